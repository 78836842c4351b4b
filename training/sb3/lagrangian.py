"""PPO-Lagrangian: SB3 PPO on the penalised reward ``r - lambda c``, ``lambda`` learnt by dual ascent
on the measured episode cost; a filler of the SB3 run's hooks (:class:`LagrangianHooks`).

The command is ``python -m training.lagrangian`` (:mod:`training.lagrangian`).

The constrained problem (Altman 1999; Ray, Achiam & Amodei 2019, *Benchmarking Safe Exploration in
Deep RL*), per follower and its episode of ``T`` agent steps::

    max_pi J_r(pi)   subject to   J_c(pi) = E[ sum_t c_t ] <= cost_limit

with ``c_t = info[agent]["cost"]`` (:mod:`nmr_env.cost`: the fraction of the period's samples past
``cost_margin`` of the barrier bound, plus the fraction in contact, plus 1 at a violation of
(7)-(8)), undiscounted. Its Lagrangian ``min_{lambda >= 0} max_pi J_r - lambda (J_c - cost_limit)``
is solved by alternating two steps:

- **primal**: PPO maximises the return of ``r_t - lambda c_t`` (:class:`CostPenaltyVecEnv`, below
  ``VecMonitor`` and ``VecNormalize``, so the penalty is normalised with the rest of the reward);
- **dual**: after each rollout in which follower episodes ended, a rule of :data:`DUAL_UPDATES`
  (``lagrangian.update``) moves ``lambda`` from ``C``, the mean cost of those episodes
  (:class:`DualAscentCallback`):

  - ``ascent`` (the default): projected dual ascent, ``lambda <- clip(lambda + lr_lambda (C -
    cost_limit), 0, lambda_max)`` (:func:`dual_ascent`);
  - ``pid``: the PID-controlled multiplier of Stooke, Achiam & Abbeel (2020, *Responsive Safety in
    Reinforcement Learning by PID Lagrangian Methods*, Algorithm 2) on the cost-normalised error
    ``e = (C - cost_limit) / max(C, cost_limit)`` (:func:`pid_update`).

**Why a second rule.** Dual ascent's step is the excess in cost-steps, which is unbounded above and
at most ``cost_limit`` below: a from-scratch agent whose first episodes cost hundreds of cost-steps
drives ``lambda`` to ``lambda_max`` in a few updates, and once the cost is under the limit it falls
by at most ``lr_lambda * cost_limit`` per update (0.05 with the shipped config, 2,000 updates from
the cap). The normalised error lies in ``[-1, 1]``, so rising and falling are equally fast; the
integral is clipped where it alone gives ``lambda_max`` (anti-windup), so no excess is remembered
beyond the cap; the proportional term lowers ``lambda`` at once when the cost falls under the limit,
and the derivative term (on rises only, as in the paper) damps the overshoot. Measured on the
from-scratch config (``docs/results/dual_update/``, two seeds): the integral term alone (``kp = kd
= 0``, ``configs/lagrangian/ppo_lagrangian_normalised.yaml``) kept the limit and let the multiplier
fall back to 0; with ``kp = kd = 10`` the first updates' jump buried the task reward and the limit
was not kept. ``ascent`` stays the default, since run directories written before this rule name none.

**Per-episode normalisation.** ``C - cost_limit`` is the dual gradient in the limit's own unit,
cost-steps per follower episode, so ``lr_lambda`` reads as "multiplier per cost-step of excess".
The alternative, ``T`` times the rollout's mean per-step cost, would update at every rollout, but
the env copies run in lockstep (without termination every episode is exactly ``T`` steps), so one
rollout covers the same stretch of every episode: the first one the start's transient, the next
ones the steady state. That estimate swings with the phase of the episode; the finished episodes'
cost does not. A rollout in which no episode ended leaves ``lambda`` as it is. The limit is per
follower, not per team, so it means the same on a seven-follower tree as on four.

Everything else is the SB3 run's (:func:`training.sb3.run.train`, whose :class:`~training.sb3.run.Hooks`
:class:`LagrangianHooks` fills): the env copies, the model, the training-episode metrics,
fixed-seed evaluations, ``best/`` and the checkpoints. A run directory holds what a
``training.train`` run holds (``config.yaml`` is the :class:`~training.config.TrainConfig` part, so
``training.evaluate --policies NAME=DIR`` loads it), plus:

- ``lagrangian.yaml``: the whole run config as this module reads it (``--config`` of a rerun);
- ``lagrangian.csv``: one row per rollout: agent steps, episodes ended, their mean cost and mean
  task return (without the penalty), ``lambda`` after the update (also TensorBoard ``lagrangian/*``);
- ``lagrangian.json``: the multiplier at the end (:class:`DualState`);
- ``checkpoints/rl_model_lagrangian_<N>_steps.json`` beside each ``rl_model_<N>_steps.zip``, written
  before it, so ``--resume`` restores ``lambda`` and the episode costs not yet used by an update.

``monitor.csv`` holds the penalised returns PPO maximised; the task return is in ``lagrangian.csv``.
``best/`` is the best evaluation return among the evaluations within the cost limit (``best.json``
has the evaluation's ``cost_per_follower``); before that rule it was the return alone. The shipped
policy is the final model. With ``env.terminate_on_violation: true`` an episode ends at its first violation,
so its cost stops there: a from-scratch agent should set it false and pay for the whole excursion.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import yaml
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from ..config import ConfigError, TrainConfig, check, check_resume_config, from_dict, read_yaml_mapping, to_dict
from ..runs import CsvLog, run_dir_of, side_file_of, write_atomic, write_json
from .run import Hooks
from .run import train as train_run

__all__ = [
    "CONFIG_FILE",
    "CSV_FIELDS",
    "CSV_FILE",
    "CostPenaltyVecEnv",
    "DUAL_UPDATES",
    "Dual",
    "DualAscentCallback",
    "DualState",
    "LagrangianConfig",
    "LagrangianHooks",
    "LagrangianRunConfig",
    "cost_limit_of",
    "dual_ascent",
    "keep_history",
    "load_lagrangian_config",
    "multiplier_path_of",
    "initial_dual",
    "normalised_error",
    "pid_update",
    "read_dual_of",
    "read_history",
    "save_lagrangian_config",
    "train",
]

CONFIG_FILE = "lagrangian.yaml"


CSV_FILE = "lagrangian.csv"


STATE_FILE = "lagrangian.json"


CSV_FIELDS = ("timesteps", "episodes", "episode_cost", "task_return", "lambda")


# Written into every multiplier file, so a future layout change is detected rather than misread.
STATE_FORMAT = "nmr_formation.lagrangian/2"
_STATE_FORMAT_1 = "nmr_formation.lagrangian/1"  # without the pid update's memory; still read


# ---------------------------------------------------------------------------
# configuration
# ---------------------------------------------------------------------------


def _require(ok: bool, key: str, value: Any, allowed: str) -> None:
    check(ok, f"lagrangian.{key}", value, allowed)


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and not math.isnan(v)


@dataclass(frozen=True)
class LagrangianConfig:
    """The constraint and its multiplier (the ``lagrangian`` section of a run config)."""

    cost_limit: float
    """Allowed mean episode cost per follower, in cost-steps (an agent step wholly past the margin
    costs 1, a violation 1 more); no default: the limit is the experiment's choice."""
    lr_lambda: float = 0.01
    """Dual step size: lambda changes by lr_lambda per cost-step of mean excess over the limit, after
    each rollout in which episodes ended (0: lambda stays lambda_init)."""
    lambda_init: float = 0.0
    """The multiplier at the start of a fresh run (0 with lr_lambda 0 is plain PPO, cost logged)."""
    lambda_max: float = 100.0
    """Upper clip of lambda, so an infeasible early stretch cannot bury the task reward for good
    (``ascent`` lowers lambda by at most lr_lambda * cost_limit per update; ``pid`` by up to
    ``2 kp + ki + 2 kd`` in one update, when the error swings from 1 to -1)."""
    update: str = "ascent"
    """The dual update, a name of :data:`DUAL_UPDATES`: ``ascent`` (uses ``lr_lambda``) or ``pid``
    (uses ``kp``, ``ki``, ``kd``)."""
    kp: float = 0.0
    """``pid``: lambda per unit of normalised error (the error is in ``[-1, 1]``)."""
    ki: float = 0.0
    """``pid``: lambda per unit of summed normalised error (> 0: ``lambda_max / ki`` updates of full
    excess reach the cap, as many of zero cost leave it)."""
    kd: float = 0.0
    """``pid``: lambda per unit of rise of the normalised error since the last update."""

    def __post_init__(self):
        _require(_number(self.cost_limit) and math.isfinite(self.cost_limit) and self.cost_limit >= 0,
                 "cost_limit", self.cost_limit, "a finite number >= 0")
        _require(_number(self.lr_lambda) and math.isfinite(self.lr_lambda) and self.lr_lambda >= 0,
                 "lr_lambda", self.lr_lambda, "a finite number >= 0")
        _require(_number(self.lambda_max) and self.lambda_max > 0, "lambda_max", self.lambda_max,
                 "a number > 0 (.inf: no clip)")
        _require(_number(self.lambda_init) and 0 <= self.lambda_init <= self.lambda_max, "lambda_init",
                 self.lambda_init, f"a number in [0, lambda_max = {self.lambda_max}]")
        _require(isinstance(self.update, str) and self.update in DUAL_UPDATES, "update", self.update,
                 f"one of {sorted(DUAL_UPDATES)}")
        for name in ("kp", "ki", "kd"):
            value = getattr(self, name)
            _require(_number(value) and math.isfinite(value) and value >= 0, name, value, "a finite number >= 0")
        if self.update == "pid":
            _require(self.ki > 0, "ki", self.ki, "a number > 0 with update: pid (the integral holds lambda "
                     "where the cost meets the limit)")
            _require(math.isfinite(self.lambda_max), "lambda_max", self.lambda_max,
                     "finite with update: pid (the integral's clip is lambda_max / ki)")
            _require(self.cost_limit > 0, "cost_limit", self.cost_limit, "a number > 0 with update: pid (with "
                     "limit 0 its normalised error is never negative: lambda could never fall)")
        else:
            for name in ("kp", "ki", "kd"):  # a gain the rule never reads is a mistake, not a setting
                _require(getattr(self, name) == 0, name, getattr(self, name), "0 with update: ascent (the gains "
                         "are update: pid's)")


