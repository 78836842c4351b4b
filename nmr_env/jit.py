"""Compiler options shared by the kernels, and where their compiled code is cached.

Options of the physics-step hot loop:

- ``error_model="numpy"``: a division by zero gives inf/nan, which the engine reports as a
  diverged team, instead of a zero test on every division;
- no fast-math flags at all: the engine's loops over robots run partly vectorised and partly
  scalar (the remainder lanes, or a single env's four followers), and both must round alike
  for a team's trajectory not to depend on where in the batch it sits. Reciprocal divisions
  (``arcp``) and multiply-add contraction are each applied differently to vector and scalar
  code by the backend; the hot loops divide by precomputed constants where it matters instead.

Every kernel that runs per robot and physics step uses :data:`HOT`; the small helpers inside
the engine's robot loops use :data:`HOT_INLINE` (inlined by numba, which is what lets LLVM
vectorise those loops); other compiled functions use :data:`CACHED`.

The cache
---------
numba keys a cached function by its own source file only: a kernel whose file did not change
keeps its cached machine code even when what it was compiled against did (the row constants of
:mod:`nmr_env.layout`, an inlined helper of another module). So the compiled code of ``nmr_env``
and ``baselines`` is cached in a directory named by a fingerprint of their sources and of the
numba version: any change of either compiles everything afresh, once. The directory is
``$NUMBA_CACHE_DIR/nmr_env-<fingerprint>`` when ``NUMBA_CACHE_DIR`` is set, else
``$XDG_CACHE_HOME/nmr_env`` (``~/.cache/nmr_env``), else a directory in the system's temporary
directory; the first that is writable (a read-only install or home directory falls through to
the next). When none is, kernels are compiled in every process (one warning says so).
Fingerprint directories unused for :data:`STALE_DAYS` days are removed.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
import time
import warnings
from pathlib import Path

import numba
from numba import config

__all__ = ["CACHE", "CACHED", "CACHE_DIR", "HOT", "HOT_INLINE", "STALE_DAYS"]

STALE_DAYS = 14


def _fingerprint() -> str:
    """Hash of the sources that compiled code depends on (this package and ``baselines``)."""
    h = hashlib.sha256(numba.__version__.encode())
    here = Path(__file__).resolve().parent
    for package in (here, here.parent / "baselines"):
        for path in sorted(package.rglob("*.py")):
            h.update(path.relative_to(package.parent).as_posix().encode())
            h.update(path.read_bytes())
    return h.hexdigest()[:16]


def _writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError:
        return False
    return True


def _prune(root: Path, keep: Path) -> None:
    """Remove fingerprint directories under ``root`` not used for STALE_DAYS days."""
    limit = time.time() - STALE_DAYS * 86400
    for old in root.glob("nmr_env-*"):
        try:
            if old != keep and old.is_dir() and old.stat().st_mtime < limit:
                shutil.rmtree(old, ignore_errors=True)
        except OSError:
            pass


def _choose_cache_dir() -> Path | None:
    user = os.environ.get("NUMBA_CACHE_DIR")
    roots = [Path(user)] if user else []
    xdg = os.environ.get("XDG_CACHE_HOME")
    roots.append(Path(xdg) / "nmr_env" if xdg else Path.home() / ".cache" / "nmr_env")
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    roots.append(Path(tempfile.gettempdir()) / f"nmr_env-cache-{uid}")
    name = f"nmr_env-{_fingerprint()}"
    for root in roots:
        if _writable(root / name):
            os.utime(root / name)
            _prune(root, root / name)
            return root / name
    return None


if config.DISABLE_JIT:
    CACHE_DIR = None
    CACHE = False
else:
    CACHE_DIR = _choose_cache_dir()
    CACHE = CACHE_DIR is not None
    if CACHE:
        # read by every cache=True decorator from here on (nmr_env's, baselines', a user's)
        config.CACHE_DIR = str(CACHE_DIR)
    else:
        warnings.warn("nmr_env: no writable directory for numba's cache (tried NUMBA_CACHE_DIR, the user cache "
                      "directory and the temporary directory); kernels are compiled in every process. Set "
                      "NUMBA_CACHE_DIR to a writable directory.", RuntimeWarning, stacklevel=2)
"""Where compiled kernels are cached (``None``: not cached)."""

CACHED = {"cache": CACHE}
HOT = {"cache": CACHE, "error_model": "numpy"}
HOT_INLINE = {**HOT, "inline": "always"}
