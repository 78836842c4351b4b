"""Robustness of the paper's expert to communication and sensing imperfections (issue 10, item 7).

Usage::

    python -m baselines.robustness --out docs/robustness [--axes latency,noise] [--leaders paper]
        [--seeds 5] [--first-seed 100000] [--episode-seconds 20] [--grid latency=0,50] [--no-stress]
        [--no-figures]

The expert (``paper``: the fuzzy-adaptive event-triggered barrier backstepping controller with its
relative actuator trigger) runs full episodes (:func:`nmr_env.scenario.simulate`) on the paper
scenario, and on the circle and figure-eight leaders, while one imperfection at a time is swept
along an axis of :data:`AXES`:

================  ==================================================================================
``latency``       every parent message arrives late (0-200 ms; stress values up to 3 s)
``loss``          independent (Bernoulli) message loss, 0-60 % (stress up to 99 %)
``burst``         30 % loss in bursts (Gilbert chain) of mean length 1-200 messages (stress 5000)
``noise``         the ``noisy_sensing`` scenario's noise on range, bearing and own speeds, scaled
                  together by 0-4 (stress up to 64)
``noise_source``  each of those four noises alone, at the ``noisy_sensing`` value
``broadcast``     event-triggered broadcasts of the parent (the channel's relative threshold)
``combined``      latency, loss and noise together at a few points
``named``         the named scenarios of the evaluation suite (``mixed_fleet`` among them)
================  ==================================================================================

Each point gives, per leader, the mean and the worst over the seeds of RMS ``z_d``, ``max |z|/kb``
(over the episode and after :data:`SETTLE_S`), violations, actuator events and communication
events (``n_comm``), the episode status, and where the expert first breaks along each axis.
Mechanism checks (:data:`CHECKS`: :func:`feedforward_check`, :func:`loss_step_check`,
:func:`noise_trigger_check`, :func:`mixed_fleet_check`, :func:`barrier_check`) measure the
explanations the report gives.

Outputs in ``--out``: ``results.json`` (every number the report quotes), ``README.md`` (generated
from ``results.json`` by :func:`render_report`, never by hand) and the PNG figures. They are
byte-deterministic: fixed seeds, no wall-clock data. A world without random draws (exact sensors,
no loss, nominal start) gives the same episode for every seed; it is run once.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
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
from nmr_env.trigger import TriggerConfig

from . import make_baseline
from .backstepping import et_command
from .config import PaperControllerConfig
from .reproduce_paper import STATUS_NAMES as _REPRODUCTION_STATUS

__all__ = [
    "AXES",
    "SETTLE_S",
    "Axis",
    "StudyConfig",
    "barrier_check",
    "break_point",
    "episode_summary",
    "feedforward_check",
    "held_samples",
    "loss_step_check",
    "main",
    "mixed_fleet_check",
    "noise_trigger_check",
    "render_report",
    "run_study",
    "true_errors",
    "write_outputs",
]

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


# ---------------------------------------------------------------------------
# Axes: what is swept, and the world of each value.
# ---------------------------------------------------------------------------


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


# ---------------------------------------------------------------------------
# The study's configuration.
# ---------------------------------------------------------------------------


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


# ---------------------------------------------------------------------------
# Measurements of one episode (pure functions of a logged rollout).
# ---------------------------------------------------------------------------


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
    return z_d, z_phi, np.cos(gamma)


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


# ---------------------------------------------------------------------------
# Running the grid.
# ---------------------------------------------------------------------------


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


# ---------------------------------------------------------------------------
# Mechanism checks: numbers behind the report's explanations.
# ---------------------------------------------------------------------------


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


def _reference(runner: Runner, config: StudyConfig, leader: str) -> Rollout:
    return runner.rollout(config.base(leader), config.first_seed)


def feedforward_check(config: StudyConfig, runner: Runner, points: Mapping[str, Any]) -> dict[str, Any] | None:
    """A first-order model of what the parent channel does to follower 1 on the paper leader.

    The messages feed only the feed-forward ``v_j cos gamma`` of (16) (range and bearing are sensed
    on board); with the held ``v_j`` short by ``e = v0(t) - v0(t_held)``, (12) reads
    ``z_d_dot = -k_d z_d + e cos gamma``. The model adds the first-order response to ``e cos gamma``
    to the ideal channel's true ``z_d`` and predicts follower 1's RMS ``z_d`` at every point of the
    channel axes (first seed, exact sensors), with the engine's loss draws. (The paper leader's
    heading is constant, so a late ``psi_j`` changes nothing.)
    """
    if "paper" not in config.leaders:
        return None
    axes = [a for a in ("latency", "loss", "burst", "combined") if a in points]
    ref = _reference(runner, config, "paper")
    z_ref, _, cos_g = true_errors(ref, config.base("paper"))
    v0 = ref.leader[:, 3]
    k_d = runner.design.k_d
    rows = []
    for axis in axes:
        for row in points[axis]["paper"]:
            world = config.world(axis, row["value"], "paper")
            if not (world.sensing.exact and simple_channel(world.channel)):
                continue
            ep = row["episodes"][0]
            if ep["ended_at_s"] is not None:
                continue
            held = held_samples(world, world.build(np.random.default_rng(ep["seed"])).noise_seed, 0)
            e = v0 - v0[held]
            z = z_ref[:, 0] + first_order(e * cos_g[:, 0], k_d, world.dt)
            rows.append({"axis": axis, "value": row["value"], "label": row["label"], "seed": ep["seed"],
                         "mean_age_ms": float((np.arange(held.size) - held).mean() * world.dt * 1000.0),
                         "measured_rms_zd1": ep["rms_zd_followers"][0],
                         "predicted_rms_zd1": float(np.sqrt(np.mean(z**2))),
                         "feedforward_rms_error": float(np.sqrt(np.mean(e**2)))})
    if not rows:
        return None
    errors = [abs(r["predicted_rms_zd1"] / r["measured_rms_zd1"] - 1.0) for r in rows]
    return {"ideal_rms_zd1": float(np.sqrt(np.mean(z_ref[:, 0] ** 2))), "points": rows,
            "max_relative_error": max(errors)}


def loss_step_check(config: StudyConfig, runner: Runner, points: Mapping[str, Any]) -> dict[str, Any] | None:
    """Why loss adds actuator events: a message heard after a loss moves the held ``v_j`` in one step,
    and (10), (16), (30) turn a step ``dv`` into a step ``dv / (delta m1bar)`` of ``rho_v``.

    Per point of the loss axes (paper leader, first seed): recovered messages (a delivery after at
    least one loss, all links), the actuator events beyond the lossless run's, their ratio, and the
    median ``rho_v`` step at follower 1's recoveries against the median actuator threshold
    ``lambda |u| + lambda2`` of the lossless run.
    """
    if "paper" not in config.leaders:
        return None
    ref = _reference(runner, config, "paper")
    v0 = ref.leader[:, 3]
    gain = 1.0 / (runner.design.delta * runner.design.nominal.m1bar)
    threshold = float(np.median(runner.trigger.lam * np.abs(ref.log["tau_v"]) + runner.trigger.lam2))
    rows = []
    for axis in ("loss", "burst"):
        for row in points.get(axis, {}).get("paper", []):
            world = config.world(axis, row["value"], "paper")
            ep = row["episodes"][0]
            if world.channel.loss == 0 or ep["ended_at_s"] is not None:
                continue
            noise_seed = world.build(np.random.default_rng(ep["seed"])).noise_seed
            recoveries, steps = 0, None
            for key in range(world.n_followers):
                held = held_samples(world, noise_seed, key)
                jump = np.flatnonzero(np.diff(held) > 1) + 1
                recoveries += jump.size
                if key == 0 and jump.size:
                    steps = np.abs(v0[held[jump]] - v0[held[jump - 1]]) * gain
            extra = ep["events"] - (ref.team["n_v"] + ref.team["n_omega"])
            rows.append({"axis": axis, "value": row["value"], "label": row["label"], "recoveries": recoveries,
                         "extra_events": extra, "extra_events_per_recovery": extra / recoveries if recoveries else None,
                         "median_rho_step": None if steps is None else float(np.median(steps))})
    if not rows:
        return None
    return {"median_threshold_v": threshold, "rho_gain_per_mps": gain, "points": rows}


@njit(**CACHED)
def _predicted_events(theta, sigma):
    # sum over samples of P(|N(0, sigma^2)| >= theta), per follower column
    total = 0.0
    for k in range(theta.shape[0]):
        for i in range(theta.shape[1]):
            total += math.erfc(theta[k, i] / (sigma[i] * math.sqrt(2.0))) if sigma[i] > 0 else 0.0
    return total


def command_jitter(w: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Per follower, the std [N m] of the command's change over one sample, ``t >= SETTLE_S``."""
    keep = t[1:] >= SETTLE_S
    return np.diff(w, axis=0)[keep].std(axis=0)


