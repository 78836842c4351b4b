"""Procedural worlds: a seeded distribution of scenarios for training and a held-out set.

A world is everything :class:`~nmr_env.scenario.ScenarioConfig` describes: the leader's
trajectory, the formation's geometry and constraints, each follower's true plant, the wheel
disturbances and the initial poses. :func:`sample_world_kwargs` draws one from the ranges of a
:class:`ProceduralWorldConfig` and a seed, as the keyword arguments of ``ScenarioConfig`` (plain
numbers, lists and mappings: they go into ``parallel_env(**kwargs)``, an evaluation scenario or a
results file as they are); :func:`sample_world` builds the ``ScenarioConfig``. The same
``(config, seed)`` gives the same world to the bit.

What is drawn (every bound is a field of the config):

- **leader** (:class:`~nmr_env.leader.HarmonicLeader`): speed and turn rate are sums of
  ``harmonics`` sinusoids each, of frequencies in ``frequency``. Amplitudes are drawn inside
  budgets that bound the trajectory in closed form: speed in ``speed`` at every instant,
  curvature ``|omega0 / v0| <= max_curvature``, acceleration
  ``|(v0_dot, v0 omega0)| <= max_acceleration`` (tangential and centripetal). The initial heading
  is uniform.
- **plants**: every :class:`~nmr_env.dynamics.RobotParams` field of every follower scaled by an
  independent factor in ``1 +- param_spread``, the two wheels sharing one damping factor; then
  ``d11 = d (1 + delta)``, ``d22 = d (1 - delta)`` with ``|delta| <= damping_asymmetry``. The
  expert knows only the nominal plant.
- **disturbances**: one amplitude cap, frequency and bias per world; each episode draws each
  follower's amplitude in ``[0, cap]`` and its wheels' phases (``disturbance_random``).
- **formation**: per follower ``d_col``, ``d_con``, ``phi_con`` from their ranges, then ``d_des``
  and ``phi_des`` with barrier bounds ``kb_d >= min_kb_d``, ``kb_phi >= min_kb_phi``; redrawn
  until the desired positions of every two robots are ``min_separation`` apart.
- **initial poses**: each follower at rest, its heading within ``initial_heading_offset`` of its
  parent's, at ``|z_d| <= initial_distance_error kb_d`` and ``|z_phi| <= initial_bearing_error kb_phi``
  (inside (7)-(8) and the barrier set by construction); redrawn until every two robots are
  ``min_separation`` apart.

Seeds: training draws world seeds from :data:`TRAIN_SEEDS`; the held-out set
(:func:`held_out_worlds`) takes them from :data:`HELD_OUT_SEEDS`, so no training world is ever a
held-out one; the validation set (:func:`validation_worlds`, on which a run chooses its model)
from :data:`VALIDATION_SEEDS`, apart from both. A world seed enters its own random stream
(:data:`WORLD_STREAM`): world ``s`` and an episode reset with seed ``s`` draw unrelated numbers.

``python -m nmr_env.worlds --n 50`` prints how the paper's expert does over the distribution.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from .checks import integer, real
from .detmath import hypot_array, sincos
from .dynamics import RobotParams
from .formation import FormationSpec, closest_pair
from .layout import LANES
from .scenario import ScenarioConfig

__all__ = [
    "HELD_OUT_SEEDS",
    "TRAIN_SEEDS",
    "VALIDATION_SEEDS",
    "WORLD_KEYS",
    "WORLD_KINDS",
    "WORLD_SEEDS_STOP",
    "MAX_WORLD_DRAWS",
    "WORLD_STREAM",
    "ProceduralWorldConfig",
    "acceptance",
    "draw_disturbance",
    "draw_formation",
    "draw_initial_poses",
    "draw_leader",
    "draw_plants",
    "draw_training_seed",
    "expert_statistics",
    "held_out_worlds",
    "make_world_config",
    "sample_world",
    "sample_world_kwargs",
    "validation_worlds",
    "world_infeasibility",
    "world_kwargs",
]

TRAIN_SEEDS = range(0, 2**32)
"""World seeds of training (what :func:`draw_training_seed` draws from)."""
HELD_OUT_SEEDS = range(2**32, 2**33)
"""World seeds of the held-out evaluation set: disjoint from :data:`TRAIN_SEEDS`."""
VALIDATION_SEEDS = range(2**33, 2**33 + 2**32)
"""World seeds of the validation set (model selection): disjoint from the training and held-out
seeds, so choosing a model never looks at a held-out world."""
WORLD_SEEDS_STOP = VALIDATION_SEEDS.stop
"""Every valid world seed is below this (training, held-out and validation)."""
WORLD_STREAM = 0x776F726C64
"""Mixed into every world seed ("world" in ASCII), so that a world's draws never coincide with an
episode's drawn from the same integer seed."""
MAX_DRAWS = 1000
"""Redraws of a formation or of initial poses before a configuration is declared infeasible."""
MAX_WORLD_DRAWS = 16
"""Draws of a whole world (:func:`sample_world`) before its seed is declared infeasible: a draw
that :class:`~nmr_env.scenario.ScenarioConfig` refuses (two desired positions closer than two
body radii, say, when ``min_separation`` is below that) is drawn again from the seed's next
stream."""

