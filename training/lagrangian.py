"""PPO-Lagrangian: SB3 PPO on the penalised reward ``r - lambda c``, ``lambda`` learnt by dual ascent
on the measured episode cost.

``python -m training.lagrangian --config configs/lagrangian/ppo_lagrangian.yaml [--total-timesteps N]
[--seed S] [--out DIR] [--resume CKPT] [--force] [--no-progress-bar]``

The constrained problem (Altman 1999; Ray, Achiam & Amodei 2019, *Benchmarking Safe Exploration in
Deep RL*), per follower and its episode of ``T`` agent steps::

    max_pi J_r(pi)   subject to   J_c(pi) = E[ sum_t c_t ] <= cost_limit

with ``c_t = info[agent]["cost"]`` (:mod:`nmr_env.cost`: the fraction of the period's samples past
``cost_margin`` of the barrier bound, plus the fraction in contact, plus 1 at a violation of
(7)-(8)), undiscounted. Its Lagrangian ``min_{lambda >= 0} max_pi J_r - lambda (J_c - cost_limit)``
is solved by alternating two steps:

- **primal**: PPO maximises the return of ``r_t - lambda c_t`` (:class:`CostPenaltyVecEnv`, below
  ``VecMonitor`` and ``VecNormalize``, so the penalty is normalised with the rest of the reward);
- **dual**: after each rollout, ``lambda <- clip(lambda + lr_lambda (C - cost_limit), 0,
  lambda_max)`` (:func:`dual_ascent`), ``C`` the mean cost of the follower episodes that ended
  during the rollout (:class:`DualAscentCallback`).

**Per-episode normalisation.** ``C - cost_limit`` is the dual gradient in the limit's own unit,
cost-steps per follower episode, so ``lr_lambda`` reads as "multiplier per cost-step of excess".
The alternative, ``T`` times the rollout's mean per-step cost, would update at every rollout, but
the env copies run in lockstep (without termination every episode is exactly ``T`` steps), so one
rollout covers the same stretch of every episode: the first one the start's transient, the next
ones the steady state. That estimate swings with the phase of the episode; the finished episodes'
cost does not. A rollout in which no episode ended leaves ``lambda`` as it is. The limit is per
follower, not per team, so it means the same on a seven-follower tree as on four.

Everything else is :mod:`training.train`'s: the env copies (:func:`~training.train.make_vec_env`),
the model (:func:`~training.train.build_model`), the training-episode metrics, fixed-seed
evaluations, ``best/`` and the checkpoints. A run directory holds what a ``training.train`` run
holds (``config.yaml`` is the :class:`~training.config.TrainConfig` part, so
``training.evaluate --policies NAME=DIR`` loads it), plus:

- ``lagrangian.yaml``: the whole run config as this module reads it (``--config`` of a rerun);
- ``lagrangian.csv``: one row per rollout: agent steps, episodes ended, their mean cost and mean
  task return (without the penalty), ``lambda`` after the update (also TensorBoard ``lagrangian/*``);
- ``lagrangian.json``: the multiplier at the end (:class:`DualState`);
- ``checkpoints/rl_model_lagrangian_<N>_steps.json`` beside each ``rl_model_<N>_steps.zip``, written
  before it, so ``--resume`` restores ``lambda`` and the episode costs not yet used by an update.

``monitor.csv`` holds the penalised returns PPO maximised; the task return is in ``lagrangian.csv``.
``best/`` is chosen by the evaluation's return, which does not see the cost: the shipped policy is
the final model. With ``env.terminate_on_violation: true`` an episode ends at its first violation,
so its cost stops there: a from-scratch agent should set it false and pay for the whole excursion.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from .config import ConfigError, TrainConfig, _check, from_dict, read_yaml_mapping, save_config, to_dict
from .run_files import write_atomic
from .train import (
    EpisodeMetricsCallback,
    FixedSeedEvalCallback,
    RunCheckpointCallback,
    _check_out,
    _clear_run,
    _resume_stats,
    _versions,
    check_device,
    load_ppo,
    make_vec_env,
    model_for,
    run_arguments,
    save_run,
)

__all__ = [
    "CSV_FILE",
    "CostPenaltyVecEnv",
    "DualAscentCallback",
    "DualState",
    "LagrangianConfig",
    "LagrangianRunConfig",
    "dual_ascent",
    "load_lagrangian_config",
    "multiplier_path_of",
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
STATE_FORMAT = "nmr_formation.lagrangian/1"
_CHECKPOINT = re.compile(r"(.*)_(\d+)_steps\.zip")


# ---------------------------------------------------------------------------
# configuration
# ---------------------------------------------------------------------------


def _require(ok: bool, key: str, value: Any, allowed: str) -> None:
    _check(ok, f"lagrangian.{key}", value, allowed)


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
    (the rule lowers lambda by at most lr_lambda * cost_limit per update)."""

    def __post_init__(self):
        _require(_number(self.cost_limit) and math.isfinite(self.cost_limit) and self.cost_limit >= 0,
                 "cost_limit", self.cost_limit, "a finite number >= 0")
        _require(_number(self.lr_lambda) and math.isfinite(self.lr_lambda) and self.lr_lambda >= 0,
                 "lr_lambda", self.lr_lambda, "a finite number >= 0")
        _require(_number(self.lambda_max) and self.lambda_max > 0, "lambda_max", self.lambda_max,
                 "a number > 0 (.inf: no clip)")
        _require(_number(self.lambda_init) and 0 <= self.lambda_init <= self.lambda_max, "lambda_init",
                 self.lambda_init, f"a number in [0, lambda_max = {self.lambda_max}]")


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