def predicted_events(w: np.ndarray, u: np.ndarray, t: np.ndarray, trigger: TriggerConfig) -> float:
    """Events of the relative rule (28)-(29) if ``w - u`` were pure jitter: the send at t = 0, then at
    each sample ``P(|w - u| >= lambda |u| + lambda2)`` for ``w - u ~ N(0, s^2)``, ``s`` the command's
    one-sample change (:func:`command_jitter`): when the noise dominates, the held ``u`` is the
    previous sample's command plus an independent draw, as ``w`` is."""
    theta = trigger.lam * np.abs(u[:-1]) + trigger.lam2
    return w.shape[1] + _predicted_events(np.ascontiguousarray(theta), command_jitter(w, t))


def rectified_push(sigma_rho: float, design: PaperControllerConfig, z_v: float = PUSH_Z_V, nodes: int = 80) -> float:
    """``-E[w]`` [N m] of the law (32) (:func:`baselines.backstepping.et_command`) at velocity error
    ``z_v > 0`` when ``rho`` is zero-mean Gaussian noise of std ``sigma_rho`` [N m] (Gauss-Hermite).

    (32) is ``w = -(1 + lambda)(rho tanh(z rho / eps) + ...)``, even in ``rho``: noise on ``rho`` does
    not average out but pushes ``w`` against ``z_v`` by about ``(1 + lambda) sigma sqrt(2 / pi)``.
    """
    if sigma_rho == 0:
        return float(-et_command(0.0, z_v, design.lam, design.lambar, design.eps))
    x, weight = np.polynomial.hermite_e.hermegauss(nodes)
    w = [et_command(float(sigma_rho * xi), z_v, design.lam, design.lambar, design.eps) for xi in x]
    return float(-np.dot(weight, w) / math.sqrt(2.0 * math.pi))


def noise_trigger_check(config: StudyConfig, runner: Runner, points: Mapping[str, Any]) -> dict[str, Any] | None:
    """What sensor noise does to the command and the trigger (main leader, first seed, noise axis).

    Per noise scale: the command jitter of each channel (:func:`command_jitter`, mean over
    followers), the median threshold ``lambda |u| + lambda2``, the measured events against
    :func:`predicted_events`, the share of samples whose *measured* ``|z|`` reaches the barrier bound,
    the estimate ``k_d sigma_d / (delta m1bar)`` of the noise on ``rho_v`` (range noise through
    ``h_dot = (alpha - h) / delta``) and the push it gives the law (:func:`rectified_push`).
    """
    if "noise" not in points:
        return None
    leader = config.leaders[0]
    consts = constants(runner.design, config.base(leader))
    rows = []
    for row in points["noise"][leader]:
        world = config.world("noise", row["value"], leader)
        seed = row["seeds"][0]
        r = runner.rollout(world, seed)
        out: dict[str, Any] = {"value": row["value"], "label": row["label"], "status": STATUS[r.status],
                               "rms_zd": r.team["rms_zd"], "energy": r.team["energy"]}
        for ch in ("v", "omega"):
            w, u = r.log[f"w_{ch}"], r.log[f"tau_{ch}"]
            jitter = command_jitter(w, r.t) if r.t[-1] >= SETTLE_S else None
            out[f"jitter_{ch}"] = None if jitter is None else float(np.sqrt(np.mean(jitter**2)))
            out[f"threshold_{ch}"] = float(np.median(runner.trigger.lam * np.abs(u) + runner.trigger.lam2))
            out[f"events_{ch}"] = r.team[f"n_{ch}"]
            out[f"predicted_events_{ch}"] = None if jitter is None else predicted_events(w, u, r.t, runner.trigger)
        kb_d, kb_phi = world.spec.kb_d, world.spec.kb_phi
        out["measured_beyond_barrier"] = float(np.mean((np.abs(r.log["z_d"]) >= kb_d)
                                                       | (np.abs(r.log["z_phi"]) >= kb_phi)))
        sigma_rho = consts["range_noise_gain"] * world.sensing.noise_d
        out["sigma_rho_v"] = sigma_rho
        out["push_v"] = rectified_push(sigma_rho, runner.design)
        rows.append(out)
    base = config.base(leader)
    return {"leader": leader, "z_v": PUSH_Z_V, "samples": base.n_steps * base.n_followers, "points": rows}


def mixed_fleet_check(config: StudyConfig, runner: Runner, points: Mapping[str, Any]) -> dict[str, Any] | None:
    """Per follower of ``mixed_fleet`` (main leader): the true input gains over the nominal ones the
    expert divides by in (30)-(31), RMS ``z_d`` and events beside the nominal fleet's, and the two
    torques the v channel must supply at the leader's peaks: against the damping drift of eq. 2,
    ``|f_v| / m1bar = |v| (d11 + d22) / r`` (no mass in it), and for the leader's acceleration,
    ``|v0_dot| / m1bar`` (with the true ``m1bar``)."""
    rows = {r["value"]: r for r in points.get("named", {}).get(config.leaders[0], [])}
    if "mixed_fleet" not in rows or "paper" not in rows:
        return None
    world = config.world("named", "mixed_fleet", config.leaders[0])
    lead = world.leader_trajectory.sample(np.arange(world.n_steps + 1) * world.dt)
    v_peak, a_peak = float(np.abs(lead[:, 3]).max()), float(np.abs(lead[:, 5]).max())
    nominal = runner.design.nominal
    plants = world.plants or (world.plant,) * world.n_followers
    mixed, paper = rows["mixed_fleet"]["episodes"][0], rows["paper"]["episodes"][0]
    return {"leader": config.leaders[0], "v_peak": v_peak, "a_peak": a_peak, "followers": [
        {"follower": i + 1, "m_c": p.m_c, "m1bar_ratio": p.m1bar / nominal.m1bar,
         "m2bar_ratio": p.m2bar / nominal.m2bar,
         "damping_torque_at_peak": v_peak * (p.d11 + p.d22) / (2.0 * (p.m11 + p.m12)) / p.m1bar,
         "inertial_torque_at_peak": a_peak / p.m1bar,
         "rms_zd": mixed["rms_zd_followers"][i], "rms_zd_nominal_fleet": paper["rms_zd_followers"][i],
         "events": mixed["events_followers"][i], "events_nominal_fleet": paper["events_followers"][i]}
        for i, p in enumerate(plants)]}