WORLD_KEYS = ("n_followers", "parents", "d_des", "phi_des", "d_col", "d_con", "phi_con", "leader", "leader_kwargs",
              "initial_poses", "plants", "disturbance_amplitude", "disturbance_frequency", "disturbance_bias",
              "disturbance_random", "episode_seconds", "dt")
"""The ``ScenarioConfig`` fields a world sets (the other fields keep whatever the caller gives)."""

Interval = tuple[float, float]


def _interval(name: str, value: Any, ok=lambda v: True, allowed: str = "finite numbers") -> Interval:
    """``value`` as ``(lo, hi)`` floats with ``lo <= hi``, both ``ok``."""
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise ValueError(f"ProceduralWorldConfig.{name} must be two numbers [lo, hi] ({allowed}), got {value!r}")
    lo, hi = (real(f"ProceduralWorldConfig.{name}[{k}]", v, ok, allowed) for k, v in enumerate(value))
    if lo > hi:
        raise ValueError(f"ProceduralWorldConfig.{name} must have lo <= hi, got {value!r}")
    return lo, hi


@dataclass(frozen=True)
class ProceduralWorldConfig:
    """The ranges worlds are drawn from (the YAML ``world`` section, with ``kind: procedural``).

    Lengths in m, angles in rad, time in s; an interval is ``[lo, hi]`` and draws are uniform in
    it. Every field is validated at construction; an error names the field and the value.
    """

    n_followers: int = 4
    """Followers of every world (fixed: a policy's slots and the env's agents do not change)."""
    parents: tuple[int, ...] | None = None
    """Topology of every world (None: the chain parent(i) = i - 1)."""
    episode_seconds: float = 20.0
    """Horizon T."""
    dt: float = 1e-3
    """Physics step."""
    speed: Interval = (0.2, 1.5)
    """Bounds of the leader's speed v0(t) at every instant [m/s] (> 0: the leader never stops)."""
    max_curvature: float = 0.3
    """Bound of the leader's path curvature |omega0 / v0| [1/m] (0.3: turns of radius >= 3.3 m)."""
    max_acceleration: float = 1.0
    """Bound of the leader's acceleration |(v0_dot, v0 omega0)|, tangential and centripetal [m/s^2]."""
    harmonics: int = 3
    """Sinusoids in the leader's speed and as many in its turn rate."""
    frequency: Interval = (0.1, 1.0)
    """Angular frequencies of those sinusoids [rad/s]."""
    param_spread: float = 0.25
    """Each plant parameter of each follower scaled by a factor in [1 - spread, 1 + spread]."""
    damping_asymmetry: float = 0.2
    """Per follower, d11 = d (1 + delta) and d22 = d (1 - delta) with |delta| <= this."""
    disturbance_amplitude: Interval = (0.0, 5.0)
    """The world's cap of the sinusoidal wheel disturbance [N m]; episodes draw each follower's in [0, cap]."""
    disturbance_frequency: Interval = (0.1, 1.0)
    """Its frequency [Hz]."""
    disturbance_bias: Interval = (-1.0, 1.0)
    """Constant wheel disturbance torque [N m] (one per world: both wheels of every follower)."""
    d_col: Interval = (2.5, 3.5)
    """Collision distance of (7), per follower."""
    d_con: Interval = (4.5, 6.0)
    """Connectivity distance of (7), per follower."""
    phi_con: Interval = (0.8, 1.2)
    """Bearing limit of (8), per follower (< pi/2)."""
    bearing: Interval = (-0.5, 0.5)
    """Desired bearing phi_des of each follower's parent; |phi_des| + min_kb_phi <= phi_con[0]."""
    min_kb_d: float = 0.5
    """Smallest barrier bound kb_d = min(d_con - d_des, d_des - d_col) of a follower."""
    min_kb_phi: float = 0.3
    """Smallest barrier bound kb_phi = phi_con - |phi_des| of a follower."""
    min_separation: float = 2.0
    """Smallest distance between any two robots' desired positions and initial positions (keep it above
    two body radii, 1.5 m for the nominal half track: closer robots touch)."""
    initial_distance_error: float = 0.7
    """|z_d(0)| <= this fraction of kb_d."""
    initial_bearing_error: float = 0.7
    """|z_phi(0)| <= this fraction of kb_phi."""
    initial_heading_offset: float = 0.5
    """|psi_i(0) - psi_parent(0)| <= this."""

    def __post_init__(self):
        integer("ProceduralWorldConfig.n_followers", self.n_followers, 1, LANES)
        try:
            spec = FormationSpec(self.n_followers, self.parents)
        except ValueError as e:
            raise ValueError(f"ProceduralWorldConfig.parents: {e}") from None
        object.__setattr__(self, "parents", None if self.parents is None else spec.parents)
        integer("ProceduralWorldConfig.harmonics", self.harmonics, 0, 64)

        def positive(name, allowed):
            real(f"ProceduralWorldConfig.{name}", getattr(self, name), lambda v: v > 0, allowed)

        def fraction(name):  # < 1: an initial error at the barrier's edge leaves the barrier set at t = 0
            real(f"ProceduralWorldConfig.{name}", getattr(self, name), lambda v: 0.0 <= v < 1.0, "a number in [0, 1)")

        real("ProceduralWorldConfig.dt", self.dt, lambda v: 0 < v <= 0.1, "a number in (0, 0.1] s")
        positive("episode_seconds", "a duration > 0 [s]")
        positive("max_curvature", "a curvature > 0 [1/m]")
        positive("max_acceleration", "an acceleration > 0 [m/s^2]")
        positive("min_kb_d", "a distance > 0 [m]")
        positive("min_kb_phi", "an angle > 0 [rad]")
        positive("min_separation", "a distance > 0 [m]")
        for name in ("param_spread", "damping_asymmetry", "initial_distance_error", "initial_bearing_error"):
            fraction(name)
        real("ProceduralWorldConfig.initial_heading_offset", self.initial_heading_offset,
             lambda v: 0.0 <= v < math.pi, "an angle in [0, pi) [rad]")
        checked = {
            "speed": _interval("speed", self.speed, lambda v: v > 0, "speeds > 0 [m/s]"),
            "frequency": _interval("frequency", self.frequency, lambda v: v > 0, "frequencies > 0 [rad/s]"),
            "disturbance_amplitude": _interval("disturbance_amplitude", self.disturbance_amplitude,
                                               lambda v: v >= 0, "torques >= 0 [N m]"),
            "disturbance_frequency": _interval("disturbance_frequency", self.disturbance_frequency,
                                               lambda v: v >= 0, "frequencies >= 0 [Hz]"),
            "disturbance_bias": _interval("disturbance_bias", self.disturbance_bias, allowed="torques [N m]"),
            "d_col": _interval("d_col", self.d_col, lambda v: v >= 0, "distances >= 0 [m]"),
            "d_con": _interval("d_con", self.d_con, lambda v: v > 0, "distances > 0 [m]"),
            "phi_con": _interval("phi_con", self.phi_con, lambda v: 0 < v < math.pi / 2, "angles in (0, pi/2)"),
            "bearing": _interval("bearing", self.bearing, lambda v: abs(v) < math.pi / 2, "angles in (-pi/2, pi/2)"),
        }
        for name, value in checked.items():
            object.__setattr__(self, name, value)
        if self.d_con[0] - self.d_col[1] < 2 * self.min_kb_d - 1e-12:  # 1e-12: exact bounds pass despite rounding
            raise ValueError(f"ProceduralWorldConfig: d_con={list(self.d_con)} and d_col={list(self.d_col)} leave no "
                             f"d_des with kb_d >= min_kb_d={self.min_kb_d}: need d_con[0] - d_col[1] >= 2 min_kb_d")
        widest = max(abs(self.bearing[0]), abs(self.bearing[1]))
        if widest + self.min_kb_phi > self.phi_con[0] + 1e-12:
            raise ValueError(f"ProceduralWorldConfig: bearing={list(self.bearing)} with min_kb_phi={self.min_kb_phi} "
                             f"does not fit phi_con={list(self.phi_con)}: need max |bearing| + min_kb_phi <= "
                             "phi_con[0]")

    @classmethod
    def field_names(cls) -> set[str]:
        return {f.name for f in fields(cls)}


