"""The robustness study's grid: its axes, the world of each point, the runner and the break points.

Each point of an axis (:data:`AXES`) is a world (:class:`StudyConfig.world`) run by :class:`Runner`
for every seed; :func:`episode_summary` measures an episode on the true errors, :func:`run_grid`
gives every point's mean and worst over the seeds and :func:`break_point` where an axis first
breaks. The mechanism checks are :mod:`baselines.robustness.checks`, the report
:mod:`baselines.robustness.report`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numba import njit

from nmr_env import detmath
from nmr_env.channel import ChannelConfig, lost
from nmr_env.checks import integer, real
from nmr_env.engine import COLLIDED, RUNNING
from nmr_env.formation import geometry
from nmr_env.jit import CACHED
from nmr_env.named_scenarios import SCENARIOS, overrides
from nmr_env.rng import counter
from nmr_env.scenario import Rollout, ScenarioConfig, simulate

from .. import make_baseline
from ..config import PaperControllerConfig
from ..reproduce_paper import STATUS_NAMES as _REPRODUCTION_STATUS

__all__ = ["AXES", "COMMAND", "EXPERT", "NO_BARRIER", "NOISY", "PUSH_Z_V", "SETTLE_S", "STATUS", "Axis", "Runner",
           "StudyConfig", "break_point", "build_world", "constants", "draws_nothing", "episode_summary",
           "first_order", "held_samples", "run_grid", "seed_summary", "simple_channel", "true_errors"]

SETTLE_S = 1.0
"""Time after which the "settled" ``max |z|/kb`` is measured [s]: the episode's maximum is the start's
offset (0.4 m of kb_d = 1 m in the paper scenario) at almost every point, so it says nothing."""


EXPERT = "paper"


NO_BARRIER = "paper_no_barrier"
"""The expert without the BLF terms of (30)-(31): the counterfactual of :func:`barrier_check`."""


STATUS = {**_REPRODUCTION_STATUS, COLLIDED: "collided"}


NOISY = dict(SCENARIOS["noisy_sensing"]["sensing"])
"""The ``noisy_sensing`` scenario's noise [m, rad, m/s, rad/s]: the unit of the ``noise`` axis."""


PUSH_Z_V = 0.1
"""Velocity error [m/s] at which :func:`rectified_push` evaluates the law (32): any ``|z_v|`` with
``|z_v| sigma_rho >> eps`` gives the same push."""


COMMAND = "python -m baselines.robustness --out docs/robustness"


