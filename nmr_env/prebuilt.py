"""Compiled kernels shipped with the package, so that a new install's first step loads instead of compiling.

    python -m nmr_env prebuild [FILE]    compile every kernel for the pinned target into FILE
                                         (default: nmr_env/prebuilt.zip, the package's own archive)

Compiling the engine costs about a minute (``docs/benchmarks/cold_start.md``) and numba's cache
is written only after that first compile, on each machine. The archive ``prebuilt.zip`` holds the
cache files of :func:`nmr_env.warmup.warm_up`'s paths, compiled for :data:`TARGET_CPU`
(``x86-64-v3``: the x86-64 psABI level that every AVX2 machine runs, tuned for none), so it is the
same on whichever machine builds it. :mod:`nmr_env.jit` calls :func:`install` once it has chosen
its private cache directory: when that directory holds no cache yet and the archive fits this
process, its files are written there, and numba loads them as its own cache from then on.

What "fits" means, each checked against the archive's manifest (a mismatch leaves the directory
alone: numba compiles as it would without the archive, and :mod:`nmr_env.jit` prints one line
saying so and why):

- the sources: the fingerprint of :mod:`nmr_env.jit` (the package's and ``baselines``' sources
  and the numba version), so an edited checkout never loads stale code;
- exact numba and llvmlite versions, the Python version and ABI flags (cache file names and the
  pickled index depend on them), and the target triple (``x86_64-unknown-linux-gnu``);
- the CPU: numba's target must be the host's (neither ``NUMBA_CPU_NAME`` nor
  ``NUMBA_CPU_FEATURES`` set; a pinned target gets exactly that target's code, compiled) and the
  host must have every feature of :data:`REQUIRED_FEATURES`. Or numba is pinned to the archive's
  own target.

How it does not change the user's code: numba keys each cached function by its signature and a
"magic tuple" (triple, CPU name, CPU features) of the codegen that compiled it. The archive's
index entries carry the pinned target's tuple; installing them rewrites that tuple to the host's,
which is what makes numba load them. Machine code for ``x86-64-v3`` runs on any host with those
features; nothing else is touched: numba's codegen, its target and its options stay the host's,
so the user's own functions (and any kernel of ours that the archive lacks) compile exactly as
before, and a user function that calls one of ours links that function's LLVM bitcode, which numba
keeps beside the machine code, and compiles it for the host. The engine's math is the same bits on
every target (:mod:`nmr_env.detmath`; ``tests/test_determinism.py``), so which code runs does not
show in a result.

numba files a module's cache under a name derived from the module's absolute directory; the
archive stores files by the package-relative directory and :func:`install` names them for where
the package is now, so one archive serves every install prefix. ``NMR_ENV_PREBUILT=0`` turns the
archive off (to measure a compile from scratch: ``benchmarks.cold_start``).
"""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

__all__ = ["ARCHIVE", "MANIFEST", "REQUIRED_FEATURES", "TARGET_CPU", "build", "install", "pack", "status"]

ARCHIVE = Path(__file__).with_name("prebuilt.zip")
"""The package's archive (absent in a checkout until ``python -m nmr_env prebuild`` made it)."""
MANIFEST = "manifest.json"
"""The archive's first member: what it was built from and for."""
FORMAT = 1
TARGET_CPU = "x86-64-v3"
"""LLVM's name for the psABI level x86-64-v3 (AVX2, BMI1/2, F16C, FMA, LZCNT, MOVBE)."""
REQUIRED_FEATURES = ("cmov", "cx8", "fxsr", "mmx", "sse", "sse2", "cx16", "sahf", "popcnt", "sse3", "sse4.1",
                     "sse4.2", "ssse3", "avx", "avx2", "bmi", "bmi2", "f16c", "fma", "lzcnt", "movbe", "xsave")
"""The features of :data:`TARGET_CPU` (the psABI's levels v1-v3, in LLVM's names): a host must have
them all to run the archive's code."""
_PACKAGES = ("nmr_env", "baselines")  # whose compiled functions the archive holds (jit's fingerprint)
_OFF = "NMR_ENV_PREBUILT"
_INDEX = ".nbi.json"  # an index in the archive: JSON data (_index_template), made a numba index by install

_status = "not installed: nothing asked for it yet"


def status() -> str:
    """What :func:`install` did in this process (one phrase: ``installed ...`` or why not)."""
    return _status


def _package_dirs() -> dict[str, Path]:
    """Package-relative name (``nmr_env/stages``) -> absolute directory, for every source folder."""
    root = Path(__file__).resolve().parent.parent
    dirs = {}
    for package in _PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            dirs.setdefault(path.parent.relative_to(root).as_posix(), path.parent)
    return dirs


def _subpath(directory: Path) -> str:
    """The name numba gives the cache folder of a module in ``directory`` (its locator's rule)."""
    from numba.core.caching import _CacheLocator

    return _CacheLocator.get_suitable_cache_subpath(str(directory / "module.py"))