WORLD_KINDS: dict[str, type] = {"procedural": ProceduralWorldConfig}
"""World generators by the name a config gives them (``world: {kind: procedural, ...}``)."""


def make_world_config(spec: Mapping[str, Any] | ProceduralWorldConfig) -> ProceduralWorldConfig:
    """A world config from ``{"kind": "procedural", <fields>}`` (``kind`` defaults to ``procedural``)
    or an instance. Unknown kinds and fields raise ``ValueError`` naming them; YAML lists are
    accepted for intervals and ``parents``."""
    if isinstance(spec, tuple(WORLD_KINDS.values())):
        return spec
    if not isinstance(spec, Mapping):
        raise ValueError(f"world must be a mapping {{kind: procedural, <ranges>}}, got {spec!r}")
    values = dict(spec)
    kind = values.pop("kind", "procedural")
    if kind not in WORLD_KINDS:
        raise ValueError(f"world.kind = {kind!r} is unknown; known: {sorted(WORLD_KINDS)}")
    cls = WORLD_KINDS[kind]
    unknown = sorted(set(values) - cls.field_names())
    if unknown:
        raise ValueError(f"unknown world field(s) {unknown}; known: {sorted(cls.field_names())}")
    if isinstance(values.get("parents"), list):
        values["parents"] = tuple(values["parents"])
    return cls(**values)


