"""Where compiled code is cached (nmr_env.jit): a private default directory (issue 21, item 2).

A cached kernel is machine code that every later process runs, so a default cache directory that
someone else owns or may write is refused (one warning, the run goes on uncached), and one made
here is mode 0700. A ``NUMBA_CACHE_DIR`` the user sets is used as given. Tests run as root, so
"someone else" is uid 65534 (chown).
"""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OTHER_UID = 65534

# choosing the directory is all nmr_env.jit does at import, and nothing compiles at import; the
# prebuilt kernels are off (NMR_ENV_PREBUILT=0 below: their copy into a fresh directory is
# tests/test_prebuilt.py's), and only nmr_env's own warnings count
_PROBE = """
import json, warnings
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    from nmr_env import jit
print(json.dumps({"dir": None if jit.CACHE_DIR is None else str(jit.CACHE_DIR),
                  "warnings": [str(w.message) for w in caught if str(w.message).startswith("nmr_env:")]}))
"""


def _cache_dir(tmp_path: Path, **env: str) -> tuple[Path | None, list[str]]:
    """``(CACHE_DIR, warnings)`` of a fresh interpreter with HOME, TMPDIR and ``env`` set (and no
    NUMBA_CACHE_DIR or XDG_CACHE_HOME unless given)."""
    base = {k: v for k, v in os.environ.items()
            if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME", "NUMBA_DISABLE_JIT")}
    base.update({"HOME": str(tmp_path / "home"), "TMPDIR": str(tmp_path / "tmp"), "NMR_ENV_PREBUILT": "0",
                 "PYTHONPATH": str(ROOT), **env})
    (tmp_path / "tmp").mkdir(exist_ok=True)
    out = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, check=True, env=base,
                         cwd=tmp_path)
    got = json.loads(out.stdout)
    return (None if got["dir"] is None else Path(got["dir"])), got["warnings"]


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_the_default_directory_is_made_private(tmp_path):
    where, warned = _cache_dir(tmp_path)
    root = tmp_path / "home" / ".cache" / "nmr_env"
    assert where is not None and where.parent == root and where.name.startswith("nmr_env-")
    assert _mode(root) == 0o700 and _mode(where) == 0o700
    assert warned == []
    assert _cache_dir(tmp_path) == (where, [])  # and it is used again


def test_a_default_directory_of_another_user_is_refused_with_one_warning(tmp_path):
    root = tmp_path / "xdg" / "nmr_env"
    root.mkdir(parents=True, mode=0o700)
    os.chown(root, OTHER_UID, OTHER_UID)
    where, warned = _cache_dir(tmp_path, XDG_CACHE_HOME=str(tmp_path / "xdg"))
    assert where is None
    assert len(warned) == 1 and f"{root} is owned by uid {OTHER_UID}" in warned[0]
    assert list(root.iterdir()) == []  # nothing written into it


def test_a_fingerprint_directory_of_another_user_is_refused(tmp_path):
    where, _ = _cache_dir(tmp_path)
    os.chown(where, OTHER_UID, OTHER_UID)
    again, warned = _cache_dir(tmp_path)
    assert again is None and len(warned) == 1 and f"{where} is owned by uid {OTHER_UID}" in warned[0]


@pytest.mark.parametrize("mode", [0o770, 0o707, 0o777], ids=oct)
def test_a_default_directory_others_may_write_is_refused(tmp_path, mode):
    root = tmp_path / "home" / ".cache" / "nmr_env"
    root.mkdir(parents=True)
    root.chmod(mode)
    where, warned = _cache_dir(tmp_path)
    assert where is None
    assert len(warned) == 1 and f"{root} is writable by its group or others (mode {mode:o})" in warned[0]


def test_a_symbolic_link_to_another_users_directory_is_refused(tmp_path):
    theirs = tmp_path / "theirs"
    theirs.mkdir(mode=0o700)
    os.chown(theirs, OTHER_UID, OTHER_UID)
    (tmp_path / "home" / ".cache").mkdir(parents=True)
    (tmp_path / "home" / ".cache" / "nmr_env").symlink_to(theirs)
    where, warned = _cache_dir(tmp_path)
    assert where is None and len(warned) == 1 and f"owned by uid {OTHER_UID}" in warned[0]


def test_the_temporary_directory_fallback_is_checked_too(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")  # nothing can be created below a file, even by root
    planted = tmp_path / "tmp" / f"nmr_env-cache-{os.getuid()}"
    planted.mkdir(parents=True, mode=0o700)
    os.chown(planted, OTHER_UID, OTHER_UID)
    where, warned = _cache_dir(tmp_path, XDG_CACHE_HOME=str(blocker))
    assert where is None and len(warned) == 1 and f"{planted} is owned by uid {OTHER_UID}" in warned[0]
    planted.rmdir()
    where, warned = _cache_dir(tmp_path, XDG_CACHE_HOME=str(blocker))
    assert where is not None and where.parent == planted and _mode(planted) == 0o700 and warned == []


def test_numba_cache_dir_is_used_as_given(tmp_path):
    shared = tmp_path / "team-cache"
    shared.mkdir(mode=0o777)
    shared.chmod(0o777)
    os.chown(shared, OTHER_UID, OTHER_UID)  # the user's choice: a cache shared on purpose
    where, warned = _cache_dir(tmp_path, NUMBA_CACHE_DIR=str(shared))
    assert where is not None and where.parent == shared and warned == []


def test_a_directory_in_a_parent_others_may_write_without_the_sticky_bit_is_refused(tmp_path):
    shared = tmp_path / "xdg"
    shared.mkdir()
    shared.chmod(0o777)  # anyone may rename nmr_env/ here after the check and put theirs in its place
    where, warned = _cache_dir(tmp_path, XDG_CACHE_HOME=str(shared))
    assert where is None
    assert len(warned) == 1 and f"{shared} (where nmr_env is) is writable by its group or others" in warned[0]
    shared.chmod(0o1777)  # sticky, as /tmp: only the owner may rename what is in it
    where, warned = _cache_dir(tmp_path, XDG_CACHE_HOME=str(shared))
    assert where is not None and where.parent == shared / "nmr_env" and warned == []


def test_a_readable_directory_of_the_user_is_made_private(tmp_path):
    root = tmp_path / "home" / ".cache" / "nmr_env"
    root.mkdir(parents=True)
    root.chmod(0o755)  # as an earlier version made it
    where, warned = _cache_dir(tmp_path)
    assert where is not None and warned == []
    assert _mode(root) == 0o700 and _mode(where) == 0o700