def _host_magic():
    from numba.core.registry import cpu_target

    return cpu_target.target_context.codegen().magic_tuple()


def _versions() -> dict:
    import llvmlite
    import numba

    return {"numba": numba.__version__, "llvmlite": llvmlite.__version__,
            "python": f"{sys.version_info[0]}.{sys.version_info[1]}{getattr(sys, 'abiflags', '')}"}


def _unfit(manifest: dict, fingerprint: str) -> str | None:
    """Why the archive cannot serve this process (``None``: it can)."""
    from llvmlite import binding as ll
    from numba import config

    if manifest.get("format") != FORMAT:
        return f"archive format {manifest.get('format')!r}, this version reads {FORMAT}"
    if manifest.get("fingerprint") != fingerprint:
        return "it was built from other sources than these"
    for key, have in _versions().items():
        if manifest.get(key) != have:
            return f"it was built with {key} {manifest.get(key)}, this is {key} {have}"
    magic = _host_magic()
    if manifest.get("triple") != magic[0]:
        return f"it was built for {manifest.get('triple')}, this is {magic[0]}"
    if config.CPU_NAME is None and config.CPU_FEATURES is None:
        host = ll.get_host_cpu_features()
        missing = [f for f in REQUIRED_FEATURES if not host.get(f, False)]
        if missing:
            return f"this CPU lacks {', '.join(missing)} of {TARGET_CPU}"
        return None
    if (config.CPU_NAME, config.CPU_FEATURES or "") != (manifest.get("cpu"), manifest.get("features")):
        return f"numba is pinned to the target {config.CPU_NAME!r} (NUMBA_CPU_NAME), the archive's is {TARGET_CPU}"
    return None


def _write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f"{path.name}.tmp.{os.getpid()}")
    tmp.write_bytes(data)
    os.replace(tmp, path)


class _Pickled:
    """A value kept as its pickle: pickled again, it unpickles to that value (numba's index reader
    calls ``pickle.loads`` on the bytes). The archive's index entries hold the signatures this way,
    so :func:`install` never unpickles them: their types name the engine's bundles, which are not
    importable yet when :mod:`nmr_env.jit` installs the archive."""

    def __init__(self, data: bytes):
        self.data = data

    def __reduce__(self):
        return pickle.loads, (self.data,)


def _index_template(index: Path, magic) -> dict:
    """A numba index file (a pickled version string, then ``(source stamp, {(signature, magic tuple,
    hashes): data file})`` as one more pickle) as JSON data, each signature as its pickle."""
    from numba.core.serialize import dumps

    with open(index, "rb") as f:
        version = pickle.load(f)
        stamp, overloads = pickle.loads(f.read())
    entries = []
    for (sig, key_magic, hashes), name in overloads.items():
        if tuple(key_magic) != tuple(magic):
            raise RuntimeError(f"{index} holds code for {key_magic[:2]}, not for {magic[:2]}")
        entries.append({"signature": dumps(sig).hex(), "hashes": list(hashes), "data": name})
    return {"version": version, "stamp": stamp.hex(), "entries": entries}


def _index_file(template: dict, magic) -> bytes:
    """The numba index file of ``template`` (:func:`_index_template`) with ``magic`` in every key."""
    overloads = {(_Pickled(bytes.fromhex(e["signature"])), tuple(magic), tuple(e["hashes"])): e["data"]
                 for e in template["entries"]}
    return (pickle.dumps(template["version"], protocol=-1)
            + pickle.dumps((bytes.fromhex(template["stamp"]), overloads), protocol=-1))


def install(cache_dir: Path, fingerprint: str) -> str:
    """Write the archive's cache files into ``cache_dir`` for this install's folders when none of
    them holds a cache yet and the archive fits this process (module docstring). Returns (and keeps,
    for :func:`status`) what it did: ``installed ...``, ``installed earlier``, ``compiled here
    earlier`` (this install's folders already hold numba's own cache) or ``not installed: <why>``;
    only the last means that the kernels compile now."""
    global _status
    _status = _install(Path(cache_dir), fingerprint)
    return _status


