"""MAPPO and IPPO on TorchRL: residual policies shared by every follower, on top of the expert.

``python -m training.marl --algo mappo|ippo --config configs/marl/mappo.yaml [--total-timesteps N] [--out DIR]
[--resume CKPT] [--force] [--no-progress-bar]``

Pipeline: one :class:`nmr_env.torchrl_env.FormationTorchRLEnv` of ``teams_per_scenario`` teams per
training world (``train_scenarios``, as the SB3 run's env copies), each collected by a TorchRL
:class:`~torchrl.collectors.Collector` (the single-process synchronous collector, called
``SyncDataCollector`` before torchrl 0.12) -> observation (and, for MAPPO, state) normalisation ->
reward scaling -> :class:`~torchrl.objectives.value.GAE` -> :class:`~torchrl.objectives.ClipPPOLoss`.

The agent interface is the SB3 policy's (:mod:`training.policies`): the action is a residual the env
adds to the expert's command (``env.base_controller``, ``env.residual_limit``), the actor's output
layer starts at zero so the initial deterministic policy *is* the expert, and the Gaussian's
log-std is a state-independent parameter starting at ``ppo.log_std_init``.

Networks (``ppo.net_arch`` hidden layers, ``ppo.activation``), all :class:`~torchrl.modules.MultiAgentMLP`
with ``share_params=True`` (one network for every follower):

* actor: local observation ``(n, 16)`` -> mean ``(n, 2)``; the std is
  :class:`~tensordict.nn.AddStateIndependentNormalScale` (``exp(log_std)``, as SB3), the
  distribution an unsquashed :class:`~torchrl.modules.IndependentNormal` (the env clips to [-1, 1]).
* MAPPO critic: the global ``"state"`` broadcast to every follower and concatenated with its own
  observation (the "agent-specific global state" of Yu et al. 2022: the critic is centralised, the
  observation tells it whose value it is) -> value ``(n, 1)``.
* IPPO critic: the local observation -> value ``(n, 1)`` (with shared parameters this is exactly
  SB3's shared PPO, written on TorchRL).

Normalisation is SB3 ``VecNormalize``'s, written here as modules (:class:`RunningNorm`,
:class:`ReturnScaler`) rather than TorchRL's ``VecNorm`` transform: statistics shared by all
followers (a ``VecNorm`` on ``(n, 16)`` would keep one per follower slot, which a shared policy
evaluated on stacked observations cannot use), clipped at ``normalize.clip_obs``, saved in the
checkpoint as plain tensors. They are frozen during a rollout and updated from it after the PPO
epochs, so the normalised observations stored with the log-probabilities are exactly those the
actor is re-evaluated on. Rewards are divided by the running std of the discounted return.

A run directory holds ``config.yaml``, ``model.pt`` (the final checkpoint), ``checkpoints/``
(``ckpt_<agent steps>.pt``), ``progress.csv`` (one row per update), ``logs/`` (TensorBoard) and
``train_info.json``. A checkpoint is a ``torch.save`` of tensors and plain values only, read with
``weights_only=True`` (nothing is unpickled): networks, optimiser, normalisation statistics, return
accumulators and the collected agent steps. ``--resume CKPT`` continues it with the same config
(only ``total_timesteps``, ``checkpoint_freq``, ``progress_bar`` and ``torch_threads`` may differ).

``python -m training.marl --describe`` prints every config field with its docstring.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import platform
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from torch import nn

from .config import ConfigError, NormalizeConfig, env_kwargs, from_dict, to_dict, validate_env_kwargs
from .run_files import write_atomic

__all__ = [
    "ALGOS",
    "CHECKPOINT_FORMAT",
    "MARLAgent",
    "MARLConfig",
    "MARLPPOConfig",
    "ReturnScaler",
    "RunningNorm",
    "load_agent",
    "load_marl_config",
    "marl_act",
    "train",
]

ALGOS = ("mappo", "ippo")
CHECKPOINT_FORMAT = "nmr_formation.marl/1"
MODEL_FILE = "model.pt"
# keys a resumed run may change; anything else must equal the checkpoint's config
RESUMABLE_KEYS = ("total_timesteps", "checkpoint_freq", "progress_bar", "torch_threads")
ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU}
MAX_SEED = 2**32 - 1


def _check(ok: bool, key: str, value: Any, allowed: str) -> None:
    if not ok:
        raise ConfigError(f"{key} = {value!r} is invalid; allowed: {allowed}")


# ---------------------------------------------------------------------------
# configuration
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class MARLPPOConfig:
    """PPO hyper-parameters shared by MAPPO and IPPO (names and defaults as training.config.PPOConfig)."""

    learning_rate: float = 3e-4
    """Adam step size (initial value under a linear schedule)."""
    lr_schedule: str = "constant"
    """constant, or linear: decay to 0 over the budget, as SB3's schedule."""
    n_steps: int = 256
    """Agent steps collected per team between updates (rollout = n_steps * teams * followers)."""
    batch_size: int = 1024
    """Minibatch size in agent samples (a multiple of the follower count: whole team-steps)."""
    n_epochs: int = 10
    """Passes over each rollout."""
    gamma: float = 0.99
    """Discount per agent step."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    clip_range: float = 0.2
    """PPO ratio clip."""
    ent_coef: float = 0.0
    """Entropy bonus coefficient."""
    vf_coef: float = 0.5
    """Value loss coefficient (squared error, as SB3)."""
    max_grad_norm: float = 0.5
    """Gradient norm clip."""
    net_arch: tuple[int, ...] = (64, 64)
    """Hidden layer sizes of both the actor and the critic (separate networks)."""
    activation: str = "tanh"
    """Hidden activation: tanh or relu."""
    log_std_init: float = -1.5
    """Initial log standard deviation of the Gaussian action noise (normalised action units)."""
    zero_init_residual: bool = True
    """Zero the actor's output layer so the initial mean action is exactly 0 (= the expert)."""

    def __post_init__(self):
        _check(self.learning_rate > 0, "ppo.learning_rate", self.learning_rate, "> 0")
        _check(self.lr_schedule in ("constant", "linear"), "ppo.lr_schedule", self.lr_schedule,
               "constant or linear")
        _check(self.n_steps >= 1, "ppo.n_steps", self.n_steps, ">= 1")
        _check(self.batch_size >= 1, "ppo.batch_size", self.batch_size, ">= 1")
        _check(self.n_epochs >= 1, "ppo.n_epochs", self.n_epochs, ">= 1")
        _check(0 < self.gamma <= 1, "ppo.gamma", self.gamma, "in (0, 1]")
        _check(0 <= self.gae_lambda <= 1, "ppo.gae_lambda", self.gae_lambda, "in [0, 1]")
        _check(self.clip_range > 0, "ppo.clip_range", self.clip_range, "> 0")
        _check(self.ent_coef >= 0, "ppo.ent_coef", self.ent_coef, ">= 0")
        _check(self.vf_coef >= 0, "ppo.vf_coef", self.vf_coef, ">= 0")
        _check(self.max_grad_norm > 0, "ppo.max_grad_norm", self.max_grad_norm, "> 0")
        _check(len(self.net_arch) >= 1 and all(h >= 1 for h in self.net_arch), "ppo.net_arch",
               self.net_arch, "a non-empty list of positive sizes")
        _check(self.activation in ACTIVATIONS, "ppo.activation", self.activation, "tanh or relu")
        _check(math.isfinite(self.log_std_init), "ppo.log_std_init", self.log_std_init, "finite")