def barrier_check(config: StudyConfig, runner: Runner, points: Mapping[str, Any]) -> dict[str, Any] | None:
    """Is the barrier what breaks under large noise? At the noise axis's first failing value and the
    larger ones (main leader, every seed), the completed episodes of the expert and of
    :data:`NO_BARRIER`, the same controller without the BLF terms ``z / (kb^2 - z^2)`` of (30)-(31),
    which the expert evaluates on the measured errors and which change sign beyond ``kb``."""
    if "noise" not in points:
        return None
    leader = config.leaders[0]
    rows = points["noise"][leader]
    first = break_point(rows, numeric=True)["first_failure"]
    if first is None:
        return None
    out = []
    for row in (r for r in rows if r["value"] >= first["value"]):
        world = config.world("noise", row["value"], leader)
        done = [runner.rollout(world, s, NO_BARRIER).status == RUNNING for s in row["seeds"]]
        out.append({"value": row["value"], "label": row["label"], "n": len(done), "expert_completed": row["completed"],
                    "no_barrier_completed": int(sum(done))})
    return {"leader": leader, "points": out}


CHECKS: dict[str, Callable[[StudyConfig, Runner, Mapping[str, Any]], dict[str, Any] | None]] = {
    "feedforward": feedforward_check,
    "loss_steps": loss_step_check,
    "noise_trigger": noise_trigger_check,
    "mixed_fleet": mixed_fleet_check,
    "barrier": barrier_check,
}
"""Name in ``results["checks"]`` -> the check (``None`` when the grid lacks what it needs)."""


def run_study(config: StudyConfig, echo: Callable[[str], None] = print) -> dict[str, Any]:
    """The whole study as plain data (what ``results.json`` holds)."""
    runner = Runner(echo)
    points = run_grid(config, runner)
    breaks = {axis: {leader: break_point(rows, AXES[axis].numeric) for leader, rows in by_leader.items()}
              for axis, by_leader in points.items()}
    echo("mechanism checks ...")
    checks = {name: check(config, runner, points) for name, check in CHECKS.items()}
    axes = {name: {"title": AXES[name].title, "unit": AXES[name].unit, "numeric": AXES[name].numeric,
                   "linthresh": AXES[name].linthresh} for name in config.axes}
    meta = {"command": COMMAND, "controller": EXPERT, "trigger": asdict(runner.trigger), "seeds": list(config.seeds),
            "leaders": list(config.leaders), "episode_seconds": config.episode_seconds, "settle_s": SETTLE_S,
            "stress": config.stress, "axes": axes}
    return _plain({"meta": meta, "constants": constants(runner.design, config.base(config.leaders[0])),
                   "points": points, "breaks": breaks, "checks": checks})


def _plain(value: Any) -> Any:
    """JSON-safe copy: numpy scalars to Python, tuples to lists, non-finite floats to ``None``."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


# ---------------------------------------------------------------------------
# The report (generated from results.json only).
# ---------------------------------------------------------------------------


def _f(x: float | None, digits: int = 4) -> str:
    return "n/a" if x is None else f"{x:.{digits}f}"


def _g(x: float | None, digits: int = 3) -> str:
    return "n/a" if x is None else f"{x:.{digits}g}"


def _n(x: float | None) -> str:
    return "n/a" if x is None else f"{x:,.0f}"


def _table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _value(axis: Mapping[str, Any], row: Mapping[str, Any]) -> str:
    text = row["label"] + (f" {axis['unit']}" if axis["unit"] and axis["unit"] != "x" else "")
    text = f"x{row['label']}" if axis["unit"] == "x" else text
    return f"{text} (stress)" if row["stress"] else text


def _ok(row: Mapping[str, Any]) -> str:
    text = f"{row['completed']}/{row['n']}" + ("*" if row["deterministic"] else "")
    end = row["first_end"]
    return text if end is None else f"{text}, {end['status']} at {end['at_s']:.2f} s"


def axis_table(axis: Mapping[str, Any], rows: Sequence[Mapping[str, Any]]) -> str:
    """The main leader's table of one axis: every metric, mean and worst over the seeds."""
    headers = ["value", "complete", "RMS z_d [m] mean / worst", "settled max abs(z_d)/kb_d",
               "settled max abs(z_phi)/kb_phi", "episode max abs(z)/kb, z_d / z_phi", "violations",
               "actuator events mean / worst", "n_comm mean", "mean age of parent info [ms]"]
    body = []
    for r in rows:
        m, w = r["mean"], r["worst"]
        body.append([_value(axis, r), _ok(r), f"{_f(m['rms_zd'])} / {_f(w['rms_zd'])}", _f(w["settled_zd_ratio"], 3),
                     _f(w["settled_zphi_ratio"], 3), f"{_f(w['max_zd_ratio'], 3)} / {_f(w['max_zphi_ratio'], 3)}",
                     w["violations"], f"{_n(m['events'])} / {_n(w['events'])}", _n(m["n_comm"]),
                     _g(m["mean_age_ms"])])
    return _table(headers, body)


def leaders_table(axis: Mapping[str, Any], by_leader: Mapping[str, Sequence[Mapping[str, Any]]],
                  leaders: Sequence[str]) -> str:
    """The other leaders' rows of one axis: completion, RMS z_d (mean / worst), events, settled ratio."""
    headers = ["value"]
    for leader in leaders:
        headers += [f"{leader}: complete", f"{leader}: RMS z_d [m]", f"{leader}: settled max abs(z_d)/kb_d",
                    f"{leader}: events"]
    body = []
    for j, r0 in enumerate(by_leader[leaders[0]]):
        cells = [_value(axis, r0)]
        for leader in leaders:
            r = by_leader[leader][j]
            cells += [_ok(r), f"{_f(r['mean']['rms_zd'])} / {_f(r['worst']['rms_zd'])}",
                      _f(r["worst"]["settled_zd_ratio"], 3), _n(r["mean"]["events"])]
        body.append(cells)
    return _table(headers, body)


def _break_cell(axis: Mapping[str, Any], b: Mapping[str, Any]) -> tuple[str, str]:
    unit = f" {axis['unit']}" if axis["unit"] and axis["unit"] != "x" else ""
    fmt = (lambda v: f"x{v:g}") if axis["unit"] == "x" else (lambda v: f"{v:g}{unit}")
    if not axis["numeric"]:
        fails = b["failures"]
        return ("none" if not fails else "; ".join(f"{f['value']}: {f['status']} at {f['at_s']:.2f} s" for f in fails),
                "n/a")
    first = b["first_failure"]
    if first is None:
        return f"none up to {fmt(b['tested_max'])}", fmt(b["last_complete"])
    return (f"{fmt(first['value'])}: {first['failed_seeds']}/{first['n']} seeds, {first['status']} at "
            f"{first['at_s']:.2f} s (earliest)", "none" if b["last_complete"] is None else fmt(b["last_complete"]))


