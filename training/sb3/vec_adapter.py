"""PettingZoo parallel env -> stable-baselines3 ``VecEnv``, one slot per agent (parameter sharing).

Several copies of a parallel env run in this process; every agent of every copy is one slot of
the vector env, so one SB3 policy serves all followers. The slots of copy ``c`` follow those of
copy ``c - 1``, its agents in ``possible_agents`` order (slot ``c * n + i`` when every copy has
``n``); copies may have different agents (per-copy worlds: a chain beside a tree).

Semantics are those of SB3's ``DummyVecEnv``:

- ``step`` returns ``(obs, rewards, dones, infos)`` with ``dones = terminated or truncated``;
  ``infos[slot]["TimeLimit.truncated"]`` is ``truncated and not terminated``, so PPO bootstraps
  the value at a time limit but not at a constraint violation;
- a finished copy is reset at once (auto-reset): the returned observation is the first one of
  the next episode and ``infos[slot]["terminal_observation"]`` holds the last one;
- ``seed(s)`` seeds copy ``c`` with ``s + c`` at the next ``reset``; later auto-resets continue
  each copy's own random stream, so a run is reproducible from one seed.

SuperSuit's ``pettingzoo_env_to_vec_env_v1`` is not used: with current Gymnasium/SB3 it drops
``TimeLimit.truncated`` and rejects ``seed=``.

All agents of a copy must end their episode at the same step (as ``FormationEnv`` does: a
violation terminates everyone, the horizon truncates everyone); an env where agents leave one
by one would need masking, which SB3's rollout buffer has no notion of.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from copy import deepcopy
from typing import Any

import gymnasium as gym
import numpy as np
from pettingzoo import ParallelEnv
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

__all__ = ["PettingZooVecEnv", "SlotActions"]


class SlotActions:
    """``step_async`` of a VecEnv with one action row per slot, and its guard in ``step_wait``."""

    num_envs: int
    _actions: np.ndarray | None = None

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions)
        if actions.shape[0] != self.num_envs:
            raise ValueError(f"expected {self.num_envs} actions (one per slot), got shape {actions.shape}")
        self._actions = actions

    def _take_actions(self) -> np.ndarray:
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        actions, self._actions = self._actions, None
        return actions


class PettingZooVecEnv(SlotActions, VecEnv):
    """SB3 vector env over copies of a PettingZoo ``ParallelEnv`` whose agents share their spaces.

    Args:
        env_fns: one thunk per copy, each returning a *new* parallel env; every agent of every
            copy must have the same observation and action spaces (one shared policy). Copies may
            have different agents (a chain of four beside a tree of six: per-copy worlds); each
            keeps its own, fixed for the life of the env (SB3's slot count is fixed).

    ``get_attr``/``set_attr``/``env_method`` address slots; the slots of one copy share its
    env, so a call reaches each copy once and its answer is repeated for each of its slots.
    """

    def __init__(self, env_fns: Sequence[Callable[[], ParallelEnv]]):
        if not env_fns:
            raise ValueError("PettingZooVecEnv needs at least one env thunk")
        self.envs: list[ParallelEnv] = [fn() for fn in env_fns]
        if len({id(e) for e in self.envs}) != len(self.envs):
            raise ValueError("env_fns returned the same env instance twice; each thunk must build a new env")
        self.copy_agents: list[list[str]] = [list(env.possible_agents) for env in self.envs]
        first = self.copy_agents[0][0]
        obs_space = self.envs[0].observation_space(first)
        act_space = self.envs[0].action_space(first)
        for c, env in enumerate(self.envs):
            for a in self.copy_agents[c]:
                if env.observation_space(a) != obs_space or env.action_space(a) != act_space:
                    raise ValueError(f"copy {c} agent {a!r}: spaces differ from copy 0's {first!r}; "
                                     "one shared policy needs identical spaces")
        self.n_copies = len(self.envs)
        self._offsets = np.cumsum([0, *(len(a) for a in self.copy_agents)]).tolist()
        self._copy_of = np.repeat(np.arange(self.n_copies), np.diff(self._offsets))
        # VecEnv.__init__ queries render_mode through get_attr, which needs self.envs first.
        super().__init__(self._offsets[-1], obs_space, act_space)
        self.buf_obs = np.zeros((self.num_envs, *obs_space.shape), dtype=obs_space.dtype)
        self.buf_rews = np.zeros(self.num_envs, dtype=np.float32)
        self.buf_dones = np.zeros(self.num_envs, dtype=bool)

    @property
    def agents(self) -> list[str]:
        """Copy 0's agents (every copy's when they are the same: :attr:`copy_agents`)."""
        return self.copy_agents[0]

    @property
    def n_agents(self) -> int | None:
        """Agents per copy, or ``None`` when copies differ (:attr:`copy_agents`)."""
        sizes = {len(a) for a in self.copy_agents}
        return sizes.pop() if len(sizes) == 1 else None

    # -- slot bookkeeping -----------------------------------------------------------------
    def _slots(self, copy: int) -> range:
        return range(self._offsets[copy], self._offsets[copy + 1])

    def _copy_seed(self, copy: int) -> int | None:
        # Every slot of a copy carries the copy's seed (see ``seed``); read the first.
        return self._seeds[self._offsets[copy]]

    def _copy_options(self, copy: int) -> dict[str, Any]:
        return self._options[self._offsets[copy]]

    def _write_obs(self, copy: int, obs: dict[str, np.ndarray]) -> None:
        for a, s in zip(self.copy_agents[copy], self._slots(copy), strict=True):
            self.buf_obs[s] = obs[a]

    # -- VecEnv API -----------------------------------------------------------------------
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Copy ``c`` is reset with ``seed + c`` at the next ``reset()`` (one entry per slot)."""
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._seeds = [seed + int(c) for c in self._copy_of]
        return self._seeds

    def reset(self) -> VecEnvObs:
        for c, env in enumerate(self.envs):
            options = self._copy_options(c)
            obs, infos = env.reset(seed=self._copy_seed(c), options=options or None)
            self._write_obs(c, obs)
            for a, s in zip(self.copy_agents[c], self._slots(c), strict=True):
                self.reset_infos[s] = infos.get(a, {})
        # As in DummyVecEnv, seeds and options apply to one reset only.
        self._reset_seeds()
        self._reset_options()
        return self.buf_obs.copy()

    def step_wait(self) -> VecEnvStepReturn:
        actions = self._take_actions()
        infos_out: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for c, env in enumerate(self.envs):
            sl, agents = self._slots(c), self.copy_agents[c]
            act = {a: actions[s] for a, s in zip(agents, sl, strict=True)}
            obs, rew, term, trunc, infos = env.step(act)
            terminated = [bool(term[a]) for a in agents]
            truncated = [bool(trunc[a]) for a in agents]
            done = [t or u for t, u in zip(terminated, truncated, strict=True)]
            if any(done) and not all(done):
                raise RuntimeError(
                    f"copy {c}: agents ended at different steps (done={dict(zip(agents, done, strict=True))}); "
                    "PettingZooVecEnv needs all agents of a copy to end together"
                )
            for i, (a, s) in enumerate(zip(agents, sl, strict=True)):
                self.buf_rews[s] = rew[a]
                self.buf_dones[s] = done[i]
                info = dict(infos.get(a, {}))
                info["TimeLimit.truncated"] = truncated[i] and not terminated[i]
                if done[i]:
                    info["terminal_observation"] = np.array(obs[a])
                infos_out[s] = info
            if done[0]:
                # Like DummyVecEnv: no seed here, the copy's own random stream continues.
                obs, reset_infos = env.reset()
                for a, s in zip(agents, sl, strict=True):
                    self.reset_infos[s] = reset_infos.get(a, {})
            self._write_obs(c, obs)
        return self.buf_obs.copy(), self.buf_rews.copy(), self.buf_dones.copy(), infos_out

    def close(self) -> None:
        for env in self.envs:
            env.close()

    def _copies_of(self, indices: VecEnvIndices) -> list[int]:
        return [int(self._copy_of[i]) for i in self._get_indices(indices)]

    def _per_copy(self, indices: VecEnvIndices, fn: Callable[[ParallelEnv], Any]) -> list[Any]:
        # Slots of one copy share its env: call once per copy, answer once per slot.
        copies = self._copies_of(indices)
        results = {c: fn(self.envs[c]) for c in dict.fromkeys(copies)}
        return [results[c] for c in copies]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return self._per_copy(indices, lambda env: getattr(env, attr_name))

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._per_copy(indices, lambda env: setattr(env, attr_name, deepcopy(value)))

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None,
                   **method_kwargs) -> list[Any]:
        return self._per_copy(
            indices, lambda env: getattr(env, method_name)(*method_args, **method_kwargs))

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        # PettingZoo envs are not Gymnasium wrappers; SB3 asks this to look for a Monitor.
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [env.render() for env in self.envs]
