"""The one SB3 training run: PPO residual, one policy shared by every follower, with hooks.

Pipeline: the env copies (:func:`~training.sb3.envs.make_vec_env`) -> a variant's wrapper
(:meth:`Hooks.wrap_env`) -> ``VecMonitor`` -> ``VecNormalize`` -> SB3 ``PPO`` with
:class:`~training.sb3.policies.ResidualActorCriticPolicy`.

The output directory holds everything needed to reload and evaluate the policy (names in
:mod:`training.runs`): ``model.zip``, ``vecnormalize.npz`` (the observation statistics, data
only), ``config.yaml``, ``train_info.json`` (budget, wall time, agent-steps/s, versions),
``monitor.csv``, ``logs/`` (``progress.csv`` and TensorBoard events), ``evaluations.csv``
(periodic fixed-seed evaluation), ``best/`` (best model by evaluation return, its score in
``best.json``) and ``checkpoints/``.

Everything is validated before anything is written, and a directory holding a finished run
(``model.zip`` or ``train_info.json``) is only overwritten with ``force``. ``resume`` continues a
checkpoint, normally into the directory of the run that wrote it: the best score, the evaluation
schedule and ``evaluations.csv`` carry on where the checkpoint left them.

A variant of the run (PPO-Lagrangian, :mod:`training.sb3.lagrangian`; a shaping wrapper) is a
:class:`Hooks` whose methods :func:`train` calls at fixed points; each default adds nothing.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecEnv

from ..config import ConfigError, TrainConfig, check_resume_config, load_config, save_config, to_dict
from ..runs import (
    BEST_DIR,
    CHECKPOINTS_DIR,
    CONFIG_FILE,
    INFO_FILE,
    LOGS_DIR,
    RunLock,
    check_out,
    clear_run,
    run_dir_of,
    versions,
    write_json,
)
from .callbacks import EpisodeMetricsCallback, FixedSeedEvalCallback, RunCheckpointCallback
from .envs import make_vec_env
from .model import check_device, load_ppo, model_for, resume_stats, save_run

__all__ = ["Hooks", "train"]


class Hooks:
    """What a variant adds to :func:`train`, at the points it calls them, in this order; every
    default adds nothing, so ``Hooks()`` is the plain run."""

    own_files: tuple[str, ...] = ()
    """The variant's files in the run directory: a fresh run refuses them (an unfinished run's),
    ``force`` clears them."""
    label: str = ""
    """Appended to the run's name in what it prints (`` (PPO-Lagrangian, ...)``)."""

    def check_resume(self, resume: Path) -> None:
        """Read and check the variant's files of checkpoint ``resume``, before anything is written."""

    def start(self, out: Path) -> None:
        """Write the variant's files of a new or resumed run into ``out`` (its config, say)."""

    def wrap_env(self, venv: VecEnv) -> VecEnv:
        """The env below ``VecMonitor`` and ``VecNormalize`` (a reward wrapper sees raw rewards)."""
        return venv

    def callbacks(self, out: Path, model: PPO) -> list[BaseCallback]:
        """Callbacks that run before the run's own, on the model about to learn."""
        return []

    best_metrics: tuple[str, ...] = ()
    """Team metrics (:data:`training.evaluation.results.REPORT_METRICS` names) the fixed-seed
    evaluation also averages, for :meth:`best_admissible` and ``best/best.json``."""

    def best_admissible(self, evaluation: dict[str, float]) -> bool:
        """Whether the evaluated model may become ``best/`` (the best return among those that may)."""
        return True

    def checkpoint_files(self, model_path: Path) -> None:
        """Write the variant's files of the checkpoint ``model_path``, before its statistics and model."""

    def finish(self, out: Path, model: PPO) -> dict[str, Any]:
        """Write the variant's final files (before the model); returns its ``train_info.json`` entries."""
        return {}


def train(cfg: TrainConfig, out: str | Path, resume: str | Path | None = None, force: bool = False,
          hooks: Hooks | None = None) -> Path:
    """Train (or resume from checkpoint ``resume``) and save the run under ``out``; returns ``out``.

    Nothing is written before everything is checked: the device, ``out`` (a finished run there
    is only overwritten with ``force``; a fresh run also refuses an unfinished run's files, which
    ``resume`` continues), the checkpoint, its statistics and ``hooks``' files of it, and the env of
    every copy.
    """
    hooks = Hooks() if hooks is None else hooks
    out = Path(out)
    check_device(cfg.device)
    resume = None if resume is None else Path(resume)
    check_out(out, resume, force, hooks.own_files)
    if resume is not None and not resume.is_file():
        raise FileNotFoundError(f"--resume {resume}: the checkpoint does not exist")
    if resume is not None:
        _check_same_run(cfg, resume, out)
    torch.set_num_threads(cfg.torch_threads)
    base = make_vec_env(cfg)  # builds every env copy, so the env's own checks run now
    stats = None
    try:
        if resume is not None:
            hooks.check_resume(resume)
            stats = resume_stats(cfg, resume)
            load_ppo(resume, cfg, base.observation_space, base.action_space)  # fails here, not half-way
        # the lock is the first thing written; under it out is checked again (a run that finished
        # meanwhile), and it is held until the run has written its last file
        with RunLock(out):
            check_out(out, resume, force, hooks.own_files)
            return _train(cfg, out, resume, force, hooks, base, stats)  # closes the envs when done
    except BaseException:
        base.close()
        raise