# ---------------------------------------------------------------------------
# Draws: each a pure function of the config and a Generator.
# ---------------------------------------------------------------------------


def _split(rng: np.random.Generator, total: float, k: int) -> np.ndarray:
    """``k`` non-negative parts of ``total``, uniform on the simplex."""
    return total * rng.dirichlet(np.ones(k)) if k else np.zeros(0)


def draw_leader(config: ProceduralWorldConfig, rng: np.random.Generator) -> dict[str, Any]:
    """Keyword arguments of a :class:`~nmr_env.leader.HarmonicLeader` inside the config's bounds.

    The speed band ``[s_lo, s_hi]`` is drawn inside ``speed`` and its half width split over the
    speed sinusoids, so ``v0`` stays in the band. The turn rate's amplitudes (constant part
    included) sum to at most ``max_curvature s_lo``, so ``|omega0| / v0 <= max_curvature``. When the
    acceleration bound ``hypot(sum |a_k| w_k, s_hi max|omega0|)`` exceeds ``max_acceleration``,
    every amplitude is shrunk by the same factor: that narrows the band about its middle and
    lowers the turn rate, so the other two bounds still hold.
    """
    k = config.harmonics
    s_lo, s_hi = np.sort(rng.uniform(*config.speed, 2))
    mean, swing = 0.5 * (s_lo + s_hi), 0.5 * (s_hi - s_lo)
    speed_amp = _split(rng, swing, k)
    speed_freq = rng.uniform(*config.frequency, k)
    speed_phase = rng.uniform(0.0, 2 * math.pi, k)
    turn_budget = rng.uniform(0.0, 1.0) * config.max_curvature * s_lo
    turn_parts = _split(rng, turn_budget, k + 1)
    turn_rate = turn_parts[0] * rng.choice((-1.0, 1.0))
    turn_amp = turn_parts[1:]
    turn_freq = rng.uniform(*config.frequency, k)
    turn_phase = rng.uniform(0.0, 2 * math.pi, k)
    heading = rng.uniform(-math.pi, math.pi)
    accel = float(hypot_array(math.fsum(speed_amp * speed_freq), s_hi * turn_budget))
    shrink = min(1.0, config.max_acceleration / accel) if accel > 0 else 1.0
    return {
        "speed": float(mean),
        "speed_amplitudes": [float(a) for a in shrink * speed_amp],
        "speed_frequencies": [float(w) for w in speed_freq],
        "speed_phases": [float(p) for p in speed_phase],
        "turn_rate": float(shrink * turn_rate),
        "turn_amplitudes": [float(c) for c in shrink * turn_amp],
        "turn_frequencies": [float(u) for u in turn_freq],
        "turn_phases": [float(q) for q in turn_phase],
        "heading": float(heading),
        "start": [0.0, 0.0],
    }


def draw_plants(config: ProceduralWorldConfig, rng: np.random.Generator) -> list[dict[str, float]]:
    """Each follower's true plant as a mapping of :class:`~nmr_env.dynamics.RobotParams` fields."""
    nominal = RobotParams()
    names = [f.name for f in fields(RobotParams)]
    s = config.param_spread
    plants = []
    for _ in range(config.n_followers):
        factor = dict(zip(names, rng.uniform(1.0 - s, 1.0 + s, len(names)), strict=True))
        delta = rng.uniform(-config.damping_asymmetry, config.damping_asymmetry)
        # One damping factor for both wheels, then the asymmetry: the spread and the asymmetry are
        # separate knobs (two independent factors would tie the asymmetry to the spread).
        factor["d11"], factor["d22"] = factor["d11"] * (1.0 + delta), factor["d11"] * (1.0 - delta)
        plants.append({k: float(getattr(nominal, k) * factor[k]) for k in names})
    return plants


