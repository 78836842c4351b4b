"""A training run's directory: its file names, atomic writes, checkpoint names, logs, guard.

Every name a run directory holds is defined here once. An SB3 run (:mod:`training.sb3.run`)
writes ``model.zip`` (the SB3 model), ``vecnormalize.npz`` (the normalisation statistics,
:class:`NormStats`), ``config.yaml`` and, once finished, ``train_info.json``; ``best/`` holds the
same files for the best evaluation plus ``best.json`` (that evaluation), ``checkpoints/`` holds
``rl_model_<N>_steps.zip`` beside its side files ``rl_model_<kind>_<N>_steps.<ext>``
(:func:`checkpoint_name`, :func:`side_file_of`: the statistics ``vecnormalize``, a
Lagrangian run's multiplier ``lagrangian``). A MARL run (:mod:`training.marl`) writes
``config.yaml``, ``train_info.json``, ``checkpoints/``, ``logs/`` and its own ``model.pt``.

Why data-only: SB3 pickles its ``VecNormalize``, and unpickling a file runs whatever code the
file names, so a crafted model directory would run code when evaluated. The statistics here are
plain arrays read with ``numpy.load(allow_pickle=False)``; old pickled ``.pkl`` statistics raise
:class:`PickledStatsError` unread (``python -m training.convert_stats DIR`` converts trusted ones).
A ``model.zip`` is checked whole before SB3 reads it (:func:`read_model_data`), so a truncated
copy names its cause.

Every file is written under a temporary name and renamed into place (:func:`write_atomic`): a
run killed while saving leaves the previous complete file, never half of one. The CSV logs
(``evaluations.csv``, ``lagrangian.csv``, ``progress.csv``) are :class:`CsvLog`: each row one
write, a killed run's partial last row dropped on reading, the rows past a resumed checkpoint
trimmed away on resume (:meth:`CsvLog.restart`), so a resumed run's log stays one curve.
"""

from __future__ import annotations

import csv
import importlib
import io
import json
import os
import platform
import re
import shutil
import zipfile
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

__all__ = [
    "BEST_DIR",
    "BEST_FILE",
    "CHECKPOINTS_DIR",
    "CONFIG_FILE",
    "EVALUATIONS_FILE",
    "FINISHED_FILES",
    "INFO_FILE",
    "LOCK_FILE",
    "LOGS_DIR",
    "MODEL_FILE",
    "MONITOR_FILE",
    "RUN_FILES",
    "STATS_FILE",
    "CsvLog",
    "NormStats",
    "PickledStatsError",
    "RunLock",
    "RunLockedError",
    "check_out",
    "checkpoint_name",
    "clear_run",
    "csv_bytes",
    "pickled_entries",
    "read_model_data",
    "read_stats_of",
    "run_dir_of",
    "side_file_of",
    "stats_path_of",
    "swap_in",
    "versions",
    "write_atomic",
    "write_json",
]

MODEL_FILE = "model.zip"
STATS_FILE = "vecnormalize.npz"
CONFIG_FILE = "config.yaml"
INFO_FILE = "train_info.json"
EVALUATIONS_FILE = "evaluations.csv"
MONITOR_FILE = "monitor.csv"
BEST_DIR = "best"
BEST_FILE = "best.json"
CHECKPOINTS_DIR = "checkpoints"
LOGS_DIR = "logs"
# Files that only a finished run has: a new run must not overwrite them unasked.
FINISHED_FILES = (MODEL_FILE, INFO_FILE)
# Files of a run that has started but not finished: a fresh run refuses them, --resume continues them.
UNFINISHED_FILES = (BEST_DIR, CHECKPOINTS_DIR, EVALUATIONS_FILE)
# Everything an SB3 run writes into its directory; force clears exactly these, nothing else there.
RUN_FILES = (MODEL_FILE, STATS_FILE, "vecnormalize.pkl", INFO_FILE, EVALUATIONS_FILE, MONITOR_FILE,
             BEST_DIR, CHECKPOINTS_DIR, LOGS_DIR, ".best.tmp", ".best.old")

# Written into every statistics file, so a future layout change is detected rather than misread.
STATS_FORMAT = "nmr_formation.vecnormalize/1"
# A checkpoint's model file: <prefix>_<N>_steps.zip (SB3's naming, which older runs also used).
_CHECKPOINT = re.compile(r"(.*)_(\d+)_steps\.zip")
CHECKPOINT_PREFIX = "rl_model"


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same directory and a rename."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def swap_in(new: Path, target: Path, old: Path) -> None:
    """Replace the directory ``target`` by ``new`` (written beside it) with two renames: ``target``
    (if any) to ``old``, ``new`` to ``target``; ``old`` is removed. A process killed between the two
    renames leaves ``new`` and ``old`` for its owner to finish the swap from."""
    shutil.rmtree(old, ignore_errors=True)
    if target.exists():
        target.rename(old)
    new.rename(target)
    shutil.rmtree(old, ignore_errors=True)


