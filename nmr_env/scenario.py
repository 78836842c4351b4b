"""Scenarios: formation, leader, initial conditions, plant perturbation and disturbances.

A :class:`ScenarioConfig` is everything about the world an episode starts from; the env,
the vector env and :func:`simulate` (the fast full-episode path the reproduction scripts use)
all build their episodes from it, from a seeded ``numpy.random.Generator``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from .channel import ChannelConfig
from .checks import integer, real, reals
from .dynamics import RobotParams
from .engine import LOG_FIELDS, Engine
from .formation import FormationSpec, place_behind
from .layout import LANES, group_fields
from .leader import Leader, make_leader
from .metrics import summarize
from .sensing import SensingConfig
from .trigger import TriggerConfig

__all__ = ["MAX_EPISODE_SAMPLES", "PAPER_LITERAL_POSES", "Episode", "Rollout", "ScenarioConfig", "simulate"]

MAX_EPISODE_SAMPLES = 2**21
"""The most physics samples an episode may have (35 min at dt = 1 ms): the leader track of a whole
episode is sampled ahead, so this bounds each env's memory (about 100 MB, and at most
:data:`nmr_env.channel.MAX_RING_BYTES` more for a delayed channel's messages in flight)."""

# Section 4's printed initial poses (leader first): followers 0.1 m from the leader, d < d_col.
PAPER_LITERAL_POSES = (
    (0.0, 0.0, 0.0),
    (0.1, 0.0, math.pi / 9),
    (-0.1, 0.0, math.pi / 9),
    (0.5, 1.0, math.pi / 4),
    (0.1, 0.0, math.pi / 4),
)
_PAPER_SPACING = (3.6, 4.4, 3.7, 4.3)
_PAPER_HEADINGS = (math.pi / 9, math.pi / 9, math.pi / 4, math.pi / 4)


def _config_of(name: str, value: Any, cls: type) -> Any:
    """``value`` as a ``cls`` (a frozen config dataclass) from an instance or a mapping of its fields."""
    if isinstance(value, cls):
        return value
    if isinstance(value, Mapping):
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(value) - known)
        if unknown:
            raise ValueError(f"unknown {name} field(s) {unknown}; known: {sorted(known)}")
        return cls(**value)
    raise ValueError(f"{name} must be a {cls.__name__} or a mapping of its fields, got {value!r}")


def _cycle(values, n):
    return tuple(values[i % len(values)] for i in range(n))