def draw_disturbance(config: ProceduralWorldConfig, rng: np.random.Generator) -> dict[str, Any]:
    """``ScenarioConfig`` disturbance fields of a world."""
    return {"disturbance_amplitude": float(rng.uniform(*config.disturbance_amplitude)),
            "disturbance_frequency": float(rng.uniform(*config.disturbance_frequency)),
            "disturbance_bias": float(rng.uniform(*config.disturbance_bias)),
            "disturbance_random": True}


def _closest_pair(points: np.ndarray) -> tuple[float, int, int]:
    """``(distance, i, j)`` of the two closest rows of ``points`` (:func:`nmr_env.formation.closest_pair`)."""
    i, j, gap = closest_pair(points)
    return gap, i, j


def draw_formation(config: ProceduralWorldConfig, rng: np.random.Generator,
                   contact: float = 0.0) -> dict[str, list[float]]:
    """Per follower ``d_col``, ``d_con``, ``phi_con``, ``d_des``, ``phi_des`` (``ScenarioConfig``
    fields) with ``kb_d >= min_kb_d``, ``kb_phi >= min_kb_phi`` and desired positions
    ``max(min_separation, contact)`` apart (``contact``: two body radii, which the scenario
    requires)."""
    n = config.n_followers
    separation = max(config.min_separation, contact)
    for _ in range(MAX_DRAWS):
        d_col = rng.uniform(*config.d_col, n)
        d_con = rng.uniform(*config.d_con, n)
        phi_con = rng.uniform(*config.phi_con, n)
        d_des = rng.uniform(d_col + config.min_kb_d, d_con - config.min_kb_d)
        phi_des = rng.uniform(*config.bearing, n)
        geo = {"d_col": d_col, "d_con": d_con, "phi_con": phi_con, "d_des": d_des, "phi_des": phi_des}
        spec = FormationSpec(n, config.parents, d_des, phi_des, d_col, d_con, phi_con)
        if n == 1 or _closest_pair(spec.desired_positions())[0] >= separation:
            return {k: [float(x) for x in v] for k, v in geo.items()}
    raise ValueError(f"ProceduralWorldConfig: no formation with desired positions {separation} m apart "
                     f"(min_separation={config.min_separation}, two body radii {contact}) in {MAX_DRAWS} draws "
                     f"(d_col={list(config.d_col)}, d_con={list(config.d_con)}, bearing={list(config.bearing)}); "
                     "lower min_separation")


def draw_initial_poses(config: ProceduralWorldConfig, spec: FormationSpec, heading: float,
                       rng: np.random.Generator, contact: float = 0.0) -> list[list[float]]:
    """``(n + 1, 3)`` poses ``(x, y, psi)``, the leader's first (at the origin with ``heading``).

    Follower ``i`` takes a heading near its parent's, then the distance ``d_des + e_d`` and the
    bearing ``phi_des + e_phi`` the config allows, and sits where its parent has them: at
    ``p_j - d (cos(psi_i + phi), sin(psi_i + phi))``. Redrawn until every two robots are
    ``max(min_separation, contact)`` apart."""
    n = spec.n_followers
    rows = spec.rows
    separation = max(config.min_separation, contact)
    for _ in range(MAX_DRAWS):
        poses = np.zeros((n + 1, 3))
        poses[0, 2] = heading
        for i in spec.topological_order():
            j = spec.parents[i - 1]
            d = rows[i - 1, 0] + rng.uniform(-1.0, 1.0) * config.initial_distance_error * spec.kb_d[i - 1]
            phi = rows[i - 1, 1] + rng.uniform(-1.0, 1.0) * config.initial_bearing_error * spec.kb_phi[i - 1]
            psi = poses[j, 2] + rng.uniform(-1.0, 1.0) * config.initial_heading_offset
            s, c = sincos(psi + phi)
            poses[i] = (poses[j, 0] - d * c, poses[j, 1] - d * s, psi)
        if n == 1 or _closest_pair(poses[:, :2])[0] >= separation:
            return [[float(x) for x in row] for row in poses]
    raise ValueError(f"ProceduralWorldConfig: no initial poses {separation} m apart in {MAX_DRAWS} "
                     "draws; lower min_separation or the initial errors")


def _world_seed(seed: Any) -> int:
    return integer("world seed", seed, 0, WORLD_SEEDS_STOP - 1)


