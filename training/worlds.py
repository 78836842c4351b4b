"""Training on procedural worlds: a PettingZoo env that draws a new world at every reset.

:class:`ProceduralFormationEnv` wraps :class:`nmr_env.env.FormationEnv`: each ``reset`` draws a
world seed from :data:`nmr_env.worlds.TRAIN_SEEDS` with the env's own random stream, builds the
world (:func:`nmr_env.worlds.sample_world`) and a fresh ``FormationEnv`` on it, and resets that
env with a seed from the same stream (about 15 ms a reset: drawing the world and sampling its
leader track take most of it, the kernels are compiled once per process; a 20 s episode of the
paper expert takes about 60 ms). So
a copy seeded once (``PettingZooVecEnv.seed``) runs a reproducible sequence of worlds, and the
copies of a vector env (seeds ``s + c``) run different ones. The agents, their spaces and the
expert are those of every world (the world config fixes the number of followers and the
topology).

In training: the ``world`` section of a :class:`training.config.TrainConfig`, or a
``train_scenarios`` entry's own ``world`` for its copies (each validated with
:func:`check_world_env` for ``env`` and the entry, rejected with ``batched: true``), and
:func:`training.sb3.envs.make_vec_env` builds each copy that has one with :func:`procedural_env`::

    world:
      kind: procedural
      speed: [0.2, 1.5]         # any field of nmr_env.worlds.ProceduralWorldConfig; the rest keep
      max_curvature: 0.3        # their defaults
    env: {base_controller: paper, residual_limit: [100.0, 10.0], decimation: 20}
    train_scenarios: [{}]       # entries may not set a field the world sets (WORLD_KEYS)

The batched path (``FormationVectorEnv``) cannot take per-reset worlds: its teams share one
leader track and one formation (``Engine.reset_team`` writes ``Engine.formation`` to every
team), so it would need a per-team track and a ``formation`` argument of ``reset_team``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from nmr_env.env import EnvConfig, FormationEnv, split_kwargs
from nmr_env.scenario import ScenarioConfig
from nmr_env.worlds import (
    WORLD_KEYS,
    WORLD_SEEDS_STOP,
    ProceduralWorldConfig,
    acceptance,
    draw_training_seed,
    make_world_config,
    sample_world,
    world_kwargs,
)

__all__ = ["CHECKED_WORLDS", "ProceduralFormationEnv", "check_world_env", "procedural_env", "world_acceptance"]

_FIRST_WORLD = 0
_CHECK_STREAM = 0x636865636B  # "check": the seeds check_world_env samples
"""World seed of the env built at construction (it answers spaces and agents until the first reset)."""


def _split(kwargs: Mapping[str, Any]) -> tuple[dict[str, Any], EnvConfig]:
    """``(ScenarioConfig keyword arguments, EnvConfig)`` of the env keyword arguments, refusing the
    fields a world sets."""
    scen_kw, env_kw = split_kwargs(dict(kwargs))
    clash = sorted(set(scen_kw) & set(WORLD_KEYS))
    if clash:
        raise TypeError(f"{clash} are set by the procedural world; give only other ScenarioConfig fields "
                        f"(sensing, channel, position_noise, ...) or EnvConfig fields")
    return scen_kw, EnvConfig(**env_kw)


CHECKED_WORLDS = 64
"""Training worlds :func:`check_world_env` draws before a run starts (seeds drawn from a fixed
stream, so the check is the same every time)."""


def check_world_env(world: Mapping[str, Any] | ProceduralWorldConfig, kwargs: Mapping[str, Any]) -> None:
    """Raise ``ValueError`` (or ``TypeError`` for a clash) when ``world`` and the env keyword
    arguments ``kwargs`` cannot make a training env: a bad world field, a field both set, or a
    sample of :data:`CHECKED_WORLDS` training worlds of which one is infeasible (none of its
    :data:`~nmr_env.worlds.MAX_WORLD_DRAWS` draws a valid scenario), which would otherwise stop
    training at the autoreset that meets it (:func:`world_acceptance` measures the whole sample)."""
    config = make_world_config(world)
    scen_kw, _ = _split(kwargs)
    for k, seed in enumerate(_sample_seeds(CHECKED_WORLDS)):
        try:
            world_kwargs(config, seed, **scen_kw)
        except ValueError as e:  # the first one stops the check: a config like this is refused whole
            raise ValueError(f"world: training world {seed} (sample {k + 1} of {CHECKED_WORLDS}) is infeasible: "
                             f"{e}") from None


def world_acceptance(world: Mapping[str, Any] | ProceduralWorldConfig, kwargs: Mapping[str, Any],
                     n: int) -> dict[str, Any]:
    """:func:`nmr_env.worlds.acceptance` of ``n`` training worlds of ``world`` with the env keyword
    arguments ``kwargs`` (world 0, then seeds from a fixed stream: the same sample every time)."""
    scen_kw, _ = _split(kwargs)
    return acceptance(make_world_config(world), _sample_seeds(n), **scen_kw)


def _sample_seeds(n: int) -> list[int]:
    """World 0, then ``n - 1`` training seeds from a fixed stream: the same sample every time."""
    rng = np.random.default_rng(_CHECK_STREAM)
    return [_FIRST_WORLD, *(draw_training_seed(rng) for _ in range(n - 1))]


class ProceduralFormationEnv(ParallelEnv):
    """``FormationEnv`` on a new procedural world at every reset (see the module docstring).

    Args:
        world: a :class:`nmr_env.worlds.ProceduralWorldConfig` or the mapping of the YAML ``world``
            section (``{kind: procedural, <fields>}``).
        **kwargs: keyword arguments of :func:`nmr_env.formation_v0.parallel_env` other than the
            world's fields (:data:`nmr_env.worlds.WORLD_KEYS`): the expert, the reward, the agent
            interface, and scenario fields the world leaves alone (``sensing``, ``channel``, ...).

    ``reset(seed, options={"world_seed": s})`` runs world ``s`` instead of a drawn one (a
    held-out or validation seed included, :mod:`nmr_env.worlds`); other options go to the
    world's env (which has none). ``infos[agent]["world_seed"]`` of every reset says which world
    runs.
    """

    metadata = FormationEnv.metadata

    def __init__(self, world: Mapping[str, Any] | ProceduralWorldConfig, **kwargs: Any):
        self.world_config = make_world_config(world)
        self._scenario_kwargs, self.config = _split(kwargs)
        self.render_mode = self.config.render_mode
        self._rng = np.random.default_rng()
        self.world_seed = _FIRST_WORLD
        self._max_cycles: int | None = None
        self._env = self._build(self.world_seed)
        self.possible_agents = list(self._env.possible_agents)
        first = self.possible_agents[0]
        self._obs_space: spaces.Box = self._env.observation_space(first)
        self._act_space: spaces.Box = self._env.action_space(first)
        self.observation_spaces = dict.fromkeys(self.possible_agents, self._obs_space)  # PettingZoo's dicts
        self.action_spaces = dict.fromkeys(self.possible_agents, self._act_space)
        self.state_space = self._env.state_space

    def _build(self, world_seed: int) -> FormationEnv:
        scenario = sample_world(self.world_config, world_seed, **self._scenario_kwargs)
        env = FormationEnv(scenario=scenario, config=self.config)
        if getattr(self, "_max_cycles", None) is not None:
            env.max_cycles = self._max_cycles
        return env

    @property
    def agents(self) -> list[str]:
        return self._env.agents

    @property
    def env(self) -> FormationEnv:
        """The env of the current world."""
        return self._env

    @property
    def scenario(self) -> ScenarioConfig:
        return self._env.scenario

    @property
    def engine(self):
        return self._env.engine

    @property
    def time(self) -> float:
        return self._env.time

    @property
    def max_cycles(self) -> int:
        """Agent steps of an episode: the current world's (the world sets its length), or what was
        set, which every later world keeps (PettingZoo's ``parallel_api_test`` sets it)."""
        return self._env.max_cycles

    @max_cycles.setter
    def max_cycles(self, cycles: int) -> None:
        self._env.max_cycles = cycles  # its checks; refused in the middle of an episode
        self._max_cycles = self._env.max_cycles

    def observation_space(self, agent: str) -> spaces.Box:
        self._env.observation_space(agent)  # the unknown-agent error of the env
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Box:
        self._env.action_space(agent)
        return self._act_space

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        options = dict(options or {})
        world_seed = options.pop("world_seed", None)
        if world_seed is None:
            world_seed = draw_training_seed(self._rng)
        elif isinstance(world_seed, bool) or not isinstance(world_seed, (int, np.integer)) \
                or not 0 <= world_seed < WORLD_SEEDS_STOP:
            raise ValueError(f"world_seed must be an integer in [0, {WORLD_SEEDS_STOP}), got {world_seed!r}")
        episode_seed = int(self._rng.integers(2**63))
        self._env.close()
        self._env = self._build(int(world_seed))
        self.world_seed = int(world_seed)
        obs, infos = self._env.reset(seed=episode_seed, options=options or None)
        return obs, {a: {**info, "world_seed": self.world_seed} for a, info in infos.items()}

    def step(self, actions):
        return self._env.step(actions)

    def state(self) -> np.ndarray:
        return self._env.state()

    def episode_metrics(self) -> tuple[list[dict[str, float]], dict[str, float]]:
        return self._env.episode_metrics()

    def render(self):
        return self._env.render()

    def close(self):
        self._env.close()


def procedural_env(world: Mapping[str, Any] | ProceduralWorldConfig, **kwargs: Any) -> ProceduralFormationEnv:
    """The training env factory: ``partial(procedural_env, world_of(cfg, c), **env_kwargs(cfg, copy=c))``
    (:func:`training.config.world_of`: a copy's own world, else the top-level one)."""
    return ProceduralFormationEnv(world, **kwargs)