@dataclass(frozen=True)
class Axis:
    """One imperfection swept over ``values`` (then ``stress``: beyond the issue's range, to find
    where the expert breaks).

    Args:
        name: the axis's key in :data:`AXES` and in the results.
        title: what the axis varies, for tables and figures.
        unit: unit of a value (``""`` for a categorical axis).
        values: the swept values, increasing numbers or the labels of ``choices``.
        world: a numeric axis's ``value -> ScenarioConfig`` field overrides (plain data: written to the
            results).
        stress: further values, tested to find the breaking point.
        low, high: a numeric value must lie in ``[low, high)`` (``None``: unbounded).
        linthresh: the figures' x axis is symlog with this linear range (``None``: linear).
        choices: a categorical axis's label -> overrides (instead of ``world``).
    """

    name: str
    title: str
    unit: str
    values: tuple[Any, ...]
    world: Callable[[Any], dict[str, Any]] | None = None
    stress: tuple[Any, ...] = ()
    low: float | None = None
    high: float | None = None
    linthresh: float | None = None
    choices: Mapping[str, Mapping[str, Any]] | None = None

    def __post_init__(self):
        if (self.world is None) == (self.choices is None):
            raise ValueError(f"axis {self.name!r} needs either world (numeric) or choices (categorical)")
        if not self.values:
            raise ValueError(f"axis {self.name!r} has no values")
        for v in self.values + self.stress:
            self.check(v)
        every = self.values + self.stress
        if len(set(every)) != len(every):
            raise ValueError(f"axis {self.name!r} repeats a value: {every}")
        if self.numeric and list(every) != sorted(every):
            raise ValueError(f"axis {self.name!r}: values must increase, got {every}")

    @property
    def numeric(self) -> bool:
        return self.choices is None

    def check(self, value: Any) -> Any:
        """``value`` if it is a value of this axis, else ``ValueError`` naming what is allowed."""
        if not self.numeric:
            if value not in self.choices:
                raise ValueError(f"axis {self.name!r}: unknown value {value!r}; known: {list(self.choices)}")
            return value
        low = -math.inf if self.low is None else self.low
        high = math.inf if self.high is None else self.high
        real(f"axis {self.name!r} value", value, lambda v: low <= v < high,
             f"a number in [{low:g}, {high:g}) [{self.unit}]")
        return value

    def parse(self, text: str) -> Any:
        """A value from the command line (numbers for a numeric axis, labels otherwise)."""
        if not self.numeric:
            return self.check(text)
        try:
            number = float(text)
        except ValueError:
            raise ValueError(f"axis {self.name!r}: {text!r} is not a number [{self.unit}]") from None
        return self.check(int(number) if number.is_integer() else number)

    def label(self, value: Any) -> str:
        return str(value) if not self.numeric else f"{value:g}"

    def overrides(self, value: Any) -> dict[str, Any]:
        """The ScenarioConfig field overrides of ``value``."""
        return self.world(value) if self.numeric else dict(self.choices[value])


def _scaled_noise(k: float) -> dict[str, Any]:
    return {"sensing": {name: k * value for name, value in NOISY.items()}}


_COMBINED: dict[str, dict[str, Any]] = {
    "100 ms + 30 %": {"channel": {"latency": 0.1, "loss": 0.3}},
    "200 ms + 60 %": {"channel": {"latency": 0.2, "loss": 0.6}},
    "100 ms + 30 % in bursts of 50 + noise x1": {"channel": {"latency": 0.1, "loss": 0.3, "burst": 50.0},
                                                 **_scaled_noise(1.0)},
}


_NAMED = ("paper", "latency_100ms", "loss_30", "bursty_loss", "noisy_sensing", "mixed_fleet")


AXES: dict[str, Axis] = {a.name: a for a in (
    Axis("latency", "latency", "ms", (0, 10, 20, 50, 100, 150, 200),
         lambda v: {"channel": {"latency": v / 1000.0}}, stress=(500, 1000, 2000, 3000), low=0.0, linthresh=10.0),
    Axis("loss", "Bernoulli loss", "%", (0, 10, 20, 30, 40, 50, 60),
         lambda v: {"channel": {"loss": v / 100.0}}, stress=(80, 90, 95, 99), low=0.0, high=100.0),
    Axis("burst", "mean burst of a 30 % Gilbert loss", "messages", (1, 10, 50, 200),
         lambda v: {"channel": {"loss": 0.3, "burst": float(v)}}, stress=(1000, 5000), low=1.0, linthresh=1.0),
    Axis("noise", "sensing noise, x noisy_sensing", "x", (0, 0.01, 0.03, 0.1, 0.25, 0.5, 1, 2, 4),
         _scaled_noise, stress=(8, 16, 32, 64), low=0.0, linthresh=0.01),
    Axis("noise_source", "one noise alone, at noisy_sensing's value", "", tuple(NOISY),
         choices={k: {"sensing": {k: v}} for k, v in NOISY.items()}),
    Axis("broadcast", "relative threshold of event-triggered broadcasts", "", (0, 0.01, 0.03, 0.1, 0.3),
         lambda v: {"channel": {"trigger": float(v)}}, stress=(1.0,), low=0.0, linthresh=0.01),
    Axis("combined", "latency, loss and noise together", "", tuple(_COMBINED), choices=_COMBINED),
    Axis("named", "named scenario", "", _NAMED, choices={name: SCENARIOS[name] for name in _NAMED}),
)}
"""The study's axes by name (the order of the report)."""