@dataclass(frozen=True)
class LagrangianRunConfig:
    """A run: the :class:`~training.config.TrainConfig` keys at the top level of the YAML file, and
    the ``lagrangian`` section (:class:`LagrangianConfig`)."""

    train: TrainConfig
    """Env, PPO, normalisation, evaluation and bookkeeping, as for ``training.train``."""
    lagrangian: LagrangianConfig
    """The cost limit and the dual ascent."""


def load_lagrangian_config(path: str | Path, **overrides: Any) -> LagrangianRunConfig:
    """Read a run config; keyword ``overrides`` replace top-level training keys (``total_timesteps``)."""
    path = Path(path)
    data = read_yaml_mapping(path)
    if "lagrangian" not in data:
        raise ConfigError(f"{path}: no 'lagrangian' section (it needs at least lagrangian.cost_limit)")
    section = data.pop("lagrangian")
    data.update({k: v for k, v in overrides.items() if v is not None})
    try:
        return LagrangianRunConfig(from_dict(TrainConfig, data), from_dict(LagrangianConfig, section, "lagrangian"))
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None


def save_lagrangian_config(cfg: LagrangianRunConfig, path: str | Path) -> None:
    """Write ``cfg`` in the format :func:`load_lagrangian_config` reads (atomically)."""
    # asdict, not to_dict: YAML writes a float inf as .inf itself, to_dict would make it a string.
    doc = {**to_dict(cfg.train), "lagrangian": asdict(cfg.lagrangian)}
    write_atomic(Path(path), yaml.safe_dump(doc, sort_keys=False).encode())


