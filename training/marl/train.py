"""A MAPPO or IPPO run: collect a rollout from every world, update the networks, log; repeat.

:func:`train` builds the run (:class:`Learner`: envs, collectors, agent, loss, optimiser; a
resumed run's state restored from its checkpoint), then per iteration :func:`collect`,
:func:`update` (normalisation, reward scaling, GAE, the PPO epochs) and :func:`log`
(TensorBoard and ``progress.csv``), and checkpoints on its schedule.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import yaml
from torch import nn
from torch.utils.tensorboard import SummaryWriter
from torchrl.collectors import Collector
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE
from tqdm.auto import tqdm

from nmr_env.torchrl_env import GROUP, FormationTorchRLEnv

from ..config import env_kwargs, to_dict
from ..runs import (
    CHECKPOINTS_DIR,
    CONFIG_FILE,
    INFO_FILE,
    LOGS_DIR,
    CsvLog,
    RunLock,
    versions,
    write_atomic,
    write_json,
)
from .agent import MARLAgent, ReturnScaler, modules
from .checkpoint import MODEL_FILE, check_compatible, checkpoint_name, read_checkpoint, save_checkpoint
from .config import MARLConfig

__all__ = ["PROGRESS_FIELDS", "PROGRESS_FILE", "Learner", "collect", "log", "train", "update"]

PROGRESS_FILE = "progress.csv"
PROGRESS_FIELDS = ("agent_steps", "iteration", "wall_s", "episodes", "episode_return", "rms_zd", "events",
                   "violations", "loss_objective", "loss_critic", "explained_variance", "clip_fraction",
                   "kl_approx", "std", "lr")
# the losses averaged over an update's minibatches
_LOSS_KEYS = ("loss_objective", "loss_critic", "clip_fraction", "kl_approx")


@dataclass
class Learner:
    """Everything an iteration uses: the worlds' envs and collectors, the agent, the return scaler,
    the loss with its advantage estimator and the optimiser."""

    cfg: MARLConfig
    envs: list[Any]
    collectors: list[Any]
    streams: list[Any]
    agent: MARLAgent
    scaler: ReturnScaler
    normalise: Any
    loss: Any
    gae: Any
    params: list[nn.Parameter]
    optim: torch.optim.Optimizer

    @property
    def teams(self) -> int:
        return self.cfg.teams_per_scenario * len(self.envs)

    @property
    def per_rollout(self) -> int:
        """Agent steps of one iteration: every team's ``n_steps`` for every follower."""
        return self.teams * self.cfg.ppo.n_steps * self.agent.n


def learner(cfg: MARLConfig, ckpt: Mapping[str, Any] | None, frames: int) -> Learner:
    """The run's envs, networks, loss and optimiser; a checkpoint's state restored, and the envs
    seeded on from the ``frames`` it collected (a resumed run draws new episodes)."""
    pc = cfg.ppo
    B = cfg.teams_per_scenario
    envs = [FormationTorchRLEnv(B, **env_kwargs(cfg, copy=s)) for s in range(len(cfg.train_scenarios))]
    n = envs[0].n_agents
    obs_dim = envs[0].observation_spec[GROUP, "observation"].shape[-1]
    state_dim = envs[0].observation_spec["state"].shape[-1]
    act_dim = envs[0].action_spec[GROUP, "action"].shape[-1]  # 4 with the env's trigger_action
    agent = MARLAgent(cfg.algo, n, obs_dim, state_dim, pc, cfg.normalize, act_dim)
    scaler = ReturnScaler(B * len(envs), n, pc.gamma, cfg.normalize.clip_reward, cfg.normalize.reward)
    policy, actor, critic, normalise = modules(agent)
    # advantages are standardised per minibatch below, over every follower at once as SB3 does
    # (ClipPPOLoss's own option warns on per-agent advantages and would need exclude-dims to match)
    loss = ClipPPOLoss(actor, critic, clip_epsilon=pc.clip_range, entropy_bonus=pc.ent_coef > 0,
                       entropy_coeff=pc.ent_coef if pc.ent_coef > 0 else None, critic_coeff=pc.vf_coef,
                       loss_critic_type="l2", normalize_advantage=False)
    keys = dict(reward=(GROUP, "reward"), done=(GROUP, "done"), terminated=(GROUP, "terminated"),
                value=(GROUP, "state_value"), advantage=(GROUP, "advantage"), value_target=(GROUP, "value_target"))
    loss.set_keys(action=(GROUP, "action"), **keys)
    gae = GAE(gamma=pc.gamma, lmbda=pc.gae_lambda, value_network=critic, average_gae=False)
    gae.set_keys(**keys)
    params = [*agent.actor_mlp.parameters(), *agent.log_std.parameters(), *agent.critic_net.parameters()]
    optim = torch.optim.Adam(params, lr=pc.learning_rate, eps=1e-5)  # SB3's Adam eps
    if ckpt:
        agent.load_state_dict(ckpt["model"])
        optim.load_state_dict(ckpt["optimizer"])
        scaler.load_state_dict(ckpt["return_scaler"])
        torch.set_rng_state(ckpt["torch_rng"])

    base_seed = cfg.seed + frames
    collectors = []
    for s, env in enumerate(envs):
        env.set_seed(base_seed + s * B)
        # the env needs no policy transform (the actor is feed-forward): no InitTracker
        collectors.append(Collector(env, policy, frames_per_batch=B * pc.n_steps, total_frames=-1,
                                    auto_register_policy_transforms=False))
    return Learner(cfg, envs, collectors, [iter(c) for c in collectors], agent, scaler, normalise, loss, gae,
                   params, optim)