def build_world(base: ScenarioConfig, world: Mapping[str, Any], named: str | None = None) -> ScenarioConfig:
    """``base`` with the overrides ``world`` (a named scenario's through
    :func:`nmr_env.named_scenarios.overrides`, which turns its lists into the config's tuples)."""
    return replace(base, **(overrides(named) if named is not None else dict(world)))


def draws_nothing(world: ScenarioConfig) -> bool:
    """Whether an episode of ``world`` is the same for every seed (nothing random is drawn)."""
    ch = world.channel
    return (world.sensing.exact and ch.loss == 0 and ch.jitter == 0 and world.position_noise == 0
            and world.heading_noise == 0 and world.param_spread == 0 and not world.disturbance_random)


@dataclass(frozen=True)
class StudyConfig:
    """What to run. Every field is validated at construction, and so is every world of the grid.

    Args:
        axes: names of :data:`AXES`, in the report's order.
        leaders: leader names (:func:`nmr_env.leader.make_leader`); the first is the main one.
        n_seeds: seeds per point (``first_seed, first_seed + 1, ...``; the evaluation suite's held-out
            seeds start at 100000).
        first_seed: the first seed.
        episode_seconds: horizon of every episode [s].
        stress: also run each axis's stress values.
        grid: axis name -> values replacing that axis's values and stress values.
    """

    axes: tuple[str, ...] = tuple(AXES)
    leaders: tuple[str, ...] = ("paper", "circle", "figure_eight")
    n_seeds: int = 5
    first_seed: int = 100_000
    episode_seconds: float = 20.0
    stress: bool = True
    grid: Mapping[str, tuple[Any, ...]] = field(default_factory=dict)

    def __post_init__(self):
        for name in ("axes", "leaders"):
            items = getattr(self, name)
            if not isinstance(items, tuple) or not items or len(set(items)) != len(items):
                raise ValueError(f"{name} must be a non-empty tuple without repeats, got {items!r}")
        unknown = [a for a in self.axes if a not in AXES]
        if unknown:
            raise ValueError(f"unknown axis {unknown}; known: {list(AXES)}")
        integer("n_seeds", self.n_seeds, 1, 100)
        integer("first_seed", self.first_seed, 0, 2**32 - 101)
        real("episode_seconds", self.episode_seconds, lambda v: 0 < v <= 600, "a horizon in (0, 600] s")
        if not isinstance(self.stress, bool):
            raise ValueError(f"stress must be true or false, got {self.stress!r}")
        for name, values in self.grid.items():
            if name not in self.axes:
                raise ValueError(f"grid names axis {name!r}, which is not among the axes run {list(self.axes)}")
            if not isinstance(values, tuple) or not values:
                raise ValueError(f"grid[{name!r}] must be a non-empty tuple of values, got {values!r}")
            for v in values:
                AXES[name].check(v)
            if len(set(values)) != len(values):
                raise ValueError(f"grid[{name!r}] repeats a value: {values}")
        for leader in self.leaders:
            try:
                self.base(leader)
            except (ValueError, TypeError) as e:
                raise ValueError(f"leader {leader!r}: {e}") from None
        for axis in self.axes:  # every world is built once here, so a bad point fails before any run
            for value, _ in self.values(axis):
                for leader in self.leaders:
                    try:
                        self.world(axis, value, leader)
                    except (ValueError, TypeError) as e:
                        raise ValueError(f"axis {axis!r} value {value!r} on leader {leader!r}: {e}") from None

    @property
    def seeds(self) -> tuple[int, ...]:
        return tuple(range(self.first_seed, self.first_seed + self.n_seeds))

    def values(self, axis: str) -> list[tuple[Any, bool]]:
        """``(value, is_stress)`` pairs of ``axis`` in the order they are run."""
        if axis in self.grid:
            return [(v, False) for v in self.grid[axis]]
        a = AXES[axis]
        return [(v, False) for v in a.values] + ([(v, True) for v in a.stress] if self.stress else [])

    def base(self, leader: str) -> ScenarioConfig:
        """The paper scenario (SPEC section 5) with ``leader`` and the study's horizon."""
        return ScenarioConfig(leader=leader, episode_seconds=self.episode_seconds)

    def world(self, axis: str, value: Any, leader: str) -> ScenarioConfig:
        a = AXES[axis]
        return build_world(self.base(leader), a.overrides(value), value if axis == "named" else None)