def cost_limit_of(run_dir: Path) -> float | None:
    """The cost limit of a PPO-Lagrangian run directory (its ``lagrangian.yaml``); None for a plain run."""
    if not (run_dir / CONFIG_FILE).exists():
        return None
    return load_lagrangian_config(run_dir / CONFIG_FILE).lagrangian.cost_limit


# ---------------------------------------------------------------------------
# the multiplier
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Dual:
    """The multiplier and what a dual update remembers between updates."""

    lam: float
    """The multiplier in use."""
    integral: float = 0.0
    """``pid``: the clipped sum of normalised errors (:func:`pid_update`)."""
    error: float = 0.0
    """``pid``: the normalised error of the last update."""


def dual_ascent(lam: float, episode_costs: Sequence[float], cfg: LagrangianConfig) -> float:
    """One projected dual step: ``clip(lam + lr_lambda (mean(episode_costs) - cost_limit), 0,
    lambda_max)``; ``lam`` unchanged when no episode ended."""
    if len(episode_costs) == 0:
        return lam
    step = cfg.lr_lambda * (float(np.mean(episode_costs)) - cfg.cost_limit)
    return float(min(max(lam + step, 0.0), cfg.lambda_max))


def initial_dual(cfg: LagrangianConfig) -> Dual:
    """A fresh run's :class:`Dual`: ``lambda_init``, and for ``pid`` the integral that alone gives it
    (``lambda_init / ki``), so the first update goes on from ``lambda_init`` instead of from 0."""
    return Dual(cfg.lambda_init, cfg.lambda_init / cfg.ki if cfg.ki > 0 else 0.0)