def breaks_table(results: Mapping[str, Any]) -> str:
    headers = ["axis", "leader", "first break (smallest value at which a seed ends early)",
               "largest value with every seed complete"]
    body = []
    for name, by_leader in results["breaks"].items():
        axis = results["meta"]["axes"][name]
        for leader, b in by_leader.items():
            body.append([f"`{name}` ({axis['title']})", leader, *_break_cell(axis, b)])
    return _table(headers, body)


def _rows(results: Mapping[str, Any], axis: str, leader: str | None = None) -> list[Mapping[str, Any]]:
    leader = leader or results["meta"]["leaders"][0]
    return list(results["points"].get(axis, {}).get(leader, []))


def _at(rows: Sequence[Mapping[str, Any]], value: Any) -> Mapping[str, Any] | None:
    return next((r for r in rows if r["value"] == value), None)


def _main_max(rows: Sequence[Mapping[str, Any]]) -> Mapping[str, Any] | None:
    main = [r for r in rows if not r["stress"]]
    return main[-1] if main else None


def _discuss_latency(results: Mapping[str, Any]) -> list[str]:
    c, rows = results["constants"], _rows(results, "latency")
    ff = results["checks"].get("feedforward")
    zero, top = (_at(rows, 0), _main_max(rows)) if rows else (None, None)
    if not (zero and top):
        return []
    last = rows[-1]
    text = ["### Latency: the messages carry only the feed-forward\n",
            f"At {top['label']} ms the mean RMS z_d is {_f(top['mean']['rms_zd'])} m against "
            f"{_f(zero['mean']['rms_zd'])} m without delay; at the largest latency tested, {last['label']} ms, it is "
            f"{_f(last['mean']['rms_zd'])} m and the settled max abs(z_d)/kb_d "
            f"{_f(last['worst']['settled_zd_ratio'], 3)}. "
            "The expert does not need its parent's messages to close its loop: range d and bearing phi are sensed on "
            "board, and what comes over the link, v_j and psi_j, enters (16)-(17) only as the feed-forward "
            "v_j cos(gamma), v_j sin(gamma). Once v follows alpha_v, a late v_j leaves (12) as "
            "z_d_dot = -k_d z_d + e cos(gamma), e the error of the held speed: a bounded input to a loop of rate "
            f"k_d = {c['k_d']:g} 1/s. On the paper leader (v0 = sqrt(2) cos t) abs(e) <= 2 max abs(v0) = "
            f"{2 * c['v_peak']:.3f} m/s whatever the delay, so by this model the delay adds at most "
            f"{c['feedforward_bound_m']:.3f} m to the z_d of follower 1 (whose parent is the leader), against "
            f"kb_d = {c['kb_d']:g} m: latency alone cannot push it out of the paper scenario's constraints.\n"]
    if ff:
        worst = max(ff["points"], key=lambda p: abs(p["predicted_rms_zd1"] / p["measured_rms_zd1"] - 1))
        text.append(
            "Measured: this first-order model (the ideal run's true z_d plus the response of z_dot = -k_d z + "
            "e cos(gamma) to the held speed's error, `checks.feedforward`) predicts follower 1's RMS z_d at every "
            f"channel point within {100 * ff['max_relative_error']:.1f} % (worst: {worst['axis']} {worst['label']} "
            f"{results['meta']['axes'][worst['axis']]['unit']}, "
            f"{_f(worst['predicted_rms_zd1'])} m predicted, {_f(worst['measured_rms_zd1'])} m measured; "
            "`fig_age.png`).\n")
        text.extend(_figure(results, "fig_age.png"))
    return text


def _discuss_loss(results: Mapping[str, Any]) -> list[str]:
    rows, bursts = _rows(results, "loss"), _rows(results, "burst")
    steps = results["checks"].get("loss_steps")
    text = ["### Loss: a random latency, plus steps\n"]
    top, zero = (_main_max(rows), _at(rows, 0)) if rows else (None, None)
    if top and zero:
        last = rows[-1]
        text.append(
            f"With {top['label']} % of the messages lost independently, the followers hold parent information "
            f"{_g(top['mean']['mean_age_ms'])} ms old on average (a lost message is replaced by the next one, a "
            f"sample later) and RMS z_d is {_f(top['mean']['rms_zd'])} m (ideal {_f(zero['mean']['rms_zd'])} m): at "
            "the paper scenario's speeds a v_j a few milliseconds old is as good as a fresh one. Even at "
            f"{last['label']} % the mean age is {_g(last['mean']['mean_age_ms'])} ms and RMS z_d "
            f"{_f(last['mean']['rms_zd'])} m.\n")
    if bursts:
        tb, lb = _main_max(bursts), bursts[-1]
        text.append(
            f"Bursts are what makes loss matter: at the same 30 % rate, bursts of {tb['label']} messages leave the "
            f"information {_g(tb['mean']['mean_age_ms'])} ms old on average (RMS z_d {_f(tb['mean']['rms_zd'])} m), "
            f"bursts of {lb['label']} {_g(lb['mean']['mean_age_ms'])} ms (RMS z_d {_f(lb['mean']['rms_zd'])} m, "
            f"worst seed {_f(lb['worst']['rms_zd'])} m). Loss acts as a random latency equal to the age of the held "
            "message: the feed-forward model of the latency section, fed with the engine's loss draws, predicts these "
            "points as well.\n")
    if steps and steps["points"]:
        text.append(
            "Loss does cost actuator events. A message heard after a loss moves the held v_j in one step dv, which "
            "(10), (16) and (30) turn into a step of rho_v of dv / (delta m1bar) = "
            f"{steps['rho_gain_per_mps']:.0f} N m per m/s; the median actuator threshold lambda abs(u) + lambda2 of "
            f"the lossless run is {steps['median_threshold_v']:.3f} N m (paper leader, first seed, "
            "`checks.loss_steps`):\n")
        body = [[p["axis"], p["label"], _n(p["recoveries"]), _g(p["median_rho_step"]), _n(p["extra_events"]),
                 _g(p["extra_events_per_recovery"])] for p in steps["points"]]
        text.append(_table(["axis", "value", "recovered messages (all links)", "median rho_v step at follower 1 [N m]",
                            "actuator events beyond the lossless run", "per recovery"], body))
        text.append("\nThe events grow with the step: steps below the threshold fire only sometimes, large ones "
                    "always. For long bursts the extra events also include the larger tracking error while the held "
                    "v_j is stale, so \"per recovery\" is an upper bound on what a step costs there.\n")
    return text if len(text) > 1 else []


def _discuss_broadcast(results: Mapping[str, Any]) -> list[str]:
    rows, c = _rows(results, "broadcast"), results["constants"]
    zero = _at(rows, 0)
    if zero is None or len(rows) < 2:
        return []
    p, last = rows[1], rows[-1]
    extra = p["mean"]["events"] - zero["mean"]["events"]
    return ["### Event-triggered broadcasts: fewer messages, more actuator events\n",
            f"With the parent broadcasting only when v, omega or psi moved by {p['label']} of its last broadcast "
            f"(+ {c['broadcast_floor']:g}), n_comm falls from {_n(zero['mean']['n_comm'])} to "
            f"{_n(p['mean']['n_comm'])} at an RMS z_d of {_f(p['mean']['rms_zd'])} m (ideal "
            f"{_f(zero['mean']['rms_zd'])} m), but the actuator events rise from {_n(zero['mean']['events'])} to "
            f"{_n(p['mean']['events'])}, {extra / p['mean']['n_comm']:.2f} extra events per message. A broadcast "
            f"triggered by v moves the held v_j by at least the floor {c['broadcast_floor']:g} m/s, a rho_v step of at "
            f"least {c['broadcast_floor_step']:.2f} N m, above the actuator threshold: the two triggers do not compose "
            f"for free. At a threshold of {last['label']}: n_comm {_n(last['mean']['n_comm'])}, RMS z_d "
            f"{_f(last['mean']['rms_zd'])} m.\n"]