def write_json(path: Path, doc: Any) -> None:
    """``doc`` as indented JSON, atomically (``train_info.json``, ``best.json``, multiplier files)."""
    write_atomic(path, json.dumps(doc, indent=1).encode())


# ---------------------------------------------------------------------------
# checkpoint names
# ---------------------------------------------------------------------------


def checkpoint_name(steps: int) -> str:
    """The model file of the checkpoint at ``steps`` agent steps: ``rl_model_<steps>_steps.zip``."""
    return f"{CHECKPOINT_PREFIX}_{steps}_steps.zip"


def side_file_of(model_path: str | Path, kind: str, run_file: str) -> Path:
    """Where a file that belongs to a model lives: ``<prefix>_<kind>_<N>_steps<ext>`` beside a
    checkpoint ``<prefix>_<N>_steps.zip`` (``ext`` that of ``run_file``), else ``run_file`` in the
    model's directory (a run's or ``best/``'s own)."""
    model_path = Path(model_path)
    m = _CHECKPOINT.fullmatch(model_path.name)
    if m:
        return model_path.with_name(f"{m.group(1)}_{kind}_{m.group(2)}_steps{Path(run_file).suffix}")
    return model_path.with_name(run_file)


# ---------------------------------------------------------------------------
# the output directory
# ---------------------------------------------------------------------------

# flock is POSIX: on Windows RunLock does nothing (runs there are not guarded against each other)
fcntl = importlib.import_module("fcntl") if os.name == "posix" else None

LOCK_FILE = ".run.lock"
"""The lock file of a run directory (:class:`RunLock`); it stays after the run, unlocked."""


class RunLockedError(RuntimeError):
    """Another process is writing the run directory."""


class RunLock:
    """An exclusive lock on a run directory while a run writes it: ``flock`` on
    ``out/.run.lock``, taken without waiting. A second run into the same directory fails at once,
    naming the process that holds it; the kernel releases the lock when its process ends, however
    it ends (a run killed with SIGKILL leaves no stale lock), so no lock is ever cleaned up by hand.
    Where ``flock`` does not exist (Windows) the directory is not locked."""

    def __init__(self, out: Path):
        self.out = Path(out)
        self._fd: int | None = None

    def __enter__(self) -> RunLock:
        if fcntl is None:  # no flock (Windows): runs there are not guarded against each other
            return self
        self.out.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.out / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 64).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise RunLockedError(f"--out {self.out} is being written by another run (pid {holder}); wait for it "
                                 "to end or choose another --out") from None
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        self._fd = fd
        return self

    def __exit__(self, *exc: object) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor releases the flock
            self._fd = None


def run_dir_of(checkpoint: Path) -> Path:
    """The run directory a checkpoint belongs to: ``RUN/checkpoints/<name>.zip`` -> ``RUN``, a
    ``RUN/model.zip`` (or another file in it) -> ``RUN``."""
    checkpoint = Path(checkpoint)
    return checkpoint.parent.parent if checkpoint.parent.name == CHECKPOINTS_DIR else checkpoint.parent


def check_out(out: Path, resume: Path | None, force: bool, unfinished: Sequence[str] = ()) -> None:
    """Refuse ``out`` when it is a file, holds a finished run (unless ``force``) or, for a fresh
    run, an unfinished one (:data:`UNFINISHED_FILES` and a variant's own ``unfinished`` files)."""
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"--out {out} is a file, not a directory")
    if force:
        return
    finished = [n for n in FINISHED_FILES if (out / n).exists()]
    if finished:
        raise FileExistsError(f"--out {out} holds a finished run ({', '.join(finished)}); choose another "
                              "--out, or pass --force (train(..., force=True)) to overwrite it")
    if resume is None:
        left = [n for n in (*UNFINISHED_FILES, *unfinished) if (out / n).exists()]
        if left:
            raise FileExistsError(f"--out {out} holds an unfinished run ({', '.join(left)}); continue it with "
                                  f"--resume {out / CHECKPOINTS_DIR}/{CHECKPOINT_PREFIX}_<N>_steps.zip, "
                                  "or pass --force to start over")


