"""The networks of a MARL run: normalisers (SB3 ``VecNormalize`` as modules), actor and critic."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from torch import nn

from ..config import NormalizeConfig
from .config import ALGOS, MARLPPOConfig

__all__ = ["ACTIVATIONS", "MARLAgent", "ReturnScaler", "RunningNorm", "marl_act", "modules"]

ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU}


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
                 normalize: NormalizeConfig, act_dim: int = 2):
        # tensordict, torchrl: the torchrl extra, needed only by a MARL agent
        from tensordict.nn import AddStateIndependentNormalScale
        from torchrl.modules import MultiAgentMLP

        super().__init__()
        if algo not in ALGOS:
            raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
        self.algo, self.n, self.act_dim = algo, n, act_dim
        arch, act = list(ppo.net_arch), ACTIVATIONS[ppo.activation]
        self.obs_norm = RunningNorm(obs_dim, normalize.clip_obs, normalize.obs)
        self.state_norm = RunningNorm(state_dim, normalize.clip_obs, normalize.obs and algo == "mappo")
        # act_dim: 2 residual torques, and with the env's trigger_action 2 trigger exponents more
        self.actor_mlp = MultiAgentMLP(obs_dim, act_dim, n, centralized=False, share_params=True,
                                       depth=len(arch), num_cells=arch, activation_class=act)
        self.log_std = AddStateIndependentNormalScale(act_dim, scale_mapping="exp", init_value=ppo.log_std_init)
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
        """Deterministic actions ``(..., n, act_dim)`` of raw observations ``(..., n, obs_dim)``."""
        return self.actor_mlp(self.obs_norm(obs))


def modules(agent: MARLAgent) -> tuple[Any, Any, Any, Any]:
    """``(collection policy, actor, critic, normalisers of a td)`` as TensorDict modules.

    The collection policy writes the normalised inputs into the rollout; the loss's actor and critic
    read those stored entries, so the PPO ratio starts at exactly 1.
    """
    # tensordict, torchrl (and nmr_env.torchrl_env, built on them): the torchrl extra, needed only to train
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
    """An evaluation's ``act`` (:data:`training.rollout.episodes.Act`): stacked observations
    ``(m, obs_dim)`` (teams of ``n`` in follower order) -> deterministic actions ``(m, act_dim)``."""

    def act(obs: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        if x.ndim != 2 or x.shape[0] % agent.n:
            raise ValueError(f"observations must be (m, obs_dim) with m a multiple of {agent.n} followers, "
                             f"got {tuple(x.shape)}")
        return agent.mean_action(x.reshape(-1, agent.n, x.shape[1])).reshape(-1, agent.act_dim).numpy()

    return act
