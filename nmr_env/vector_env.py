"""Batched vector env: B independent teams in one process, on the same compiled engine.

Gymnasium ``VectorEnv`` semantics with ``num_envs = B`` teams. A team's observation is the
``(n, 16)`` array of its followers' observations (the layout of :class:`nmr_env.env.FormationEnv`),
its action the ``(n, 2)`` residuals, its reward the sum over followers; the per-follower rewards
are ``infos["agent_rewards"]`` ``(B, n)``, which is what a parameter-shared policy trains on.

Autoreset is ``SAME_STEP``: a team that ends in a step is reset in that same step; the returned
observation is the new episode's first, and ``infos["final_obs"]`` ``(B, n, 16)`` holds the
last observation of the ended episodes where the mask ``infos["_final_obs"]`` is true, with
``infos["final_info"]`` (objects: per-follower SPEC section 6 metrics and the end status).

Seeding: ``reset(seed=s)`` seeds team ``b`` with ``s + b`` (or ``seed[b]`` for a list), so team
``b`` follows exactly the episodes of a single :class:`~nmr_env.env.FormationEnv` reset with
that seed and then reset without one. ``parallel=True`` spreads the teams over numba's threads
(``numba.set_num_threads``); teams are independent, so results do not depend on the count.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from . import engine as E
from .checks import integer
from .env import (
    ACTION_DIM_TRIGGER,
    STATUS_NAMES,
    EnvConfig,
    apply_actions,
    episode_reward_terms,
    episode_track,
    exponent_map,
    make_engine,
    merge_configs,
)
from .layout import R
from .metrics import summarize
from .observation import bounds
from .scenario import ScenarioConfig
from .state import state_space, team_state

__all__ = ["FormationVectorEnv"]


class FormationVectorEnv(VectorEnv):
    """B teams of the formation task (see the module docstring).

    Args:
        num_envs: number of teams B.
        parallel: advance the teams on numba's thread pool: ``True``, ``False`` or ``"auto"``
            (threads from 16 teams on, where they pay for their start-up; below that a pool
            only adds synchronisation, and it spins badly when the cores are shared).
        scenario, config, **kwargs: as :class:`nmr_env.env.FormationEnv`.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, num_envs: int, scenario: ScenarioConfig | None = None,
                 config: EnvConfig | None = None, parallel: bool | str = "auto", **kwargs):
        integer("num_envs", num_envs, 1)
        scenario, config = merge_configs(scenario, config, kwargs)
        if config.render_mode is not None:
            raise ValueError("FormationVectorEnv does not render; use FormationEnv for render_mode")
        self.scenario, self.config = scenario, config
        self.num_envs = int(num_envs)
        if parallel not in (True, False, "auto"):
            raise ValueError(f"parallel must be True, False or 'auto', got {parallel!r}")
        self.parallel = self.num_envs >= 16 if parallel == "auto" else bool(parallel)
        n = scenario.spec.n_followers
        self.n_followers = n
        self.engine, self.controller, self.trigger = make_engine(scenario, config, self.num_envs)
        self._limits = np.array(config.residual_limit)
        self._exponents = exponent_map(config.trigger_exponents)
        self._decimation = int(config.decimation)
        self._track, self._n_agent_steps = episode_track(scenario, self._decimation)
        low, high = bounds(config.observe_channel)
        self.single_observation_space = spaces.Box(np.tile(low, (n, 1)), np.tile(high, (n, 1)),
                                                   dtype=np.float32)
        self._act_dim = ACTION_DIM_TRIGGER if config.trigger_action else 2
        self.single_action_space = spaces.Box(-1.0, 1.0, (n, self._act_dim), dtype=np.float32)
        self.single_state_space = state_space(n)
        self.state_space = spaces.Box(np.tile(self.single_state_space.low, (self.num_envs, 1)),
                                      np.tile(self.single_state_space.high, (self.num_envs, 1)), dtype=np.float32)
        self.observation_space = spaces.Box(np.tile(low, (self.num_envs, n, 1)),
                                            np.tile(high, (self.num_envs, n, 1)), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (self.num_envs, n, self._act_dim), dtype=np.float32)
        self._rngs = [np.random.default_rng() for _ in range(self.num_envs)]
        self._agent_steps = np.zeros(self.num_envs, dtype=np.int64)
        self._reset_mask = np.zeros(self.num_envs, dtype=np.bool_)
        self._started = False

    def _reset_team(self, b: int) -> None:
        ep = self.scenario.build(self._rngs[b])
        self.engine.reset_team(b, ep.states, ep.plant_rows, ep.dist_rows, noise_seed=ep.noise_seed)
        self._agent_steps[b] = 0

    def reset(self, *, seed: int | Sequence[int] | None = None, options: dict | None = None):
        del options  # the episode is fully described by the config and seed
        if seed is not None:
            seeds = [seed + b for b in range(self.num_envs)] if np.isscalar(seed) else list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed list must have {self.num_envs} entries, got {len(seeds)}")
            self._rngs = [np.random.default_rng(s) for s in seeds]
        for b in range(self.num_envs):
            self._reset_team(b)
        self.engine.measure(self._track, parallel=self.parallel)
        self._started = True
        return self.engine.obs.copy(), {}

    def _parse_actions(self, actions) -> np.ndarray:
        try:
            act = np.asarray(actions)
        except (ValueError, TypeError):
            act = np.empty(0, dtype=object)
        expected = (self.num_envs, self.n_followers, self._act_dim)
        if act.dtype.kind not in "biuf":
            raise ValueError(f"actions must be real numbers of shape {expected}, got dtype {act.dtype}")
        if act.shape != expected:
            raise ValueError(f"actions must have shape {expected} (teams, followers, {self._act_dim}), got {act.shape}")
        act = act.astype(np.float64)
        if not np.isfinite(act).all():
            bad = np.argwhere(~np.isfinite(act))[:5].tolist()
            raise ValueError(f"non-finite actions at (team, follower, channel) {bad}")
        return np.clip(act, -1.0, 1.0)

    def step(self, actions):
        if not self._started:
            raise RuntimeError("step() called before reset()")
        act = self._parse_actions(actions)
        eng = self.engine
        if self._act_dim == 2:
            np.multiply(act, self._limits, out=eng.residual)
        else:
            apply_actions(eng, act, self._limits, self._exponents)
        eng.advance(self._track, self._decimation, parallel=self.parallel)
        self._agent_steps += 1
        agent_rewards = eng.reward.copy()
        terminated = eng.status != E.RUNNING
        truncated = ~terminated & (self._agent_steps >= self._n_agent_steps)
        infos = {"agent_rewards": agent_rewards, "cost": eng.cost.copy(), "status": eng.status.copy(),
                 "contact": eng.lanes[:, :, R.call_contact] > 0}
        ended = terminated | truncated
        obs = eng.obs.copy()
        if ended.any():
            final_info = np.full(self.num_envs, None, dtype=object)
            for b in np.flatnonzero(ended):
                per, team = summarize(eng.lanes[b], self.scenario.spec, self.scenario.dt)
                status = E.RUNNING if truncated[b] else int(eng.status[b])
                final_info[b] = {"episode_metrics": per, "team_metrics": team,
                                 "reward_terms": episode_reward_terms(eng, b), "status": STATUS_NAMES[status]}
                self._reset_team(b)
            infos["final_obs"] = obs
            infos["_final_obs"] = ended
            infos["final_info"] = final_info
            infos["_final_info"] = ended
            eng.measure(self._track, active=ended, parallel=self.parallel)
            obs = eng.obs.copy()
        return obs, agent_rewards.sum(axis=1), terminated, truncated, infos

    def state(self) -> np.ndarray:
        """``(B, state_dim)`` global states of the teams (:mod:`nmr_env.state`), after the last step's
        autoresets (the state matching the returned observation)."""
        if not self._started:
            raise RuntimeError("state() called before reset()")
        eng = self.engine
        rows = np.minimum(eng.step_count, len(self._track) - 1)
        c = self.config
        return team_state(eng.lanes, self._track[rows], eng.time / self.scenario.episode_seconds,
                          (c.v_scale, c.omega_scale, c.tau_scale))

    def close_extras(self, **kwargs):
        self._started = False