def clear_run(out: Path, own: Sequence[str] = ()) -> None:
    """Remove what a run writes (:data:`RUN_FILES`, a variant's ``own`` files), nothing else."""
    for name in (*RUN_FILES, *own):
        p = out / name
        if p.is_dir():
            shutil.rmtree(p)
        else:
            p.unlink(missing_ok=True)
    for p in out.glob("monitor_resume_*.csv"):
        p.unlink()


def versions(*packages: str) -> dict[str, str]:
    """The Python version and each (already imported) package's ``__version__``, for ``train_info.json``."""
    return {"python": platform.python_version(),
            **{name: importlib.import_module(name).__version__ for name in packages}}


# ---------------------------------------------------------------------------
# CSV logs
# ---------------------------------------------------------------------------


def csv_bytes(rows: Sequence[Sequence[Any]]) -> bytes:
    """``rows`` as CSV text (``csv.writer``'s dialect), encoded."""
    buf = io.StringIO()
    csv.writer(buf).writerows(rows)
    return buf.getvalue().encode()


class CsvLog:
    """A CSV log of a run: a header, then one row per event, its first column the agent steps.

    Each row is appended with one write, so a killed run leaves at most a partial last row;
    :meth:`rows` drops that one and refuses any other malformed row (a complete row has one
    value per column, an integer first and numbers, or nothing, after it).
    """

    def __init__(self, path: Path, header: Sequence[str]):
        self.path = Path(path)
        self.header = list(header)

    def rows(self) -> list[list[str]]:
        """The complete rows as written (strings); none when the file does not exist."""
        if not self.path.exists():
            return []
        with open(self.path, newline="") as f:
            lines = list(csv.reader(f))
        if not lines:
            return []
        if lines[0] != self.header:
            raise ValueError(f"{self.path}: header {lines[0]} is not that of this log ({self.header})")
        rows = lines[1:]
        bad = [i for i, r in enumerate(rows) if not self._complete(r)]
        if bad and bad != [len(rows) - 1]:
            raise ValueError(f"{self.path}: row {bad[0] + 2} is malformed: {rows[bad[0]]}")
        return [r for i, r in enumerate(rows) if i not in bad]

    def _complete(self, row: list[str]) -> bool:
        if len(row) != len(self.header) or not row[0].isdigit():
            return False
        try:
            [float(x) for x in row[1:] if x != ""]
        except ValueError:
            return False
        return True

    def restart(self, rows: Sequence[Sequence[Any]] = ()) -> None:
        """Rewrite the log (atomically) as its header and ``rows``: a fresh log, or a resumed run's
        rows up to its checkpoint, so an abandoned continuation's rows leave the curve."""
        write_atomic(self.path, csv_bytes([self.header, *rows]))

    def append(self, row: Sequence[Any]) -> None:
        """Add one row in one write (a killed run leaves at most a partial last line)."""
        with open(self.path, "ab") as f:
            f.write(csv_bytes([row]))


# ---------------------------------------------------------------------------
# normalisation statistics
# ---------------------------------------------------------------------------


class PickledStatsError(ValueError):
    """Statistics stored as a pickle: refused unread, since unpickling can run code."""