def sample_world_kwargs(config: ProceduralWorldConfig, seed: int, draw: int = 0,
                        contact: float = 0.0) -> dict[str, Any]:
    """Draw ``draw`` of world ``seed`` of ``config`` as ``ScenarioConfig`` keyword arguments
    (:data:`WORLD_KEYS`): JSON-able numbers, lists and mappings, not yet checked by
    ``ScenarioConfig`` (:func:`sample_world` and :func:`world_kwargs` check them and draw again).
    A pure function: the same arguments give the same world to the bit. Desired and initial
    positions are ``max(min_separation, contact)`` apart (``contact``: the scenario's two body
    radii, which :func:`sample_world` passes).

    Each part draws from its own child stream of the seed, so a change to how one part is drawn
    (more harmonics, say) leaves the others of every seed as they were; draw ``k > 0`` has streams
    of its own (draw 0's are those of every world before the redraw rule).
    """
    config = make_world_config(config)
    entropy = [WORLD_STREAM, _world_seed(seed)] + ([integer("draw", draw, 0, MAX_WORLD_DRAWS - 1)] if draw else [])
    leader_rng, formation_rng, plant_rng, dist_rng, pose_rng = (
        np.random.default_rng(s) for s in np.random.SeedSequence(entropy).spawn(5))
    leader = draw_leader(config, leader_rng)
    geo = draw_formation(config, formation_rng, contact)
    spec = FormationSpec(config.n_followers, config.parents, geo["d_des"], geo["phi_des"], geo["d_col"],
                         geo["d_con"], geo["phi_con"])
    return {
        "n_followers": config.n_followers,
        "parents": None if config.parents is None else list(config.parents),
        **geo,
        "leader": "harmonic",
        "leader_kwargs": leader,
        "initial_poses": draw_initial_poses(config, spec, leader["heading"], pose_rng, contact),
        "plants": draw_plants(config, plant_rng),
        **draw_disturbance(config, dist_rng),
        "episode_seconds": config.episode_seconds,
        "dt": config.dt,
    }


def _drawn(config: ProceduralWorldConfig, seed: int, overrides: Mapping[str, Any]
           ) -> tuple[ScenarioConfig, dict[str, Any], int, str | None]:
    """``(scenario, its world kwargs, the draw that gave it, why the first draw was refused)``: the
    first of :data:`MAX_WORLD_DRAWS` draws of world ``seed`` that ``ScenarioConfig`` (with
    ``overrides``) accepts."""
    clash = sorted(set(overrides) & set(WORLD_KEYS))
    if clash:
        raise ValueError(f"{clash} are set by the procedural world; override only other ScenarioConfig fields")
    config = make_world_config(config)
    contact = _contact(overrides)
    first = None
    for draw in range(MAX_WORLD_DRAWS):
        try:  # a stream on which no formation or start keeps its distances is refused like a scenario
            kwargs = sample_world_kwargs(config, seed, draw, contact)
            fields_ = {**kwargs, "parents": None if kwargs["parents"] is None else tuple(kwargs["parents"])}
            return ScenarioConfig(**fields_, **overrides), kwargs, draw, first
        except ValueError as e:
            reason = e
            first = first or str(e)
    raise ValueError(f"world seed {seed}: none of {MAX_WORLD_DRAWS} draws is a valid scenario (the last: {reason}); "
                     "the world's ranges (or min_separation) cannot make one here")


def _contact(overrides: Mapping[str, Any]) -> float:
    """Two body radii of the scenario ``overrides`` make (``ScenarioConfig.radius``: ``robot_radius``,
    else the nominal plant's half track), the least distance the draws keep robots apart."""
    radius = overrides.get("robot_radius")
    if radius is None:
        plant = overrides.get("plant")
        radius = (plant if isinstance(plant, RobotParams) else RobotParams()).b
    try:
        return 2.0 * float(radius)
    except (TypeError, ValueError):
        return 0.0  # not a number: ScenarioConfig names the field at the first draw


def sample_world(config: ProceduralWorldConfig, seed: int, **overrides: Any) -> ScenarioConfig:
    """World ``seed`` as a :class:`~nmr_env.scenario.ScenarioConfig`; ``overrides`` set the fields the
    world leaves alone (``sensing``, ``channel``, ...; a field of :data:`WORLD_KEYS` raises). A draw
    the scenario refuses is drawn again (:data:`MAX_WORLD_DRAWS`, reproducibly from the seed)."""
    return _drawn(config, seed, overrides)[0]


def world_kwargs(config: ProceduralWorldConfig, seed: int, **overrides: Any) -> dict[str, Any]:
    """The keyword arguments of :func:`sample_world`'s world ``seed`` (its accepted draw)."""
    return _drawn(config, seed, overrides)[1]