def _ascent(dual: Dual, episode_costs: Sequence[float], cfg: LagrangianConfig) -> Dual:
    return Dual(dual_ascent(dual.lam, episode_costs, cfg), dual.integral, dual.error)


def normalised_error(cost: float, limit: float) -> float:
    """``(cost - limit) / max(cost, limit)``, in ``[-1, 1]``: 1 far above the limit, -1 at zero cost
    under a positive limit, 0 at the limit (and when both are 0)."""
    scale = max(cost, limit)
    return (cost - limit) / scale if scale > 0 else 0.0


def pid_update(dual: Dual, episode_costs: Sequence[float], cfg: LagrangianConfig) -> Dual:
    """The PID-controlled multiplier (Stooke et al. 2020, Algorithm 2) on the normalised error
    ``e`` of the mean episode cost (:func:`normalised_error`)::

        I      <- clip(I + e, 0, lambda_max / ki)      (anti-windup: I alone never exceeds the cap)
        lambda <- clip(kp e + ki I + kd max(e - e_prev, 0), 0, lambda_max)

    ``dual`` unchanged when no episode ended. With ``kp = kd = 0`` it is dual ascent on the
    normalised error, clipped."""
    if len(episode_costs) == 0:
        return dual
    e = normalised_error(float(np.mean(episode_costs)), cfg.cost_limit)
    integral = min(max(dual.integral + e, 0.0), cfg.lambda_max / cfg.ki)
    lam = cfg.kp * e + cfg.ki * integral + cfg.kd * max(e - dual.error, 0.0)
    return Dual(float(min(max(lam, 0.0), cfg.lambda_max)), float(integral), float(e))


DUAL_UPDATES = MappingProxyType({"ascent": _ascent, "pid": pid_update})
"""The dual updates by name (``lagrangian.update``): ``(Dual, episode costs, config) -> Dual``."""