def _noise_source_sentence(results: Mapping[str, Any]) -> str:
    src = {r["value"]: r for r in _rows(results, "noise_source")}
    one = _at(_rows(results, "noise"), 1)
    if not src:
        return ""
    cells = "; ".join(f"{name}: {_n(r['mean']['n_v'])} tau_v + {_n(r['mean']['n_omega'])} tau_omega events, RMS z_d "
                      f"{_f(r['mean']['rms_zd'])} m" for name, r in src.items())
    text = f"One noise at a time (`noise_source`, at the `noisy_sensing` value): {cells}"
    if one:
        m = one["mean"]
        text += f"; all four together: {_n(m['n_v'])} + {_n(m['n_omega'])}, RMS z_d {_f(m['rms_zd'])} m"
    return text + ". "


def _discuss_noise(results: Mapping[str, Any]) -> list[str]:
    c, nt = results["constants"], results["checks"].get("noise_trigger")
    if nt is None:
        return []
    pts = {p["value"]: p for p in nt["points"]}
    zero, one, tenth = pts.get(0), pts.get(1), pts.get(0.1)
    first = ("The trigger (28)-(29) sends when abs(w - u) >= lambda abs(u) + lambda2, with lambda = "
             f"{c['lam']:g} and lambda2 = {c['lam2']:g} N m: it assumes a command w that moves smoothly between "
             "events. The expert differentiates its own virtual control through the command filter (10), "
             f"h_dot = (alpha - h) / delta with delta = {c['delta']:g} s, and alpha_v contains k_d z_d (16). Range "
             "noise of std sigma_d therefore reaches rho_v (30) as noise of std about k_d sigma_d / (delta m1bar) = "
             f"{c['range_noise_gain']:.0f} N m per metre, fresh at every sample.")
    if zero and one and one["jitter_v"] is not None:
        first += (
            f" At the `noisy_sensing` values (sigma_d = {c['noisy_sensing']['noise_d']:g} m) that is "
            f"{one['sigma_rho_v']:.1f} N m; the measured one-sample change of w_v has std {one['jitter_v']:.1f} N m "
            f"(ideal {zero['jitter_v']:.3f} N m), {one['jitter_v'] / one['threshold_v']:.0f} times the median "
            f"threshold of {one['threshold_v']:.3f} N m, so nearly every sample is an event: "
            f"{_n(one['events_v'])} tau_v events in {_n(nt['samples'])} samples (ideal {_n(zero['events_v'])}), and "
            f"{_n(one['events_omega'])} tau_omega (ideal {_n(zero['events_omega'])}). If w - u were pure jitter of "
            f"the measured std, the rule would fire {_n(one['predicted_events_v'])} + "
            f"{_n(one['predicted_events_omega'])} times (`predicted_events`), against {_n(one['events_v'])} + "
            f"{_n(one['events_omega'])} measured ({nt['leader']} leader, first seed; `checks.noise_trigger`, "
            "`fig_noise_trigger.png`).")
    text = ["### Sensing noise: why the relative trigger fires at every sample\n", first + "\n",
            *_figure(results, "fig_noise_trigger.png")]
    low = [p for p in nt["points"] if 0 < p["value"] < 1 and p["jitter_v"] is not None]
    if low and zero:
        p = low[0]
        para = (f"It takes very little: at x{p['label']} (sigma_d = "
                f"{p['value'] * c['noisy_sensing']['noise_d']:.2g} m) the jitter of w_v is {p['jitter_v']:.2f} N m "
                f"against a {p['threshold_v']:.3f} N m threshold and the team fires "
                f"{_n(p['events_v'] + p['events_omega'])} events "
                f"(ideal {_n(zero['events_v'] + zero['events_omega'])}). "
                "The absolute threshold lambda2 cannot simply be raised to reject the noise: the law needs "
                f"lambar >= lambda2 / (1 - lambda), and lambar = {c['lambar']:g} N m is the paper's.")
        quarter = pts.get(0.25)
        if tenth and quarter and one and tenth["jitter_omega"] and one["jitter_omega"] and p["jitter_omega"]:
            para += (
                f" The omega channel's jitter grows x{tenth['jitter_omega'] / p['jitter_omega']:.1f} from "
                f"x{p['label']} to x0.1, but x{one['jitter_omega'] / quarter['jitter_omega']:.1f} from x0.25 to x1. "
                "Its command is tiny on a leader that does not turn, so abs(z rho) << eps in the tanh of (33) and "
                "w_omega ~ -(1 + lambda) rho^2 z / eps: noise n on rho enters as 2 rho n + n^2, linear while it is "
                "small against rho, quadratic beyond, until abs(z rho) > eps makes the law linear again. The jitter "
                f"model is right for tau_v at every scale, not for tau_omega at small noise (x0.1: "
                f"{_n(tenth['predicted_events_omega'])} predicted, {_n(tenth['events_omega'])} measured), where w - u "
                "is not a fresh draw at each sample.")
        text.append(para + "\n")
    sentence = _noise_source_sentence(results)
    if sentence:
        text.append(sentence + "Range noise drives the tau_v channel, bearing and turn-rate noise the tau_omega "
                    "channel; speed noise enters z_v = v - h1 of (30) and adds tau_v events.\n")
    big = [p for p in nt["points"] if p["value"] >= 1 and p["status"] == "ok"]
    if zero and big:
        best = min(big, key=lambda p: p["rms_zd"])
        src = {r["value"]: r for r in _rows(results, "noise_source")}
        para = (
            f"RMS z_d falls with noise, to {_f(best['rms_zd'])} m at x{best['label']} (ideal {_f(zero['rms_zd'])} m), "
            f"while the control energy rises from {zero['energy']:.3g} to {best['energy']:.3g} N^2 m^2 s. The law "
            "(32), w = -(1 + lambda)(rho tanh(z rho / eps) + ...), is even in rho: once abs(z rho) >> eps it is "
            "-(1 + lambda) abs(rho) sign(z), so zero-mean noise on rho does not average out, it adds a push against "
            f"the velocity error. Averaging (32) over Gaussian rho noise (`rectified_push`, z_v = {nt['z_v']:g} m/s) "
            f"gives a push of {best['push_v']:.0f} N m at x{best['label']}"
            + (f" and {one['push_v']:.0f} N m at x1" if one and one is not best else "")
            + f", against the {c['drift_torque_at_peak']:.0f} N m the uncompensated damping drift needs at the "
            f"leader's peak speed {c['v_peak']:.3f} m/s (the drift sets the ideal run's residual error, "
            "`docs/paper_deviations.md` section 4.4): the noise acts like a switching (sliding-mode) term.")
        if "noise_d" in src and "noise_v" in src:
            para += (f" It comes through the range noise: at x1, noise_d alone gives RMS z_d "
                     f"{_f(src['noise_d']['mean']['rms_zd'])} m, noise_v alone "
                     f"{_f(src['noise_v']['mean']['rms_zd'])} m.")
        para += " A side effect, not a design: it costs an event per sample and the energy above.\n"
        text += ["### Sensing noise: why the error first *falls*\n", para]
    return text + _discuss_noise_break(results)