def acceptance(config: ProceduralWorldConfig, seeds: Sequence[int], **overrides: Any) -> dict[str, Any]:
    """How often the first draw of a world is valid, over ``seeds``: ``{"seeds", "first_draw",
    "redrawn", "infeasible", "rate", "max_draws", "reason"}`` (``reason``: the first refusal seen).
    A seed none of whose draws is valid counts as infeasible (training would fail on it)."""
    first = redrawn = infeasible = worst = 0
    reason = None
    config = make_world_config(config)
    for seed in seeds:
        try:
            _, _, draw, refused = _drawn(config, seed, overrides)
        except ValueError as e:
            infeasible += 1
            reason = reason or str(e)
            continue
        worst = max(worst, draw + 1)
        first += draw == 0
        redrawn += draw > 0
        reason = reason or refused
    n = len(seeds)
    return {"seeds": n, "first_draw": first, "redrawn": redrawn, "infeasible": infeasible,
            "rate": first / n if n else math.nan, "max_draws": worst, "reason": reason}


def draw_training_seed(rng: np.random.Generator) -> int:
    """A world seed of :data:`TRAIN_SEEDS`, uniform."""
    return int(rng.integers(TRAIN_SEEDS.start, TRAIN_SEEDS.stop))


def held_out_worlds(config: ProceduralWorldConfig, n: int, first: int = 0) -> dict[str, dict[str, Any]]:
    """``n`` named held-out worlds, ``procedural_<k>`` for ``k = first .. first + n - 1``: world seed
    ``HELD_OUT_SEEDS.start + k`` (never a training seed), as ``ScenarioConfig`` keyword arguments
    (an evaluation scenario each)."""
    n = integer("n", n, 1)
    first = integer("first", first, 0, len(HELD_OUT_SEEDS) - n)
    return {f"procedural_{k:04d}": world_kwargs(config, HELD_OUT_SEEDS.start + k) for k in range(first, first + n)}


def validation_worlds(config: ProceduralWorldConfig, n: int, first: int = 0) -> list[dict[str, Any]]:
    """The ``ScenarioConfig`` keyword arguments of validation worlds ``first .. first + n - 1``
    (world seed ``VALIDATION_SEEDS.start + k``: never a training or held-out world)."""
    n = integer("n", n, 1)
    first = integer("first", first, 0, len(VALIDATION_SEEDS) - n)
    return [world_kwargs(config, VALIDATION_SEEDS.start + k) for k in range(first, first + n)]


def world_infeasibility(scenario: ScenarioConfig, min_separation: float) -> str | None:
    """Why ``scenario`` is not a feasible world, or ``None``: barrier bounds not positive, initial poses
    outside (7)-(8) or the barrier set, or two robots closer than ``min_separation`` in the desired
    formation or at t = 0."""
    spec = scenario.spec
    if not (np.all(spec.kb_d > 0) and np.all(spec.kb_phi > 0)):
        return f"barrier bounds not positive: kb_d={spec.kb_d.tolist()}, kb_phi={spec.kb_phi.tolist()}"
    if scenario.initial_poses is None:
        return "no initial_poses (a procedural world places every follower)"
    poses = np.array(scenario.initial_poses, dtype=np.float64)
    poses[0] = scenario.leader_trajectory.sample(0.0)[0, :3]
    reason = spec.infeasibility(poses)
    if reason is not None:
        return reason
    if spec.n_followers == 1:
        return None
    for what, points in (("desired positions", spec.desired_positions()), ("initial positions", poses[:, :2])):
        gap, i, j = _closest_pair(points)
        if gap < min_separation:
            return f"{what} of robots {i} and {j} are {gap:.4g} m apart (< min_separation={min_separation} m)"
    return None


# ---------------------------------------------------------------------------
# python -m nmr_env.worlds: the expert over the distribution.
# ---------------------------------------------------------------------------


def _quantiles(values: Sequence[float]) -> str:
    q = np.quantile(np.asarray(values, dtype=np.float64), [0.0, 0.25, 0.5, 0.75, 1.0])
    return "  ".join(f"{v:10.4g}" for v in q)