def collect(run: Learner) -> Any:
    """One rollout of every world's teams, ``(teams, n_steps)``."""
    return torch.cat([next(st) for st in run.streams], 0)


def episode_stats(env: Any, data: Any) -> dict[str, float]:
    """Means over the episodes that ended in a rollout (from the env's episode-metric entries)."""
    done = data["next", "done"].squeeze(-1)
    k = int(done.sum())
    if k == 0:
        return {"episodes": 0}
    per, team = env.episode_metrics(data["next"][done])
    ret = sum(v for m, v in per.items() if m.startswith("reward_"))  # (k, n): each follower's return
    return {"episodes": k, "episode_return": float(ret.mean()), "rms_zd": float(team["rms_zd"].mean()),
            "events": float((team["n_v"] + team["n_omega"]).mean()), "violations": float(team["violations"].mean())}


def update(run: Learner, data: Any, lr: float) -> dict[str, float]:
    """The PPO update of one rollout at learning rate ``lr``: inputs normalised with the statistics the
    rollout used, rewards scaled, GAE, ``n_epochs`` passes of minibatches of whole team-steps; then
    the normalisation statistics take in the rollout. Returns the update's row of ``progress.csv``."""
    pc, agent = run.cfg.ppo, run.agent
    with torch.no_grad():
        run.normalise(data["next"])  # the bootstrap inputs, with the statistics the rollout used
        reward = data["next", GROUP, "reward"]
        data.set(("next", GROUP, "reward"), run.scaler(reward, data["next", GROUP, "done"]))
        run.gae(data)
    target, value = data[GROUP, "value_target"], data[GROUP, "state_value"]
    explained = float(1 - (target - value).var() / target.var().clamp_min(1e-12))
    for g in run.optim.param_groups:
        g["lr"] = lr
    flat = data.reshape(-1)
    mb = pc.batch_size // agent.n  # team-steps per minibatch
    sums: dict[str, float] = {}
    n_mb = 0
    for _ in range(pc.n_epochs):
        for idx in torch.randperm(flat.shape[0]).split(mb):
            mbatch = flat[idx]
            adv = mbatch[GROUP, "advantage"]
            mbatch.set((GROUP, "advantage"), (adv - adv.mean()) / (adv.std() + 1e-8))
            out_td = run.loss(mbatch)
            total = out_td["loss_objective"] + out_td["loss_critic"]
            if pc.ent_coef > 0:  # ClipPPOLoss adds loss_entropy only with the bonus on
                total = total + out_td["loss_entropy"]
            run.optim.zero_grad()
            total.backward()
            nn.utils.clip_grad_norm_(run.params, pc.max_grad_norm)
            run.optim.step()
            n_mb += 1
            for k in _LOSS_KEYS:
                sums[k] = sums.get(k, 0.0) + float(out_td[k].detach().mean())
    agent.obs_norm.update(data[GROUP, "observation"])
    agent.state_norm.update(data["state"])
    for c in run.collectors:
        c.update_policy_weights_()
    return {**{k: v / n_mb for k, v in sums.items()}, "explained_variance": explained,
            "std": float(agent.log_std.state_independent_scale.detach().exp().mean()), "lr": lr}


def log(writer: Any, progress: CsvLog, row: Mapping[str, Any]) -> None:
    """One iteration's row: every value to TensorBoard (``train/<key>``), the row to ``progress.csv``."""
    step = int(row["agent_steps"])
    for k, v in row.items():
        if k not in ("agent_steps", "iteration") and v is not None:
            writer.add_scalar(f"train/{k}", v, step)
    progress.append([row.get(k, "") for k in PROGRESS_FIELDS])


def _learning_rate(cfg: MARLConfig, frames: int) -> float:
    """The step size after ``frames`` agent steps (SB3's linear schedule, or constant)."""
    pc = cfg.ppo
    return pc.learning_rate * (max(1.0 - frames / cfg.total_timesteps, 0.0) if pc.lr_schedule == "linear" else 1.0)


