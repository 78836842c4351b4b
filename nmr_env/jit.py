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
``<root>/nmr_env-<fingerprint>`` under the first root that is writable (a read-only install or
home directory falls through to the next):

1. ``$NUMBA_CACHE_DIR`` when it is set, used as given: no check of its owner or mode, since the
   user chose it (a cache a team shares on purpose, a container's volume);
2. ``$XDG_CACHE_HOME/nmr_env`` (``~/.cache/nmr_env``);
3. ``nmr_env-cache-<uid>`` in the system's temporary directory.

A cached file is machine code and an index numba unpickles, so whoever can write the cache can
run code in every process that reads it. The default roots (2, 3) and their fingerprint
directories are therefore private: created with mode ``0700``, and an existing one (or a
symbolic link to one) that is not owned by the user, that its group or others may write, or that
sits in a directory others may write without the sticky bit (they could swap it after the check),
is refused with one warning, and kernels are compiled in every process (the run goes on, uncached):
someone else may have put it there first, which in a shared ``/tmp`` anyone can. When no root is
writable, kernels are also compiled in every process (one warning says so). A default directory
of the user's that others may read (made by an earlier version) is made ``0700``. Fingerprint
directories unused for :data:`STALE_DAYS` days are removed.

Once the directory is chosen (and checked), :func:`nmr_env.prebuilt.install` fills it from the
package's prebuilt kernels when this install's folders hold no cache there yet and the archive fits
this process; the first kernel of this package that numba compiles all the same prints one line
saying so, with what became of the prebuilt kernels.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import stat
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numba
from numba import config
from numba.core import event

from . import prebuilt

__all__ = ["CACHE", "CACHED", "CACHE_DIR", "FINGERPRINT", "HOT", "HOT_INLINE", "STALE_DAYS", "UnsafeCacheError",
           "compiled", "note_compiled"]

STALE_DAYS = 14


def _fingerprint() -> str:
    """Hash of the sources that compiled code depends on (this package and ``baselines``)."""
    h = hashlib.sha256(numba.__version__.encode())
    root = Path(__file__).resolve().parent.parent
    for package in (root / name for name in prebuilt.PACKAGES):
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


class UnsafeCacheError(Exception):
    """A default cache directory exists that someone else could write (the message says why)."""


def _check_private(path: Path) -> None:
    """Raise :class:`UnsafeCacheError` when the existing ``path`` (or the directory a symbolic link
    there points to) is not owned by this user, its group or others may write it, or it sits in a
    directory others may write without the sticky bit; a directory of this user's that others may
    read is made ``0700``."""
    if not hasattr(os, "getuid"):
        return  # no POSIX owners and modes (Windows): a profile directory is private by its ACL
    uid = os.getuid()
    link, target = os.lstat(path), os.stat(path)
    if stat.S_ISLNK(link.st_mode) and link.st_uid != uid:
        raise UnsafeCacheError(f"{path} is a symbolic link owned by uid {link.st_uid}, not by this user ({uid})")
    if target.st_uid != uid:
        raise UnsafeCacheError(f"{path} is owned by uid {target.st_uid}, not by this user ({uid})")
    if target.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise UnsafeCacheError(f"{path} is writable by its group or others (mode {stat.S_IMODE(target.st_mode):o})")
    parent = os.stat(path.parent)
    if parent.st_mode & (stat.S_IWGRP | stat.S_IWOTH) and not parent.st_mode & stat.S_ISVTX:
        # whoever may write the parent may rename the checked directory away after this check and
        # put their own in its place; a sticky parent (/tmp) lets only the owner rename it
        raise UnsafeCacheError(f"{path.parent} (where {path.name} is) is writable by its group or others "
                               f"without the sticky bit (mode {stat.S_IMODE(parent.st_mode):o})")
    if stat.S_IMODE(target.st_mode) & 0o077 and not stat.S_ISLNK(link.st_mode):
        os.chmod(path, 0o700)  # ours, made by an earlier version with the umask's mode: made private


def _private_dir(path: Path) -> bool:
    """Make ``path`` a directory only this user may write (mode 0700 when created here); ``False``
    when it cannot be created, :class:`UnsafeCacheError` when it exists and is not private."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with contextlib.suppress(FileExistsError):  # made before, by this user or not: checked below
            os.mkdir(path, 0o700)
        if not path.is_dir():
            return False
        _check_private(path)
    except OSError:
        return False
    return True


class _CompileLog(event.Listener):
    """Every function numba compiles in this process from nmr_env's import on (:func:`compiled`; a
    cache load is no compile), and once, at the first kernel of this package among them, a line
    saying that kernels compile now (once) and what became of the prebuilt ones (a process that
    compiles nothing says nothing)."""

    def __init__(self):
        self.names: list[str] = []
        self.said = False

    def on_start(self, ev) -> None:
        # defensive: an exception in a listener would abort the compile it reports
        self.note(getattr(ev.data.get("dispatcher"), "py_func", None))

    def note(self, fn) -> None:
        module = getattr(fn, "__module__", None) or ""
        if not self.said and module.split(".")[0] in prebuilt.PACKAGES:
            self.said = True
            if CACHE_DIR is None:  # the warning of the cache's choice said why
                print("nmr_env: compiling kernels for this machine, about a minute for the whole engine, in "
                      "every process (no cache)", file=sys.stderr)
            else:
                print(f"nmr_env: compiling kernels for this machine, once (about a minute for the whole engine; "
                      f"prebuilt kernels: {prebuilt.status()}); later processes load them from {CACHE_DIR}",
                      file=sys.stderr)
        self.names.append(f"{module}.{getattr(fn, '__qualname__', '?')}")

    def on_end(self, ev) -> None:
        pass


_LOG = _CompileLog()
event.register("numba:compile", _LOG)


def note_compiled(fn) -> None:
    """Log a compile numba's events do not report: a ``cfunc`` (:class:`nmr_env.controller.Kernel`)
    compiled rather than loaded from the cache."""
    _LOG.note(fn)


def compiled() -> tuple[str, ...]:
    """The functions numba compiled in this process since ``nmr_env`` was imported (``module.name``,
    in order; loads from the cache are not compiles): what the prebuilt kernels and the cache save
    shows as an empty tuple."""
    return tuple(_LOG.names)


def _choose_cache_dir(fingerprint: str) -> Path | None:
    name = f"nmr_env-{fingerprint}"
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user and _writable(Path(user) / name):
        return _use(Path(user), name)
    xdg = os.environ.get("XDG_CACHE_HOME")
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    for root in (Path(xdg) / "nmr_env" if xdg else Path.home() / ".cache" / "nmr_env",
                 Path(tempfile.gettempdir()) / f"nmr_env-cache-{uid}"):
        if _private_dir(root) and _private_dir(root / name) and _writable(root / name):
            return _use(root, name)
    return None


def _use(root: Path, name: str) -> Path:
    os.utime(root / name)
    _prune(root, root / name)
    return root / name


FINGERPRINT = _fingerprint()
"""What the cache directory is named by (``nmr_env-<FINGERPRINT>``)."""
if config.DISABLE_JIT:
    CACHE_DIR = None
    CACHE = False
else:
    try:
        CACHE_DIR = _choose_cache_dir(FINGERPRINT)
        _refused = None
    except UnsafeCacheError as e:
        CACHE_DIR, _refused = None, e
    CACHE = CACHE_DIR is not None
    if CACHE:
        # read by every cache=True decorator from here on (nmr_env's, baselines', a user's)
        config.CACHE_DIR = str(CACHE_DIR)
        prebuilt.install(CACHE_DIR, FINGERPRINT)
    elif _refused is not None:
        warnings.warn(f"nmr_env: not caching compiled code: {_refused}, so someone else could put code there that "
                      "this process would run; kernels are compiled in every process. Remove that directory (it "
                      "is made again, private), make it yours with mode 700, or set NUMBA_CACHE_DIR to a "
                      "directory you trust.", RuntimeWarning, stacklevel=2)
    else:
        warnings.warn("nmr_env: no writable directory for numba's cache (tried NUMBA_CACHE_DIR, the user cache "
                      "directory and the temporary directory); kernels are compiled in every process. Set "
                      "NUMBA_CACHE_DIR to a writable directory.", RuntimeWarning, stacklevel=2)
"""Where compiled kernels are cached (``None``: not cached)."""

CACHED = {"cache": CACHE}
HOT = {"cache": CACHE, "error_model": "numpy"}
HOT_INLINE = {**HOT, "inline": "always"}