# ---------------------------------------------------------------------------
# the multiplier
# ---------------------------------------------------------------------------


def dual_ascent(lam: float, episode_costs: Sequence[float], cfg: LagrangianConfig) -> float:
    """One projected dual step: ``clip(lam + lr_lambda (mean(episode_costs) - cost_limit), 0,
    lambda_max)``; ``lam`` unchanged when no episode ended."""
    if len(episode_costs) == 0:
        return lam
    step = cfg.lr_lambda * (float(np.mean(episode_costs)) - cfg.cost_limit)
    return float(min(max(lam + step, 0.0), cfg.lambda_max))


@dataclass(frozen=True)
class DualState:
    """What ``--resume`` needs of the dual ascent: the content of a multiplier file."""

    lam: float
    """The multiplier in use."""
    pending: tuple[float, ...] = ()
    """Costs of the episodes that ended since the last update (used by the next one)."""
    timesteps: int = 0
    """Agent steps of the model at which the state was taken."""

    def __post_init__(self):
        if not (_number(self.lam) and math.isfinite(self.lam) and self.lam >= 0):
            raise ValueError(f"lam = {self.lam!r} is invalid; allowed: a finite number >= 0")
        if not all(_number(c) and math.isfinite(c) and c >= 0 for c in self.pending):
            raise ValueError(f"pending = {self.pending!r} is invalid; allowed: finite episode costs >= 0")
        if isinstance(self.timesteps, bool) or not isinstance(self.timesteps, int) or self.timesteps < 0:
            raise ValueError(f"timesteps = {self.timesteps!r} is invalid; allowed: an integer >= 0")

    def save(self, path: str | Path) -> None:
        doc = {"format": STATE_FORMAT, "lambda": self.lam, "pending": list(self.pending),
               "timesteps": self.timesteps}
        write_atomic(Path(path), json.dumps(doc, indent=1).encode())

    @classmethod
    def load(cls, path: str | Path) -> DualState:
        path = Path(path)
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            raise ValueError(f"{path}: not a readable multiplier file ({type(e).__name__}: {e})") from None
        if not isinstance(doc, dict) or doc.get("format") != STATE_FORMAT:
            found = doc.get("format") if isinstance(doc, dict) else None
            raise ValueError(f"{path}: format = {found!r}; expected {STATE_FORMAT!r}")
        try:
            return cls(doc["lambda"], tuple(doc["pending"]), doc["timesteps"])
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"{path}: {type(e).__name__}: {e}") from None