def _next_checkpoint(cfg: MARLConfig, frames: int) -> int | None:
    return (frames // cfg.checkpoint_freq + 1) * cfg.checkpoint_freq if cfg.checkpoint_freq else None


def train(cfg: MARLConfig, out: str | Path, resume: str | Path | None = None, force: bool = False) -> dict:
    """Train ``cfg`` into ``out``; returns the ``train_info.json`` contents."""
    out = Path(out)
    ckpt = None
    if resume is not None:
        ckpt = read_checkpoint(resume)
        check_compatible(cfg, ckpt["config"], Path(resume))
    elif not force and any((out / f).exists() for f in (MODEL_FILE, INFO_FILE)):
        raise FileExistsError(f"{out} holds a finished run ({MODEL_FILE} or {INFO_FILE}); pass --force to "
                              f"replace it or --resume {out / MODEL_FILE} to continue it")
    torch.set_num_threads(cfg.torch_threads)
    torch.manual_seed(cfg.seed)
    frames = int(ckpt["frames"]) if ckpt else 0
    run = learner(cfg, ckpt, frames)  # builds the envs: their checks run before anything is written
    try:
        with RunLock(out):  # the first file written, held until the run ends: a second run fails at once
            if resume is None and not force and any((out / f).exists() for f in (MODEL_FILE, INFO_FILE)):
                raise FileExistsError(f"{out} holds a run that finished meanwhile; pass --force to replace it")
            return _train_locked(cfg, out, ckpt, run, frames)
    finally:  # once, however the run ends
        for c in run.collectors:
            c.shutdown()


def _train_locked(cfg: MARLConfig, out: Path, ckpt: Mapping[str, Any] | None, run: Learner, frames: int) -> dict:
    """:func:`train` once everything is checked and ``out`` is locked."""
    iteration = int(ckpt["iteration"]) if ckpt else 0

    out.mkdir(parents=True, exist_ok=True)
    (out / CHECKPOINTS_DIR).mkdir(exist_ok=True)
    write_atomic(out / CONFIG_FILE, yaml.safe_dump(to_dict(cfg), sort_keys=False).encode())
    progress = CsvLog(out / PROGRESS_FILE, PROGRESS_FIELDS)
    # a resumed run keeps the rows up to its checkpoint (not an abandoned continuation's), one curve
    progress.restart([r for r in progress.rows() if int(r[0]) <= frames] if ckpt else [])
    writer = SummaryWriter(str(out / LOGS_DIR))
    next_ckpt = _next_checkpoint(cfg, frames)
    bar = tqdm(total=cfg.total_timesteps, initial=min(frames, cfg.total_timesteps), unit="step",
               disable=not cfg.progress_bar, dynamic_ncols=True)
    # wall_s in progress.csv counts on from the checkpoint's, so a resumed curve is one curve
    t0, start_frames = time.perf_counter() - (float(ckpt.get("wall_s", 0.0)) if ckpt else 0.0), frames
    try:
        while frames < cfg.total_timesteps:
            data = collect(run)
            frames += run.per_rollout
            iteration += 1
            stats = episode_stats(run.envs[0], data)
            losses = update(run, data, _learning_rate(cfg, frames))
            row = {"agent_steps": frames, "iteration": iteration, "wall_s": time.perf_counter() - t0, **stats,
                   **losses}
            log(writer, progress, row)
            bar.update(min(frames, cfg.total_timesteps) - bar.n)
            if "episode_return" in row:
                bar.set_postfix(ret=f"{row['episode_return']:.2f}", rms_zd=f"{row['rms_zd']:.4f}", refresh=False)
            if next_ckpt is not None and frames >= next_ckpt:
                save_checkpoint(out / CHECKPOINTS_DIR / checkpoint_name(frames), cfg, run.agent, run.optim,
                                run.scaler, frames, iteration, time.perf_counter() - t0)
                next_ckpt = _next_checkpoint(cfg, frames)
    finally:
        bar.close()
        writer.close()
    wall = time.perf_counter() - t0
    save_checkpoint(out / MODEL_FILE, cfg, run.agent, run.optim, run.scaler, frames, iteration, wall)
    this_run = wall - (float(ckpt.get("wall_s", 0.0)) if ckpt else 0.0)
    info = {"algo": cfg.algo, "name": cfg.run_name, "agent_steps": frames, "resumed_from": start_frames,
            "iterations": iteration, "wall_s": round(wall, 1), "wall_s_this_run": round(this_run, 1),
            "agent_steps_per_s": round((frames - start_frames) / max(this_run, 1e-9), 1),
            "rollout_agent_steps": run.per_rollout, "teams": run.teams, "n_followers": run.agent.n,
            "versions": versions("torch", "torchrl", "tensordict")}
    write_json(out / INFO_FILE, info)
    return info