@dataclass(frozen=True)
class DualState:
    """What ``--resume`` needs of the dual ascent: the content of a multiplier file."""

    lam: float
    """The multiplier in use."""
    pending: tuple[float, ...] = ()
    """Costs of the episodes that ended since the last update (used by the next one)."""
    timesteps: int = 0
    """Agent steps of the model at which the state was taken."""
    integral: float = 0.0
    """The ``pid`` update's integral (:class:`Dual`; 0 for ``ascent``)."""
    error: float = 0.0
    """The ``pid`` update's last normalised error."""

    def __post_init__(self):
        if not (_number(self.lam) and math.isfinite(self.lam) and self.lam >= 0):
            raise ValueError(f"lam = {self.lam!r} is invalid; allowed: a finite number >= 0")
        if not (_number(self.integral) and math.isfinite(self.integral) and self.integral >= 0):
            raise ValueError(f"integral = {self.integral!r} is invalid; allowed: a finite number >= 0")
        if not (_number(self.error) and -1.0 <= self.error <= 1.0):
            raise ValueError(f"error = {self.error!r} is invalid; allowed: a number in [-1, 1]")
        if not all(_number(c) and math.isfinite(c) and c >= 0 for c in self.pending):
            raise ValueError(f"pending = {self.pending!r} is invalid; allowed: finite episode costs >= 0")
        if isinstance(self.timesteps, bool) or not isinstance(self.timesteps, int) or self.timesteps < 0:
            raise ValueError(f"timesteps = {self.timesteps!r} is invalid; allowed: an integer >= 0")

    @property
    def dual(self) -> Dual:
        return Dual(self.lam, self.integral, self.error)

    def save(self, path: str | Path) -> None:
        write_json(Path(path), {"format": STATE_FORMAT, "lambda": self.lam, "pending": list(self.pending),
                                "timesteps": self.timesteps, "integral": self.integral, "error": self.error})

    @classmethod
    def load(cls, path: str | Path) -> DualState:
        path = Path(path)
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            raise ValueError(f"{path}: not a readable multiplier file ({type(e).__name__}: {e})") from None
        if not isinstance(doc, dict) or doc.get("format") not in (STATE_FORMAT, _STATE_FORMAT_1):
            found = doc.get("format") if isinstance(doc, dict) else None
            raise ValueError(f"{path}: format = {found!r}; expected {STATE_FORMAT!r} (or {_STATE_FORMAT_1!r})")
        try:
            # format 1 (before the pid update) has no integral and error: dual ascent needs neither
            memory = (doc["integral"], doc["error"]) if doc["format"] == STATE_FORMAT else (0.0, 0.0)
            return cls(doc["lambda"], tuple(doc["pending"]), doc["timesteps"], *memory)
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"{path}: {type(e).__name__}: {e}") from None


def multiplier_path_of(model_path: str | Path) -> Path:
    """Where the multiplier of a model file lives: ``<prefix>_lagrangian_<N>_steps.json`` beside a
    checkpoint ``<prefix>_<N>_steps.zip``, else ``lagrangian.json`` in the model's directory."""
    return side_file_of(model_path, "lagrangian", STATE_FILE)


def read_dual_of(model_path: str | Path) -> DualState:
    """The multiplier saved with ``model_path``; a checkpoint without one (of ``training.train``)
    cannot continue a Lagrangian run, since lambda would restart from lambda_init."""
    path = multiplier_path_of(model_path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: missing; a Lagrangian run resumes from one of its own checkpoints, "
                                "whose multiplier file lies beside the model")
    return DualState.load(path)