def _episode_figures(run, scenario: ScenarioConfig, steady_after: float) -> dict[str, float]:
    """From a logged episode: RMS ``z_d`` and the largest ``|z_d| / kb_d`` after ``steady_after`` [s]
    (the transient of the initial error excluded), and the smallest distance between two robots [m]."""
    k0 = min(int(round(steady_after / scenario.dt)), run.n_samples - 1)
    z_d = run.log["z_d"][k0:]
    every = slice(None, None, 10)  # 100 Hz is dense enough for the gap between robots
    xy = np.concatenate([run.leader[every, None, :2],
                         np.stack([run.log["x"][every], run.log["y"][every]], axis=-1)], axis=1)
    gap = np.linalg.norm(xy[:, :, None, :] - xy[:, None, :, :], axis=-1)
    gap[:, np.arange(xy.shape[1]), np.arange(xy.shape[1])] = np.inf
    return {"steady_rms_zd": float(np.sqrt(np.mean(z_d**2))),
            "steady_max_zd_ratio": float(np.max(np.abs(z_d) / scenario.spec.kb_d)),
            "min_gap": float(gap.min())}


def expert_statistics(config: ProceduralWorldConfig, seeds: Sequence[int], controller: str = "paper",
                      episode_seed: int = 0, steady_after: float = 2.0) -> list[dict[str, float]]:
    """One full episode of the expert ``controller`` (zero residual, its own trigger rule) per world seed:
    the team metrics with ``completed`` (the horizon reached without a stop), ``status``, ``t_end`` [s],
    the figures of :func:`_episode_figures` and the world's leader bounds."""
    from .engine import RUNNING
    from .env import resolve_controller
    from .scenario import simulate

    rows = []
    for seed in seeds:
        scenario = sample_world(config, seed)
        expert, trigger = resolve_controller(controller, nominal=scenario.plant)
        run = simulate(scenario, expert, trigger, seed=episode_seed)
        lead = scenario.leader_trajectory
        rows.append({**run.team, "events": run.team["n_v"] + run.team["n_omega"], "status": run.status,
                     "completed": float(run.status == RUNNING and run.n_samples == scenario.n_steps),
                     "t_end": run.n_samples * scenario.dt, "seed": seed,
                     **_episode_figures(run, scenario, steady_after), "v_min": lead.speed_range()[0],
                     "v_max": lead.speed_range()[1],
                     "omega_max": lead.max_turn_rate()})
    return rows


def main(argv: Sequence[str] | None = None) -> list[dict[str, float]]:
    p = argparse.ArgumentParser(prog="python -m nmr_env.worlds", description=(
        "Statistics of the procedural distribution: one episode of the expert per world."))
    p.add_argument("--n", type=int, default=50, help="worlds (default 50)")
    p.add_argument("--held-out", action="store_true", help="the held-out worlds (default: training seeds 0..n-1)")
    p.add_argument("--controller", default="paper", help="the expert (a registered controller name)")
    p.add_argument("--episode-seed", type=int, default=0, help="reset seed of every episode (disturbance draws)")
    args = p.parse_args(argv)
    config = ProceduralWorldConfig()
    first = HELD_OUT_SEEDS.start if args.held_out else TRAIN_SEEDS.start
    seeds = range(first, first + integer("--n", args.n, 1))
    t0 = time.perf_counter()
    rows = expert_statistics(config, seeds, args.controller, args.episode_seed)
    from .env import STATUS_NAMES

    done = [r for r in rows if r["completed"]]
    print(f"{args.controller} on {len(rows)} {'held-out' if args.held_out else 'training'} worlds "
          f"(seeds {seeds.start}..{seeds.stop - 1}, episode seed {args.episode_seed}, "
          f"{config.episode_seconds:g} s each; {time.perf_counter() - t0:.1f} s)")
    print(f"completed without a stop: {len(done)}/{len(rows)} ({100 * len(done) / len(rows):.0f}%)")
    statuses = {STATUS_NAMES[s]: sum(r["status"] == s for r in rows) for s in sorted({r["status"] for r in rows})}
    print(f"end status: {statuses}")
    print(f"{'quantiles (all worlds)':<24s}{'min':>10s}  {'25%':>10s}  {'50%':>10s}  {'75%':>10s}  {'max':>10s}")
    for key in ("rms_zd", "steady_rms_zd", "rms_zphi", "events", "max_zd_ratio", "steady_max_zd_ratio",
                "max_zphi_ratio", "min_gap", "t_end", "v_min", "v_max", "omega_max"):
        print(f"{key:<24s}{_quantiles([r[key] for r in rows])}")
    if done and len(done) < len(rows):
        print("completed worlds only:")
        for key in ("rms_zd", "events", "max_zd_ratio"):
            print(f"{key:<24s}{_quantiles([r[key] for r in done])}")
    stopped = [r["seed"] for r in rows if not r["completed"]]
    if stopped:
        print(f"stopped worlds (seeds): {stopped}")
    return rows


if __name__ == "__main__":
    main()
