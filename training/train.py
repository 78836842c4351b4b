"""PPO residual training: one policy shared by every follower, on top of the expert.

``python -m training.train --config configs/ppo_residual.yaml [--total-timesteps N] [--out DIR] [--resume CKPT]``

Pipeline: ``n_envs`` copies of the PettingZoo env -> :class:`training.vec_adapter.PettingZooVecEnv`
(one slot per follower) -> ``VecMonitor`` (episode returns for the training curves) ->
``VecNormalize`` -> SB3 ``PPO`` with :class:`training.policies.ResidualActorCriticPolicy`.

The output directory holds everything needed to reload and evaluate the policy:
``model.zip``, ``vecnormalize.pkl`` (the observation statistics), ``config.yaml``,
``train_info.json`` (budget, wall time, agent-steps/s, versions), ``monitor.csv``,
``logs/`` (``progress.csv`` and TensorBoard events), ``evaluations.csv`` (periodic
fixed-seed evaluation), ``best/`` (best model by evaluation return) and ``checkpoints/``.
"""

from __future__ import annotations

import argparse
import csv
import json
import platform
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

from nmr_env.formation_v0 import parallel_env
from nmr_env.vector_env import FormationVectorEnv

from .batched_adapter import BatchedVecEnv
from .config import TrainConfig, env_kwargs, load_config, save_config
from .policies import ACTIVATIONS, ResidualActorCriticPolicy
from .vec_adapter import PettingZooVecEnv

__all__ = ["EpisodeMetricsCallback", "FixedSeedEvalCallback", "make_vec_env", "train"]


def make_vec_env(cfg: TrainConfig, n_envs: int | None = None) -> PettingZooVecEnv | BatchedVecEnv:
    """``n_envs`` env copies (copy c uses ``train_scenarios[c % len]``) as one SB3 VecEnv.

    With ``cfg.batched`` the copies of each scenario are the teams of one batched vector env.
    """
    n = cfg.n_envs if n_envs is None else n_envs
    if not cfg.batched:
        return PettingZooVecEnv([partial(parallel_env, **env_kwargs(cfg, copy=c)) for c in range(n)])
    k = len(cfg.train_scenarios)
    teams = [len(range(s, n, k)) for s in range(min(k, n))]
    return BatchedVecEnv([FormationVectorEnv(B, **env_kwargs(cfg, copy=s)) for s, B in enumerate(teams)])


def wrap(venv: PettingZooVecEnv | BatchedVecEnv, cfg: TrainConfig, monitor_file: Path | None) -> VecNormalize:
    venv = VecMonitor(venv, str(monitor_file) if monitor_file else None)
    nc = cfg.normalize
    return VecNormalize(venv, norm_obs=nc.obs, norm_reward=nc.reward, clip_obs=nc.clip_obs,
                        clip_reward=nc.clip_reward, gamma=cfg.ppo.gamma)


def build_model(cfg: TrainConfig, venv: VecNormalize) -> PPO:
    pc = cfg.ppo
    arch = list(pc.net_arch)
    slots = venv.num_envs
    lr: float | Callable[[float], float] = pc.learning_rate
    if pc.lr_schedule == "linear":
        lr = partial(_linear, pc.learning_rate)
    return PPO(
        ResidualActorCriticPolicy,
        venv,
        learning_rate=lr,
        n_steps=pc.n_steps,
        batch_size=min(pc.batch_size, pc.n_steps * slots),
        n_epochs=pc.n_epochs,
        gamma=pc.gamma,
        gae_lambda=pc.gae_lambda,
        clip_range=pc.clip_range,
        ent_coef=pc.ent_coef,
        vf_coef=pc.vf_coef,
        max_grad_norm=pc.max_grad_norm,
        target_kl=pc.target_kl,
        policy_kwargs={
            "net_arch": {"pi": arch, "vf": arch},
            "activation_fn": ACTIVATIONS[pc.activation],
            "log_std_init": pc.log_std_init,
            "zero_init_residual": pc.zero_init_residual,
        },
        seed=cfg.seed,
        device=cfg.device,
        verbose=0,
    )


def _linear(initial: float, progress_remaining: float) -> float:
    """SB3 schedule: ``progress_remaining`` goes from 1 to 0 over the run."""
    return initial * progress_remaining


# ---------------------------------------------------------------------------
# callbacks
# ---------------------------------------------------------------------------