@dataclass(frozen=True)
class ScenarioConfig:
    """The world of an episode. Every field is validated; lengths in m, angles in rad, time in s.

    Args:
        n_followers: number of followers.
        parents: parent list (``None`` = chain ``parent(i) = i - 1``).
        d_des, phi_des, d_col, d_con, phi_con: desired geometry and constraints (7)-(8),
            scalars or one entry per follower.
        leader: ``"paper"``, ``"circle"``, ``"figure_eight"``, ``"straight"``, a
            :class:`nmr_env.leader.Leader` or a callable ``t -> (x, y, psi, v, omega)``.
        leader_kwargs: arguments of a named leader (e.g. ``{"radius": 8.0}``).
        spacing: initial distance of each follower behind its parent along ``-psi0(0)``
            (SPEC section 5; cycled when shorter than ``n_followers``).
        heading_offsets: initial heading of each follower relative to ``psi0(0)`` (cycled).
            The defaults give the paper's headings ``(pi/9, pi/9, pi/4, pi/4)``.
        initial_poses: explicit ``(n + 1, 3)`` poses (leader first, the leader's pose is
            ignored and taken from the trajectory) instead of ``spacing``/``heading_offsets``.
        paper_literal: use Section 4's printed poses; they violate (7) and are rejected.
        position_noise, heading_noise: std of Gaussian noise added to the initial follower
            positions [m] and headings [rad] at every reset (infeasible draws are redrawn).
        plant: nominal physical parameters (what the controller knows).
        param_scale: fixed factors applied to the true plant of every follower, e.g.
            ``{"m_c": 1.2}``.
        param_spread: each physical parameter of each follower's true plant scaled by an
            independent uniform factor in ``[1 - spread, 1 + spread]`` at every reset.
        disturbance_amplitude: wheel disturbance torque amplitude [N m].
        disturbance_frequency: its frequency [Hz] (0 with a bias gives a constant torque).
        disturbance_bias: constant wheel disturbance torque [N m].
        disturbance_random: draw each follower's amplitude in ``[0, amplitude]`` and its wheel
            phases uniformly at every reset (otherwise phases are 0 and pi/2).
        plants: one true plant per follower (a :class:`~nmr_env.dynamics.RobotParams` or a mapping of
            its fields each), instead of ``plant``; ``param_scale`` and ``param_spread`` apply on
            top. The expert still knows only ``plant`` (its nominal model).
        sensing: :class:`nmr_env.sensing.SensingConfig` (or a mapping of its fields): noise of the
            follower's own sensors.
        channel: :class:`nmr_env.channel.ChannelConfig` (or a mapping of its fields): the network
            over which a follower hears its parent.
        steady_after: where the steady state of the metrics starts [s] (``rms_zd_ss``, ...;
            :mod:`nmr_env.metrics`): after the transient every episode starts with.
        robot_radius: body radius [m] of every robot: two robots closer than twice this touch
            (``None``: the nominal half track ``plant.b``; 0: contact is never detected). The
            formation's desired positions must keep every two robots that far apart.
        episode_seconds: horizon T.
        dt: physics step.
    """

    n_followers: int = 4
    parents: tuple[int, ...] | None = None
    d_des: Any = 4.0
    phi_des: Any = 0.0
    d_col: Any = 3.0
    d_con: Any = 5.0
    phi_con: Any = 1.0
    leader: str | Leader | Callable = "paper"
    leader_kwargs: Mapping[str, Any] = field(default_factory=dict)
    spacing: tuple[float, ...] = _PAPER_SPACING
    heading_offsets: tuple[float, ...] = tuple(h - math.pi / 4 for h in _PAPER_HEADINGS)
    initial_poses: Any = None
    paper_literal: bool = False
    position_noise: float = 0.0
    heading_noise: float = 0.0
    plant: RobotParams = RobotParams()
    param_scale: Mapping[str, float] | None = None
    param_spread: float = 0.0
    disturbance_amplitude: float = 0.0
    disturbance_frequency: float = 0.5
    disturbance_bias: float = 0.0
    disturbance_random: bool = False
    plants: Any = None
    sensing: Any = field(default_factory=SensingConfig)
    channel: Any = field(default_factory=ChannelConfig)
    robot_radius: float | None = None
    steady_after: float = 2.0
    episode_seconds: float = 20.0
    dt: float = 1e-3

    def __post_init__(self):
        integer("n_followers", self.n_followers, 1, LANES)
        spec = FormationSpec(self.n_followers, self.parents, self.d_des, self.phi_des, self.d_col,
                             self.d_con, self.phi_con)
        object.__setattr__(self, "_spec", spec)
        if not isinstance(self.leader_kwargs, Mapping):
            raise ValueError(f"leader_kwargs must be a mapping of the leader's arguments, got {self.leader_kwargs!r}")
        object.__setattr__(self, "_leader", make_leader(self.leader, **dict(self.leader_kwargs)))
        if not isinstance(self.plant, RobotParams):
            raise TypeError(f"plant must be a RobotParams, got {type(self.plant).__name__}")
        if self.param_scale is not None:
            if not isinstance(self.param_scale, Mapping):
                raise ValueError(f"param_scale must be a mapping of RobotParams fields to factors, got "
                                 f"{self.param_scale!r}")
            for key, factor in self.param_scale.items():
                real(f"param_scale[{key!r}]", factor, lambda v: v > 0, "a finite number > 0")
            self.plant.scaled(dict(self.param_scale))  # validates names and the result
        for name in ("position_noise", "heading_noise", "disturbance_amplitude", "disturbance_frequency"):
            real(name, getattr(self, name), lambda v: v >= 0, "a finite number >= 0")
        real("disturbance_bias", self.disturbance_bias)
        real("param_spread", self.param_spread, lambda v: 0.0 <= v < 1.0, "a number in [0, 1)")
        for name in ("paper_literal", "disturbance_random"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be true or false, got {getattr(self, name)!r}")
        dt = real("dt", self.dt, lambda v: 0 < v <= 0.1, "a number in (0, 0.1] s")
        real("episode_seconds", self.episode_seconds, lambda v: v >= dt, f"a number >= dt = {dt} s")
        if self.n_steps > MAX_EPISODE_SAMPLES:
            raise ValueError(
                f"episode_seconds={self.episode_seconds} at dt={dt} is {self.n_steps:,} samples, more than the "
                f"{MAX_EPISODE_SAMPLES:,} an episode may have: the leader is sampled for the whole episode ahead "
                f"(48 bytes a sample, {MAX_EPISODE_SAMPLES * 48 / 2**20:.0f} MB at the limit); shorten the episode "
                "or raise dt")
        for name in ("spacing", "heading_offsets"):
            values = getattr(self, name)
            if not isinstance(values, (tuple, list)) or not values:
                raise ValueError(f"{name} must be a non-empty sequence of numbers (cycled over the followers), "
                                 f"got {values!r}")
        for k, value in enumerate(self.spacing):
            real(f"spacing[{k}]", value, lambda v: v > 0, "a distance > 0 [m]")
        for k, value in enumerate(self.heading_offsets):
            real(f"heading_offsets[{k}]", value, allowed="a finite angle [rad]")
        object.__setattr__(self, "sensing", _config_of("sensing", self.sensing, SensingConfig))
        object.__setattr__(self, "channel", _config_of("channel", self.channel, ChannelConfig))
        latency, jitter, _ = self.channel.samples(dt)
        if latency + jitter >= self.n_steps:
            delay = self.channel.latency + self.channel.jitter
            raise ValueError(f"channel.latency + channel.jitter = {delay} s is not shorter than the episode "
                             f"({self.episode_seconds} s): no message would arrive")
        if self.plants is not None:
            if not isinstance(self.plants, (tuple, list)) or len(self.plants) != self.n_followers:
                got = len(self.plants) if isinstance(self.plants, (tuple, list)) else type(self.plants).__name__
                raise ValueError(f"plants must be a list of one RobotParams per follower ({self.n_followers}), "
                                 f"got {got}")
            plants = tuple(_config_of(f"plants[{k}]", p, RobotParams) for k, p in enumerate(self.plants))
            object.__setattr__(self, "plants", plants)
        if self.robot_radius is not None:
            real("robot_radius", self.robot_radius, lambda v: v >= 0, "a number >= 0 [m] (0: no contact detection)")
        real("steady_after", self.steady_after, lambda v: v >= 0, "a time >= 0 [s]")
        spec.check_spacing(2.0 * self.radius)
        # Fail at construction, not at the first reset, when the start is infeasible.
        spec.check_poses(self._nominal_poses(), 2.0 * self.radius)

    @property
    def spec(self) -> FormationSpec:
        return self._spec

    @property
    def radius(self) -> float:
        """The robots' body radius [m] (``robot_radius``, default the nominal half track)."""
        return float(self.plant.b if self.robot_radius is None else self.robot_radius)

    @property
    def leader_trajectory(self) -> Leader:
        return self._leader

    @property
    def n_steps(self) -> int:
        """Physics steps per episode."""
        return int(round(float(self.episode_seconds) / float(self.dt)))

    @classmethod
    def field_names(cls) -> set[str]:
        return {f.name for f in fields(cls)}

    def _nominal_poses(self) -> np.ndarray:
        lead = self._leader.sample(0.0)[0, :3]
        n = self.n_followers
        if self.paper_literal:
            if n != 4:
                raise ValueError(f"paper_literal needs n_followers=4, got {n}")
            poses = np.array(PAPER_LITERAL_POSES, dtype=np.float64)
            poses[0] = lead
            return poses
        if self.initial_poses is not None:
            poses = reals("initial_poses", self.initial_poses, (n + 1, 3)).copy()
            poses[0] = lead
            return poses
        headings = [lead[2] + h for h in _cycle(self.heading_offsets, n)]
        return place_behind(self._spec, lead, _cycle(self.spacing, n), headings)

    def build(self, rng: np.random.Generator) -> Episode:
        """Draw an episode's initial conditions (deterministic given ``rng``)."""
        n = self.n_followers
        poses = self._nominal_poses()
        if self.position_noise > 0 or self.heading_noise > 0:
            for _attempt in range(100):
                trial = poses.copy()
                trial[1:, :2] += rng.normal(0.0, self.position_noise, (n, 2))
                trial[1:, 2] += rng.normal(0.0, self.heading_noise, n)
                if self._spec.infeasibility(trial, 2.0 * self.radius) is None:
                    poses = trial
                    break
            else:
                raise ValueError(
                    f"position_noise={self.position_noise}, heading_noise={self.heading_noise}: "
                    "no feasible initial pose in 100 draws"
                )
        states = np.zeros((n, 5))
        states[:, :3] = poses[1:]
        bases = self.plants if self.plants is not None else (self.plant,) * n
        if self.param_scale:
            bases = tuple(p.scaled(dict(self.param_scale)) for p in bases)
        plant_rows = np.stack([bases[i].perturbed(rng, self.param_spread).as_array() for i in range(n)])
        amp = np.full(n, self.disturbance_amplitude)
        phases = np.tile([0.0, math.pi / 2], (n, 1))
        if self.disturbance_random:
            amp = rng.uniform(0.0, self.disturbance_amplitude, n)
            phases = rng.uniform(0.0, 2 * math.pi, (n, 2))
        columns = {"dist_bias1": self.disturbance_bias, "dist_bias2": self.disturbance_bias, "dist_amp1": amp,
                   "dist_amp2": amp, "dist_freq": self.disturbance_frequency, "dist_phase1": phases[:, 0],
                   "dist_phase2": phases[:, 1]}
        dist = np.stack([np.broadcast_to(columns[name], (n,)) for name in group_fields("disturbance")], axis=1)
        # drawn last and only when used, so that an exact, ideal world's episodes stay as they were
        noisy = not (self.sensing.exact and self.channel.ideal)
        return Episode(states, plant_rows, dist, int(rng.integers(2**52)) if noisy else 0)

    def leader_track(self, extra_steps: int = 0) -> np.ndarray:
        """``(n_steps + 1 + extra_steps, 6)`` leader rows at every physics sample."""
        t = np.arange(self.n_steps + 1 + extra_steps) * self.dt
        return self._leader.sample(t)


@dataclass
class Episode:
    """Initial conditions of one team: follower states ``(n, 5)``, true plant rows ``(n, 7)``,
    disturbance rows ``(n, 7)``, the seed of its sensor noise and channel draws."""

    states: np.ndarray
    plant_rows: np.ndarray
    dist_rows: np.ndarray
    noise_seed: int = 0


@dataclass
class Rollout:
    """A logged full episode: ``log[field]`` is ``(K, n)`` per physics sample (see ``LOG_FIELDS``)."""

    t: np.ndarray
    leader: np.ndarray
    log: dict[str, np.ndarray]
    metrics: list[dict[str, float]]
    team: dict[str, float]
    status: int
    n_samples: int


def simulate(
    scenario: ScenarioConfig,
    controller,
    trigger: TriggerConfig | None = None,
    seed: int | None = 0,
    tau_max: float = math.inf,
) -> Rollout:
    """Run one full episode in a single compiled call and return its per-sample log and metrics.

    ``controller`` satisfies :class:`nmr_env.controller.Controller` (``None`` = zero torque).
    The run stops early at a constraint violation (``Rollout.status`` = 1) or divergence (2).
    """
    trigger = trigger or TriggerConfig()
    rng = np.random.default_rng(seed)
    ep = scenario.build(rng)
    eng = Engine(scenario.spec, controller, trigger, n_teams=1, dt=scenario.dt, tau_max=tau_max,
                 sensing=scenario.sensing, channel=scenario.channel, robot_radius=scenario.radius,
                 steady_after=scenario.steady_after)
    eng.reset_team(0, ep.states, ep.plant_rows, ep.dist_rows, noise_seed=ep.noise_seed)
    K = scenario.n_steps
    track = scenario.leader_track()
    log = np.full((1, K, scenario.n_followers, len(LOG_FIELDS)), np.nan)
    eng.advance(track, K, log=log)
    done = int(eng.step_count[0])
    logd = {name: log[0, :done, :, j] for j, name in enumerate(LOG_FIELDS)}
    per, team = summarize(eng.lanes[0], scenario.spec, scenario.dt)
    return Rollout(np.arange(done) * scenario.dt, track[:done], logd, per, team,
                   int(eng.status[0]), done)
