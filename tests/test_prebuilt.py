"""The prebuilt kernels (nmr_env.prebuilt, issue 18 item 2): an archive compiled for x86-64-v3 is
installed into a fresh cache, numba loads it instead of compiling, and an archive that does not fit
is left alone with the reason said. The whole archive, installed from a wheel into two prefixes,
is tested in tests/test_packaging.py."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from numba import config

from nmr_env import prebuilt

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(config.DISABLE_JIT, reason="the archive holds compiled code")

# nmr_env.jit.compiled(): every compile since nmr_env's import (its first module), by name
_COUNT = """
import json, os, sys
from nmr_env import jit
def compiles_since(k=0):
    return [name.rsplit(".", 1)[-1] for name in jit.compiled()[k:]]
"""

# compiled for the archive's target, into a fresh cache, then packed as python -m nmr_env prebuild packs
_BUILD = """
import sys
from pathlib import Path
from nmr_env import detmath, jit, prebuilt
value = detmath.exp(0.3)
prebuilt.pack(jit.CACHE_DIR, Path(sys.argv[1]), prebuilt.host_magic(), 0.0, jit.FINGERPRINT)
print(value.hex())
"""

# a process of the host's target whose cache is fresh: the archive is installed, then used
_USE = _COUNT + """
from pathlib import Path
from nmr_env import detmath, jit, prebuilt
at_import = compiles_since()
prebuilt.ARCHIVE = Path(sys.argv[1])
os.environ["NMR_ENV_PREBUILT"] = "1"
first = prebuilt.install(jit.CACHE_DIR, jit.FINGERPRINT)
value = detmath.exp(0.3)
print(json.dumps({"first": first, "again": prebuilt.install(jit.CACHE_DIR, jit.FINGERPRINT),
                  "at_import": at_import, "compiles": compiles_since(len(at_import)), "value": value.hex()}))