class EpisodeMetricsCallback(BaseCallback):
    """Log SPEC section 6 metrics of finished training episodes and the episode sum of each named
    reward term (``reward/<term>``, as mujoco_playground does), means over the rollout."""

    KEYS = ("rms_zd", "rms_zphi", "violations")

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            m = info.get("episode_metrics")
            if m is not None:
                for k in self.KEYS:
                    self.logger.record_mean(f"train/{k}", float(m[k]))
                self.logger.record_mean("train/events", float(m["n_v"] + m["n_omega"]))
            for term, value in info.get("reward_terms", {}).items():
                self.logger.record_mean(f"reward/{term}", float(value))
        return True


class FixedSeedEvalCallback(BaseCallback):
    """``EvalCallback`` for the multi-agent env: deterministic episodes on fixed seeds.

    At the start and every ``freq`` agent steps it runs the policy (observations normalised
    with the current training statistics); once at the start it also runs the zero action on
    the same seeds (``expert_*``: the expert alone, or zero torque when training from
    scratch). It logs ``eval/*`` to TensorBoard, appends a row to ``evaluations.csv`` and
    keeps the best model by mean return in ``best/``.
    """

    FIELDS = ("timesteps", "return", "rms_zd", "rms_zphi", "events", "violations")

    def __init__(self, cfg: TrainConfig, out: Path):
        super().__init__()
        self.cfg = cfg
        self.out = out
        self.seeds = list(range(cfg.eval.first_seed, cfg.eval.first_seed + cfg.eval.n_seeds))
        self.kwargs = env_kwargs(cfg, cfg.eval.scenario)
        self.best = -np.inf
        self.next_eval = cfg.eval.freq
        self.expert: dict[str, float] = {}

    def _summary(self, act) -> dict[str, float]:
        from .evaluate import run_episodes

        teams = [t for t, _, _ in run_episodes(self.kwargs, act, self.seeds)]
        return {k: float(np.mean([t[k] for t in teams])) for k in self.FIELDS[1:]}

    def _init_callback(self) -> None:
        self.expert = self._summary(None)
        self.next_eval = self.num_timesteps + self.cfg.eval.freq
        path = self.out / "evaluations.csv"
        if not path.exists():
            with open(path, "w", newline="") as f:
                csv.writer(f).writerow([*self.FIELDS, *(f"expert_{k}" for k in self.FIELDS[1:])])
        # The starting point of the curves (the expert itself for a zero-initialised residual).
        self.evaluate()

    def _on_step(self) -> bool:
        if self.num_timesteps < self.next_eval:
            return True
        self.next_eval += self.cfg.eval.freq
        self.evaluate()
        return True

    def evaluate(self) -> dict[str, float]:
        from .evaluate import sb3_act

        vecnorm = self.model.get_vec_normalize_env()
        res = self._summary(sb3_act(self.model, vecnorm))
        for k, v in res.items():
            self.logger.record(f"eval/{k}", v)
            self.logger.record(f"eval/expert_{k}", self.expert[k])
        with open(self.out / "evaluations.csv", "a", newline="") as f:
            csv.writer(f).writerow([self.num_timesteps, *res.values(), *self.expert.values()])
        if res["return"] > self.best:
            self.best = res["return"]
            save_run(self.model, self.cfg, self.out / "best")
        tqdm_write(f"[eval @ {self.num_timesteps}] return {res['return']:.3f} "
                   f"(expert {self.expert['return']:.3f})  rms_zd {res['rms_zd']:.4f} "
                   f"(expert {self.expert['rms_zd']:.4f})  events {res['events']:.0f} "
                   f"(expert {self.expert['events']:.0f})  violations {res['violations']:.1f}")
        return res


def tqdm_write(msg: str) -> None:
    """Print above an active progress bar instead of through it."""
    try:
        from tqdm import tqdm

        tqdm.write(msg)
    except ImportError:  # pragma: no cover - tqdm ships with the train extra
        print(msg, flush=True)


# ---------------------------------------------------------------------------
# save / load
# ---------------------------------------------------------------------------


def save_run(model: PPO, cfg: TrainConfig, out: Path) -> None:
    """Model, normalisation statistics and config together in one directory."""
    out.mkdir(parents=True, exist_ok=True)
    model.save(out / "model.zip")
    vecnorm = model.get_vec_normalize_env()
    if vecnorm is not None:
        vecnorm.save(str(out / "vecnormalize.pkl"))
    save_config(cfg, out / "config.yaml")