def true_errors(rollout: Rollout, world: ScenarioConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """True ``z_d`` [m], ``z_phi`` [rad] and ``cos gamma`` ``(K, n)`` at every logged sample, from the
    logged poses (the log's ``z_d``, ``z_phi`` rows are what the noisy sensors reported)."""
    log = rollout.log
    K, n = log["x"].shape
    poses = np.empty((K, n + 1, 3))
    poses[:, 0] = rollout.leader[:, :3]
    for j, name in enumerate(("x", "y", "psi")):
        poses[:, 1:, j] = log[name]
    parents = np.asarray(world.spec.parents)
    d, phi, gamma = geometry(poses[:, 1:], poses[:, parents])
    z_d, z_phi = world.spec.errors(d, phi)
    return z_d, z_phi, detmath.cos_array(gamma)


@njit(**CACHED)
def _held(cp, seed, key, latency, out):
    # The engine's draws for a channel that offers every sample without jitter: the first message
    # is heard at once and the loss chain starts good; the message sent at s arrives at s + latency.
    n = out.shape[0]
    delivered = np.zeros(n, dtype=np.bool_)
    delivered[0] = True
    bad = 0.0
    for k in range(1, n):
        gone, bad = lost(cp, counter(seed, key, k), bad)
        delivered[k] = not gone
    newest = 0
    for k in range(n):
        s = k - latency
        if s >= 0 and delivered[s]:
            newest = s
        out[k] = newest


def simple_channel(channel: ChannelConfig) -> bool:
    """Whether :func:`held_samples` models ``channel`` exactly: a message offered every sample,
    no event trigger, no jitter."""
    return channel.period is None and channel.trigger == 0 and channel.jitter == 0


def held_samples(world: ScenarioConfig, noise_seed: int, key: int) -> np.ndarray:
    """``(K,)`` the sample whose parent state link ``key`` (follower ``key + 1``) holds at each sample
    of an episode of ``world`` with the episode's ``noise_seed`` (the engine's loss draws)."""
    if not simple_channel(world.channel):
        raise ValueError(f"held_samples models a channel without period, trigger or jitter, got {world.channel}")
    out = np.zeros(world.n_steps, dtype=np.int64)
    latency = world.channel.samples(world.dt)[0]
    _held(world.channel.params(world.dt), np.int64(noise_seed), np.int64(key), np.int64(latency), out)
    return out


@njit(**CACHED)
def _first_order(e, rate, dt, out):
    a = detmath.exp(-rate * dt)
    b = (1.0 - a) / rate
    s = 0.0
    for k in range(e.shape[0]):
        s = a * s + b * e[k]
        out[k] = s


def first_order(e: np.ndarray, rate: float, dt: float) -> np.ndarray:
    """``z`` of ``z_dot = -rate z + e``, ``z(0) = 0``, exactly for ``e`` held over each sample ``dt`` [s]."""
    out = np.empty(e.shape[0])
    _first_order(np.ascontiguousarray(e, dtype=np.float64), float(rate), float(dt), out)
    return out


def episode_summary(rollout: Rollout, world: ScenarioConfig, seed: int) -> dict[str, Any]:
    """Status and metrics of one episode; ``settled_*`` are ``max |z|/kb`` over ``t >= SETTLE_S`` of
    the true errors, ``mean_age_ms`` the mean age of the parent state the followers hold [ms]
    (``None`` where :func:`held_samples` does not model the channel)."""
    t = rollout.team
    z_d, z_phi, _ = true_errors(rollout, world)
    keep = rollout.t >= SETTLE_S
    done = rollout.status == RUNNING
    age = None
    if simple_channel(world.channel):
        noise_seed = world.build(np.random.default_rng(seed)).noise_seed
        k = np.arange(rollout.n_samples)
        ages = [(k - held_samples(world, noise_seed, i)[: rollout.n_samples]).mean() for i in range(world.n_followers)]
        age = float(np.mean(ages) * world.dt * 1000.0)
    return {
        "seed": seed,
        "status": STATUS[rollout.status],
        "ended_at_s": None if done else rollout.n_samples * world.dt,
        "rms_zd": t["rms_zd"],
        "rms_zphi": t["rms_zphi"],
        "max_zd_ratio": t["max_zd_ratio"],
        "max_zphi_ratio": t["max_zphi_ratio"],
        "settled_zd_ratio": float((np.abs(z_d[keep]) / world.spec.kb_d).max()) if keep.any() else None,
        "settled_zphi_ratio": float((np.abs(z_phi[keep]) / world.spec.kb_phi).max()) if keep.any() else None,
        "violations": t["violations"],
        "n_v": t["n_v"],
        "n_omega": t["n_omega"],
        "events": t["n_v"] + t["n_omega"],
        "n_comm": t["n_comm"],
        "energy": t["energy"],
        "min_distance": t["min_distance"],
        "mean_age_ms": age,
        "rms_zd_followers": [m["rms_zd"] for m in rollout.metrics],
        "events_followers": [m["n_v"] + m["n_omega"] for m in rollout.metrics],
    }


WORST: dict[str, Callable[[Sequence[float]], float]] = {
    "rms_zd": max, "rms_zphi": max, "max_zd_ratio": max, "max_zphi_ratio": max, "settled_zd_ratio": max,
    "settled_zphi_ratio": max, "violations": max, "n_v": max, "n_omega": max, "events": max, "n_comm": max,
    "energy": max, "min_distance": min, "mean_age_ms": max,
}
"""Metric -> the worst of several seeds' values (the mean is the other summary)."""


def seed_summary(episodes: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Mean and worst of each :data:`WORST` metric over ``episodes``, how many completed, and the
    earliest end among those that did not."""
    mean, worst = {}, {}
    for name, pick in WORST.items():
        values = [e[name] for e in episodes if e[name] is not None]
        mean[name] = float(np.mean(values)) if values else None
        worst[name] = pick(values) if values else None
    ended = [e for e in episodes if e["ended_at_s"] is not None]
    first = min(ended, key=lambda e: e["ended_at_s"]) if ended else None
    return {"n": len(episodes), "completed": len(episodes) - len(ended), "mean": mean, "worst": worst,
            "first_end": None if first is None else {"seed": first["seed"], "status": first["status"],
                                                     "at_s": first["ended_at_s"]}}


class Runner:
    """Runs the expert's episodes, each world and seed once (the zero points of several axes are the
    same world), and keeps the ideal reference rollouts the checks compare with."""

    def __init__(self, echo: Callable[[str], None] = print):
        self._experts = {name: make_baseline(name, nominal=ScenarioConfig().plant) for name in (EXPERT, NO_BARRIER)}
        self.controller, self.trigger = self._experts[EXPERT]
        self.design: PaperControllerConfig = self.controller.config
        self.echo = echo
        self._done: dict[str, dict[str, Any]] = {}

    def rollout(self, world: ScenarioConfig, seed: int, expert: str = EXPERT) -> Rollout:
        """One logged episode of ``expert`` (:data:`EXPERT`, or :data:`NO_BARRIER` for a check)."""
        controller, trigger = self._experts[expert]
        return simulate(world, controller, trigger, seed=seed)

    def episode(self, world: ScenarioConfig, seed: int) -> dict[str, Any]:
        key = f"{world!r}|{seed}"
        if key not in self._done:
            self._done[key] = episode_summary(self.rollout(world, seed), world, seed)
        return self._done[key]

    def point(self, world: ScenarioConfig, seeds: Sequence[int]) -> dict[str, Any]:
        run = seeds[:1] if draws_nothing(world) else seeds
        episodes = [self.episode(world, s) for s in run]
        return {"seeds": list(run), "deterministic": draws_nothing(world), "episodes": episodes,
                **seed_summary(episodes)}


def run_grid(config: StudyConfig, runner: Runner) -> dict[str, Any]:
    """``points[axis][leader]``: one entry per value, with its overrides and seed summary."""
    total = sum(len(config.values(a)) for a in config.axes) * len(config.leaders)
    points: dict[str, Any] = {}
    count = 0
    for axis in config.axes:
        a = AXES[axis]
        points[axis] = {}
        for leader in config.leaders:
            rows = []
            for value, stress in config.values(axis):
                count += 1
                world = config.world(axis, value, leader)
                p = runner.point(world, config.seeds)
                rows.append({"value": value, "label": a.label(value), "stress": stress, "overrides": a.overrides(value),
                             **p})
                runner.echo(f"[{count}/{total}] {axis}={a.label(value)}{(' ' + a.unit) if a.unit else ''} "
                            f"({leader}): {p['completed']}/{p['n']} complete, RMS z_d {p['mean']['rms_zd']:.4f} m, "
                            f"events {p['mean']['events']:.0f}, n_comm {p['mean']['n_comm']:.0f}")
            points[axis][leader] = rows
    return points


def break_point(rows: Sequence[Mapping[str, Any]], numeric: bool) -> dict[str, Any]:
    """Where the expert first breaks along one axis (rows in the order tested).

    Numeric axes: ``first_failure``, the smallest value at which any seed ended early (its status and
    the earliest end), and ``last_complete``, the largest value below it at which every seed completed
    (the largest tested value when nothing failed). Categorical axes: the failing labels.
    """
    failing = [r for r in rows if r["completed"] < r["n"]]
    if not numeric:
        return {"failures": [{"value": r["value"], **r["first_end"]} for r in failing]}
    first = min(failing, key=lambda r: r["value"]) if failing else None
    below = [r["value"] for r in rows if first is None or r["value"] < first["value"]]
    return {
        "first_failure": None if first is None else {
            "value": first["value"], "failed_seeds": first["n"] - first["completed"], "n": first["n"],
            **first["first_end"]},
        "last_complete": max(below) if below else None,
        "tested_max": max(r["value"] for r in rows),
    }


def constants(design: PaperControllerConfig, world: ScenarioConfig) -> dict[str, Any]:
    """The expert's design constants and the paper scenario's quantities the report's reasoning uses."""
    p = design.nominal
    lead = world.leader_trajectory.sample(np.arange(world.n_steps + 1) * world.dt)
    v_peak = float(np.abs(lead[:, 3]).max())
    drift_gain = (p.d11 + p.d22) / (2.0 * (p.m11 + p.m12))  # |f_v| / |v| of eq. 2 [1/s]
    return {
        "k_d": design.k_d, "k_phi": design.k_phi, "c_v": design.c_v, "delta": design.delta, "lam": design.lam,
        "lam2": design.lam2, "lambar": design.lambar, "eps": design.eps, "m1bar": p.m1bar, "m2bar": p.m2bar,
        "kb_d": float(world.spec.kb_d[0]), "kb_phi": float(world.spec.kb_phi[0]), "dt": world.dt,
        "noisy_sensing": NOISY, "v_peak": v_peak,
        "drift_torque_at_peak": drift_gain * v_peak / p.m1bar,
        "range_noise_gain": design.k_d / (design.delta * p.m1bar),
        "feedforward_bound_m": 2.0 * v_peak / design.k_d,
        "broadcast_floor": ChannelConfig().trigger_floor,
        "broadcast_floor_step": ChannelConfig().trigger_floor / (design.delta * p.m1bar),
    }
