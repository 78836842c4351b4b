"""Batched vector envs -> stable-baselines3 ``VecEnv``: B teams x n followers slots.

The batched counterpart of :class:`training.sb3.vec_adapter.PettingZooVecEnv`, with the same
semantics (DummyVecEnv-like auto-reset, ``terminal_observation``, ``TimeLimit.truncated``, one
slot per follower so one policy serves all), over one or more
:class:`nmr_env.vector_env.FormationVectorEnv` -- typically one per training scenario, each
with its own B. Slot order: vector env k, then team b, then follower i.

Seeding: ``seed(s)`` then ``reset()`` seeds team b of vector env k with ``s + offset_k + b``,
where ``offset_k`` counts the teams of the vector envs before k, so the teams draw from the
same seeds as the copies of ``PettingZooVecEnv`` would.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from nmr_env.vector_env import FormationVectorEnv

from .vec_adapter import SlotActions

__all__ = ["BatchedVecEnv"]


class BatchedVecEnv(SlotActions, VecEnv):
    """SB3 vector env over batched formation envs with identical follower spaces."""

    def __init__(self, vec_envs: Sequence[FormationVectorEnv]):
        if not vec_envs:
            raise ValueError("BatchedVecEnv needs at least one FormationVectorEnv")
        self.vec_envs = list(vec_envs)
        n = {v.n_followers for v in self.vec_envs}
        if len(n) != 1:
            raise ValueError(f"all vector envs must have the same number of followers, got {sorted(n)}")
        self.n_agents = n.pop()
        first = self.vec_envs[0]
        obs_space = gym.spaces.Box(first.single_observation_space.low[0],
                                   first.single_observation_space.high[0], dtype=np.float32)
        dims = {v.single_action_space.shape[-1] for v in self.vec_envs}
        if len(dims) != 1:
            raise ValueError(f"all vector envs must have the same action size (2, or 4 with trigger_action), "
                             f"got {sorted(dims)}")
        # one follower's action: the residual (2), then the trigger exponents with trigger_action (4)
        act_space = gym.spaces.Box(-1.0, 1.0, (dims.pop(),), dtype=np.float32)
        self._teams = [v.num_envs for v in self.vec_envs]
        self._team_offsets = np.cumsum([0, *self._teams[:-1]]).tolist()
        self._slot_offsets = [o * self.n_agents for o in self._team_offsets]
        self.n_teams = sum(self._teams)
        super().__init__(self.n_teams * self.n_agents, obs_space, act_space)
        self._base_seed: int | None = None

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._base_seed = int(seed)
        return [seed + t for t in range(self.n_teams) for _ in range(self.n_agents)]

    def reset(self) -> VecEnvObs:
        parts = []
        for env, offset in zip(self.vec_envs, self._team_offsets, strict=True):
            seed = None if self._base_seed is None else self._base_seed + offset
            obs, _ = env.reset(seed=seed)
            parts.append(obs.reshape(-1, obs.shape[-1]))
        self._base_seed = None  # as in DummyVecEnv, a seed applies to one reset only
        return np.concatenate(parts)

    def step_wait(self) -> VecEnvStepReturn:
        actions = self._take_actions()
        n = self.n_agents
        obs_parts, rew_parts, done_parts = [], [], []
        infos: list[dict[str, Any]] = []
        for env, start, B in zip(self.vec_envs, self._slot_offsets, self._teams, strict=True):
            act = actions[start : start + B * n].reshape(B, n, -1)
            obs, _, term, trunc, info = env.step(act)
            obs_parts.append(obs.reshape(B * n, -1))
            rew_parts.append(info["agent_rewards"].reshape(-1))
            done_parts.append(np.repeat(term | trunc, n))
            cost = info["cost"]
            for b in range(B):
                ended = term[b] or trunc[b]
                for i in range(n):
                    slot = {"cost": float(cost[b, i]), "TimeLimit.truncated": bool(trunc[b] and not term[b])}
                    if ended:
                        final = info["final_info"][b]
                        slot["terminal_observation"] = info["final_obs"][b, i].copy()
                        slot["episode_metrics"] = final["episode_metrics"][i]
                        slot["reward_terms"] = final["reward_terms"][i]
                    infos.append(slot)
        return (np.concatenate(obs_parts), np.concatenate(rew_parts).astype(np.float32),
                np.concatenate(done_parts), infos)

    def close(self) -> None:
        for env in self.vec_envs:
            env.close()

    def _envs_of(self, indices: VecEnvIndices) -> list[FormationVectorEnv]:
        bounds = np.cumsum([B * self.n_agents for B in self._teams])
        return [self.vec_envs[int(np.searchsorted(bounds, i, side="right"))] for i in self._get_indices(indices)]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(env, attr_name) for env in self._envs_of(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for env in dict.fromkeys(self._envs_of(indices)):
            setattr(env, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        return [getattr(env, method_name)(*method_args, **method_kwargs) for env in self._envs_of(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]