def _install(cache_dir: Path, fingerprint: str) -> str:
    dirs = _package_dirs()
    root = Path(__file__).resolve().parent.parent
    # one marker per install location: the same sources installed elsewhere share the fingerprint
    # directory, but numba files their cache under other folder names
    marker = cache_dir / f"prebuilt-{_subpath(root).rsplit('_', 1)[-1][:16]}.json"
    if marker.exists():
        return "installed earlier"
    targets = {folder: cache_dir / _subpath(path) for folder, path in dirs.items()}
    if any(any(t.glob("*.nbi")) for t in targets.values() if t.is_dir()):
        return "compiled here earlier"
    if os.environ.get(_OFF, "1") == "0":
        return f"not installed: {_OFF}=0"
    if not ARCHIVE.is_file():
        return "not installed: this install has no prebuilt kernels (python -m nmr_env prebuild makes them)"
    try:
        with zipfile.ZipFile(ARCHIVE) as archive:
            manifest = json.loads(archive.read(MANIFEST))
            why = _unfit(manifest, fingerprint)
            if why is not None:
                return f"not installed: {why}"
            magic = _host_magic()
            members = [m for m in archive.namelist() if m != MANIFEST]
            unknown = sorted({m.rsplit("/", 1)[0] for m in members} - set(targets))
            if unknown:
                return f"not installed: the archive has folders this install lacks: {unknown}"
            # data files before indexes: an index never names a file that is not there yet
            for member in sorted(members, key=lambda m: m.endswith(_INDEX)):
                folder, name = member.rsplit("/", 1)
                targets[folder].mkdir(mode=0o700, exist_ok=True)
                if name.endswith(_INDEX):
                    index = _index_file(json.loads(archive.read(member)), magic)
                    _write(targets[folder] / name.removesuffix(".json"), index)
                else:
                    _write(targets[folder] / name, archive.read(member))
    except (OSError, zipfile.BadZipFile, KeyError, ValueError) as e:
        return f"not installed: the archive {ARCHIVE} cannot be read ({type(e).__name__}: {e})"
    _write(marker, json.dumps({"archive": str(ARCHIVE), **manifest}, indent=1).encode())
    return f"installed {len(members)} files for {TARGET_CPU}"


def build(out: Path = ARCHIVE, verbose: bool = True) -> dict:
    """Compile :func:`nmr_env.warmup.warm_up`'s kernels for :data:`TARGET_CPU` in a fresh process and
    a fresh cache and :func:`pack` them into ``out``. Returns the manifest."""
    out = Path(out).resolve()
    with tempfile.TemporaryDirectory(prefix="nmr_env-prebuild-") as tmp:
        env = {**os.environ, "NUMBA_CPU_NAME": TARGET_CPU, "NUMBA_CPU_FEATURES": "", "NUMBA_CACHE_DIR": tmp,
               _OFF: "0"}
        env.pop("NUMBA_DISABLE_JIT", None)
        script = ("import sys; from pathlib import Path; from nmr_env import jit, prebuilt, warmup; "
                  "seconds = warmup.warm_up(verbose=False); "
                  "prebuilt.pack(jit.CACHE_DIR, Path(sys.argv[1]), prebuilt._host_magic(), seconds)")
        subprocess.run([sys.executable, "-c", script, str(out)], env=env, check=True,
                       cwd=Path(__file__).resolve().parent.parent)
    with zipfile.ZipFile(out) as archive:
        manifest = json.loads(archive.read(MANIFEST))
        count = len(archive.namelist()) - 1
    if verbose:
        print(f"nmr_env: {count} cache files for {manifest['cpu']} in {out} ({out.stat().st_size / 1e6:.1f} MB, "
              f"compiled in {manifest['compile_seconds']:.0f} s)")
    return manifest


def pack(cache: Path, out: Path, magic, compile_seconds: float) -> dict:
    """Write the cache directory ``cache`` (numba's files of this package's kernels, compiled for the
    target of ``magic``) with its manifest to the archive ``out`` (atomically); returns the manifest."""
    from .jit import FINGERPRINT

    triple, cpu, features = magic
    manifest = {"format": FORMAT, "fingerprint": FINGERPRINT, **_versions(), "triple": triple, "cpu": cpu,
                "features": features, "required_features": list(REQUIRED_FEATURES),
                "compile_seconds": round(compile_seconds, 1)}
    folders = {_subpath(path): name for name, path in _package_dirs().items()}
    members = []
    for sub in sorted(Path(cache).iterdir()):
        if not sub.is_dir():
            continue
        if sub.name not in folders:
            raise RuntimeError(f"numba cached into {sub}, which is no source folder of {_PACKAGES}")
        for f in sorted(sub.iterdir()):
            if f.suffix == ".nbi":
                template = json.dumps(_index_template(f, magic), indent=1).encode()
                members.append((f"{folders[sub.name]}/{f.name}.json", template))
            elif f.suffix == ".nbc":
                members.append((f"{folders[sub.name]}/{f.name}", f.read_bytes()))
    out = Path(out)
    tmp_out = out.with_name(f"{out.name}.tmp.{os.getpid()}")
    with zipfile.ZipFile(tmp_out, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr(zipfile.ZipInfo(MANIFEST), json.dumps(manifest, indent=1), zipfile.ZIP_DEFLATED)
        for name, data in members:
            archive.writestr(zipfile.ZipInfo(name), data, zipfile.ZIP_DEFLATED)
    os.replace(tmp_out, out)
    return manifest


def main(argv: list[str]) -> int:
    if len(argv) > 1 or (argv and argv[0].startswith("-")):
        raise SystemExit("usage: python -m nmr_env prebuild [FILE]")
    try:
        build(Path(argv[0]) if argv else ARCHIVE)
    except (OSError, subprocess.CalledProcessError) as e:
        raise SystemExit(f"python -m nmr_env prebuild: {e}") from None
    return 0
