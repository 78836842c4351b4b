"""Centralised single-agent Gymnasium view of the formation env.

One agent controls every follower: the observation stacks the followers' observations
(``n * 16``), the action stacks their actions (``n * 2``, or ``n * 4`` with ``trigger_action``:
each follower's residual, then its two threshold exponents) and the reward is their sum. All
other semantics (termination, truncation, clipping, errors) are those of
:class:`nmr_env.env.FormationEnv`.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .env import FormationEnv


class CentralizedFormationEnv(gym.Env):
    """Gymnasium ``Env`` over :class:`nmr_env.env.FormationEnv` (same keyword arguments)."""

    metadata = FormationEnv.metadata

    def __init__(self, **kwargs):
        self.par = FormationEnv(**kwargs)
        self.render_mode = self.par.render_mode
        agents = self.par.possible_agents
        obs0 = self.par.observation_space(agents[0])
        n = len(agents)
        self.observation_space = spaces.Box(np.tile(obs0.low, n), np.tile(obs0.high, n),
                                            dtype=np.float32)
        self._per = self.par.action_space(agents[0]).shape[0]  # 2, or 4 with trigger_action
        self.action_space = spaces.Box(-1.0, 1.0, (self._per * n,), dtype=np.float32)
        self._n = n

    def _stack(self, d):
        return np.concatenate([d[a] for a in self.par.possible_agents]).astype(np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        obs, infos = self.par.reset(seed=seed, options=options)
        return self._stack(obs), {"agents": infos}

    def step(self, action):
        a = np.asarray(action)
        shape, k = self.action_space.shape, self._per
        if a.dtype.kind not in "biuf":
            raise ValueError(f"action must be real numbers of shape {shape}, got dtype {a.dtype}: {action!r}")
        if a.shape != shape:
            raise ValueError(f"action must have shape {shape}, got {a.shape}")
        acts = {ag: a[k * i : k * i + k] for i, ag in enumerate(self.par.possible_agents)}
        obs, rew, term, trunc, infos = self.par.step(acts)
        agents = self.par.possible_agents
        cost = sum(infos[ag]["cost"] for ag in agents)
        return (self._stack(obs), float(sum(rew.values())), bool(term[agents[0]]),
                bool(trunc[agents[0]]), {"agents": infos, "cost": cost})

    def render(self):
        return self.par.render()

    def close(self):
        self.par.close()