def _discuss_noise_break(results: Mapping[str, Any]) -> list[str]:
    c, leader = results["constants"], results["meta"]["leaders"][0]
    b = results["breaks"].get("noise", {}).get(leader)
    nt, bc = results["checks"].get("noise_trigger"), results["checks"].get("barrier")
    if not b or b["first_failure"] is None:
        return []
    first = b["first_failure"]
    pts = {p["value"]: p for p in nt["points"]} if nt else {}
    para = (f"On the {leader} leader the first failure is at x{first['value']:g} ({first['failed_seeds']} of "
            f"{first['n']} seeds, {first['status']}, the earliest at {first['at_s']:.2f} s): range noise of "
            f"{first['value'] * c['noisy_sensing']['noise_d']:.2g} m std against a barrier kb_d = {c['kb_d']:g} m. "
            "The barrier terms z / (kb^2 - z^2) of (30)-(31) are evaluated on the measured errors and change sign "
            "beyond kb.")
    around = [pts[v] for v in (b["last_complete"], first["value"]) if v in pts]
    if around:
        para += " The measured errors reach the bound in " + ", ".join(
            f"{100 * p['measured_beyond_barrier']:.2f} % of the samples at x{p['label']}" for p in around) + \
            " (first seed)."
    if bc:
        cells = ", ".join(f"x{p['label']}: {p['expert_completed']}/{p['n']} with the barrier, "
                          f"{p['no_barrier_completed']}/{p['n']} without" for p in bc["points"])
        para += (f" Counterfactual (`checks.barrier`: the same controller without the BLF terms, "
                 f"`paper_no_barrier`), seeds complete: {cells}. Where the variant without barrier survives and the "
                 "expert does not, the barrier acting on noisy errors is what breaks it; where both fail, the noise "
                 "alone is too large for the constraints.")
    return ["### Sensing noise: where it breaks\n", para + "\n"]


def _discuss_mixed(results: Mapping[str, Any]) -> list[str]:
    mf, c = results["checks"].get("mixed_fleet"), results["constants"]
    if not mf:
        return []
    rows = [[f["follower"], f"{f['m_c']:g}", f"{f['m1bar_ratio']:.3f}", f"{f['m2bar_ratio']:.3f}",
             f"{f['damping_torque_at_peak']:.1f}", f"{f['inertial_torque_at_peak']:.1f}",
             _f(f["rms_zd_nominal_fleet"]), _f(f["rms_zd"]), _n(f["events_nominal_fleet"]), _n(f["events"])]
            for f in mf["followers"]]
    worst = max(mf["followers"], key=lambda f: abs(f["rms_zd"] / f["rms_zd_nominal_fleet"] - 1))
    low = min(mf["followers"], key=lambda f: f["m1bar_ratio"])
    gain = (1.0 + c["lam"]) * (c["c_v"] + 0.5)
    return ["### Mixed fleet: a wrong mass barely matters here\n",
            f"Per follower ({mf['leader']} leader, `checks.mixed_fleet`): the true input gains of eq. 2 over the "
            "nominal ones the expert divides by in (30)-(31), and the torques the v channel needs at the leader's "
            f"peaks, against the damping drift at abs(v0) = {mf['v_peak']:.3f} m/s and for the acceleration "
            f"abs(v0_dot) = {mf['a_peak']:.3f} m/s^2.\n",
            _table(["follower", "m_c [kg]", "true/nominal m1bar", "true/nominal m2bar", "damping torque [N m]",
                    "inertial torque [N m]", "RMS z_d [m], nominal fleet", "RMS z_d [m], mixed fleet",
                    "events, nominal fleet", "events, mixed fleet"], rows),
            f"\nThe largest change of RMS z_d is follower {worst['follower']}'s, "
            f"x{worst['rms_zd'] / worst['rms_zd_nominal_fleet']:.3f}. The residual error is set by the damping drift "
            "(`docs/paper_deviations.md` section 4.4), and the torque that cancels it, abs(v) (d11 + d22) / r, has no "
            "mass in it; the expert turns the velocity error into torque with its nominal gain, so the error it needs "
            "for that torque is the same for every robot. Mass enters through the acceleration torque, an order of "
            f"magnitude smaller, and through the loop gain: follower {low['follower']}'s true m1bar is "
            f"{low['m1bar_ratio']:.2f} of the nominal, which lowers the rate of its velocity loop from "
            f"(1 + lambda)(c_v + 1/2) = {gain:.1f} to {gain * low['m1bar_ratio']:.1f} 1/s: well above the leader's "
            f"1 rad/s, but no longer faster than the outer loop's k_d = {c['k_d']:g} 1/s (the usual time-scale "
            "separation of backstepping); on this leader that costs the RMS change above.\n"]


def _assumptions(results: Mapping[str, Any]) -> list[str]:
    c = results["constants"]
    return ["## What the expert assumes\n",
            "1. **Its parent's v_j and psi_j are exact and current.** They are only feed-forward in (16)-(17); the "
            "feedback runs on on-board range and bearing, so latency and loss degrade it gracefully (on the paper "
            f"leader the error they add to follower 1 is at most 2 max abs(v0) / k_d = {c['feedforward_bound_m']:.3f} "
            "m).",
            "2. **Its measurements are noise-free.** The command filter (10)-(11) differentiates alpha, "
            f"h_dot = (alpha - h) / delta (delta = {c['delta']:g} s), which turns range noise into "
            f"k_d / (delta m1bar) = {c['range_noise_gain']:.0f} N m per metre of rho_v; the trigger's absolute "
            f"threshold lambda2 = {c['lam2']:g} N m assumes a smooth command. Together they turn the event-triggered "
            "controller into a continuously updated one under any realistic sensor noise.",
            "3. **Its errors are the true ones.** The BLF terms z / (kb^2 - z^2) of (30)-(31) keep the follower inside "
            "the constraints for true errors inside the barrier; on measured errors they change sign beyond kb.",
            "4. **It knows its robot's input gains m1bar, m2bar.** It uses the nominal ones; the mixed fleet's 2x and "
            "0.6x masses change little here.",
            "5. **Continuous time.** It runs as a sampled-data controller at 1 kHz; the relative trigger has no dwell "
            "time (its minimum inter-event time is the sample period), so nothing prevents an event at every "
            "sample.\n"]


def _headlines(results: Mapping[str, Any]) -> list[str]:
    """The findings in a few lines, each read from the results."""
    meta, out = results["meta"], []
    leaders = meta["leaders"]
    for name, by_leader in results["breaks"].items():
        axis = meta["axes"][name]
        if not axis["numeric"]:
            continue
        if all(b["first_failure"] is None for b in by_leader.values()):
            upto = _break_cell(axis, by_leader[leaders[0]])[1]
            worst = _f(_rows(results, name)[-1]["worst"]["rms_zd"])
            out.append(f"- `{name}`: no episode ends early on any leader up to {upto} (RMS z_d there, "
                       f"{leaders[0]} leader, worst seed: {worst} m).")
        else:
            cells = "; ".join(f"{leader}: {_break_cell(axis, b)[0]}, every seed complete up to "
                              f"{_break_cell(axis, b)[1]}" for leader, b in by_leader.items())
            out.append(f"- `{name}` breaks. {cells}.")
    noise = {r["value"]: r for r in _rows(results, "noise")}
    if 0 in noise and 1 in noise:
        z, o = noise[0]["mean"], noise[1]["mean"]
        out.append(f"- Sensor noise at the `noisy_sensing` values multiplies the actuator events by "
                   f"{o['events'] / z['events']:.1f} ({_n(z['events'])} -> {_n(o['events'])}, {leaders[0]} leader) "
                   f"while RMS z_d goes {_f(z['rms_zd'])} -> {_f(o['rms_zd'])} m.")
    mf = results["checks"].get("mixed_fleet")
    if mf:
        worst = max(abs(f["rms_zd"] / f["rms_zd_nominal_fleet"] - 1) for f in mf["followers"])
        out.append(f"- `mixed_fleet`: every episode completes; no follower's RMS z_d changes by more than "
                   f"{100 * worst:.1f} %.")
    return ["## Headlines\n", "\n".join(out) + "\n"] if out else []