"""


def _python(code: str, *args: str, cache: Path, **env: str) -> subprocess.CompletedProcess:
    environ = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "NMR_ENV_"))}
    environ.update(NUMBA_CACHE_DIR=str(cache), NMR_ENV_PREBUILT="0", **env)
    run = subprocess.run([sys.executable, "-c", code, *args], cwd=ROOT, env=environ, capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    return run


@pytest.fixture(scope="module")
def small_archive(tmp_path_factory) -> tuple[Path, str]:
    """An archive of one kernel (detmath.exp) compiled for x86-64-v3, and the value it computed."""
    tmp = tmp_path_factory.mktemp("prebuilt")
    archive = tmp / "small.zip"
    run = _python(_BUILD, str(archive), cache=tmp / "build", NUMBA_CPU_NAME=prebuilt.TARGET_CPU,
                  NUMBA_CPU_FEATURES="")
    return archive, run.stdout.split()[-1]


@pytest.mark.skipif(not prebuilt.host_fits(), reason="this CPU lacks a feature of x86-64-v3")
def test_an_archive_is_installed_into_a_fresh_cache_and_loaded_instead_of_compiled(small_archive, tmp_path):
    archive, built_value = small_archive
    with zipfile.ZipFile(archive) as z:
        manifest = json.loads(z.read(prebuilt.MANIFEST))
        names = z.namelist()
    assert manifest["cpu"] == "x86-64-v3" and manifest["features"] == ""
    assert any(n.startswith("nmr_env/detmath.exp-") and n.endswith(".nbi.json") for n in names)
    out = json.loads(_python(_USE, str(archive), cache=tmp_path / "use").stdout.splitlines()[-1])
    assert out["at_import"] == []  # importing nmr_env compiles nothing
    assert out["first"].startswith("installed ") and out["again"] == "installed earlier (for the installing host's CPU)"
    assert out["compiles"] == []  # loaded from the archive's files
    assert out["value"] == built_value
    # whatever goes wrong in an install, import goes on: a marker that is not what it should be
    marker = next((tmp_path / "use").rglob("prebuilt-*.json"))
    marker.write_text("[1, 2]")
    broken = json.loads(_python(_USE, str(archive), cache=tmp_path / "use").stdout.splitlines()[-1])
    assert broken["first"].startswith("installed earlier, but its marker ") and broken["compiles"] == []


def test_an_archive_of_other_sources_or_versions_is_refused_with_the_reason(small_archive, tmp_path):
    archive, _ = small_archive
    with zipfile.ZipFile(archive) as z:
        members = {n: z.read(n) for n in z.namelist()}
    manifest = json.loads(members[prebuilt.MANIFEST])
    cases = {"fingerprint": ("0" * 16, "built from other sources"),
             "numba": ("0.1.0", "built with numba 0.1.0, this is numba "),
             "llvmlite": ("0.1.0", "built with llvmlite 0.1.0"),
             "python": ("2.7", "built with python 2.7"),
             "triple": ("aarch64-unknown-linux-gnu", "built for aarch64-unknown-linux-gnu")}
    for field, (value, reason) in cases.items():
        other = tmp_path / f"{field}.zip"
        with zipfile.ZipFile(other, "w") as z:
            for name, data in members.items():
                z.writestr(name, json.dumps({**manifest, field: value}) if name == prebuilt.MANIFEST else data)
        out = json.loads(_python(_USE, str(other), cache=tmp_path / field).stdout.splitlines()[-1])
        assert out["first"].startswith("not installed: ") and reason in out["first"], (field, out["first"])
        assert out["compiles"] == ["exp"]  # left alone: numba compiles as it would without an archive
        assert not list((tmp_path / field).rglob("prebuilt-*.json"))


def test_a_pinned_target_gets_its_own_code_and_the_first_compile_says_why(small_archive, tmp_path):
    archive, _ = small_archive
    run = _python(_USE, str(archive), cache=tmp_path / "generic", NUMBA_CPU_NAME="generic")
    out = json.loads(run.stdout.splitlines()[-1])
    assert out["first"] == ("not installed: numba's target is pinned (NUMBA_CPU_NAME 'generic'; the archive is "
                            "for NUMBA_CPU_NAME 'x86-64-v3')")
    assert out["compiles"] == ["exp"]
    # the line of a process whose kernels compile: once, at the first compile, with why
    lines = [line for line in run.stderr.splitlines() if line.startswith("nmr_env: compiling")]
    assert len(lines) == 1 and "prebuilt kernels: not installed: numba's target is pinned" in lines[0]
    # the name alone keeps the host's features: not the archive's target either
    named = _python(_USE, str(archive), cache=tmp_path / "named", NUMBA_CPU_NAME="x86-64-v3")
    assert json.loads(named.stdout.splitlines()[-1])["first"] == (
        "not installed: numba's target is pinned (NUMBA_CPU_FEATURES unset; the archive is for NUMBA_CPU_FEATURES '')")
    # the archive's own target, both variables: its code serves
    own = _python(_USE, str(archive), cache=tmp_path / "own", NUMBA_CPU_NAME="x86-64-v3", NUMBA_CPU_FEATURES="")
    assert json.loads(own.stdout.splitlines()[-1])["compiles"] == []


def test_a_process_pinned_to_another_target_after_the_install_compiles_and_says_so(small_archive, tmp_path):
    archive, _ = small_archive
    first = json.loads(_python(_USE, str(archive), cache=tmp_path / "c").stdout.splitlines()[-1])
    assert first["first"].startswith("installed ")
    run = _python(_USE, str(archive), cache=tmp_path / "c", NUMBA_CPU_NAME="generic")
    out = json.loads(run.stdout.splitlines()[-1])
    assert out["first"] == ("not installed: installed earlier for numba's target {'cpu_name': None, 'cpu_features': "
                            "None}, this process's is {'cpu_name': 'generic', 'cpu_features': ''} (None: the host's)")
    assert out["compiles"] == ["exp"]
    assert "nmr_env: compiling kernels" in run.stderr


_SYMLINKED = _COUNT + """
from pathlib import Path
from nmr_env import detmath, prebuilt
value = detmath.exp(0.3)
print(json.dumps({"status": prebuilt.status(), "compiles": compiles_since(), "file": detmath.__file__}))
"""


@pytest.mark.skipif(not prebuilt.host_fits(), reason="this CPU lacks a feature of x86-64-v3")
def test_an_install_reached_through_a_symbolic_link_is_filled_where_numba_looks(small_archive, tmp_path):
    """numba names a module's cache folder after its path as imported, links kept: the archive goes
    there, not to the folders of the link's target."""
    archive, _ = small_archive
    tree = tmp_path / "tree"
    for package in prebuilt.PACKAGES:
        shutil.copytree(ROOT / package, tree / package, ignore=shutil.ignore_patterns("__pycache__", "*.zip"))
    shutil.copy(archive, tree / "nmr_env" / prebuilt.ARCHIVE.name)
    (tmp_path / "link").symlink_to(tree, target_is_directory=True)
    environ = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "NMR_ENV_"))}
    environ.update(NUMBA_CACHE_DIR=str(tmp_path / "cache"), PYTHONPATH=str(tmp_path / "link"))
    run = subprocess.run([sys.executable, "-c", _SYMLINKED], cwd=tmp_path, env=environ, capture_output=True,
                         text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    out = json.loads(run.stdout.splitlines()[-1])
    assert out["file"].startswith(str(tmp_path / "link")) and out["status"].startswith("installed ")
    assert out["compiles"] == []


_FAILING = _COUNT + """
from pathlib import Path
from nmr_env import detmath, jit, prebuilt
prebuilt.ARCHIVE = Path(sys.argv[1])
os.environ["NMR_ENV_PREBUILT"] = "1"
real = prebuilt._write
def failing(path, data):
    if path.name.endswith(".nbi"):
        raise OSError(28, "No space left on device")
    real(path, data)
prebuilt._write = failing
failed = prebuilt.install(jit.CACHE_DIR, jit.FINGERPRINT)
left = sorted(p.name for p in Path(jit.CACHE_DIR).rglob("*") if p.is_file() and p.suffix in (".nbc", ".nbi", ".tmp"))
prebuilt._write = real
again = prebuilt.install(jit.CACHE_DIR, jit.FINGERPRINT)
detmath.exp(0.3)
print(json.dumps({"failed": failed, "left": left, "again": again, "compiles": compiles_since()}))
"""


def test_a_failed_install_removes_what_it_wrote_and_the_next_one_succeeds(small_archive, tmp_path):
    archive, _ = small_archive
    out = json.loads(_python(_FAILING, str(archive), cache=tmp_path / "c").stdout.splitlines()[-1])
    assert out["failed"].startswith("not installed: writing into ") and "No space left on device" in out["failed"]
    assert out["left"] == []  # nothing half-written stays behind
    assert out["again"].startswith("installed ") and out["compiles"] == []


def test_a_missing_feature_is_named(monkeypatch, small_archive):
    from llvmlite import binding as ll

    archive, _ = small_archive
    with zipfile.ZipFile(archive) as z:
        manifest = json.loads(z.read(prebuilt.MANIFEST))
    host = dict(ll.get_host_cpu_features())
    host.update(avx2=False, fma=False)
    monkeypatch.setattr(ll, "get_host_cpu_features", lambda: host)
    monkeypatch.setattr(config, "CPU_NAME", None)
    monkeypatch.setattr(config, "CPU_FEATURES", None)
    from nmr_env.jit import FINGERPRINT

    assert prebuilt._unfit(manifest, FINGERPRINT) == "this CPU lacks avx2, fma of x86-64-v3"


def test_a_cache_compiled_here_is_not_overwritten(small_archive, tmp_path):
    archive, _ = small_archive
    warm = _COUNT + ("from nmr_env import detmath\ndetmath.exp(0.3)\n")
    _python(warm, cache=tmp_path / "warm")
    out = json.loads(_python(_USE, str(archive), cache=tmp_path / "warm").stdout.splitlines()[-1])
    assert out["first"] == "compiled here earlier" and out["compiles"] == []