def _check_same_run(cfg: TrainConfig, resume: Path, out: Path) -> None:
    """Refuse a resume whose config differs from the run's (the checkpoint's run directory, and
    ``out``'s when it holds another) in more than :data:`training.config.RESUMABLE_KEYS`."""
    runs = dict.fromkeys([run_dir_of(resume), out])
    saved = [run / CONFIG_FILE for run in runs if (run / CONFIG_FILE).is_file()]
    if not saved:
        raise ConfigError(f"--resume {resume}: no {CONFIG_FILE} in its run directory {run_dir_of(resume)}, so "
                          "the config it was trained with cannot be checked; resume from a run's checkpoints/")
    for path in saved:
        # through the dataclass, so a config.yaml without a field added since reads as its default
        check_resume_config(to_dict(cfg), to_dict(load_config(path)), str(path.parent))


def _train(cfg: TrainConfig, out: Path, resume: Path | None, force: bool, hooks: Hooks, base: VecEnv,
           stats: Any) -> Path:
    """:func:`train` once everything is checked and ``out`` is locked."""
    if force and resume is None:
        clear_run(out, hooks.own_files)
    out.mkdir(parents=True, exist_ok=True)
    save_config(cfg, out / CONFIG_FILE)
    hooks.start(out)
    venv, model = model_for(hooks.wrap_env(base), cfg, out, resume, stats)
    start = model.num_timesteps
    model.set_logger(configure(str(out / LOGS_DIR / f"segment_{start}"), ["csv", "tensorboard"]))

    try:
        callbacks: list[BaseCallback] = [*hooks.callbacks(out, model), EpisodeMetricsCallback()]
        evaluator = None
        if cfg.eval.freq:
            evaluator = FixedSeedEvalCallback(cfg, out, resume=resume, extra_metrics=hooks.best_metrics,
                                              admissible=hooks.best_admissible)
            callbacks.append(evaluator)
        if cfg.checkpoint_freq:
            # after the evaluator: at a step where both fall, the checkpoint's copy of best/ already
            # holds that step's evaluation, which the resumed evaluations.csv keeps
            callbacks.append(RunCheckpointCallback(cfg.checkpoint_freq, out / CHECKPOINTS_DIR, hooks.checkpoint_files,
                                                   best_dir=out / BEST_DIR))
        remaining = max(cfg.total_timesteps - start, 0)
        per_copy = (f"x {base.n_agents} followers" if base.n_agents is not None else
                    f"of {'+'.join(str(len(a)) for a in base.copy_agents)} followers")
        print(f"training {cfg.name}{hooks.label}: {remaining} agent steps, {cfg.n_envs} env copies {per_copy}"
              f" = {venv.num_envs} slots, expert={cfg.env.get('base_controller', 'paper')!r}"
              f" -> {out}", flush=True)
        t0 = time.perf_counter()
        model.learn(remaining, callback=CallbackList(callbacks), progress_bar=cfg.progress_bar,
                    reset_num_timesteps=resume is None)
        wall = time.perf_counter() - t0
        if evaluator is not None and evaluator.last_eval != model.num_timesteps:
            evaluator.evaluate()
        extra = hooks.finish(out, model)
        save_run(model, cfg, out)
        info: dict[str, Any] = {
            "name": cfg.name,
            "timesteps": int(model.num_timesteps),
            "trained_this_run": int(model.num_timesteps - start),
            "wall_s": wall,
            "agent_steps_per_s": (model.num_timesteps - start) / max(wall, 1e-9),
            "slots": venv.num_envs,
            "resumed_from": str(resume) if resume else None,
            **extra,
            "versions": versions("torch", "stable_baselines3", "gymnasium", "pettingzoo", "numpy"),
        }
        write_json(out / INFO_FILE, info)
        print(f"done{hooks.label}: {info['trained_this_run']} agent steps in {wall:.0f} s "
              f"({info['agent_steps_per_s']:.0f} agent-steps/s) -> {out}", flush=True)
    finally:
        model.logger.close()  # its CSV and TensorBoard files, which SB3 leaves open for the GC to close
    venv.close()
    return out