def multiplier_path_of(model_path: str | Path) -> Path:
    """Where the multiplier of a model file lives: ``<prefix>_lagrangian_<N>_steps.json`` beside a
    checkpoint ``<prefix>_<N>_steps.zip``, else ``lagrangian.json`` in the model's directory."""
    model_path = Path(model_path)
    m = _CHECKPOINT.fullmatch(model_path.name)
    if m:
        return model_path.with_name(f"{m.group(1)}_lagrangian_{m.group(2)}_steps.json")
    return model_path.with_name(STATE_FILE)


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
    multiplier (:func:`dual_ascent`), hand it to ``penalty``, log ``lagrangian/*`` and append a row to
    ``csv_path``."""

    def __init__(self, cfg: LagrangianConfig, penalty: CostPenaltyVecEnv, csv_path: Path):
        super().__init__()
        self.cfg = cfg
        self.penalty = penalty
        self.csv_path = csv_path
        self.pending: list[float] = []
        self.returns: list[float] = []

    def restore(self, state: DualState) -> None:
        self.penalty.lam = state.lam
        self.pending = list(state.pending)

    def state(self) -> DualState:
        return DualState(self.penalty.lam, tuple(self.pending), int(self.model.num_timesteps))

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            if "episode_cost" in info:
                self.pending.append(info["episode_cost"])
                self.returns.append(info["episode_task_return"])
        return True

    def _on_rollout_end(self) -> None:
        lam = dual_ascent(self.penalty.lam, self.pending, self.cfg)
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
        with open(self.csv_path, "ab") as f:
            # One write of the whole row: a killed run leaves at most a partial last line.
            f.write(_csv_line([int(self.model.num_timesteps), n, cost, task, lam]))
        self.pending, self.returns = [], []


class LagrangianCheckpointCallback(RunCheckpointCallback):
    """:class:`~training.train.RunCheckpointCallback` that also writes the multiplier beside each
    checkpoint, first: a checkpoint whose model exists has its multiplier."""

    def __init__(self, freq: int, path: Path, dual: DualAscentCallback):
        super().__init__(freq, path)
        self.dual = dual

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next_save:
            self.dual.state().save(multiplier_path_of(self.path / f"rl_model_{self.num_timesteps}_steps.zip"))
        return super()._on_step()


def _csv_line(row: Sequence[Any]) -> bytes:
    buf = io.StringIO()
    csv.writer(buf).writerow(row)
    return buf.getvalue().encode()


def read_history(path: str | Path) -> list[dict[str, float]]:
    """The rows of a ``lagrangian.csv`` as numbers, without a killed run's partial last line."""
    path = Path(path)
    with open(path, newline="") as f:
        lines = list(csv.reader(f))
    if not lines or tuple(lines[0]) != CSV_FIELDS:
        raise ValueError(f"{path}: header {lines[0] if lines else None} is not {list(CSV_FIELDS)}")
    rows = []
    for i, line in enumerate(lines[1:]):
        try:
            if len(line) != len(CSV_FIELDS):
                raise ValueError(f"{len(line)} fields")
            rows.append({k: float(v) for k, v in zip(CSV_FIELDS, line, strict=True)})
        except ValueError as e:
            if i != len(lines) - 2:
                raise ValueError(f"{path}: row {i + 2} is malformed ({e}): {line}") from None
    return rows


def _keep_history(path: Path, start: int) -> None:
    """A resumed run's ``lagrangian.csv``: the rows before the checkpoint (an abandoned continuation's
    later rows go). A checkpoint at the last step of a rollout is written before that rollout's dual
    update (SB3 calls ``on_step`` before ``on_rollout_end``), so the row at ``start`` records an
    update the checkpoint's multiplier does not have: it goes too, and the resumed run redoes it."""
    rows = [r for r in read_history(path) if r["timesteps"] < start] if path.exists() else []
    lines = [_csv_line(CSV_FIELDS)] + [_csv_line([int(r["timesteps"]), int(r["episodes"]), r["episode_cost"],
                                                  r["task_return"], r["lambda"]]) for r in rows]
    write_atomic(path, b"".join(lines))


# ---------------------------------------------------------------------------
# training
# ---------------------------------------------------------------------------

_OWN_FILES = (CONFIG_FILE, CSV_FILE, STATE_FILE)


def train(cfg: LagrangianRunConfig, out: str | Path, resume: str | Path | None = None,
          force: bool = False) -> Path:
    """Train (or resume from checkpoint ``resume``) and save the run under ``out``; returns ``out``.

    As :func:`training.train.train`: nothing is written before the device, ``out``, the checkpoint,
    its statistics and its multiplier and every env copy are checked.
    """
    out = Path(out)
    tc = cfg.train
    check_device(tc.device)
    resume = None if resume is None else Path(resume)
    _check_out(out, resume, force)
    if not force and resume is None and (out / CSV_FILE).exists():
        raise FileExistsError(f"--out {out} holds an unfinished run ({CSV_FILE}); continue it with --resume "
                              f"{out / 'checkpoints'}/rl_model_<N>_steps.zip, or pass --force to start over")
    if resume is not None and not resume.is_file():
        raise FileNotFoundError(f"--resume {resume}: the checkpoint does not exist")
    torch.set_num_threads(tc.torch_threads)
    base = make_vec_env(tc)  # builds every env copy, so the env's own checks run now
    stats = dual = None
    try:
        if resume is not None:
            dual = read_dual_of(resume)
            stats = _resume_stats(tc, resume)
            load_ppo(resume, tc, base.observation_space, base.action_space)  # fails here, not half-way
    except BaseException:
        base.close()
        raise

    if force and resume is None:
        _clear_run(out)
        for name in _OWN_FILES:
            (out / name).unlink(missing_ok=True)
    out.mkdir(parents=True, exist_ok=True)
    save_config(tc, out / "config.yaml")
    save_lagrangian_config(cfg, out / CONFIG_FILE)
    penalty = CostPenaltyVecEnv(base, cfg.lagrangian.lambda_init)
    venv, model = model_for(penalty, tc, out, resume, stats)
    start = model.num_timesteps
    _keep_history(out / CSV_FILE, start)
    model.set_logger(configure(str(out / "logs" / f"segment_{start}"), ["csv", "tensorboard"]))

    ascent = DualAscentCallback(cfg.lagrangian, penalty, out / CSV_FILE)
    if dual is not None:
        ascent.restore(dual)
    callbacks: list[BaseCallback] = [ascent, EpisodeMetricsCallback()]
    if tc.checkpoint_freq:
        callbacks.append(LagrangianCheckpointCallback(tc.checkpoint_freq, out / "checkpoints", ascent))
    evaluator = None
    if tc.eval.freq:
        evaluator = FixedSeedEvalCallback(tc, out, resumed=resume is not None)
        callbacks.append(evaluator)
    remaining = max(tc.total_timesteps - start, 0)
    lc = cfg.lagrangian
    print(f"training {tc.name} (PPO-Lagrangian, cost_limit {lc.cost_limit:g}, lambda {penalty.lam:g}): "
          f"{remaining} agent steps, {tc.n_envs} env copies x {base.n_agents} followers = {venv.num_envs} slots, "
          f"expert={tc.env.get('base_controller', 'paper')!r} -> {out}", flush=True)
    t0 = time.perf_counter()
    model.learn(remaining, callback=CallbackList(callbacks), progress_bar=tc.progress_bar,
                reset_num_timesteps=resume is None)
    wall = time.perf_counter() - t0
    if evaluator is not None and evaluator.last_eval != model.num_timesteps:
        evaluator.evaluate()
    final = ascent.state()
    final.save(out / STATE_FILE)  # before model.zip: a run whose model exists has its multiplier
    save_run(model, tc, out)
    history = read_history(out / CSV_FILE)
    measured = [r for r in history if r["episodes"] > 0]
    info: dict[str, Any] = {
        "name": tc.name,
        "timesteps": int(model.num_timesteps),
        "trained_this_run": int(model.num_timesteps - start),
        "wall_s": wall,
        "agent_steps_per_s": (model.num_timesteps - start) / max(wall, 1e-9),
        "slots": venv.num_envs,
        "resumed_from": str(resume) if resume else None,
        "lagrangian": {"cost_limit": lc.cost_limit, "lambda": final.lam,
                       "lambda_peak": max((r["lambda"] for r in history), default=final.lam),
                       "last_episode_cost": measured[-1]["episode_cost"] if measured else None},
        "versions": _versions(),
    }
    write_atomic(out / "train_info.json", json.dumps(info, indent=1).encode())
    print(f"done: {info['trained_this_run']} agent steps in {wall:.0f} s "
          f"({info['agent_steps_per_s']:.0f} agent-steps/s), lambda {final.lam:.4g} -> {out}", flush=True)
    venv.close()
    return out


def main(argv: Sequence[str] | None = None) -> Path:
    a = run_arguments(__doc__.split("\n")[0],
                      "YAML run config: TrainConfig keys and a 'lagrangian' section").parse_args(argv)
    cfg = load_lagrangian_config(a.config, total_timesteps=a.total_timesteps, seed=a.seed)
    if a.no_progress_bar:
        cfg = replace(cfg, train=replace(cfg.train, progress_bar=False))
    return train(cfg, a.out or Path("runs") / cfg.train.name, a.resume, force=a.force)


if __name__ == "__main__":
    main()