class CostPenaltyVecEnv(VecEnvWrapper):
    """Rewards ``r - lam * c`` per slot, ``c`` the step's ``info["cost"]``.

    At the end of a slot's episode its info also holds ``episode_cost`` (the sum of ``c``, the env's
    episode metric ``cost``) and ``episode_task_return`` (the sum of ``r``, without the penalty).
    ``lam`` is set by :class:`DualAscentCallback` between rollouts.
    """

    def __init__(self, venv: VecEnv, lam: float = 0.0):
        super().__init__(venv)
        self.lam = float(lam)
        self._cost = np.zeros(self.num_envs)
        self._task = np.zeros(self.num_envs)

    def reset(self) -> VecEnvObs:
        self._cost[:] = 0.0
        self._task[:] = 0.0
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        try:
            cost = np.array([info["cost"] for info in infos], dtype=np.float64)
        except KeyError:
            raise KeyError("CostPenaltyVecEnv needs info['cost'] in every slot's info (nmr_env >= the safety "
                           "cost); the wrapped env gives none") from None
        self._cost += cost
        self._task += rewards
        for slot in np.flatnonzero(dones):
            infos[slot]["episode_cost"] = float(self._cost[slot])
            infos[slot]["episode_task_return"] = float(self._task[slot])
        self._cost[dones] = 0.0
        self._task[dones] = 0.0
        return obs, (rewards - self.lam * cost).astype(rewards.dtype), dones, infos


class DualAscentCallback(BaseCallback):
    """Collect the finished episodes' costs at each step; at the end of each rollout update the
    multiplier (the config's rule of :data:`DUAL_UPDATES`), hand it to ``penalty``, log
    ``lagrangian/*`` and append a row to ``csv_path``."""

    def __init__(self, cfg: LagrangianConfig, penalty: CostPenaltyVecEnv, csv_path: Path):
        super().__init__()
        self.cfg = cfg
        self.penalty = penalty
        self.dual = initial_dual(cfg)
        self.log = CsvLog(csv_path, CSV_FIELDS)
        self.pending: list[float] = []
        self.returns: list[float] = []

    def restore(self, state: DualState) -> None:
        self.dual = state.dual
        self.penalty.lam = state.lam
        self.pending = list(state.pending)

    def state(self) -> DualState:
        return DualState(self.dual.lam, tuple(self.pending), int(self.model.num_timesteps), self.dual.integral,
                         self.dual.error)

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            if "episode_cost" in info:
                self.pending.append(info["episode_cost"])
                self.returns.append(info["episode_task_return"])
        return True

    def _on_rollout_end(self) -> None:
        self.dual = DUAL_UPDATES[self.cfg.update](self.dual, self.pending, self.cfg)
        lam = self.dual.lam
        n = len(self.pending)
        cost = float(np.mean(self.pending)) if n else math.nan
        task = float(np.mean(self.returns)) if self.returns else math.nan
        self.penalty.lam = lam
        self.logger.record("lagrangian/lambda", lam)
        self.logger.record("lagrangian/cost_limit", self.cfg.cost_limit)
        self.logger.record("lagrangian/episodes", n)
        if n:
            self.logger.record("lagrangian/episode_cost", cost)
        if self.returns:
            self.logger.record("lagrangian/task_return", task)
        self.log.append([int(self.model.num_timesteps), n, cost, task, lam])
        self.pending, self.returns = [], []


def read_history(path: str | Path) -> list[dict[str, float]]:
    """The rows of a ``lagrangian.csv`` as numbers, without a killed run's partial last line."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such multiplier history")
    return [{k: float(v) for k, v in zip(CSV_FIELDS, r, strict=True)} for r in CsvLog(path, CSV_FIELDS).rows()]


def keep_history(path: Path, start: int) -> None:
    """A resumed run's ``lagrangian.csv``: the rows before the checkpoint (an abandoned continuation's
    later rows go). A checkpoint at the last step of a rollout is written before that rollout's dual
    update (SB3 calls ``on_step`` before ``on_rollout_end``), so the row at ``start`` records an
    update the checkpoint's multiplier does not have: it goes too, and the resumed run redoes it."""
    log = CsvLog(path, CSV_FIELDS)
    log.restart([r for r in log.rows() if int(r[0]) < start])