@dataclass(frozen=True)
class NormStats:
    """The state of an SB3 ``VecNormalize`` as plain numbers: the content of ``vecnormalize.npz``."""

    obs_mean: np.ndarray
    """Running mean of each observation entry, shape ``(obs_dim,)``."""
    obs_var: np.ndarray
    """Running variance of each observation entry, shape ``(obs_dim,)``."""
    obs_count: float
    """Number of observations behind the running moments (SB3 starts it at 1e-4)."""
    ret_mean: float
    """Running mean of the discounted return (its variance scales the rewards)."""
    ret_var: float
    """Running variance of the discounted return."""
    ret_count: float
    """Number of returns behind the running moments."""
    clip_obs: float
    """Normalised observations are clipped to +-clip_obs."""
    clip_reward: float
    """Normalised rewards are clipped to +-clip_reward."""
    epsilon: float
    """Added to the variances before the square root."""
    gamma: float
    """Discount of the running return."""
    norm_obs: bool
    """Whether observations are normalised."""
    norm_reward: bool
    """Whether rewards are normalised."""

    def __post_init__(self):
        for name in ("obs_mean", "obs_var"):
            v = getattr(self, name)
            if not (isinstance(v, np.ndarray) and v.ndim == 1 and v.dtype == np.float64 and np.isfinite(v).all()):
                raise ValueError(f"{name} must be a 1-D array of finite float64, got {v!r}")
        if self.obs_var.shape != self.obs_mean.shape or (self.obs_var < 0).any():
            raise ValueError(f"obs_var must be >= 0 with the shape of obs_mean {self.obs_mean.shape}, "
                             f"got {self.obs_var!r}")
        for name, ok, allowed in (("obs_count", _positive, "> 0"), ("ret_count", _positive, "> 0"),
                                  ("clip_obs", _positive, "> 0"), ("clip_reward", _positive, "> 0"),
                                  ("epsilon", _positive, "> 0"), ("ret_var", _nonnegative, ">= 0"),
                                  ("ret_mean", _finite, "finite")):
            v = getattr(self, name)
            if not (isinstance(v, float) and ok(v)):
                raise ValueError(f"{name} = {v!r} is invalid; allowed: a number {allowed}")
        if not (isinstance(self.gamma, float) and 0 < self.gamma <= 1):
            raise ValueError(f"gamma = {self.gamma!r} is invalid; allowed: in (0, 1]")
        for name in ("norm_obs", "norm_reward"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be true or false, got {getattr(self, name)!r}")

    @classmethod
    def of(cls, vecnorm: Any) -> NormStats:
        """The statistics of a live (or unpickled) SB3 ``VecNormalize``."""
        return cls(
            obs_mean=np.array(vecnorm.obs_rms.mean, dtype=np.float64),
            obs_var=np.array(vecnorm.obs_rms.var, dtype=np.float64),
            obs_count=float(vecnorm.obs_rms.count),
            ret_mean=float(vecnorm.ret_rms.mean),
            ret_var=float(vecnorm.ret_rms.var),
            ret_count=float(vecnorm.ret_rms.count),
            clip_obs=float(vecnorm.clip_obs),
            clip_reward=float(vecnorm.clip_reward),
            epsilon=float(vecnorm.epsilon),
            gamma=float(vecnorm.gamma),
            norm_obs=bool(vecnorm.norm_obs),
            norm_reward=bool(vecnorm.norm_reward),
        )

    def save(self, path: str | Path) -> None:
        """Write an uncompressed ``.npz`` of plain arrays (atomically)."""
        buf = io.BytesIO()
        np.savez(buf, format=np.array(STATS_FORMAT), **{f.name: np.asarray(getattr(self, f.name))
                                                         for f in fields(self)})
        write_atomic(Path(path), buf.getvalue())

    @classmethod
    def load(cls, path: str | Path) -> NormStats:
        """Read a file written by :meth:`save`; never unpickles (``allow_pickle=False``)."""
        path = Path(path)
        if path.suffix == ".pkl" or _is_pickle(path):
            raise PickledStatsError(
                f"{path} is a pickle, which can run code when loaded; convert it with "
                f"`python -m training.convert_stats {path.parent}` if you trust it")
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except (ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error) as e:
            raise ValueError(f"{path}: not a readable statistics file ({type(e).__name__}: {e})") from None
        if str(arrays.get("format", "")) != STATS_FORMAT:
            raise ValueError(f"{path}: format = {str(arrays.get('format'))!r}; expected {STATS_FORMAT!r}")
        names = [f.name for f in fields(cls)]
        missing = [n for n in names if n not in arrays]
        if missing:
            raise ValueError(f"{path}: missing field(s) {missing}")
        kw: dict[str, Any] = {}
        for n in names:
            a = arrays[n]
            if n in ("obs_mean", "obs_var"):
                kw[n] = a
            elif n in ("norm_obs", "norm_reward"):
                kw[n] = bool(a) if a.dtype == np.bool_ and a.ndim == 0 else a
            else:
                kw[n] = float(a) if a.dtype.kind == "f" and a.ndim == 0 else a
        try:
            return cls(**kw)
        except ValueError as e:
            raise ValueError(f"{path}: {e}") from None

    def check_settings(self, expected: dict[str, Any], where: str) -> None:
        """Raise naming each setting (``norm_obs``, ``clip_obs``, ...) that differs from ``expected``."""
        bad = {k: (getattr(self, k), v) for k, v in expected.items() if getattr(self, k) != v}
        if bad:
            raise ValueError(f"{where}: the statistics were saved with "
                             + ", ".join(f"{k} = {s!r} (the config says {c!r})" for k, (s, c) in bad.items()))

    def apply_to(self, vecnorm: Any) -> None:
        """Continue training with these statistics: copy the running moments into a live ``VecNormalize``."""
        if vecnorm.obs_rms.mean.shape != self.obs_mean.shape:
            raise ValueError(f"statistics of {self.obs_mean.shape[0]} observation entries, the env has "
                             f"{vecnorm.obs_rms.mean.shape[0]}")
        vecnorm.obs_rms.mean = self.obs_mean.copy()
        vecnorm.obs_rms.var = self.obs_var.copy()
        vecnorm.obs_rms.count = self.obs_count
        vecnorm.ret_rms.mean = np.float64(self.ret_mean)
        vecnorm.ret_rms.var = np.float64(self.ret_var)
        vecnorm.ret_rms.count = self.ret_count

    def vecnormalize(self) -> Any:
        """An SB3 ``VecNormalize`` for inference (``training=False``, no venv): ``normalize_obs`` as saved."""
        # stable_baselines3: the train extra, needed only by an SB3 policy
        from stable_baselines3.common.running_mean_std import RunningMeanStd
        from stable_baselines3.common.vec_env import VecNormalize

        obs_rms = RunningMeanStd(shape=self.obs_mean.shape)
        obs_rms.mean, obs_rms.var, obs_rms.count = self.obs_mean.copy(), self.obs_var.copy(), self.obs_count
        ret_rms = RunningMeanStd(shape=())
        ret_rms.mean, ret_rms.var, ret_rms.count = np.float64(self.ret_mean), np.float64(self.ret_var), self.ret_count
        # The state SB3 itself restores when it unpickles a VecNormalize (__setstate__, venv None):
        # normalize_obs then runs SB3's own arithmetic, so actions match the pickled object's exactly.
        vecnorm = VecNormalize.__new__(VecNormalize)
        vecnorm.__setstate__({
            "observation_space": gym.spaces.Box(-np.inf, np.inf, self.obs_mean.shape, np.float32),
            "norm_obs_keys": None, "obs_rms": obs_rms, "ret_rms": ret_rms, "clip_obs": self.clip_obs,
            "clip_reward": self.clip_reward, "gamma": self.gamma, "epsilon": self.epsilon,
            "training": False, "norm_obs": self.norm_obs, "norm_reward": self.norm_reward,
            "old_obs": np.array([]), "old_reward": np.array([]),
        })
        return vecnorm


def _finite(v: float) -> bool:
    return bool(np.isfinite(v))


def _positive(v: float) -> bool:
    return _finite(v) and v > 0


def _nonnegative(v: float) -> bool:
    return _finite(v) and v >= 0


def _is_pickle(path: Path) -> bool:
    # Protocol 2+ pickles start with PROTO (0x80); an .npz is a zip ("PK").
    try:
        with open(path, "rb") as f:
            return f.read(1) == b"\x80"
    except OSError:
        return False


def stats_path_of(model_path: str | Path) -> Path:
    """Where the statistics of a model file live: ``<prefix>_vecnormalize_<N>_steps.npz`` beside a
    checkpoint ``<prefix>_<N>_steps.zip``, else ``vecnormalize.npz`` in the model's directory."""
    return side_file_of(model_path, "vecnormalize", STATS_FILE)


def read_stats_of(model_path: str | Path, required: bool, why: str = "") -> NormStats | None:
    """The statistics beside ``model_path``; ``None`` when absent and not ``required``.

    An old pickled ``.pkl`` in their place raises :class:`PickledStatsError` without being read.
    """
    path = stats_path_of(model_path)
    if path.exists():
        return NormStats.load(path)
    pickled = path.with_suffix(".pkl")
    if pickled.exists():
        NormStats.load(pickled)  # raises PickledStatsError, naming the conversion command
    if required:
        raise FileNotFoundError(f"{path}: missing; {why or 'the model needs its normalisation statistics'}")
    return None


# ---------------------------------------------------------------------------
# SB3 model archives
# ---------------------------------------------------------------------------


def read_model_data(path: str | Path) -> dict[str, Any]:
    """The JSON ``data`` entry of an SB3 ``model.zip``, after checking every member's CRC.

    Pickled entries stay as SB3 wrote them (``{":serialized:": ...}``, see :func:`pickled_entries`).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such model file")
    try:
        with zipfile.ZipFile(path) as z:
            bad = z.testzip()
            if bad is not None:
                raise ValueError(f"member {bad!r} fails its CRC check")
            missing = sorted({"data", "policy.pth"} - set(z.namelist()))
            if missing:
                raise ValueError(f"member(s) {missing} missing")
            data = json.loads(z.read("data").decode())
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error, UnicodeDecodeError) as e:
        raise ValueError(f"{path} is truncated or corrupt ({type(e).__name__}: {e}); copy it again or "
                         "use another checkpoint") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: its 'data' entry is not a JSON object")
    return data


def pickled_entries(data: dict[str, Any]) -> set[str]:
    """Keys of a model's ``data`` that SB3 stored with cloudpickle (loading them would run code)."""
    return {k for k, v in data.items() if isinstance(v, dict) and ":serialized:" in v}