@dataclass(frozen=True)
class MARLConfig:
    """One MAPPO or IPPO run: algorithm, environment, PPO, normalisation and bookkeeping."""

    algo: str = "mappo"
    """mappo (centralised critic on the global state) or ippo (critic on the local observation)."""
    name: str | None = None
    """Run name, the policy name in evaluation reports (None = the algo)."""
    seed: int = 0
    """Seeds torch and the envs (world s, team b: seed + s * teams_per_scenario + b)."""
    total_timesteps: int = 1_500_000
    """Training budget in agent steps (one step of one follower), as training.train's."""
    teams_per_scenario: int = 1
    """Teams of each training world's batched env (teams = this * len(train_scenarios))."""
    env: Mapping[str, Any] = field(default_factory=lambda: {"base_controller": "paper"})
    """Keyword arguments of the env (nmr_env.formation_v0.parallel_env's) shared by every world."""
    train_scenarios: tuple[Mapping[str, Any], ...] = ({},)
    """Per-world overrides of env: one batched env each (a mixture of training worlds)."""
    ppo: MARLPPOConfig = field(default_factory=MARLPPOConfig)
    """PPO hyper-parameters."""
    normalize: NormalizeConfig = field(default_factory=NormalizeConfig)
    """Observation/state normalisation and reward scaling (SB3 VecNormalize's settings)."""
    checkpoint_freq: int = 500_000
    """Save a checkpoint every this many agent steps (0 = never; the final model is always saved)."""
    torch_threads: int = 1
    """torch intra-op threads (1 is fastest for these small MLPs)."""
    progress_bar: bool = True
    """Show a tqdm progress bar."""

    def __post_init__(self):
        _check(self.algo in ALGOS, "algo", self.algo, " or ".join(ALGOS))
        _check(self.name is None or (bool(self.name) and "/" not in self.name), "name", self.name,
               "null or a non-empty name without '/'")
        _check(0 <= self.seed <= MAX_SEED // 2, "seed", self.seed, f"0 .. {MAX_SEED // 2}")
        _check(self.total_timesteps >= 1, "total_timesteps", self.total_timesteps, ">= 1")
        _check(self.teams_per_scenario >= 1, "teams_per_scenario", self.teams_per_scenario, ">= 1")
        _check(len(self.train_scenarios) >= 1, "train_scenarios", self.train_scenarios,
               "a non-empty list (use [{}] for none)")
        _check(self.checkpoint_freq >= 0, "checkpoint_freq", self.checkpoint_freq, ">= 0")
        _check(self.torch_threads >= 1, "torch_threads", self.torch_threads, ">= 1")
        validate_env_kwargs(self.env, "env")
        counts = set()
        for i, over in enumerate(self.train_scenarios):
            kw = {**self.env, **over}
            validate_env_kwargs(kw, f"train_scenarios[{i}]")
            _check(kw.get("render_mode") is None, f"train_scenarios[{i}].render_mode", kw.get("render_mode"),
                   "null (training does not render)")
            counts.add(_n_followers(kw))
        # one network serves every world, so every world must have the same followers
        _check(len(counts) == 1, "train_scenarios", self.train_scenarios, "worlds with the same n_followers")
        n = counts.pop()
        _check(self.ppo.batch_size % n == 0, "ppo.batch_size", self.ppo.batch_size,
               f"a multiple of n_followers = {n} (minibatches are whole team-steps)")

    @property
    def run_name(self) -> str:
        return self.name or self.algo

    @property
    def n_followers(self) -> int:
        return _n_followers(self.env)


def _n_followers(kw: Mapping[str, Any]) -> int:
    from nmr_env.env import split_kwargs
    from nmr_env.scenario import ScenarioConfig

    scen_kw, _ = split_kwargs(dict(kw))
    return ScenarioConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in scen_kw.items()}).spec.n_followers


