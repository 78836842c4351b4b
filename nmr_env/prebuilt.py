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
alone: numba compiles as it would without the archive, and the first kernel it compiles prints one
line saying so and why, :mod:`nmr_env.jit`):

- the sources: the fingerprint of :mod:`nmr_env.jit` (the package's and ``baselines``' sources
  and the numba version), so an edited checkout never loads stale code;
- exact numba and llvmlite versions, numpy's minor version (numba types numpy calls by it), the
  Python version and ABI flags (cache file names and the pickled index depend on them), and the
  target triple (``x86_64-unknown-linux-gnu``);
- the CPU: numba's target must be the host's (neither ``NUMBA_CPU_NAME`` nor
  ``NUMBA_CPU_FEATURES`` set; a pinned target gets exactly that target's code, compiled) and the
  host must have every feature of :data:`REQUIRED_FEATURES`. Or numba is pinned to the archive's
  own target, both variables.

One process installs at a time (a lock file beside the marker); the marker is written last and a
failed install removes what it wrote, so a half-filled cache never passes for a complete one. The
archive is built with every other ``NUMBA_`` setting of the builder's environment removed.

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
the package is now, so one archive serves every install prefix. ``NMR_ENV_PREBUILT=0`` keeps the
archive out of a fresh cache (to measure a compile from scratch: ``benchmarks.cold_start``); a
cache it was installed into earlier keeps what it holds.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import pickle
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import llvmlite
import numba
import numpy as np
from llvmlite import binding as ll
from numba import config
from numba.core.caching import UserProvidedCacheLocator
from numba.core.registry import cpu_target
from numba.core.serialize import dumps

try:
    import fcntl
except ImportError:  # Windows: no flock; concurrent first processes there may install twice (the same files)
    fcntl = None

__all__ = ["ARCHIVE", "MANIFEST", "PACKAGES", "REQUIRED_FEATURES", "TARGET_CPU", "build", "host_fits", "host_magic",
           "install", "pack", "status"]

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
PACKAGES = ("nmr_env", "baselines")
"""The packages whose compiled functions the archive holds (and whose sources :mod:`nmr_env.jit`
fingerprints)."""
_OFF = "NMR_ENV_PREBUILT"
_INDEX = ".nbi.json"  # an index in the archive: JSON data (_index_template), made a numba index by install

_status = "not installed: nothing asked for it yet"


def status() -> str:
    """What :func:`install` did in this process (one phrase: ``installed ...`` or why not)."""
    return _status


def _root() -> Path:
    # numba names a module's cache folder after os.path.abspath of its file, symbolic links kept:
    # resolving them here would fill folders numba never reads
    return Path(os.path.abspath(__file__)).parent.parent


def _package_dirs() -> dict[str, Path]:
    """Package-relative name (``nmr_env/stages``) -> absolute directory, for every source folder."""
    root, dirs = _root(), {}
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            dirs.setdefault(path.parent.relative_to(root).as_posix(), path.parent)
    return dirs


def _subpath(directory: Path) -> str:
    """The name numba gives the cache folder of a module in ``directory`` (its locator's rule)."""
    return UserProvidedCacheLocator.get_suitable_cache_subpath(str(directory / "module.py"))


def host_magic() -> tuple[str, str, str]:
    """numba's key of this process's code generator: ``(triple, CPU name, CPU features)``."""
    return tuple(cpu_target.target_context.codegen().magic_tuple())


def _missing_features() -> list[str]:
    host = ll.get_host_cpu_features()
    return [f for f in REQUIRED_FEATURES if not host.get(f, False)]


def host_fits() -> bool:
    """Whether this CPU has every feature of :data:`TARGET_CPU` (so the archive's code runs here)."""
    return not _missing_features()


def _versions() -> dict:
    numpy = ".".join(np.__version__.split(".")[:2])  # numba's typing of numpy differs across minors
    return {"numba": numba.__version__, "llvmlite": llvmlite.__version__, "numpy": numpy,
            "python": f"{sys.version_info[0]}.{sys.version_info[1]}{getattr(sys, 'abiflags', '')}"}


def _target_unfit(manifest: dict) -> str | None:
    """Why numba's target in this process is not one the archive's code is for (``None``: it is)."""
    if config.CPU_NAME is None and config.CPU_FEATURES is None:
        missing = _missing_features()
        return f"this CPU lacks {', '.join(missing)} of {TARGET_CPU}" if missing else None
    # a pinned target gets exactly that target's code: the archive's only if both match
    # (NUMBA_CPU_NAME alone keeps the host's features)
    for var, have, want in (("NUMBA_CPU_NAME", config.CPU_NAME, manifest.get("cpu")),
                            ("NUMBA_CPU_FEATURES", config.CPU_FEATURES, manifest.get("features"))):
        if have != want:
            shown = "unset" if have is None else repr(have)
            return f"numba's target is pinned ({var} {shown}; the archive is for {var} {want!r})"
    return None


def _unfit(manifest: dict, fingerprint: str) -> str | None:
    """Why the archive cannot serve this process (``None``: it can)."""
    if manifest.get("format") != FORMAT:
        return f"archive format {manifest.get('format')!r}, this version reads {FORMAT}"
    if manifest.get("fingerprint") != fingerprint:
        return "it was built from other sources than these"
    for key, have in _versions().items():
        if manifest.get(key) != have:
            return f"it was built with {key} {manifest.get(key)}, this is {key} {have}"
    triple = host_magic()[0]
    if manifest.get("triple") != triple:
        return f"it was built for {manifest.get('triple')}, this is {triple}"
    return _target_unfit(manifest)


def _write(path: Path, data: bytes) -> None:
    """``data`` into ``path`` through a temporary file of a unique name (two processes, or two
    containers with the same pid, never share one), removed on failure."""
    fd, tmp = tempfile.mkstemp(prefix=f"{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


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
    it never raises (it runs at import).

    One process at a time installs (a lock file in ``cache_dir``); the marker file that says it is
    done is written last, and a failed install removes what it wrote, so a later process tries again."""
    global _status
    try:
        _status = _install(Path(cache_dir), fingerprint)
    except Exception as e:  # called at import: whatever goes wrong here, nmr_env imports and compiles
        _status = f"not installed: {type(e).__name__}: {e}"
    return _status


@contextlib.contextmanager
def _locked(cache_dir: Path):
    """An exclusive lock on ``cache_dir/prebuilt.lock`` while the block runs, or none where there is
    no flock, the file cannot be opened (a directory shared with another user) or the filesystem
    refuses locks (NFS without a lock daemon): the install is then unserialised, as numba's own
    cache writes are."""
    lock = None
    if fcntl is not None:
        try:
            lock = open(cache_dir / "prebuilt.lock", "a")  # noqa: SIM115 (closed in finally)
            fcntl.flock(lock, fcntl.LOCK_EX)
        except OSError:
            if lock is not None:
                lock.close()
            lock = None
    try:
        yield
    finally:
        if lock is not None:
            lock.close()  # releases the lock


def _pinned() -> dict:
    """numba's target settings of this process (``None``: left to the host)."""
    return {"cpu_name": config.CPU_NAME, "cpu_features": config.CPU_FEATURES}


def _install(cache_dir: Path, fingerprint: str) -> str:
    # one marker per install location: the same sources installed elsewhere share the fingerprint
    # directory, but numba files their cache under other folder names
    marker = cache_dir / f"prebuilt-{_subpath(_root()).rsplit('_', 1)[-1][:16]}.json"
    if not marker.exists():
        if os.environ.get(_OFF, "1") == "0":
            return f"not installed: {_OFF}=0"
        with _locked(cache_dir):
            if not marker.exists():
                return _install_locked(cache_dir, fingerprint, marker)
    try:
        installed_for = json.loads(marker.read_text())["target"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        return f"installed earlier, but its marker {marker} cannot be read ({type(e).__name__}: {e})"
    # the index keys name the target of the process that installed them: another one compiles its own
    if installed_for != _pinned():
        return (f"not installed: installed earlier for numba's target {installed_for}, this process's is "
                f"{_pinned()} (None: the host's)")
    return "installed earlier (for the installing host's CPU)"


def _install_locked(cache_dir: Path, fingerprint: str, marker: Path) -> str:
    targets = {folder: cache_dir / _subpath(path) for folder, path in _package_dirs().items()}
    if any(any(t.glob("*.nbi")) for t in targets.values() if t.is_dir()):
        return "compiled here earlier"
    if not ARCHIVE.is_file():
        return "not installed: this install has no prebuilt kernels"
    try:
        with zipfile.ZipFile(ARCHIVE) as archive:
            manifest = json.loads(archive.read(MANIFEST))
            why = _unfit(manifest, fingerprint)
            members = {m: archive.read(m) for m in archive.namelist() if m != MANIFEST} if why is None else {}
    except Exception as e:  # a damaged archive: zipfile, zlib or json errors alike
        return f"not installed: the archive {ARCHIVE} cannot be read ({type(e).__name__}: {e})"
    if why is not None:
        return f"not installed: {why}"
    unknown = sorted({m.rsplit("/", 1)[0] for m in members} - set(targets))
    if unknown:
        return f"not installed: the archive has folders this install lacks: {unknown}"
    magic, written = host_magic(), []
    try:
        # data files before indexes: an index never names a file that is not there yet
        for member in sorted(members, key=lambda m: m.endswith(_INDEX)):
            folder, name = member.rsplit("/", 1)
            targets[folder].mkdir(mode=0o700, exist_ok=True)
            if name.endswith(_INDEX):
                path, data = targets[folder] / name.removesuffix(".json"), _index_file(json.loads(members[member]),
                                                                                     magic)
            else:
                path, data = targets[folder] / name, members[member]
            _write(path, data)
            written.append(path)
        _write(marker, json.dumps({"archive": str(ARCHIVE), "target": _pinned(), **manifest}, indent=1).encode())
    except Exception as e:
        for path in written:  # a half-filled cache would read as "compiled here earlier" for good
            with contextlib.suppress(OSError):
                path.unlink()
        return f"not installed: writing into {cache_dir} failed ({type(e).__name__}: {e})"
    return f"installed {len(members)} files for {TARGET_CPU}"


def build(out: Path = ARCHIVE, verbose: bool = True) -> dict:
    """Compile :func:`nmr_env.warmup.warm_up`'s kernels for :data:`TARGET_CPU` in a fresh process and
    a fresh cache and :func:`pack` them into ``out``. Returns the manifest."""
    out = Path(out).resolve()
    with tempfile.TemporaryDirectory(prefix="nmr_env-prebuild-") as tmp:
        # every other NUMBA_ setting (NUMBA_OPT, NUMBA_BOUNDSCHECK, ...) would change the shipped code
        env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
        env.update(NUMBA_CPU_NAME=TARGET_CPU, NUMBA_CPU_FEATURES="", NUMBA_CACHE_DIR=tmp, **{_OFF: "0"})
        script = ("import sys; from pathlib import Path; from nmr_env import jit, prebuilt, warmup; "
                  "seconds = warmup.warm_up(verbose=False); "
                  "prebuilt.pack(jit.CACHE_DIR, Path(sys.argv[1]), prebuilt.host_magic(), seconds, jit.FINGERPRINT)")
        subprocess.run([sys.executable, "-c", script, str(out)], env=env, check=True, cwd=_root())
    with zipfile.ZipFile(out) as archive:
        manifest = json.loads(archive.read(MANIFEST))
        count = len(archive.namelist()) - 1
    if verbose:
        print(f"nmr_env: {count} cache files for {manifest['cpu']} in {out} ({out.stat().st_size / 1e6:.1f} MB, "
              f"compiled in {manifest['compile_seconds']:.0f} s)")
    return manifest


def pack(cache: Path, out: Path, magic, compile_seconds: float, fingerprint: str) -> dict:
    """Write the cache directory ``cache`` (numba's files of this package's kernels, compiled for the
    target of ``magic`` from the sources of ``fingerprint``, :data:`nmr_env.jit.FINGERPRINT`) with its
    manifest to the archive ``out`` (atomically); returns the manifest."""
    triple, cpu, features = magic
    manifest = {"format": FORMAT, "fingerprint": fingerprint, **_versions(), "triple": triple, "cpu": cpu,
                "features": features, "required_features": list(REQUIRED_FEATURES),
                "compile_seconds": round(compile_seconds, 1)}
    folders = {_subpath(path): name for name, path in _package_dirs().items()}
    members = []
    for sub in sorted(Path(cache).iterdir()):
        if not sub.is_dir():
            continue
        if sub.name not in folders:
            raise RuntimeError(f"numba cached into {sub}, which is no source folder of {PACKAGES}")
        for f in sorted(sub.iterdir()):
            if f.suffix == ".nbi":
                template = json.dumps(_index_template(f, magic), indent=1).encode()
                members.append((f"{folders[sub.name]}/{f.name}.json", template))
            elif f.suffix == ".nbc":
                members.append((f"{folders[sub.name]}/{f.name}", f.read_bytes()))
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr(zipfile.ZipInfo(MANIFEST), json.dumps(manifest, indent=1), zipfile.ZIP_DEFLATED)
        for name, data in members:
            archive.writestr(zipfile.ZipInfo(name), data, zipfile.ZIP_DEFLATED)
    _write(Path(out), buffer.getvalue())
    return manifest


def main(argv: list[str]) -> int:
    if len(argv) > 1 or (argv and argv[0].startswith("-")):
        raise SystemExit("usage: python -m nmr_env prebuild [FILE]")
    try:
        build(Path(argv[0]) if argv else ARCHIVE)
    except (OSError, subprocess.CalledProcessError) as e:
        raise SystemExit(f"python -m nmr_env prebuild: {e}") from None
    return 0