def _vecnormalize_of(ckpt: Path) -> Path:
    """CheckpointCallback's stats file beside ``<prefix>_<N>_steps.zip``."""
    m = re.fullmatch(r"(.*)_(\d+)_steps\.zip", ckpt.name)
    if m:
        cand = ckpt.with_name(f"{m.group(1)}_vecnormalize_{m.group(2)}_steps.pkl")
        if cand.exists():
            return cand
    cand = ckpt.with_name("vecnormalize.pkl")
    if cand.exists():
        return cand
    raise FileNotFoundError(f"no normalisation statistics found beside {ckpt}")


# ---------------------------------------------------------------------------
# training
# ---------------------------------------------------------------------------


def train(cfg: TrainConfig, out: str | Path, resume: str | Path | None = None) -> Path:
    """Train (or resume) and save the run under ``out``; returns ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(cfg.torch_threads)
    save_config(cfg, out / "config.yaml")
    base = make_vec_env(cfg)
    if resume is not None:
        resume = Path(resume)
        venv = VecNormalize.load(str(_vecnormalize_of(resume)),
                                 VecMonitor(base, str(out / f"monitor_resume_{int(time.time())}.csv")))
        model = PPO.load(resume, env=venv, device=cfg.device)
        venv.seed(cfg.seed + model.num_timesteps)  # fresh episodes, still reproducible
    else:
        venv = wrap(base, cfg, out / "monitor.csv")
        model = build_model(cfg, venv)
    start = model.num_timesteps
    model.set_logger(configure(str(out / "logs" / f"segment_{start}"), ["csv", "tensorboard"]))

    slots = venv.num_envs
    callbacks: list[BaseCallback] = [EpisodeMetricsCallback()]
    if cfg.checkpoint_freq:
        callbacks.append(CheckpointCallback(max(cfg.checkpoint_freq // slots, 1),
                                            str(out / "checkpoints"), save_vecnormalize=True))
    evaluator = None
    if cfg.eval.freq:
        evaluator = FixedSeedEvalCallback(cfg, out)
        callbacks.append(evaluator)
    remaining = max(cfg.total_timesteps - start, 0)
    print(f"training {cfg.name}: {remaining} agent steps, {cfg.n_envs} env copies x "
          f"{base.n_agents} followers = {slots} slots, expert={cfg.env.get('base_controller', 'paper')!r}"
          f" -> {out}", flush=True)
    t0 = time.perf_counter()
    model.learn(remaining, callback=CallbackList(callbacks), progress_bar=cfg.progress_bar,
                reset_num_timesteps=resume is None)
    wall = time.perf_counter() - t0
    if evaluator is not None:
        evaluator.evaluate()
    save_run(model, cfg, out)
    info: dict[str, Any] = {
        "name": cfg.name,
        "timesteps": int(model.num_timesteps),
        "trained_this_run": int(model.num_timesteps - start),
        "wall_s": wall,
        "agent_steps_per_s": (model.num_timesteps - start) / max(wall, 1e-9),
        "slots": slots,
        "resumed_from": str(resume) if resume else None,
        "versions": _versions(),
    }
    (out / "train_info.json").write_text(json.dumps(info, indent=1))
    print(f"done: {info['trained_this_run']} agent steps in {wall:.0f} s "
          f"({info['agent_steps_per_s']:.0f} agent-steps/s) -> {out}", flush=True)
    venv.close()
    return out


def _versions() -> dict[str, str]:
    import gymnasium
    import pettingzoo
    import stable_baselines3

    return {"python": platform.python_version(), "torch": torch.__version__,
            "stable_baselines3": stable_baselines3.__version__, "gymnasium": gymnasium.__version__,
            "pettingzoo": pettingzoo.__version__, "numpy": np.__version__}


def main(argv: Sequence[str] | None = None) -> Path:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--config", required=True, help="YAML run config (see python -m training.config)")
    p.add_argument("--total-timesteps", type=int, default=None, help="override total_timesteps")
    p.add_argument("--seed", type=int, default=None, help="override seed")
    p.add_argument("--out", default=None, help="output directory (default runs/<name>)")
    p.add_argument("--resume", default=None, help="checkpoint .zip to continue from")
    p.add_argument("--no-progress-bar", action="store_true", help="disable the progress bar")
    a = p.parse_args(argv)
    cfg = load_config(a.config, total_timesteps=a.total_timesteps, seed=a.seed)
    if a.no_progress_bar:
        cfg = replace(cfg, progress_bar=False)
    return train(cfg, a.out or Path("runs") / cfg.name, a.resume)


if __name__ == "__main__":
    main()