def load_marl_config(path: str | Path, **overrides: Any) -> MARLConfig:
    """Load a YAML MARL config; keyword ``overrides`` replace top-level keys (``algo``, ``total_timesteps``)."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML: {e}") from None
    except OSError as e:
        raise ConfigError(f"{path}: cannot read the config: {e.strerror}") from None
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path}: the top level must be a mapping, got {type(data).__name__}")
    data = {**data, **{k: v for k, v in overrides.items() if v is not None}}
    try:
        return from_dict(MARLConfig, data)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None


# ---------------------------------------------------------------------------
# normalisation (SB3 VecNormalize, as modules)
# ---------------------------------------------------------------------------


class RunningNorm(nn.Module):
    """Running mean/variance of the last axis (SB3's ``RunningMeanStd``), applied clipped.

    ``forward(x)`` is ``clip((x - mean) / sqrt(var + 1e-8), -clip, clip)``; ``update(x)`` merges a
    batch ``(..., size)`` (Chan et al.'s parallel formula). Statistics start at mean 0, var 1 and
    count 1e-4, as SB3's, and are float64 buffers (they sum millions of samples).
    """

    def __init__(self, size: int, clip: float, enabled: bool = True):
        super().__init__()
        self.clip, self.enabled = float(clip), bool(enabled)
        self.register_buffer("mean", torch.zeros(size, dtype=torch.float64))
        self.register_buffer("var", torch.ones(size, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(1e-4, dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        if not self.enabled:
            return
        x = x.reshape(-1, self.mean.shape[0]).to(torch.float64)
        b_mean, b_var, b_count = x.mean(0), x.var(0, unbiased=False), x.shape[0]
        delta = b_mean - self.mean
        total = self.count + b_count
        m2 = self.var * self.count + b_var * b_count + delta**2 * self.count * b_count / total
        self.mean += delta * b_count / total
        self.var.copy_(m2 / total)
        self.count.copy_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.enabled:
            return x
        y = (x - self.mean.to(x.dtype)) / torch.sqrt(self.var + 1e-8).to(x.dtype)
        return y.clamp(-self.clip, self.clip)


class ReturnScaler(nn.Module):
    """SB3 ``VecNormalize(norm_reward=True)``: rewards over the running std of the discounted return.

    ``returns`` ``(teams, n)`` carries each follower's discounted return across rollouts (zeroed
    at episode ends), so the scale is that of whole episodes, not of one rollout's slice.
    """

    def __init__(self, teams: int, n: int, gamma: float, clip: float, enabled: bool = True):
        super().__init__()
        self.gamma, self.clip, self.enabled = float(gamma), float(clip), bool(enabled)
        self.register_buffer("returns", torch.zeros(teams, n, dtype=torch.float64))
        self.rms = RunningNorm(1, clip=math.inf)

    @torch.no_grad()
    def forward(self, reward: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
        """Scaled rewards of a rollout: ``reward`` ``(teams, T, n, 1)``, ``done`` the same shape."""
        if not self.enabled:
            return reward
        out = torch.empty_like(reward)
        for t in range(reward.shape[1]):  # sequential by nature: the return of step t needs step t-1's
            self.returns.mul_(self.gamma).add_(reward[:, t, :, 0].to(torch.float64))
            self.rms.update(self.returns.reshape(-1, 1))
            scale = torch.sqrt(self.rms.var + 1e-8).to(reward.dtype)
            out[:, t] = (reward[:, t] / scale).clamp(-self.clip, self.clip)
            self.returns[done[:, t, :, 0]] = 0.0
        return out


# ---------------------------------------------------------------------------
# networks
# ---------------------------------------------------------------------------


class _StateAndObservation(nn.Module):
    """MAPPO's critic input: the global state broadcast to every follower, then its observation."""

    def __init__(self, mlp: nn.Module):
        super().__init__()
        self.mlp = mlp

    def forward(self, state: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        s = state.unsqueeze(-2).expand(*obs.shape[:-1], state.shape[-1])
        return self.mlp(torch.cat([s, obs], -1))


class MARLAgent(nn.Module):
    """Normalisers, actor and critic of one run (the ``model`` entry of a checkpoint)."""

    def __init__(self, algo: str, n: int, obs_dim: int, state_dim: int, ppo: MARLPPOConfig,
                 normalize: NormalizeConfig):
        from tensordict.nn import AddStateIndependentNormalScale
        from torchrl.modules import MultiAgentMLP

        super().__init__()
        if algo not in ALGOS:
            raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
        self.algo, self.n = algo, n
        arch, act = list(ppo.net_arch), ACTIVATIONS[ppo.activation]
        self.obs_norm = RunningNorm(obs_dim, normalize.clip_obs, normalize.obs)
        self.state_norm = RunningNorm(state_dim, normalize.clip_obs, normalize.obs and algo == "mappo")
        self.actor_mlp = MultiAgentMLP(obs_dim, 2, n, centralized=False, share_params=True, depth=len(arch),
                                       num_cells=arch, activation_class=act)
        self.log_std = AddStateIndependentNormalScale(2, scale_mapping="exp", init_value=ppo.log_std_init)
        critic_in = obs_dim + (state_dim if algo == "mappo" else 0)
        critic_mlp = MultiAgentMLP(critic_in, 1, n, centralized=False, share_params=True, depth=len(arch),
                                   num_cells=arch, activation_class=act)
        self.critic_net = _StateAndObservation(critic_mlp) if algo == "mappo" else critic_mlp
        if ppo.zero_init_residual:
            # MultiAgentMLP keeps its weights in a TensorDict; the stateful view shares them, so an
            # in-place zero reaches the actor (its documented way to re-initialise parameters)
            net = self.actor_mlp.get_stateful_net()
            last = [m for m in net.modules() if isinstance(m, nn.Linear)][-1]
            with torch.no_grad():
                last.weight.zero_()
                last.bias.zero_()

    @torch.no_grad()
    def mean_action(self, obs: torch.Tensor) -> torch.Tensor:
        """Deterministic actions ``(..., n, 2)`` of raw observations ``(..., n, obs_dim)``."""
        return self.actor_mlp(self.obs_norm(obs))


def _modules(agent: MARLAgent):
    """``(collection policy, actor, critic, normalisers of a td)`` as TensorDict modules.

    The collection policy writes the normalised inputs into the rollout; the loss's actor and critic
    read those stored entries, so the PPO ratio starts at exactly 1.
    """
    from tensordict.nn import TensorDictModule, TensorDictSequential
    from torchrl.modules import IndependentNormal, ProbabilisticActor, ValueOperator

    from nmr_env.torchrl_env import GROUP

    obs, obs_n = (GROUP, "observation"), (GROUP, "observation_norm")
    norms = [TensorDictModule(agent.obs_norm, in_keys=[obs], out_keys=[obs_n])]
    if agent.algo == "mappo":
        norms.append(TensorDictModule(agent.state_norm, in_keys=["state"], out_keys=["state_norm"]))
    head = TensorDictModule(nn.Sequential(agent.actor_mlp, agent.log_std), in_keys=[obs_n],
                            out_keys=[(GROUP, "loc"), (GROUP, "scale")])
    actor = ProbabilisticActor(head, in_keys=[(GROUP, "loc"), (GROUP, "scale")], out_keys=[(GROUP, "action")],
                               distribution_class=IndependentNormal, return_log_prob=True)
    critic_in = ["state_norm", obs_n] if agent.algo == "mappo" else [obs_n]
    critic = ValueOperator(agent.critic_net, in_keys=critic_in, out_keys=[(GROUP, "state_value")])
    normalise = TensorDictSequential(*norms)
    return TensorDictSequential(normalise, actor), actor, critic, normalise


def marl_act(agent: MARLAgent) -> Callable[[np.ndarray], np.ndarray]:
    """``training.evaluate``'s ``act``: stacked observations ``(m, obs_dim)`` (teams of ``n`` in
    follower order) -> deterministic actions ``(m, 2)``."""

    def act(obs: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        if x.ndim != 2 or x.shape[0] % agent.n:
            raise ValueError(f"observations must be (m, obs_dim) with m a multiple of {agent.n} followers, "
                             f"got {tuple(x.shape)}")
        return agent.mean_action(x.reshape(-1, agent.n, x.shape[1])).reshape(-1, 2).numpy()

    return act


# ---------------------------------------------------------------------------
# checkpoints
# ---------------------------------------------------------------------------


def save_checkpoint(path: Path, cfg: MARLConfig, agent: MARLAgent, optim: torch.optim.Optimizer,
                    scaler: ReturnScaler, frames: int, iteration: int, wall_s: float) -> None:
    """Everything a resume needs, as tensors and plain values (written atomically)."""
    import io

    buf = io.BytesIO()
    torch.save({"format": CHECKPOINT_FORMAT, "config": to_dict(cfg), "frames": int(frames),
                "iteration": int(iteration), "wall_s": float(wall_s), "model": agent.state_dict(),
                "optimizer": optim.state_dict(), "return_scaler": scaler.state_dict(),
                "torch_rng": torch.get_rng_state()}, buf)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, buf.getvalue())


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """A checkpoint's contents (``weights_only``: no code runs), its format checked."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such checkpoint (a model.pt or checkpoints/ckpt_<N>.pt of a run)")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several types for a truncated or foreign file
        raise ValueError(f"{path}: not a readable checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        found = ckpt.get("format") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise ValueError(f"{path}: format {found!r}, expected {CHECKPOINT_FORMAT!r} (written by training.marl)")
    return ckpt


def _dims(cfg: MARLConfig) -> tuple[int, int, int]:
    """``(n, obs_dim, state_dim)`` of the config's env, from its spaces (no engine is compiled)."""
    from nmr_env.formation_v0 import parallel_env

    env = parallel_env(**env_kwargs(cfg))
    agent = env.possible_agents[0]
    dims = len(env.possible_agents), env.observation_space(agent).shape[0], env.state_space.shape[0]
    env.close()
    return dims


def load_agent(path: str | Path) -> tuple[MARLConfig, MARLAgent, dict[str, Any]]:
    """``(config, agent in eval mode, checkpoint)`` of a checkpoint file or a run directory."""
    path = Path(path)
    ckpt = read_checkpoint(path / MODEL_FILE if path.is_dir() else path)
    cfg = from_dict(MARLConfig, ckpt["config"])
    agent = MARLAgent(cfg.algo, *_dims(cfg), cfg.ppo, cfg.normalize)
    agent.load_state_dict(ckpt["model"])
    return cfg, agent.eval(), ckpt


# ---------------------------------------------------------------------------
# training
# ---------------------------------------------------------------------------

PROGRESS_FIELDS = ("agent_steps", "iteration", "wall_s", "episodes", "episode_return", "rms_zd", "events",
                   "violations", "loss_objective", "loss_critic", "explained_variance", "clip_fraction",
                   "kl_approx", "std", "lr")


def _compatible(cfg: MARLConfig, saved: Mapping[str, Any], path: Path) -> None:
    mine, theirs = to_dict(cfg), dict(saved)
    diff = sorted(k for k in set(mine) | set(theirs) if k not in RESUMABLE_KEYS and mine.get(k) != theirs.get(k))
    if diff:
        raise ConfigError(f"--resume {path}: the config differs from the checkpoint's in {diff} (only "
                          f"{list(RESUMABLE_KEYS)} may change on resume)")


def _episode_stats(env, data) -> dict[str, float]:
    """Means over the episodes that ended in a rollout (from the env's episode-metric entries)."""
    done = data["next", "done"].squeeze(-1)
    k = int(done.sum())
    if k == 0:
        return {"episodes": 0}
    per, team = env.episode_metrics(data["next"][done])
    ret = sum(v for m, v in per.items() if m.startswith("reward_"))  # (k, n): each follower's return
    return {"episodes": k, "episode_return": float(ret.mean()), "rms_zd": float(team["rms_zd"].mean()),
            "events": float((team["n_v"] + team["n_omega"]).mean()), "violations": float(team["violations"].mean())}


def train(cfg: MARLConfig, out: str | Path, resume: str | Path | None = None, force: bool = False) -> dict:
    """Train ``cfg`` into ``out``; returns the ``train_info.json`` contents."""
    from torch.utils.tensorboard import SummaryWriter
    from torchrl.collectors import Collector
    from torchrl.objectives import ClipPPOLoss
    from torchrl.objectives.value import GAE
    from tqdm.auto import tqdm

    from nmr_env.torchrl_env import GROUP, FormationTorchRLEnv

    out = Path(out)
    ckpt = None
    if resume is not None:
        ckpt = read_checkpoint(resume)
        _compatible(cfg, ckpt["config"], Path(resume))
    elif not force and any((out / f).exists() for f in (MODEL_FILE, "train_info.json")):
        raise FileExistsError(f"{out} holds a finished run ({MODEL_FILE} or train_info.json); pass --force to "
                              f"replace it or --resume {out / MODEL_FILE} to continue it")
    torch.set_num_threads(cfg.torch_threads)
    torch.manual_seed(cfg.seed)
    pc = cfg.ppo
    frames = int(ckpt["frames"]) if ckpt else 0
    iteration = int(ckpt["iteration"]) if ckpt else 0

    B = cfg.teams_per_scenario
    envs = [FormationTorchRLEnv(B, **env_kwargs(cfg, copy=s)) for s in range(len(cfg.train_scenarios))]
    n = envs[0].n_agents
    obs_dim = envs[0].observation_spec[GROUP, "observation"].shape[-1]
    state_dim = envs[0].observation_spec["state"].shape[-1]
    agent = MARLAgent(cfg.algo, n, obs_dim, state_dim, pc, cfg.normalize)
    teams = B * len(envs)
    scaler = ReturnScaler(teams, n, pc.gamma, cfg.normalize.clip_reward, cfg.normalize.reward)
    policy, actor, critic, normalise = _modules(agent)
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

    # a resumed run draws new episodes: its seeds move on by the steps already collected
    base_seed = cfg.seed + frames
    collectors = []
    for s, env in enumerate(envs):
        env.set_seed(base_seed + s * B)
        # the env needs no policy transform (the actor is feed-forward): no InitTracker
        collectors.append(Collector(env, policy, frames_per_batch=B * pc.n_steps, total_frames=-1,
                                    auto_register_policy_transforms=False))
    streams = [iter(c) for c in collectors]

    out.mkdir(parents=True, exist_ok=True)
    (out / "checkpoints").mkdir(exist_ok=True)
    write_atomic(out / "config.yaml", yaml.safe_dump(to_dict(cfg), sort_keys=False).encode())
    progress_path = out / "progress.csv"
    _start_progress(progress_path, frames if ckpt else None)
    writer = SummaryWriter(str(out / "logs"))
    per_rollout = teams * pc.n_steps * n
    mb = pc.batch_size // n  # team-steps per minibatch
    next_ckpt = (frames // cfg.checkpoint_freq + 1) * cfg.checkpoint_freq if cfg.checkpoint_freq else None
    bar = tqdm(total=cfg.total_timesteps, initial=min(frames, cfg.total_timesteps), unit="step",
               disable=not cfg.progress_bar, dynamic_ncols=True)
    # wall_s in progress.csv counts on from the checkpoint's, so a resumed curve is one curve
    t0, start_frames = time.perf_counter() - (float(ckpt.get("wall_s", 0.0)) if ckpt else 0.0), frames
    try:
        while frames < cfg.total_timesteps:
            data = torch.cat([next(st) for st in streams], 0)  # (teams, n_steps)
            frames += per_rollout
            iteration += 1
            stats = _episode_stats(envs[0], data)
            with torch.no_grad():
                normalise(data["next"])  # the bootstrap inputs, with the statistics the rollout used
                reward = data["next", GROUP, "reward"]
                data.set(("next", GROUP, "reward"), scaler(reward, data["next", GROUP, "done"]))
                gae(data)
            target, value = data[GROUP, "value_target"], data[GROUP, "state_value"]
            explained = float(1 - (target - value).var() / target.var().clamp_min(1e-12))
            lr = pc.learning_rate * (max(1.0 - frames / cfg.total_timesteps, 0.0)
                                     if pc.lr_schedule == "linear" else 1.0)
            for g in optim.param_groups:
                g["lr"] = lr
            flat = data.reshape(-1)
            sums: dict[str, float] = {}
            n_mb = 0
            for _ in range(pc.n_epochs):
                for idx in torch.randperm(flat.shape[0]).split(mb):
                    mbatch = flat[idx]
                    adv = mbatch[GROUP, "advantage"]
                    mbatch.set((GROUP, "advantage"), (adv - adv.mean()) / (adv.std() + 1e-8))
                    out_td = loss(mbatch)
                    total = out_td["loss_objective"] + out_td["loss_critic"]
                    if pc.ent_coef > 0:  # ClipPPOLoss adds loss_entropy only with the bonus on
                        total = total + out_td["loss_entropy"]
                    optim.zero_grad()
                    total.backward()
                    nn.utils.clip_grad_norm_(params, pc.max_grad_norm)
                    optim.step()
                    n_mb += 1
                    for k in ("loss_objective", "loss_critic", "clip_fraction", "kl_approx"):
                        sums[k] = sums.get(k, 0.0) + float(out_td[k].detach().mean())
            agent.obs_norm.update(data[GROUP, "observation"])
            agent.state_norm.update(data["state"])
            for c in collectors:
                c.update_policy_weights_()
            row = {"agent_steps": frames, "iteration": iteration, "wall_s": time.perf_counter() - t0, **stats,
                   **{k: v / n_mb for k, v in sums.items()}, "explained_variance": explained,
                   "std": float(agent.log_std.state_independent_scale.detach().exp().mean()), "lr": lr}
            _log(writer, progress_path, row)
            bar.update(min(frames, cfg.total_timesteps) - bar.n)
            if "episode_return" in row:
                bar.set_postfix(ret=f"{row['episode_return']:.2f}", rms_zd=f"{row['rms_zd']:.4f}", refresh=False)
            if next_ckpt is not None and frames >= next_ckpt:
                save_checkpoint(out / "checkpoints" / f"ckpt_{frames}.pt", cfg, agent, optim, scaler, frames, iteration,
                                time.perf_counter() - t0)
                next_ckpt = (frames // cfg.checkpoint_freq + 1) * cfg.checkpoint_freq
    finally:
        bar.close()
        writer.close()
        for c in collectors:
            c.shutdown()
    wall = time.perf_counter() - t0
    save_checkpoint(out / MODEL_FILE, cfg, agent, optim, scaler, frames, iteration, wall)
    import tensordict
    import torchrl

    this_run = wall - (float(ckpt.get("wall_s", 0.0)) if ckpt else 0.0)
    info = {"algo": cfg.algo, "name": cfg.run_name, "agent_steps": frames, "resumed_from": start_frames,
            "iterations": iteration, "wall_s": round(wall, 1), "wall_s_this_run": round(this_run, 1),
            "agent_steps_per_s": round((frames - start_frames) / max(this_run, 1e-9), 1),
            "rollout_agent_steps": per_rollout, "teams": teams, "n_followers": n,
            "versions": {"python": platform.python_version(), "torch": torch.__version__,
                         "torchrl": torchrl.__version__, "tensordict": tensordict.__version__}}
    write_atomic(out / "train_info.json", json.dumps(info, indent=1).encode())
    return info


def _start_progress(path: Path, resumed_at: int | None) -> None:
    """A new ``progress.csv``, or on resume the old one without the rows past the checkpoint (those of
    an abandoned continuation), so the file stays one curve."""
    header = ",".join(PROGRESS_FIELDS) + "\n"
    if resumed_at is None or not path.exists():
        write_atomic(path, header.encode())
        return
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    kept = [r for r in rows if r.get("agent_steps", "").isdigit() and int(r["agent_steps"]) <= resumed_at]
    lines = [header] + [",".join(r.get(k, "") or "" for k in PROGRESS_FIELDS) + "\n" for r in kept]
    write_atomic(path, "".join(lines).encode())


def _log(writer, path: Path, row: Mapping[str, Any]) -> None:
    step = int(row["agent_steps"])
    for k, v in row.items():
        if k not in ("agent_steps", "iteration") and v is not None:
            writer.add_scalar(f"train/{k}", v, step)
    with open(path, "a", newline="") as f:
        csv.DictWriter(f, PROGRESS_FIELDS).writerow({k: row.get(k, "") for k in PROGRESS_FIELDS})


# ---------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------


def describe(cls: type = MARLConfig, prefix: str = "") -> list[str]:
    """One line per field, ``key = default: doc``, nested sections expanded."""
    import dataclasses
    import typing

    from .config import field_docs

    lines, docs, hints, defaults = [], field_docs(cls), typing.get_type_hints(cls), cls()
    for f in fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            lines.append(f"{prefix}{f.name}: {docs.get(f.name, '')}")
            lines += describe(hints[f.name], prefix + f.name + ".")
        else:
            lines.append(f"{prefix}{f.name} = {to_dict(getattr(defaults, f.name))!r}: {docs.get(f.name, '')}")
    return lines


def main(argv: Sequence[str] | None = None) -> dict | None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algo", choices=ALGOS, default=None, help="override the config's algo")
    p.add_argument("--config", default=None, help="YAML MARLConfig (configs/marl/mappo.yaml, configs/marl/ippo.yaml)")
    p.add_argument("--total-timesteps", type=int, default=None, help="override the budget (agent steps)")
    p.add_argument("--name", default=None, help="override the run name")
    p.add_argument("--out", default=None, help="run directory (default runs/<name>)")
    p.add_argument("--resume", default=None, help="continue this checkpoint file")
    p.add_argument("--force", action="store_true", help="replace a finished run in --out")
    p.add_argument("--no-progress-bar", action="store_true", help="no tqdm bar (logs and CI)")
    p.add_argument("--describe", action="store_true", help="print every config field and exit")
    a = p.parse_args(argv)
    if a.describe:
        print("\n".join(describe()))
        return None
    if a.config is None:
        p.error("--config is required (e.g. configs/marl/mappo.yaml)")
    cfg = load_marl_config(a.config, algo=a.algo, total_timesteps=a.total_timesteps, name=a.name,
                           progress_bar=False if a.no_progress_bar else None)
    if a.algo is not None and a.name is None and cfg.name is not None and cfg.name in ALGOS and cfg.name != a.algo:
        cfg = replace(cfg, name=a.algo)  # --algo ippo on the MAPPO config names the run ippo, not mappo
    out = Path(a.out) if a.out else Path("runs") / cfg.run_name
    info = train(cfg, out, resume=a.resume, force=a.force)
    print(f"{cfg.run_name}: {info['agent_steps']:,} agent steps in {info['wall_s']:.0f} s "
          f"({info['agent_steps_per_s']:,.0f}/s) -> {out / MODEL_FILE}")
    return info


if __name__ == "__main__":
    main()
