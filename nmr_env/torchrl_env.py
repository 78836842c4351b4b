"""Native batched TorchRL env: :class:`FormationTorchRLEnv`, B teams of the formation task.

An :class:`torchrl.envs.EnvBase` over :class:`nmr_env.vector_env.FormationVectorEnv` (same engine,
same episodes, same seeds), in TorchRL's multi-agent layout: one agent group ``"follower"``, the
global ``"state"`` at the root. Needs the optional extra ``pip install -e ".[torchrl]"`` (torch
first, see the Makefile); ``nmr_env`` itself never imports this module, so torch stays optional.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from .env import STATUS_NAMES
from .metrics import summarize
from .reward import REWARD_TERMS
from .vector_env import FormationVectorEnv

__all__ = ["GROUP", "STATUS_CODES", "FormationTorchRLEnv"]

GROUP = "follower"
"""The agent group's name: the key prefix of every per-follower entry."""
STATUS_CODES = {name: code for code, name in STATUS_NAMES.items()}
"""Codes of the ``status`` column of ``"episode_metrics"``: ``truncated`` 0, then the engine's
termination statuses (``violated``, ``diverged``, ... of :data:`nmr_env.env.STATUS_NAMES`)."""


class _TerminalStateVectorEnv(FormationVectorEnv):
    """The vector env, plus what TorchRL needs that its public API does not give.

    * ``terminal_state``: the ``(B, state_dim)`` global states at the end of the last step,
      *before* the SAME_STEP autoreset overwrote the ended teams (``state()`` afterwards is the new
      episodes'). A truncated episode's value is bootstrapped from it, so it must be the true one.
    * ``last_lengths``: each team's agent steps at the end of the last step (the episode length of
      the teams that ended in it; the vector env zeroes its counter when it resets them).
    * ``reset_teams(mask)``: reset chosen running teams (e.g. truncated by a ``StepCounter``
      transform), each drawing its next episode from its own generator, as an autoreset would.

    They lean on the vector env's internals (``_reset_team``, ``_agent_steps``, ``_track``, the
    engine); ``tests/test_torchrl_env.py`` pins that this class still equals the plain vector env step
    for step. A ``final_state`` in the vector env's ``infos`` and a public per-team reset would retire it.
    """

    terminal_state: np.ndarray | None = None
    last_lengths: np.ndarray | None = None
    _stepping = False

    def step(self, actions):
        self.terminal_state = None
        self.last_lengths = self._agent_steps + 1
        self._stepping = True
        try:
            return super().step(actions)
        finally:
            self._stepping = False

    def _reset_team(self, b: int) -> None:
        # step() resets the ended teams one by one after measuring them; the first reset of a step
        # is the last moment at which every team still holds its end-of-step state.
        if self._stepping and self.terminal_state is None:
            self.terminal_state = self.state()
        super()._reset_team(b)

    def reset_teams(self, mask: np.ndarray) -> np.ndarray:
        """Reset the teams where ``mask`` is true; returns the observations of all teams."""
        for b in np.flatnonzero(mask):
            self._reset_team(int(b))
        self.engine.measure(self._track, active=mask, parallel=self.parallel)
        return self.engine.obs.copy()