def _figure(results: Mapping[str, Any], name: str) -> list[str]:
    """The markdown of figure ``name`` when it was drawn."""
    return [f"![{name}]({name})\n"] if name in results.get("figures", []) else []


def render_report(results: Mapping[str, Any]) -> str:
    """``README.md`` from ``results`` (as loaded from ``results.json``): every number in it is read from
    there, never written by hand."""
    meta, c = results["meta"], results["constants"]
    leaders = meta["leaders"]
    seeds = meta["seeds"]
    out = [f"<!-- generated by `{meta['command']}` from results.json; do not edit by hand -->\n",
           "# Robustness of the expert to communication and sensing imperfections\n",
           f"The expert (`{meta['controller']}`: the paper's fuzzy-adaptive event-triggered barrier backstepping "
           f"controller, relative actuator trigger lambda = {meta['trigger']['lam']:g}, lambda2 = "
           f"{meta['trigger']['lam2']:g} N m) on the paper scenario (four followers in a chain, T = "
           f"{meta['episode_seconds']:g} s, dt = {c['dt'] * 1000:g} ms), with the leaders {', '.join(leaders)} and "
           f"seeds {seeds[0]}..{seeds[-1]} ({len(seeds)} per point; mean and worst over them). One imperfection at a "
           "time is swept (the channel of `nmr_env/channel.py`, the sensors of `nmr_env/sensing.py`); stress values "
           "go beyond the issue's ranges to find where the expert breaks. `results.json` holds every number below.\n",
           "Columns: RMS z_d of the team (true errors); max abs(z)/kb over the episode (set by the start's offset at "
           f"almost every point) and settled (t >= {meta['settle_s']:g} s, worst seed); violations of (7)-(8) "
           "(worst seed; the engine ends an episode at the first one); actuator trigger events n_v + n_omega of the "
           "team; n_comm, the parent messages sent (lost ones included); the mean age of the parent state the "
           "followers hold. `*`: a world without random draws, the same episode for every seed, run once.\n",
           *_headlines(results),
           "## Where the expert breaks\n",
           breaks_table(results)]
    out.append("\n## Results per axis\n")
    for name in results["points"]:
        axis = meta["axes"][name]
        out.append(f"### `{name}`: {axis['title']}\n")
        out.append(f"{leaders[0]} leader:\n\n" + axis_table(axis, _rows(results, name)))
        if len(leaders) > 1:
            out.append("\nOther leaders:\n\n" + leaders_table(axis, results["points"][name], leaders[1:]))
        out.extend(_figure(results, f"fig_{name}.png"))
        out.append("")
    out.append("## Why\n")
    for part in (_discuss_latency, _discuss_loss, _discuss_broadcast, _discuss_noise, _discuss_mixed):
        out.extend(part(results))
    out.extend(_assumptions(results))
    out.append("## Limits of this study\n")
    out.append("- The paper scenario is deterministic: only the channel's loss draws and the sensor noise depend on "
               "the seed, so latency, broadcast-trigger and mixed-fleet points are single episodes.\n"
               "- Each axis varies one imperfection; `combined` tries a few joint points only.\n"
               "- The feed-forward model covers the paper leader, whose heading is constant; on the circle and "
               "figure-eight leaders a late psi_j also enters, which the model leaves out.\n"
               "- Breaks are searched only at the tested values; between the largest complete value and the first "
               "failure the boundary is not resolved.\n"
               "- The mechanism checks use one episode per point (the first seed), except `checks.barrier`.\n"
               "- n_comm counts the messages sent, lost ones included: loss and latency leave it at one per sample "
               "and link; only the broadcast trigger lowers it.\n")
    return "\n".join(out).rstrip() + "\n"


# ---------------------------------------------------------------------------
# Figures (from results.json only).
# ---------------------------------------------------------------------------

DPI = 100
_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # a command-line tool: never a screen
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    # no "Software" metadata: the PNG bytes depend only on the data and the layout
    fig.savefig(path, dpi=DPI, metadata={"Software": None})
    fig.clf()


def plot_axis(results: Mapping[str, Any], name: str, path: Path) -> None:
    """One numeric axis: RMS z_d (mean, worst), settled max abs(z)/kb, events, n_comm and completion
    against the value, one colour per leader; stress values shaded, failures marked x."""
    plt = _pyplot()
    axis = results["meta"]["axes"][name]
    fig, axes = plt.subplots(2, 3, figsize=(14, 7.5))
    panels = (("rms_zd", "RMS z_d [m]"), ("settled_zd_ratio", "settled max abs(z_d)/kb_d (worst)"),
              ("settled_zphi_ratio", "settled max abs(z_phi)/kb_phi (worst)"), ("events", "actuator events"),
              ("n_comm", "n_comm (messages sent)"), ("completed", "seeds complete (fraction)"))
    for j, leader in enumerate(results["meta"]["leaders"]):
        rows = results["points"][name][leader]
        x = [r["value"] for r in rows]
        color = _COLORS[j % len(_COLORS)]
        for ax, (key, _) in zip(axes.flat, panels, strict=True):
            if key == "completed":
                ax.plot(x, [r["completed"] / r["n"] for r in rows], "o-", color=color, label=leader)
                continue
            worst_only = key.startswith("settled")
            if not worst_only:
                ax.plot(x, [r["mean"][key] for r in rows], "o-", color=color, label=f"{leader} mean")
            ax.plot(x, [r["worst"][key] for r in rows], "s--" if not worst_only else "o-", color=color, ms=4,
                    label=f"{leader} worst")
            bad = [(r["value"], r["worst"][key]) for r in rows
                   if r["completed"] < r["n"] and r["worst"][key] is not None]
            if bad:
                ax.plot(*zip(*bad, strict=True), "x", color="k", ms=9, mew=2)
    stress = [r["value"] for r in results["points"][name][results["meta"]["leaders"][0]] if r["stress"]]
    for ax, (key, title) in zip(axes.flat, panels, strict=True):
        if axis["linthresh"] is not None:
            ax.set_xscale("symlog", linthresh=axis["linthresh"])
        if stress:
            ax.axvspan(min(stress), max(stress), color="0.9", zorder=0)
        if key.startswith("settled"):
            ax.axhline(1.0, color="k", lw=0.8, ls=":")
        ax.set_title(title, fontsize=10)
        ax.set_xlabel(f"{axis['title']} [{axis['unit']}]" if axis["unit"] else axis["title"])
        ax.grid(alpha=0.3)
    axes.flat[0].legend(fontsize=7)
    fig.suptitle(f"{name}: {axis['title']} (grey: stress values, x: a seed ended early)")
    _save(fig, path)
    plt.close(fig)


