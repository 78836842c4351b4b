"""The classical front on the error-events plane, and every policy held against it.

A policy is not judged against single named baselines but against the best that classical control
reaches at the policy's own event count. On one scenario, the classical points are every classical
family of the evaluation at every swept trigger threshold, plus the named classical policies
(``meta["front"]["points"]``, written by :func:`training.evaluation.suite.evaluate_main`). Each point
is the mean over the front's seeds of its episodes' trigger events (x) and RMS z_d (y).

**The front** (:func:`lower_front`) is the lower convex hull of those points, from the point with
the fewest events down to the point of lowest error, and flat beyond it (more events are never
needed to reach that error). Convex, not a staircase: running classical controller A on a share
``1 - w`` of the episodes and B on the rest sends ``(1 - w) e_A + w e_B`` events and errs
``(1 - w) y_A + w y_B`` on average, so every point of the hull's segments is reachable by classical
control, and a policy above it is beaten at its own event count.

**A comparison** (:func:`compare`) places the policy's mean events ``e`` on the front: the mixture
of the two hull vertices A, B around ``e`` with weight ``w``. On each of the front's seeds ``s``
the front's error is ``(1 - w) y_A(s) + w y_B(s)`` and the gap is the policy's error minus it: the
mean gap and its 95% t-interval are paired over seeds (every policy runs the same seeds). The
same mixture gives the front's RMS z_phi at ``e``. Verdicts, means deciding and the interval
grading as in the dominance tables:

- ``below``: a lower error than the front at the policy's events (the policy is on the front's
  better side: no classical point or mixture beats it);
- ``on``: the same error (a classical vertex compared with itself);
- ``above``: a higher error: the front (a swept point, or a mixture of two) dominates it;
- ``beyond``: fewer events than the front's coarsest point: not judged (the λ sweep did not reach
  that far, :data:`training.evaluation.sweeps.LAMBDA_EXTENSION`).

A policy must also not pay in another metric: ``zphi_ok`` (its mean RMS z_phi no higher than the
front's at ``e``) and ``torque_ok`` (its ``peak_wheel_tau``, a bound of its commanded wheel torques,
within its ``tau_max``; unknown, and not held against it, in a results file without the metric).

What the interval does not hold: the uncertainty of the front itself (which points are its vertices,
and the weight ``w``, are taken from the front's means as if exact). The front is the lower envelope
of many noisy means, so on a randomised scenario with few seeds it sits a little below the
classical controllers' true front: the comparison leans against the policy there.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..stats import mean_ci95

__all__ = ["FALLBACK_CLASSICAL", "VERDICTS", "Front", "FrontComparison", "FrontPoint", "Mixture", "build_front",
           "compare", "compare_all", "episode_table", "front_members", "front_seeds", "lower_front", "standing",
           "unspanned", "unspanned_families"]

FALLBACK_CLASSICAL = ("expert", "expert_continuous", "computed_torque", "computed_torque_ff", "paper_tuned")
"""The classical policies of a results file written before ``meta["front"]`` existed (the named
baselines and the expert's lambda sweep)."""

VERDICTS = ("below", "on", "above", "beyond")
"""A policy against the front (module docstring)."""

Table = Mapping[tuple[str, str], Mapping[int, Mapping[str, float]]]
"""(policy, scenario) -> seed -> that episode's team metrics."""


@dataclass(frozen=True)
class FrontPoint:
    """One classical point of a scenario: means over the front's seeds."""

    policy: str
    events: float
    rms_zd: float


@dataclass(frozen=True)
class Mixture:
    """The front at an event count: vertex ``low`` on a share ``1 - weight`` of the episodes, vertex
    ``high`` (more events) on the rest; ``low is high`` beyond the front's last vertex."""

    low: FrontPoint
    high: FrontPoint
    weight: float

    def of(self, low: Any, high: Any) -> Any:
        """The mixture of a value of ``low`` and one of ``high`` (numbers, or per-seed arrays)."""
        return (1.0 - self.weight) * low + self.weight * high

    def names(self) -> str:
        """``a`` or ``a + b (w = 0.30)``: which classical points make the front here."""
        if self.low is self.high or self.weight == 0.0:
            return self.low.policy
        if self.weight == 1.0:
            return self.high.policy
        return f"{self.low.policy} + {self.high.policy} (w = {self.weight:.2f})"


@dataclass(frozen=True)
class Front:
    """The classical front of one scenario (module docstring)."""

    scenario: str
    seeds: tuple[int, ...]
    """The seeds whose episodes every classical point has; every comparison is over them."""
    points: tuple[FrontPoint, ...]
    """Every classical point."""
    vertices: tuple[FrontPoint, ...]
    """The lower convex hull, by increasing events, from the fewest events to the lowest error."""

    def at(self, events: float) -> Mixture | None:
        """The front at ``events`` (``None`` below the coarsest vertex: outside its span)."""
        first, last = self.vertices[0], self.vertices[-1]
        if not math.isfinite(events) or events < first.events:
            return None
        if events >= last.events:
            return Mixture(last, last, 0.0)
        for a, b in zip(self.vertices, self.vertices[1:], strict=False):
            if a.events <= events <= b.events:
                return Mixture(a, b, (events - a.events) / (b.events - a.events))
        raise AssertionError("a front's vertices cover [first, last]")  # pragma: no cover

    def rms_zd_at(self, events: float) -> float:
        """The front's mean RMS z_d at ``events`` (NaN outside its span)."""
        mix = self.at(events)
        return math.nan if mix is None else mix.of(mix.low.rms_zd, mix.high.rms_zd)


def lower_front(points: Iterable[FrontPoint]) -> tuple[FrontPoint, ...]:
    """The lower convex hull of ``points`` on the (events, RMS z_d) plane, from the point with the
    fewest events (the lower error among ties) to the point of lowest error (the fewer events among
    ties), by increasing events. Refused when a point is not finite."""
    pts = sorted(points, key=lambda p: (p.events, p.rms_zd))
    if not pts:
        raise ValueError("a front needs at least one classical point")
    bad = [p.policy for p in pts if not (math.isfinite(p.events) and math.isfinite(p.rms_zd))]
    if bad:
        raise ValueError(f"classical point(s) {bad} have no finite mean events and RMS z_d")
    hull: list[FrontPoint] = []
    for p in pts:
        if hull and p.events == hull[-1].events:
            continue  # the same events, a higher (or equal) error: never on the lower hull
        while len(hull) >= 2 and _cross(hull[-2], hull[-1], p) <= 0.0:
            hull.pop()
        hull.append(p)
    best = min(range(len(hull)), key=lambda k: (hull[k].rms_zd, hull[k].events))
    return tuple(hull[:best + 1])


def _cross(o: FrontPoint, a: FrontPoint, b: FrontPoint) -> float:
    # > 0: o -> a -> b turns left (a lies below the chord o-b, so it stays on the lower hull)
    return (a.events - o.events) * (b.rms_zd - o.rms_zd) - (a.rms_zd - o.rms_zd) * (b.events - o.events)


def episode_table(episodes: Iterable[Mapping[str, Any]]) -> dict[tuple[str, str], dict[int, Mapping[str, float]]]:
    """``(policy, scenario) -> seed -> team metrics`` of a results file's ``episodes``."""
    table: dict[tuple[str, str], dict[int, Mapping[str, float]]] = {}
    for e in episodes:
        table.setdefault((e["policy"], e["scenario"]), {})[int(e["seed"])] = e["team"]
    return table


def front_members(meta: Mapping[str, Any]) -> list[str]:
    """The classical points of an evaluation: ``meta["front"]["points"]``, or, for a results file
    written before it, the named baselines and the expert's lambda sweep."""
    if "front" in meta:
        return list(meta["front"]["points"])
    sweep = meta.get("sweeps", {}).get("expert", {}).get("points", {})
    return [p for p in meta["policies"] if p in FALLBACK_CLASSICAL or p in sweep]


def front_seeds(meta: Mapping[str, Any]) -> list[int]:
    """The seeds of the front: those of its sweeps (the first of the evaluation's), or all."""
    if "front" in meta:
        return list(meta["front"]["seeds"])
    return list(meta.get("sweeps", {}).get("expert", {}).get("seeds", meta["seeds"]))


def build_front(table: Table, classical: Sequence[str], scenario: str, seeds: Sequence[int]) -> Front | None:
    """The front of ``scenario`` from the ``classical`` points that ran on it (``None`` when none
    did). Every point must have an episode on every one of ``seeds``: a point whose means are over
    other episodes than another's is not comparable, so it is refused, naming it."""
    members = [c for c in classical if (c, scenario) in table]
    if not members:
        return None
    points = []
    for c in members:
        runs = table[(c, scenario)]
        missing = [s for s in seeds if s not in runs]
        if missing:
            raise ValueError(f"classical point {c!r} has no episode of seed(s) {missing[:5]} on {scenario!r}; "
                             "the front's points must share its seeds")
        points.append(FrontPoint(c, float(np.mean([runs[s]["events"] for s in seeds])),
                                 float(np.mean([runs[s]["rms_zd"] for s in seeds]))))
    return Front(scenario, tuple(seeds), tuple(points), lower_front(points))


@dataclass(frozen=True)
class FrontComparison:
    """One policy against one scenario's front, over the front's seeds (module docstring)."""

    policy: str
    scenario: str
    n_seeds: int
    events: float
    """The policy's mean trigger events."""
    rms_zd: float
    """The policy's mean RMS z_d [m]."""
    mixture: Mixture | None
    """The front at ``events`` (``None``: beyond its span)."""
    front_rms_zd: float
    gap: float
    """Mean of the paired per-seed gaps, policy minus front, RMS z_d [m] (NaN beyond the span)."""
    gap_ci: float
    """95% half-width of ``gap`` (0 on a deterministic scenario, NaN with one seed)."""
    rms_zphi: float
    front_rms_zphi: float
    zphi_gap: float
    zphi_gap_ci: float
    peak_wheel_tau: float
    """The largest commanded wheel torque bound of the episodes [N m] (``peak_wheel_tau``)."""
    tau_max: float
    """The policy's wheel torque limit [N m] (``inf``: none, the paper's setting)."""
    violations: float
    """Mean constraint violations per episode."""
    dominator: tuple[str, str, float] | None = None
    """A classical point or mixture of two, ``(A, B, w)`` (``w`` of B; ``A == B`` for a point), whose
    mean events, RMS z_d and RMS z_phi are all no higher than the policy's (:func:`dominating_mixture`),
    or ``None``: no such one (set by :func:`compare_all`)."""

    @property
    def pareto_dominated(self) -> bool:
        """Some classical point or mixture of two is no worse in events, RMS z_d and RMS z_phi at once
        (:attr:`dominator`): weaker than :attr:`not_dominated`'s test, which holds the policy's z_phi
        to the z_d-best mixture's at its events, and stronger than the plane's."""
        return self.dominator is not None

    @property
    def verdict(self) -> str:
        """One of :data:`VERDICTS`: means decide."""
        if self.mixture is None:
            return "beyond"
        return "below" if self.gap < 0.0 else "above" if self.gap > 0.0 else "on"

    @property
    def clear(self) -> bool:
        """The gap's 95% interval excludes 0 (never with an unknown interval or beyond the span)."""
        return math.isfinite(self.gap_ci) and abs(self.gap) > self.gap_ci

    @property
    def zphi_ok(self) -> bool:
        """Its mean RMS z_phi is no higher than the front's at its events."""
        return self.mixture is not None and self.zphi_gap <= 0.0

    @property
    def torque_ok(self) -> bool:
        """Its ``peak_wheel_tau`` is within its limit (true when the results file has no peak)."""
        return not self.peak_wheel_tau > self.tau_max

    @property
    def not_dominated(self) -> bool:
        """On or below the front, no worse in z_phi, within its torque limit and without violations:
        no classical point (nor mixture of two) does better at its event count without paying."""
        return self.verdict in ("below", "on") and self.zphi_ok and self.torque_ok and self.violations == 0

    @property
    def label(self) -> str:
        """``below (clear)``, ``above``, ``below, but pays (z_phi)``, ``beyond its span``."""
        if self.verdict == "beyond":
            return "beyond its span"
        text = self.verdict if self.verdict == "on" else f"{self.verdict}{' (clear)' if self.clear else ''}"
        if self.not_dominated or self.verdict == "above":
            return text
        pays = [w for w, bad in (("z_phi", not self.zphi_ok), ("torque", not self.torque_ok),
                                 ("violations", self.violations != 0)) if bad]
        return f"{text}, but pays ({', '.join(pays)})"


def compare(table: Table, front: Front, policy: str, tau_max: float = math.inf) -> FrontComparison | None:
    """``policy`` against ``front`` over the front's seeds (``None`` when it did not run on the
    scenario); paired per seed (module docstring)."""
    runs = table.get((policy, front.scenario))
    if runs is None:
        return None
    missing = [s for s in front.seeds if s not in runs]
    if missing:
        raise ValueError(f"policy {policy!r} has no episode of seed(s) {missing[:5]} on {front.scenario!r}; it is "
                         "compared with the front over the front's seeds")
    seeds = list(front.seeds)

    def per_seed(name: str, metric: str) -> np.ndarray:
        return np.array([table[(name, front.scenario)][s][metric] for s in seeds], dtype=np.float64)

    events = float(per_seed(policy, "events").mean())
    mix = front.at(events)
    zd, zphi = per_seed(policy, "rms_zd"), per_seed(policy, "rms_zphi")
    if mix is None:
        front_zd = front_zphi = np.full(len(seeds), math.nan)
    else:
        front_zd = mix.of(per_seed(mix.low.policy, "rms_zd"), per_seed(mix.high.policy, "rms_zd"))
        front_zphi = mix.of(per_seed(mix.low.policy, "rms_zphi"), per_seed(mix.high.policy, "rms_zphi"))
    gap, gap_ci = _paired(zd - front_zd)
    zphi_gap, zphi_gap_ci = _paired(zphi - front_zphi)
    peak = per_seed(policy, "peak_wheel_tau") if "peak_wheel_tau" in runs[seeds[0]] else np.array([math.nan])
    return FrontComparison(policy, front.scenario, len(seeds), events, float(zd.mean()), mix, float(front_zd.mean()),
                           gap, gap_ci, float(zphi.mean()), float(front_zphi.mean()), zphi_gap, zphi_gap_ci,
                           float(peak.max()), float(tau_max), float(per_seed(policy, "violations").mean()))


def _paired(diff: np.ndarray) -> tuple[float, float]:
    if not np.all(np.isfinite(diff)):
        return math.nan, math.nan
    return mean_ci95(diff)


def standing(rows: Sequence[FrontComparison]) -> tuple[list[str], FrontComparison | None]:
    """Of one scenario's comparisons: the policies the front does not dominate, and the one nearest
    to (or furthest below) the front, by the gap relative to the front's error (``None`` when every
    policy lies beyond the front's span)."""
    winners = [c.policy for c in rows if c.not_dominated]
    judged = [c for c in rows if c.mixture is not None]
    return winners, min(judged, key=lambda c: c.gap / c.front_rms_zd) if judged else None


def compare_all(doc: Mapping[str, Any], policies: Sequence[str], scenarios: Sequence[str]
                ) -> dict[str, tuple[Front | None, list[FrontComparison]]]:
    """scenario -> (its front, each of ``policies`` against it) of an evaluation ``doc``; a policy's
    torque limit is ``meta["front"]["tau_max"][policy]`` (``None`` or absent: none)."""
    meta = doc["meta"]
    table = episode_table(doc["episodes"])
    limits = meta.get("front", {}).get("tau_max", {})
    classical, seeds = front_members(meta), front_seeds(meta)
    out = {}
    for scen in scenarios:
        front = build_front(table, classical, scen, seeds)
        rows = []
        if front is not None:
            for pol in policies:
                limit = limits.get(pol)
                row = compare(table, front, pol, math.inf if limit is None else float(limit))
                if row is not None:
                    found = dominating_mixture(table, [q.policy for q in front.points], row, seeds)
                    rows.append(replace(row, dominator=found))
        out[scen] = (front, rows)
    return out


def unspanned(table: Table, classical: Sequence[str], others: Sequence[str], scenarios: Sequence[str],
              seeds: Sequence[int]) -> dict[str, list[str]]:
    """scenario -> the policies of ``others`` whose mean events lie below the front's coarsest point
    there (only scenarios with such a policy): where the λ sweep must reach further."""
    out = {}
    for scen in scenarios:
        front = build_front(table, classical, scen, seeds)
        if front is None:
            continue
        low = []
        for pol in others:
            runs = table.get((pol, scen))
            if runs is None:
                continue
            mine = [runs[s]["events"] for s in seeds if s in runs]
            if mine and float(np.mean(mine)) < front.vertices[0].events:
                low.append(pol)
        if low:
            out[scen] = low
    return out


def unspanned_families(table: Table, family_points: Mapping[str, Sequence[str]], others: Sequence[str],
                       scenarios: Sequence[str], seeds: Sequence[int]) -> dict[str, list[str]]:
    """family -> the scenarios where a policy of ``others`` sends fewer mean events than the family's
    coarsest point that ran there (only families with such a scenario): where that family's own
    sweep must reach further, so that the front is not a long segment to a weaker family's point
    across events where a stronger family was never run."""
    def fewest(names: Sequence[str], scen: str) -> float:
        """The fewest mean events over ``seeds`` of ``names`` on ``scen`` (inf when none ran there)."""
        means = [float(np.mean(m)) for m in ([runs[s]["events"] for s in seeds if s in runs]
                                            for runs in (table.get((n, scen)) for n in names) if runs) if m]
        return min(means, default=math.inf)

    policies = {scen: fewest(others, scen) for scen in scenarios}
    out: dict[str, list[str]] = {}
    for family, points in family_points.items():
        short = [scen for scen in scenarios if policies[scen] < fewest(points, scen) < math.inf]
        if short:
            out[family] = short
    return out


DOMINANCE_METRICS = ("events", "rms_zd", "rms_zphi")
"""What a classical mixture must be no worse in to dominate a policy (:func:`dominating_mixture`)."""


def dominating_mixture(table: Table, classical: Sequence[str], row: FrontComparison, seeds: Sequence[int]
                       ) -> tuple[str, str, float] | None:
    """A classical point, or a mixture of two over episodes (weight ``w`` of the second), whose mean
    events, RMS z_d and RMS z_phi over ``seeds`` are each no higher than the policy's of ``row``, not
    all equal (the one with the lowest RMS z_d), or ``None``. Exact over points and pairs: every
    metric of a mixture is linear in ``w``, so each gives an interval of ``w`` and a pair dominates
    where the three intervals meet."""
    scen = row.scenario
    names = [c for c in classical if (c, scen) in table]
    if not names:
        return None
    means = np.array([[np.mean([table[(c, scen)][s][m] for s in seeds]) for m in DOMINANCE_METRICS] for c in names])
    policy = np.array([row.events, row.rms_zd, row.rms_zphi])
    best: tuple[float, tuple[str, str, float]] | None = None
    for i in range(len(names)):
        for j in range(i, len(names)):
            lo, hi = 0.0, 1.0 if j > i else 0.0
            a, b = means[i], means[j]
            for k in range(len(DOMINANCE_METRICS)):  # (1 - w) a_k + w b_k <= p_k
                slope, room = b[k] - a[k], policy[k] - a[k]
                if slope > 0.0:
                    hi = min(hi, room / slope)
                elif slope < 0.0:
                    lo = max(lo, room / slope)
                elif room < 0.0:
                    lo, hi = 1.0, 0.0
            if lo > hi:
                continue
            w = lo if b[1] >= a[1] else hi  # the lowest RMS z_d in the interval
            q = (1.0 - w) * a + w * b
            if np.all(q == policy):
                continue
            if best is None or q[1] < best[0]:
                best = (float(q[1]), (names[i], names[j], float(w)))
    return None if best is None else best[1]