class FormationTorchRLEnv(EnvBase):
    """
    ## Description

    ``num_envs`` teams of :class:`nmr_env.env.FormationEnv` (a leader and ``n`` followers) as one
    TorchRL env with ``batch_size == [num_envs]``, on the compiled engine of
    :class:`nmr_env.vector_env.FormationVectorEnv`. Team ``b`` follows exactly the episodes of the
    vector env's team ``b`` (and of a single ``FormationEnv`` reset with seed ``s + b``).

    ## Keys and specs (``B = num_envs``, ``n`` followers)

    | Key                                   | Shape            | Spec / dtype                    | In          |
    |---------------------------------------|------------------|---------------------------------|-------------|
    | ``("follower", "action")``            | ``(B, n, 2)``    | ``Bounded(-1, 1)`` float32      | action      |
    | (with ``trigger_action``)             | ``(B, n, 4)``    | ``Bounded(-1, 1)`` float32      | action      |
    | ``("follower", "observation")``       | ``(B, n, 16)``   | ``Bounded`` (the Box) float32   | observation |
    | ``"state"``                           | ``(B, 5 + 10n)`` | ``Bounded`` (the Box) float32   | observation |
    | ``("follower", "reward")``            | ``(B, n, 1)``    | ``Unbounded`` float32           | reward      |
    | ``("follower", "done" / "terminated" / "truncated")`` | ``(B, n, 1)`` | ``Categorical(2)`` bool | done |
    | ``"done"``, ``"terminated"``, ``"truncated"`` | ``(B, 1)``   | ``Categorical(2)`` bool         | done        |
    | ``("follower", "episode_metrics")``   | ``(B, n, Kf)``   | ``Unbounded`` float32           | observation |
    | ``"episode_metrics"``                 | ``(B, Kt)``      | ``Unbounded`` float32           | observation |

    The observation and action are those of ``FormationEnv`` (its docstring has the tables); the
    state is :mod:`nmr_env.state`'s. The per-follower reward is the vector env's
    ``infos["agent_rewards"]`` (parameter sharing trains on it; the team reward is its sum). The
    done flags are per follower *and* at the root, as :class:`torchrl.envs.PettingZooWrapper`
    lays them out; an episode always ends for the whole team, so they agree.

    ## Episode metrics

    Two plain tensors, because collectors and replay buffers stack them like any observation at
    the cost of one entry each (a non-tensor entry of dicts would be carried as Python objects at
    every step, and one entry per metric made the step about twice as slow). In the step where a
    team's episode ends (``("next", "done")`` true) they hold that episode's
    ``infos["final_info"][b]``; everywhere else they are 0. Column ``k`` is named by
    ``env.follower_metric_names[k]`` / ``env.team_metric_names[k]``, and
    :meth:`episode_metrics` turns a tensordict's entries into a dict of named tensors:

    * ``("follower", "episode_metrics")``: each follower's SPEC section 6 metrics (``rms_zd``,
      ``n_v``, ``saving_paper``, ... of :func:`nmr_env.metrics.summarize`), then ``reward_<term>``,
      each reward term's sum over the episode (they add up to the follower's return);
    * ``"episode_metrics"``: the team metrics, then ``length`` (agent steps) and ``status``
      (0 truncated, else the engine's termination status, :data:`STATUS_CODES`).

    ## Autoreset

    The vector env resets an ended team inside the step (Gymnasium's SAME_STEP). This env hides
    that from TorchRL: the step's ``"next"`` holds the *ended* episode's last observation and state
    (``infos["final_obs"]``, and the pre-reset state) with its done flags set, and the new episode's
    first observation and state are kept; TorchRL's ``maybe_reset`` / ``step_and_maybe_reset`` then
    calls ``reset`` with a ``"_reset"`` mask (root ``(B, 1)`` or ``("follower", "_reset")``) and
    gets exactly those kept values. A rollout (``env.rollout(..., break_when_any_done=False)`` or
    a collector) therefore equals the vector env step for step, and bootstrapping a truncated
    episode sees its true last state. A ``"_reset"`` mask on a team that has *not* ended (say a
    ``StepCounter`` truncation) resets it by drawing its next episode from its own generator.
    Without a mask, ``reset`` resets every team.

    ## Seeding

    ``set_seed(s)`` seeds the next full reset and ``reset(seed=s)`` does one now: team ``b`` gets
    ``s + b``, as ``FormationVectorEnv.reset(seed=s)``. Later episodes of a team (autoresets, and
    full resets without a seed) come from its own generator.

    ## Arguments

    ``FormationTorchRLEnv(num_envs, parallel="auto", device="cpu", **env_kwargs)``: ``env_kwargs``
    are those of :class:`nmr_env.env.FormationEnv` (``scenario``, ``config`` or any of their fields,
    e.g. ``base_controller="paper"``, ``residual_limit=(100, 10)``); ``parallel`` as the vector
    env's. Tensors live on the CPU (the engine is numpy): ``device`` is accepted, as TorchRL's envs
    take it, but only as the CPU; move batches to another device downstream (a transform or the
    collector's ``device``).

    ## Version History

    - v0: initial release.
    """

    batch_locked = True

    def __init__(self, num_envs: int = 1, *, parallel: bool | str = "auto", device: str | torch.device | None = "cpu",
                 **env_kwargs):
        try:
            on_cpu = device is None or torch.device(device).type == "cpu"  # None: TorchRL's "unspecified"
        except (RuntimeError, TypeError):
            on_cpu = False
        if not on_cpu:
            raise ValueError(f"device must be the CPU ('cpu'), got {device!r}: the engine is numpy, so batches "
                             "are moved to another device downstream (a transform, a collector's device)")
        vec = _TerminalStateVectorEnv(num_envs, parallel=parallel, **env_kwargs)
        super().__init__(device="cpu", batch_size=torch.Size([vec.num_envs]))
        self.vector_env = vec
        self.n_agents = vec.n_followers
        self._seed: int | None = None
        # the kept first observation/state of the new episodes of teams whose episode just ended
        self._pending = np.zeros(vec.num_envs, dtype=bool)
        self._pending_obs: np.ndarray | None = None
        self._pending_state: np.ndarray | None = None
        self._make_specs()

    # ------------------------------------------------------------------ specs

    def _make_specs(self) -> None:
        vec = self.vector_env
        B, n = vec.num_envs, self.n_agents
        obs_box, state_box = vec.single_observation_space, vec.single_state_space
        # metric names from the same function that fills them, so the spec cannot drift from it
        per, team = summarize(np.zeros_like(vec.engine.lanes[0]), vec.scenario.spec, vec.scenario.dt)
        self.follower_metric_names = (*per[0], *(f"reward_{t}" for t in REWARD_TERMS))
        self.team_metric_names = (*team, "length", "status")
        f32 = torch.float32

        def box(space, shape):
            return Bounded(low=torch.as_tensor(np.broadcast_to(space.low, shape).copy()),
                           high=torch.as_tensor(np.broadcast_to(space.high, shape).copy()),
                           shape=shape, dtype=f32)

        def flags(shape):
            return Composite({k: Categorical(2, shape=shape, dtype=torch.bool)
                              for k in ("done", "terminated", "truncated")}, shape=shape[:-1])

        self.observation_spec = Composite(
            {GROUP: Composite({"observation": box(obs_box, (B, n, obs_box.shape[-1])),
                               "episode_metrics": Unbounded((B, n, len(self.follower_metric_names)), dtype=f32)},
                              shape=(B, n)),
             "state": box(state_box, (B, state_box.shape[0])),
             "episode_metrics": Unbounded((B, len(self.team_metric_names)), dtype=f32)},
            shape=(B,))
        self.action_spec = Composite(
            {GROUP: Composite({"action": Bounded(-1.0, 1.0, (B, n, vec.single_action_space.shape[-1]), dtype=f32)},
                              shape=(B, n))}, shape=(B,))
        self.reward_spec = Composite(
            {GROUP: Composite({"reward": Unbounded((B, n, 1), dtype=f32)}, shape=(B, n))}, shape=(B,))
        done = flags((B, 1))
        done[GROUP] = flags((B, n, 1))
        self.done_spec = done

    # ------------------------------------------------------------------ seeding and reset

    def _set_seed(self, seed: int | None) -> None:
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
            raise ValueError(f"seed must be a non-negative integer or None, got {seed!r}")
        self._seed = None if seed is None else int(seed)

    def _team_mask(self, tensordict: TensorDictBase | None) -> np.ndarray | None:
        """The teams a ``"_reset"`` entry asks to reset, or None for a full reset."""
        if tensordict is None:
            return None
        root = tensordict.get("_reset", None)
        if root is not None:
            return root.reshape(self.batch_size[0], -1).any(-1).numpy()
        group = tensordict.get((GROUP, "_reset"), None)
        if group is None:
            return None
        per = group.reshape(self.batch_size[0], self.n_agents).numpy()
        mixed = per.any(-1) & ~per.all(-1)
        if mixed.any():
            raise ValueError(f"('{GROUP}', '_reset') must be all-or-none within a team (an episode ends for the whole "
                             f"team); teams {np.flatnonzero(mixed).tolist()} mix followers")
        return per.any(-1)

    def _reset(self, tensordict: TensorDictBase | None = None, seed: int | None = None,
               **kwargs) -> TensorDictBase:
        if kwargs:
            raise TypeError(f"unknown reset argument(s) {sorted(kwargs)}; FormationTorchRLEnv.reset takes seed")
        vec = self.vector_env
        mask = None if seed is not None else self._team_mask(tensordict)
        if mask is None:
            if seed is not None:
                self._set_seed(seed)
            obs, _ = vec.reset(seed=self._seed)
            self._seed = None  # later full resets continue each team's generator, as the vector env
            state = vec.state()
            self._pending[:] = False
        else:
            forced = mask & ~self._pending
            obs = vec.reset_teams(forced) if forced.any() else vec.engine.obs.copy()
            state = vec.state()
            kept = mask & self._pending
            if kept.any():
                obs[kept] = self._pending_obs[kept]
                state[kept] = self._pending_state[kept]
            self._pending &= ~mask
        never = torch.zeros(self.batch_size[0], 1, dtype=torch.bool)
        return self._output(obs, state, *self._no_metrics(), never, never)

    # ------------------------------------------------------------------ step

    def episode_metrics(self, tensordict: TensorDictBase) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        """``(per follower, team)`` dicts name -> tensor of the episode-metric entries of ``tensordict``
        (a step's ``"next"`` or a whole rollout's; the last axis of each entry is split by name)."""
        per = tensordict.get((GROUP, "episode_metrics"))
        team = tensordict.get("episode_metrics")
        return ({m: per[..., k] for k, m in enumerate(self.follower_metric_names)},
                {m: team[..., k] for k, m in enumerate(self.team_metric_names)})

    def _output(self, obs: np.ndarray, state: np.ndarray, follower_metrics: torch.Tensor, team_metrics: torch.Tensor,
                terminated: torch.Tensor, truncated: torch.Tensor, reward: np.ndarray | None = None) -> TensorDict:
        """One tensordict of a step's (or reset's) outputs, built in one go: TensorDict's per-key
        validation is the larger part of the step's cost at small batches."""
        B, n = self.batch_size[0], self.n_agents
        done = terminated | truncated

        def agents(flag):
            return flag.unsqueeze(1).expand(B, n, 1).clone()

        group = {"observation": torch.from_numpy(obs), "episode_metrics": follower_metrics,
                 "done": agents(done), "terminated": agents(terminated), "truncated": agents(truncated)}
        if reward is not None:
            group["reward"] = torch.from_numpy(reward.astype(np.float32)).unsqueeze(-1)
        # built on the env's device: EnvBase.step's .to(device) is then free instead of a walk over the leaves
        return TensorDict({GROUP: TensorDict(group, batch_size=(B, n), device=self.device),
                           "state": torch.from_numpy(state), "episode_metrics": team_metrics,
                           "done": done, "terminated": terminated, "truncated": truncated},
                          batch_size=(B,), device=self.device)

    def _no_metrics(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Zeroed episode-metric tensors. numpy's zeros are calloc'd pages; torch.zeros fills them on
        torch's thread pool, which at B = 1024 waits ~5 ms a step for numba's busy threads."""
        B, n = self.batch_size[0], self.n_agents
        return (torch.from_numpy(np.zeros((B, n, len(self.follower_metric_names)), np.float32)),
                torch.from_numpy(np.zeros((B, len(self.team_metric_names)), np.float32)))

    def _metrics(self, final_info: np.ndarray, ended: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        per, team = self._no_metrics()
        lengths = self.vector_env.last_lengths
        for b in np.flatnonzero(ended):
            fi = final_info[b]
            per[b] = torch.tensor([[*p.values(), *(r[t] for t in REWARD_TERMS)]
                                   for p, r in zip(fi["episode_metrics"], fi["reward_terms"], strict=True)])
            team[b] = torch.tensor([*fi["team_metrics"].values(), lengths[b], STATUS_CODES[fi["status"]]])
        return per, team

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        vec = self.vector_env
        action = tensordict.get((GROUP, "action"))
        obs, _, terminated, truncated, infos = vec.step(action.detach().numpy())
        ended = terminated | truncated
        if ended.any():
            # keep the new episodes' start for the reset TorchRL asks for next; expose the ended ones
            if self._pending_obs is None:
                self._pending_obs, self._pending_state = np.empty_like(obs), np.empty_like(vec.terminal_state)
            self._pending_obs[ended] = obs[ended]
            self._pending_state[ended] = vec.state()[ended]
            self._pending |= ended
            obs, state = infos["final_obs"], vec.terminal_state
            per, team = self._metrics(infos["final_info"], ended)
        else:
            state = vec.state()
            per, team = self._no_metrics()
        return self._output(obs, state, per, team, torch.from_numpy(terminated).unsqueeze(-1),
                            torch.from_numpy(truncated).unsqueeze(-1), reward=infos["agent_rewards"])