def plot_age(results: Mapping[str, Any], path: Path) -> None:
    """Follower 1's RMS z_d against the mean age of the parent state it holds, measured and as the
    feed-forward model predicts, for the channel axes (paper leader)."""
    plt = _pyplot()
    ff = results["checks"]["feedforward"]
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    for j, axis in enumerate(sorted({p["axis"] for p in ff["points"]})):
        pts = [p for p in ff["points"] if p["axis"] == axis]
        color = _COLORS[j % len(_COLORS)]
        ages = [max(p["mean_age_ms"], 1e-3) for p in pts]
        ax.plot(ages, [p["measured_rms_zd1"] for p in pts], "o", color=color, label=f"{axis}: measured")
        ax.plot(ages, [p["predicted_rms_zd1"] for p in pts], "+", color=color, ms=12, mew=1.5,
                label=f"{axis}: first-order model")
    ax.axhline(ff["ideal_rms_zd1"], color="k", lw=0.8, ls=":", label="ideal channel")
    ax.set_xscale("log")
    ax.set_xlabel("mean age of the held parent state [ms]")
    ax.set_ylabel("RMS z_d of follower 1 [m]")
    ax.set_title("the channel as a feed-forward error (paper leader, first seed)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    _save(fig, path)
    plt.close(fig)


def plot_noise_trigger(results: Mapping[str, Any], path: Path) -> None:
    """Left: the command's one-sample jitter per channel against the noise scale, with the median
    trigger thresholds. Right: events measured and as :func:`predicted_events` gives them."""
    plt = _pyplot()
    nt = results["checks"]["noise_trigger"]
    pts = [p for p in nt["points"] if p["value"] > 0 and p["jitter_v"] is not None]
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4.6))
    x = [p["value"] for p in pts]
    for j, ch in enumerate(("v", "omega")):
        color = _COLORS[j]
        left.plot(x, [p[f"jitter_{ch}"] for p in pts], "o-", color=color, label=f"std of one-sample change of w_{ch}")
        left.plot(x, [p[f"threshold_{ch}"] for p in pts], "--", color=color, label=f"median threshold, tau_{ch}")
        right.plot(x, [p[f"events_{ch}"] for p in pts], "o-", color=color, label=f"tau_{ch}: measured")
        right.plot(x, [p[f"predicted_events_{ch}"] for p in pts], "+", color=color, ms=12, mew=1.5,
                   label=f"tau_{ch}: jitter model")
    right.axhline(nt["samples"], color="k", lw=0.8, ls=":", label="one event per sample")
    left.set_yscale("log")
    for ax in (left, right):
        ax.set_xscale("log")
        ax.set_xlabel("sensing noise, x noisy_sensing")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    left.set_ylabel("N m")
    right.set_ylabel("events (team)")
    left.set_title("command jitter against the trigger threshold")
    right.set_title(f"actuator events ({nt['leader']} leader, first seed)")
    _save(fig, path)
    plt.close(fig)


FIGURES: dict[str, Callable[[Mapping[str, Any]], list[tuple[str, Callable[[Path], None]]]]] = {
    "axes": lambda res: [(f"fig_{name}.png", lambda p, n=name: plot_axis(res, n, p))
                         for name in res["points"] if res["meta"]["axes"][name]["numeric"]],
    "age": lambda res: [("fig_age.png", lambda p: plot_age(res, p))] if res["checks"].get("feedforward") else [],
    "noise_trigger": lambda res: ([("fig_noise_trigger.png", lambda p: plot_noise_trigger(res, p))]
                                  if res["checks"].get("noise_trigger") else []),
}
"""Figure groups -> the ``(file name, draw)`` pairs they give for a results document."""


def figure_plan(results: Mapping[str, Any]) -> list[tuple[str, Callable[[Path], None]]]:
    return [item for group in FIGURES.values() for item in group(results)]


def write_outputs(results: Mapping[str, Any], out: Path, figures: bool = True) -> list[Path]:
    """Write ``results.json``, the figures and ``README.md`` (rendered from the file just written)."""
    out.mkdir(parents=True, exist_ok=True)
    doc = dict(results)
    plan = figure_plan(doc) if figures else []
    doc["figures"] = [name for name, _ in plan]
    path = out / "results.json"
    path.write_text(json.dumps(_plain(doc), indent=1, allow_nan=False) + "\n", encoding="utf-8")
    loaded = json.loads(path.read_text(encoding="utf-8"))
    written = [path]
    for name, draw in figure_plan(loaded) if figures else []:
        draw(out / name)
        written.append(out / name)
    (out / "README.md").write_text(render_report(loaded), encoding="utf-8")
    return [*written, out / "README.md"]


# ---------------------------------------------------------------------------
# Command line.
# ---------------------------------------------------------------------------


def _names(text: str) -> tuple[str, ...]:
    return tuple(s.strip() for s in text.split(",") if s.strip())


def _grid(specs: Sequence[str]) -> dict[str, tuple[Any, ...]]:
    grid: dict[str, tuple[Any, ...]] = {}
    for spec in specs:
        name, sep, values = spec.partition("=")
        name = name.strip()
        if not sep or name not in AXES:
            raise ValueError(f"--grid {spec!r}: expected AXIS=v1,v2,... with AXIS one of {list(AXES)}")
        if name in grid:
            raise ValueError(f"--grid names axis {name!r} twice")
        grid[name] = tuple(AXES[name].parse(v) for v in _names(values)) or ()
        if not grid[name]:
            raise ValueError(f"--grid {spec!r}: no values")
    return grid


def parse_args(argv: Sequence[str] | None = None) -> tuple[StudyConfig, Path, bool]:
    p = argparse.ArgumentParser(prog="python -m baselines.robustness", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, type=Path, help="output folder (results.json, README.md, figures)")
    p.add_argument("--axes", default=",".join(AXES), help=f"comma-separated axes, of {', '.join(AXES)}")
    p.add_argument("--leaders", default="paper,circle,figure_eight", help="comma-separated leader names")
    p.add_argument("--seeds", type=int, default=5, help="seeds per point (1..100)")
    p.add_argument("--first-seed", type=int, default=100_000, help="first seed (the evaluation suite's start)")
    p.add_argument("--episode-seconds", type=float, default=20.0, help="episode horizon [s]")
    p.add_argument("--grid", action="append", default=[], metavar="AXIS=v1,v2",
                   help="replace an axis's values (and stress values); repeatable")
    p.add_argument("--no-stress", action="store_true", help="skip the stress values beyond the issue's ranges")
    p.add_argument("--no-figures", action="store_true", help="write results.json and README.md only")
    args = p.parse_args(argv)
    try:
        config = StudyConfig(axes=_names(args.axes), leaders=_names(args.leaders), n_seeds=args.seeds,
                             first_seed=args.first_seed, episode_seconds=args.episode_seconds,
                             stress=not args.no_stress, grid=_grid(args.grid))
    except ValueError as e:
        p.error(str(e))
    return config, args.out, not args.no_figures


def main(argv: Sequence[str] | None = None) -> int:
    config, out, figures = parse_args(argv)
    t0 = time.perf_counter()
    print(f"robustness study: axes {list(config.axes)}, leaders {list(config.leaders)}, seeds "
          f"{config.seeds[0]}..{config.seeds[-1]} (kernels compile on first use)", flush=True)
    results = run_study(config, echo=lambda s: print(s, flush=True))
    for path in write_outputs(results, out, figures):
        print(f"wrote {path}", flush=True)
    print(f"done in {time.perf_counter() - t0:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