# ---------------------------------------------------------------------------
# the run's hooks
# ---------------------------------------------------------------------------


class LagrangianHooks(Hooks):
    """PPO-Lagrangian as a filler of the SB3 run's hooks: the penalty wrapper below the monitor,
    the dual ascent as a callback, the multiplier beside every checkpoint and at the end."""

    own_files = (CONFIG_FILE, CSV_FILE, STATE_FILE)
    best_metrics = ("cost_per_follower",)

    def __init__(self, cfg: LagrangianRunConfig):
        self.cfg = cfg
        self.penalty: CostPenaltyVecEnv | None = None
        self.ascent: DualAscentCallback | None = None
        self.resumed: DualState | None = None

    @property
    def label(self) -> str:
        lam = self.cfg.lagrangian.lambda_init if self.penalty is None else self.penalty.lam
        return f" (PPO-Lagrangian, cost_limit {self.cfg.lagrangian.cost_limit:g}, lambda {lam:g})"

    def check_resume(self, resume: Path) -> None:
        saved = run_dir_of(resume) / CONFIG_FILE
        if not saved.is_file():
            raise ConfigError(f"--resume {resume}: no {CONFIG_FILE} in its run directory {saved.parent}, so the "
                              "Lagrangian settings it was trained with cannot be checked")
        # the same allowed list as the run's own config (training.config.RESUMABLE_KEYS)
        check_resume_config(to_dict(self.cfg.lagrangian), to_dict(load_lagrangian_config(saved).lagrangian),
                            str(saved))
        self.resumed = read_dual_of(resume)

    def start(self, out: Path) -> None:
        save_lagrangian_config(self.cfg, out / CONFIG_FILE)

    def wrap_env(self, venv: VecEnv) -> VecEnv:
        self.penalty = CostPenaltyVecEnv(venv, self.cfg.lagrangian.lambda_init)
        return self.penalty

    def callbacks(self, out: Path, model: PPO) -> list[BaseCallback]:
        keep_history(out / CSV_FILE, model.num_timesteps)
        self.ascent = DualAscentCallback(self.cfg.lagrangian, self.penalty, out / CSV_FILE)
        if self.resumed is not None:
            self.ascent.restore(self.resumed)
        return [self.ascent]

    def best_admissible(self, evaluation: dict[str, float]) -> bool:
        """``best/`` is the best return among the evaluations within the cost limit (the mean
        episode cost per follower on the evaluation seeds, the limit's own unit)."""
        return evaluation["cost_per_follower"] <= self.cfg.lagrangian.cost_limit

    def checkpoint_files(self, model_path: Path) -> None:
        self.ascent.state().save(multiplier_path_of(model_path))

    def finish(self, out: Path, model: PPO) -> dict[str, Any]:
        final = self.ascent.state()
        final.save(out / STATE_FILE)  # before model.zip: a run whose model exists has its multiplier
        history = read_history(out / CSV_FILE)
        measured = [r for r in history if r["episodes"] > 0]
        return {"lagrangian": {"cost_limit": self.cfg.lagrangian.cost_limit, "lambda": final.lam,
                               "lambda_peak": max((r["lambda"] for r in history), default=final.lam),
                               "last_episode_cost": measured[-1]["episode_cost"] if measured else None}}


def train(cfg: LagrangianRunConfig, out: str | Path, resume: str | Path | None = None,
          force: bool = False) -> Path:
    """Train (or resume from checkpoint ``resume``) and save the run under ``out``; returns ``out``.

    The SB3 run (:func:`training.sb3.run.train`) with :class:`LagrangianHooks`: nothing is written
    before the device, ``out``, the checkpoint, its statistics and its multiplier and every env copy
    are checked.
    """
    return train_run(cfg.train, out, resume, force, LagrangianHooks(cfg))
