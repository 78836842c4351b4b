"""Evaluation report: markdown tables (mean +- 95% CI), the issue's target check, and plots.

Written by :func:`write_report` into the evaluation directory:

- ``report.md``: the target check of each learned policy (:func:`target_check`), the error-events
  plane with its dominance tables, per-scenario tables of every policy (the whole-episode RMS
  errors beside the steady state's, the settling time and the events after the transient), the
  named worlds and the held-out procedural set in separate sections, and the figures;
- ``fig_errors_<scenario>.png``: z_d and z_phi of every follower over time (first seed),
  expert vs the learned policies;
- ``fig_triggers_<scenario>.png``: cumulative trigger events over time;
- ``fig_trajectories_<scenario>.png``: leader and follower paths, expert vs learned;
- ``fig_pareto_<scenario>.png``: every policy on the error-events plane (x: trigger events, y: RMS
  z_d; each sweep -- the expert's lambda, a learned trigger's fixed exponents -- as a line), beside
  the dominance table of :func:`dominance`;
- ``fig_training_<run>.png``: training curves (monitor returns, periodic evaluation).

Dominance on the error-events plane (:func:`dominance`): policy A dominates B on a scenario when
A's *mean* RMS z_d and *mean* trigger events are both strictly lower than B's. A tie in either
(equal means: the same episodes, as a zero residual and its expert give) is no dominance. The
95% intervals do not decide dominance; they grade it: a dominance is *clear* when in both metrics
the gap between the means exceeds the sum of the two half-widths (the intervals are disjoint),
otherwise the table marks it as within the intervals. With one seed there is no interval, and no
dominance is clear. Every policy runs on the same seeds, so a paired test would be sharper than
disjoint intervals: "clear" is conservative.
"""

from __future__ import annotations

import csv
import math
import warnings
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..runs import EVALUATIONS_FILE
from .front import Front, FrontComparison, compare_all, front_members, standing

__all__ = ["PARETO_AXES", "TABLE_METRICS", "Dominance", "ParetoPoint", "all_scenarios",
           "cost_check", "dominance", "pareto_points", "target_check", "trigger_usage", "write_report"]

# (metric, column title, format): the whole-episode figures, each steady-state one beside it
TABLE_METRICS = (
    ("return", "return", "{:.2f}"),
    ("rms_zd", "RMS z_d [m]", "{:.4f}"),
    ("rms_zd_ss", "RMS z_d, t ≥ 2 s [m]", "{:.4f}"),
    ("rms_zphi", "RMS z_phi [rad]", "{:.4f}"),
    ("rms_zphi_ss", "RMS z_phi, t ≥ 2 s [rad]", "{:.4f}"),
    ("events", "trigger events", "{:.0f}"),
    ("events_ss", "events, t ≥ 2 s", "{:.0f}"),
    ("settling_s", "settling [s]", "{:.2f}"),
    ("violations", "violations", "{:.2f}"),
    ("cost_per_follower", "cost / follower", "{:.2f}"),
    ("max_zd_ratio", "max \\|z_d\\|/kb_d", "{:.3f}"),
    ("energy", "energy [N²m²s]", "{:.3g}"),
)
RMS_TARGET = 0.40  # issue 11: RMS z_d (whole episode and steady state) at least 40% below the expert's
PARETO_AXES = ("events", "rms_zd")
"""The error-events plane: x = trigger events (both channels, all followers), y = RMS z_d [m]."""


def _fmt(mean: float, ci: float, fmt: str) -> str:
    if not math.isfinite(mean):
        return "-"
    if not math.isfinite(ci):
        return fmt.format(mean)
    return f"{fmt.format(mean)} ± {fmt.format(ci)}"


def _index(summary: Sequence[Mapping[str, Any]]) -> dict[tuple[str, str, str], Mapping[str, Any]]:
    return {(r["policy"], r["scenario"], r["metric"]): r for r in summary}


def all_scenarios(meta: Mapping[str, Any]) -> list[str]:
    """The scenarios of an evaluation: the named worlds, then the held-out sets (``meta["held_out"]``)."""
    return [*meta["scenarios"], *meta.get("held_out", {})]


def target_check(doc: Mapping[str, Any], learned: str, expert: str = "expert") -> list[dict[str, Any]]:
    """Per scenario (named and held out), the targets of issue 11 for ``learned`` against ``expert``.

    Residual targets: RMS z_d of the whole episode and of the steady state both at least 40% below
    the expert's (``rms_ok``, ``rms_ss_ok``), no more trigger events (``events_ok``), zero violations,
    a higher return, and not dominated by the classical front (``classical_ok``: on or below it at
    its own events, no worse in RMS z_phi, within its torque limit, :mod:`training.reports.front`;
    ``front`` is the comparison, ``None`` where no front ran or it lies beyond the front's span,
    which is no pass). Trigger target: ``dominates_expert``, strictly lower mean RMS z_d and strictly
    fewer mean events. ``all_ok`` is the residual targets together.
    """
    idx = _index(doc["summary"])
    meta = doc["meta"]
    fronts = compare_all(doc, [learned], all_scenarios(meta))
    rows = []
    for scen in all_scenarios(meta):
        if (learned, scen, "rms_zd") not in idx or (expert, scen, "rms_zd") not in idx:
            continue

        def m(pol, metric, scen=scen):
            row = idx.get((pol, scen, metric))
            return math.nan if row is None else row["mean"]

        cmp = next(iter(fronts[scen][1]), None)
        row = {
            "scenario": scen,
            "held_out": scen in meta.get("held_out", {}),
            "rms_zd_reduction": 1.0 - m(learned, "rms_zd") / m(expert, "rms_zd"),
            "rms_zd_ss_reduction": 1.0 - m(learned, "rms_zd_ss") / m(expert, "rms_zd_ss"),
            "events_ratio": m(learned, "events") / m(expert, "events"),
            "return_gain": m(learned, "return") - m(expert, "return"),
            "front": cmp,
        }
        row.update({
            "rms_ok": row["rms_zd_reduction"] >= RMS_TARGET,
            "rms_ss_ok": row["rms_zd_ss_reduction"] >= RMS_TARGET,
            "events_ok": m(learned, "events") <= m(expert, "events"),
            "violations_ok": m(learned, "violations") == 0,
            "return_ok": m(learned, "return") > m(expert, "return"),
            "classical_ok": cmp is not None and cmp.not_dominated,
            "dominates_expert": (m(learned, "rms_zd") < m(expert, "rms_zd")
                                 and m(learned, "events") < m(expert, "events")),
        })
        row["all_ok"] = all(row[k] for k in ("rms_ok", "rms_ss_ok", "events_ok", "violations_ok", "return_ok",
                                             "classical_ok"))
        rows.append(row)
    return rows


def cost_check(doc: Mapping[str, Any], policy: str, expert: str = "expert") -> list[dict[str, Any]]:
    """Per scenario, a PPO-Lagrangian ``policy``'s mean episode cost per follower against its limit
    (``doc["meta"]["cost_limits"]``) and its RMS z_d against ``expert``'s (NaN without the expert).

    ``cost_ok`` is the mean within the limit; ``cost_ci_ok`` also its 95% interval's upper end, so a
    mean just under the limit over a few seeds is told apart from one that holds on every episode.
    """
    limit = doc["meta"].get("cost_limits", {}).get(policy)
    if limit is None:
        raise ValueError(f"policy {policy!r} has no cost limit in the evaluation (not a PPO-Lagrangian model)")
    idx = _index(doc["summary"])
    rows = []
    for scen in all_scenarios(doc["meta"]):
        cost = idx.get((policy, scen, "cost_per_follower"))
        if cost is None:
            continue
        mine, ref = idx.get((policy, scen, "rms_zd")), idx.get((expert, scen, "rms_zd"))
        ci = cost["ci95"] if math.isfinite(cost["ci95"]) else 0.0
        rows.append({"scenario": scen, "cost": cost["mean"], "cost_ci95": cost["ci95"], "limit": limit,
                     "cost_ok": cost["mean"] <= limit, "cost_ci_ok": cost["mean"] + ci <= limit,
                     "rms_zd": mine["mean"] if mine else math.nan,
                     "rms_zd_vs_expert": (mine["mean"] / ref["mean"] - 1.0) if mine and ref else math.nan})
    return rows


def _cost_section(doc: Mapping[str, Any]) -> list[str]:
    limits = doc["meta"].get("cost_limits", {})
    if not limits:
        return []
    yes = {True: "yes", False: "**no**"}
    lines = ["## Cost limit check (PPO-Lagrangian)", "",
             "A PPO-Lagrangian policy's mean episode safety cost per follower (`cost_per_follower`: the steps past "
             "`cost_margin` of the barrier bounds, plus the steps in contact, plus 1 per violation, `nmr_env.cost`) "
             "against the `cost_limit` it "
             "was trained with, and its RMS z_d against the expert's, on every scenario.", "",
             "| policy | scenario | cost per follower | limit | within (mean) | within (95% upper) | RMS z_d [m] "
             "| RMS z_d vs expert |", "|---|---|---|---|---|---|---|---|"]
    verdicts = []
    for pol in limits:
        rows = cost_check(doc, pol)
        for r in rows:
            lines.append(f"| `{pol}` | {r['scenario']} | {_fmt(r['cost'], r['cost_ci95'], '{:.2f}')} | "
                         f"{r['limit']:g} | {yes[r['cost_ok']]} | {yes[r['cost_ci_ok']]} | {r['rms_zd']:.4f} | "
                         f"{_pct(r['rms_zd_vs_expert'])} |")
        missed = [r["scenario"] for r in rows if not r["cost_ok"]]
        verdicts.append(f"- `{pol}`: within its cost limit on {len(rows) - len(missed)} of {len(rows)} scenarios"
                        + (f" (not on {', '.join(missed)})" if missed else "") + ".")
    return lines + [""] + verdicts + [""]


TRIGGER_BOUND = 0.9
"""A trigger action at or above this (at or below its negative) counts as at the upper (lower) bound:
the top (bottom) 5% of the action's range [-1, 1], whatever exponent range the env maps it onto
(``EnvConfig.trigger_exponents``)."""


def trigger_usage(results: Sequence[Any], skip: Sequence[str] = ()) -> list[dict[str, Any]]:
    """For each (policy, scenario) whose traced episode (the first seed) has the trigger actions in
    its actions (``trigger_action``), the share of agent steps with each channel's action at the
    upper bound (>= :data:`TRIGGER_BOUND`, after the env's clip to [-1, 1]), at the lower bound
    (<= its negative), and its mean; policies in ``skip`` (the fixed-exponent sweep points) are
    left out."""
    rows = []
    for r in results:
        trace = getattr(r, "trace", None)
        if r.policy in skip or trace is None or np.asarray(trace.get("action")).ndim != 3:
            continue
        action = np.clip(np.asarray(trace["action"]), -1.0, 1.0)
        if action.shape[-1] != 4:
            continue
        exps = action[..., 2:].reshape(-1, 2)
        rows.append({"policy": r.policy, "scenario": r.scenario, "seed": r.seed,
                     "at_bound": tuple(float(x) for x in (exps >= TRIGGER_BOUND).mean(0)),
                     "at_lower": tuple(float(x) for x in (exps <= -TRIGGER_BOUND).mean(0)),
                     "mean": tuple(float(x) for x in exps.mean(0))})
    return rows


def _trigger_section(results: Sequence[Any] | None, meta: Mapping[str, Any]) -> list[str]:
    rows = trigger_usage(results or [], skip=sorted(_swept(meta)))
    if not rows:
        return []
    lines = ["## The learned trigger's actions", "",
             f"Share of agent steps whose trigger action (in [-1, 1], mapped onto the policy's exponent range "
             f"`trigger_exponents`, its config; -1..1 by default) is at the upper bound (≥ "
             f"{TRIGGER_BOUND:g}: the coarsest thresholds it may choose) or at the lower one (≤ −{TRIGGER_BOUND:g}), "
             "and the mean action, per channel (v, ω), in the traced episode (the first seed) of each policy that "
             "chooses its trigger.", "",
             "| policy | scenario | at upper bound, v | at upper bound, ω | at lower bound, v | at lower bound, ω "
             "| mean action, v | mean action, ω |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| `{r['policy']}` | {r['scenario']} | {100 * r['at_bound'][0]:.1f}% | "
                     f"{100 * r['at_bound'][1]:.1f}% | {100 * r['at_lower'][0]:.1f}% | {100 * r['at_lower'][1]:.1f}% | "
                     f"{r['mean'][0]:+.3f} | {r['mean'][1]:+.3f} |")
    return lines + [""]


def _target_section(doc: Mapping[str, Any], learned: Sequence[str]) -> list[str]:
    yes = {True: "yes", False: "**no**"}
    lines = ["## Target check (issue 11)", "",
             "Against `expert`, per scenario, the held-out procedural set last. Residual targets: RMS z_d at least "
             "40% lower over the whole episode and in the steady state (t ≥ 2 s), no more trigger events, zero "
             "violations, a higher return, and not dominated by the classical front (on or below it at its own "
             "events, no worse in RMS z_phi, within its torque limit: the next section). Trigger target: dominates "
             "the expert (strictly lower mean RMS z_d and strictly fewer mean events).", "",
             "| policy | scenario | RMS z_d vs expert | steady RMS z_d vs expert | events vs expert | zero violations "
             "| return − expert | vs the classical front | residual targets | dominates expert |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    verdicts = []
    for pol in learned:
        rows = target_check(doc, pol)
        for r in rows:
            by = _verdict(r["front"])
            lines.append(f"| `{pol}` | {r['scenario']} | {_pct(-r['rms_zd_reduction'])} | "
                         f"{_pct(-r['rms_zd_ss_reduction'])} | {_pct(r['events_ratio'] - 1)} | "
                         f"{yes[r['violations_ok']]} | {r['return_gain']:+.1f} | {by} | {yes[r['all_ok']]} | "
                         f"{yes[r['dominates_expert']]} |")
        if rows:
            missed = [r["scenario"] for r in rows if not r["all_ok"]]
            under = [r["scenario"] for r in rows if not r["dominates_expert"]]
            verdicts.append(f"- `{pol}`: residual targets met on {len(rows) - len(missed)} of {len(rows)} scenarios"
                            + (f" (not on {', '.join(missed)})" if missed else "")
                            + f"; dominates the expert on {len(rows) - len(under)} of {len(rows)}"
                            + (f" (not on {', '.join(under)})" if under else "") + ".")
    return lines + [""] + verdicts + [""]


def _signed(mean: float, ci: float) -> str:
    """``+0.00814 ± 0.00120``: a signed gap and its half-width (``-`` when unknown)."""
    if not math.isfinite(mean):
        return "-"
    text = f"{mean:+.5f}".replace("-", "−")
    return text if not math.isfinite(ci) else f"{text} ± {ci:.5f}"


def _verdict(c: FrontComparison | None) -> str:
    return "-" if c is None else c.label

def _front_section(doc: Mapping[str, Any], learned: Sequence[str]) -> list[str]:
    """Every learned policy against the classical front, per scenario, headline first."""
    meta = doc["meta"]
    front_meta = meta.get("front")
    if not learned or front_meta is None:
        return []
    scenarios = all_scenarios(meta)
    fronts = compare_all(doc, learned, scenarios)
    families = ", ".join(f"`{f}`" for f in front_meta["families"])
    extended = front_meta.get("extended", [])
    added = {e["lam"] for e in extended}
    lams = sorted({v for f in front_meta["families"] for v in meta.get("sweeps", {}).get(f, {}).get("points", {}
                                                                                                    ).values()} - added)
    lines = ["## Against the classical front", "",
             f"The classical front of each scenario: the lower convex hull, on the error-events plane, of every "
             f"classical point — the families {families} at λ = {', '.join(f'{v:g}' for v in lams)}"
             + (f" (extended, so that it spans the policies' events, {_extension_text(extended)})"
                if extended else "")
             + " and every other policy without a learned action — from its fewest events down to its lowest "
             "error (mixing two classical controllers over episodes reaches every point of a segment). "
             f"Means over the front's {len(front_meta['seeds'])} seeds (the first of the evaluation's "
             f"{len(meta['seeds'])}: the policies are compared over the same episodes). A policy is "
             "placed at its own mean events; `front` is the front's RMS z_d there (which points make it, and the "
             "mixture's weight), `gap` the policy's minus it, paired per seed with its 95% interval (± 0: a "
             "deterministic scenario). `below`: lower error than any classical point or mixture at its events; "
             "`above`: the front beats it; `(clear)`: the interval excludes 0; `beyond its span`: fewer events "
             "than the coarsest classical point (not judged). *Not dominated* also needs its RMS z_phi no higher "
             "than the front's at its events, its `peak_wheel_tau` (a bound of its commanded wheel torques: the two "
             "channels' peaks over 2, which may fall at different samples) within its τ_max (none: ∞, the paper's "
             "setting) and zero violations. `dominated by` is weaker and three-dimensional: a classical point or "
             "mixture of two whose mean events, RMS z_d and RMS z_phi are all no higher than the policy's (the one "
             "with the lowest RMS z_d; `-`: none), where *not dominated* holds the policy's z_phi to the z_d-best "
             "mixture's at its events. The markers of the figures below are means over all the evaluation's "
             "seeds, the front's line over its own.", ""]
    headline = []
    for scen in scenarios:
        front, rows = fronts[scen]
        if front is None:
            continue
        winners, best = standing(rows)
        if winners:
            headline.append(f"- **{scen}**: not dominated by the classical front: "
                            + ", ".join(f"`{w}` ({next(c.label for c in rows if c.policy == w)})" for w in winners)
                            + ".")
        elif best is not None:
            free = [c.policy for c in rows if c.mixture is not None and not c.pareto_dominated and c.violations == 0
                    and c.torque_ok]
            headline.append(f"- **{scen}**: no learned policy is on or below the classical front without paying; the "
                            f"nearest, `{best.policy}`, errs {_pct(best.gap / best.front_rms_zd)} against it at its "
                            f"{best.events:.0f} events ({best.label})"
                            + (f"; no classical point or mixture of two is as good in events, RMS z_d and RMS z_phi "
                               f"at once as {', '.join(f'`{p}`' for p in free)}" if free else "") + ".")
        else:
            headline.append(f"- **{scen}**: no learned policy lies within the front's span.")
    short = front_meta.get("unspanned") or {}
    if short:
        last = extended[-1] if extended else None
        reach = ("" if last is None else f" even at λ = {last['lam']:g}"
                 + ("" if last["lam2"] is None else f", λ2 = {last['lam2']:g} N m"))
        headline.append("- The front does not reach the events of "
                        + "; ".join(f"{', '.join(f'`{p}`' for p in pols)} on {scen}" for scen, pols in short.items())
                        + f"{reach}: not judged there.")
    for family, scens in (front_meta.get("unspanned_families") or {}).items():
        steps = [e for e in extended if e.get("family") == family]
        reach = "" if not steps else f" even at λ = {steps[-1]['lam']:g}" + (
            "" if steps[-1]["lam2"] is None else f", λ2 = {steps[-1]['lam2']:g} N m")
        headline.append(f"- `{family}`'s own curve does not reach the policies' fewest events on "
                        f"{', '.join(scens)}{reach}: the front there is made of the other families.")
    lines += headline + ["", "| scenario | policy | events | RMS z_d [m] | front [m] | made of | gap [m] | gap "
                         "| RMS z_phi − front [rad] | wheel torque bound [N m] | verdict | not dominated | "
                         "dominated by (events, z_d, z_phi) |",
                         "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    yes = {True: "yes", False: "**no**"}
    for scen in scenarios:
        for c in fronts[scen][1]:
            made = "-" if c.mixture is None else c.mixture.names()
            lines.append(f"| {scen} | `{c.policy}` | {c.events:.0f} | {c.rms_zd:.5f} | "
                         f"{_fmt(c.front_rms_zd, math.nan, '{:.5f}')} | {made} | "
                         f"{_signed(c.gap, c.gap_ci)} | {_pct(c.gap / c.front_rms_zd)} | "
                         f"{_signed(c.zphi_gap, c.zphi_gap_ci)} | {_fmt(c.peak_wheel_tau, math.nan, '{:.0f}')} | "
                         f"{_verdict(c)} | "
                         f"{yes[c.not_dominated]} | {_dominator(c.dominator)} |")
    return lines + [""]


def _dominator(found: tuple[str, str, float] | None) -> str:
    """A dominating classical point or mixture, ``A`` or ``A + B (w = ...)``, or ``-``."""
    if found is None:
        return "-"
    a, b, w = found
    return f"`{a}`" if a == b or w == 0.0 else f"`{b}`" if w == 1.0 else f"`{a}` + `{b}` (w = {w:.2f})"


def _extension_text(extended: Sequence[Mapping[str, Any]]) -> str:
    """``computed_torque_ff at λ = 0.6 (on paper, circle), λ = 0.8 (on paper); ...``: the thresholds an
    evaluation added to its front, per family (an entry without one, from results files before
    per-family extensions, added every family), each with the scenarios it ran on."""
    by_family: dict[str | None, list[Mapping[str, Any]]] = {}
    for e in extended:
        by_family.setdefault(e.get("family"), []).append(e)
    parts = []
    for family, steps in by_family.items():
        text = []
        for e in steps:
            at = f"λ = {e['lam']:g}" + ("" if e["lam2"] is None else f", λ2 = {e['lam2']:g} N m")
            scens = e["scenarios"]
            text.append(f"{at} (on {', '.join(scens) if len(scens) <= 3 else f'{len(scens)} scenarios'})")
        parts.append(("every family" if family is None else f"`{family}`") + " at " + ", ".join(text))
    return "; ".join(parts)


def _pct(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{100 * x:+.1f}%".replace("-", "−")


# ---------------------------------------------------------------------------
# the error-events plane
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ParetoPoint:
    """One policy on one scenario's error-events plane: means and 95% half-widths over seeds."""

    policy: str
    events: float
    """Mean trigger events of an episode (both channels, all followers)."""
    events_ci: float
    """95% half-width of ``events`` (NaN with one seed)."""
    rms_zd: float
    """Mean RMS z_d of an episode [m]."""
    rms_zd_ci: float
    """95% half-width of ``rms_zd`` [m] (NaN with one seed)."""

    def dominates(self, other: ParetoPoint) -> bool:
        """Strictly fewer events and strictly lower error (means; a tie in either is no dominance)."""
        return self.events < other.events and self.rms_zd < other.rms_zd

    def clearly_dominates(self, other: ParetoPoint) -> bool:
        """Dominates with disjoint 95% intervals in both metrics (never when an interval is unknown)."""
        gap_events = other.events - self.events
        gap_rms = other.rms_zd - self.rms_zd
        return (self.dominates(other) and gap_events > self.events_ci + other.events_ci
                and gap_rms > self.rms_zd_ci + other.rms_zd_ci)


@dataclass(frozen=True)
class Dominance:
    """Who dominates one policy on one scenario (:func:`dominance`)."""

    point: ParetoPoint
    dominated_by: tuple[str, ...]
    """Every policy that dominates it, by increasing RMS z_d."""
    clear: tuple[str, ...]
    """Those of ``dominated_by`` whose dominance is clear (disjoint intervals in both metrics)."""

    @property
    def on_front(self) -> bool:
        """No policy dominates it: it is on the scenario's Pareto front."""
        return not self.dominated_by


def pareto_points(doc: Mapping[str, Any], scenario: str) -> list[ParetoPoint]:
    """The policies of an evaluation ``doc`` on ``scenario``'s error-events plane, in the order of
    ``doc["meta"]["policies"]``; a policy without finite means of both metrics is left out."""
    if scenario not in all_scenarios(doc["meta"]):
        raise ValueError(f"scenario {scenario!r} is not in the evaluation; it has {all_scenarios(doc['meta'])}")
    idx = _index(doc["summary"])
    points = []
    for pol in doc["meta"]["policies"]:
        ev, rms = idx.get((pol, scenario, "events")), idx.get((pol, scenario, "rms_zd"))
        if ev is None or rms is None or not (math.isfinite(ev["mean"]) and math.isfinite(rms["mean"])):
            continue
        points.append(ParetoPoint(pol, ev["mean"], ev["ci95"], rms["mean"], rms["ci95"]))
    return points


def dominance(points: Sequence[ParetoPoint]) -> list[Dominance]:
    """For each point, the points that dominate it (module docstring: means decide, ties do not
    dominate, the intervals grade a dominance as clear)."""
    out = []
    for p in points:
        better = sorted((q for q in points if q.dominates(p)), key=lambda q: (q.rms_zd, q.events))
        out.append(Dominance(p, tuple(q.policy for q in better), tuple(q.policy for q in better
                                                                     if q.clearly_dominates(p))))
    return out


def _sweep_points(meta: Mapping[str, Any], owner: str = "expert") -> dict[str, float]:
    """Policy name -> swept value of ``owner``'s sweep (empty without one): the expert's lambda sweep,
    or a learned trigger policy's fixed exponents."""
    return dict(meta.get("sweeps", {}).get(owner, {}).get("points", {}))


def _pareto_section(doc: Mapping[str, Any]) -> list[str]:
    meta = doc["meta"]
    scenarios = all_scenarios(meta)
    sweeps = meta.get("sweeps", {})
    lines = ["## Error-events plane (Pareto)", "",
             "x = trigger events, y = RMS z_d, per scenario (`fig_pareto_<scenario>.png`). A policy *dominates* "
             "another when both its mean RMS z_d and its mean events are strictly lower; equal means (a tie) are "
             "no dominance. The 95% intervals grade a dominance: † marks one where the intervals overlap in at "
             "least one of the two metrics (or are unknown, with one seed), so that more seeds could undo it. "
             "Means are compared unrounded: on a deterministic scenario an RMS z_d lower by 0.00001 m counts, "
             "so read the margins in the tables."]
    for owner, sweep in sweeps.items():
        pts = ", ".join(f"{v:g}" for v in sweep["points"].values())
        if sweep.get("parameter") == "trigger.lam":
            lines[-1] += (f" `{owner}`'s λ sweep (`{owner}_lam<λ>`, λ = {pts}; only the trigger's λ changes, the "
                          "controller keeps its own)")
        else:
            lines[-1] += (f" `{owner}` with its trigger actions held fixed (`{owner}_fixed<a>`, a = {pts}: its own "
                          "residual under the relative rule with both thresholds scaled by 10^s, s the exponent its "
                          "`trigger_exponents` map a to (s = a on the default range -1..1, 0.5 + 1.5 a on -1..2), "
                          "the curve its learned trigger is measured against at the same error)")
        lines[-1] += f" ran on {len(sweep['seeds'])} of the {len(meta['seeds'])} seeds"
        lines[-1] += ("." if len(sweep["seeds"]) == len(meta["seeds"]) else
                      " (the first ones): on the randomised scenarios its means and intervals are over fewer "
                      "episodes than the other policies'.")
    # every point dominates and is dominated, but only the policies themselves get a row: the sweeps'
    # points are the curves (and the classical front) they are measured against
    swept = _swept(meta)
    tables = {scen: [d for d in dominance(pareto_points(doc, scen)) if d.point.policy not in swept]
              for scen in scenarios}
    policies = list(dict.fromkeys(d.point.policy for doms in tables.values() for d in doms))
    lines += ["", "Overview (the policies; the sweeps' points count as dominating points but have no row): `front` = "
              "not dominated; otherwise by how many points (clear ones in brackets).",
              "", "| policy | " + " | ".join(scenarios) + " |", "|---|" + "---|" * len(scenarios)]
    for pol in policies:
        cells = []
        for scen in scenarios:
            d = next((d for d in tables[scen] if d.point.policy == pol), None)
            cells.append("-" if d is None else "front" if d.on_front
                         else f"{len(d.dominated_by)} ({len(d.clear)})")
        lines.append(f"| `{pol}` | " + " | ".join(cells) + " |")
    for scen in scenarios:
        lines += ["", f"### {scen}: dominance", "", "| policy | RMS z_d [m] | trigger events | dominated by |",
                  "|---|---|---|---|"]
        for d in tables[scen]:
            p = d.point
            by = ", ".join(f"`{q}`" + ("" if q in d.clear else "†") for q in d.dominated_by) or "— (front)"
            lines.append(f"| `{p.policy}` | {_fmt(p.rms_zd, p.rms_zd_ci, '{:.5f}')} | "
                         f"{_fmt(p.events, p.events_ci, '{:.0f}')} | {by} |")
    return lines + [""]


def _swept(meta: Mapping[str, Any]) -> set[str]:
    """The policies that are points of a sweep (not the sweep's owner)."""
    return {name for owner, sweep in meta.get("sweeps", {}).items() for name in sweep.get("points", {})
            if name != owner}


def _scenario_table(idx: Mapping[tuple[str, str, str], Mapping[str, Any]], policies: Sequence[str],
                    scen: str) -> list[str]:
    lines = ["| policy | " + " | ".join(t for _, t, _ in TABLE_METRICS) + " |", "|---|" + "---|" * len(TABLE_METRICS)]
    for pol in policies:
        cells = []
        for metric, _, fmt in TABLE_METRICS:
            r = idx.get((pol, scen, metric))
            cells.append(_fmt(r["mean"], r["ci95"], fmt) if r else "-")
        lines.append(f"| `{pol}` | " + " | ".join(cells) + " |")
    return lines + [""]


def write_report(out: Path, doc: Mapping[str, Any], results: Sequence[Any] | None = None,
                 plots: bool = True, training_runs: Mapping[str, Path] | None = None,
                 extra: str = "") -> Path:
    """Write ``report.md`` (and the figures) for an evaluation ``doc`` of training.evaluate."""
    out = Path(out)
    meta = doc["meta"]
    idx = _index(doc["summary"])
    policies = meta["policies"]
    seeds = meta["seeds"]
    lines = [
        "# Evaluation: expert vs learned policies",
        "",
        f"Policies {', '.join(f'`{p}`' for p in policies)}; {len(seeds)} seeds per scenario "
        f"({seeds[0]}..{seeds[-1]}, identical for every policy); mean ± 95% t-interval over seeds. "
        "Team metrics (SPEC §6): RMS over followers and samples, events = n_v + n_omega summed "
        "over followers, return = per-follower episode return with one set of reward weights "
        f"for every policy: `{meta.get('reward', {})}`. Scenarios without randomisation "
        "(paper, circle, figure_eight) give the same episode for every seed. Every episode starts "
        "with the same transient (|z_d| = 0.4 m on the named worlds), which dominates the whole-episode "
        "RMS: the tables give the steady state's beside it (t ≥ 2 s, `ScenarioConfig.steady_after`), "
        "the settling time (after which the normalised error stays below 10% of its initial value) and "
        "the events after the transient.",
        "",
    ]
    if extra:
        lines += [extra, ""]
    # a PPO-Lagrangian policy has the cost targets, not the residual's
    learned = [p for p in policies if p.startswith("ppo") and p not in _swept(meta)
               and p not in meta.get("cost_limits", {})]
    classical = set(front_members(meta))
    lines += _front_section(doc, [p for p in policies if p not in classical and p not in _swept(meta)])
    if learned and "expert" in policies:
        lines += _target_section(doc, learned)
    lines += _cost_section(doc)
    lines += _pareto_section(doc)
    if plots:
        sweeps = {owner: _sweep_points(meta, owner) for owner in meta.get("sweeps", {})}
        fronts = compare_all(doc, [], all_scenarios(meta)) if "front" in meta else {}
        lam_owners = [o for o, sw in meta.get("sweeps", {}).items() if sw.get("parameter") == "trigger.lam"]
        floors = {q: v for sw in meta.get("sweeps", {}).values() for q, v in sw.get("lam2", {}).items()}
        for scen in all_scenarios(meta):
            front = fronts.get(scen, (None, []))[0]
            fig = _drawn(_plot_pareto, out / f"fig_pareto_{scen}.png", pareto_points(doc, scen), sweeps, scen,
                         front, lam_owners, floors)
            if fig is not None:
                lines.append(f"![{fig.stem}]({fig.name})")
        lines.append("")
    lines += _trigger_section(results, meta)
    lines += ["## Results by scenario: the named worlds", ""]
    for scen, over in meta["scenarios"].items():
        lines += [f"### {scen} `{over}`", ""] + _scenario_table(idx, policies, scen)
    for scen, held in meta.get("held_out", {}).items():
        first, last = held["world_seeds"]
        lines += [f"## Held-out procedural worlds: {scen}", "",
                  f"One world per seed: the episode of seed k runs held-out world k (world seeds {first}..{last} of "
                  "`nmr_env.worlds.HELD_OUT_SEEDS`, which no training run draws), drawn from the generator's ranges "
                  f"`{held['config']}`. Means and intervals are over worlds.", "",
                  f"### {scen} (held out)", ""] + _scenario_table(idx, policies, scen)
    if plots and results is not None:
        figs = plot_all(out, results, [p for p in policies if p not in _swept(meta)], all_scenarios(meta),
                        training_runs or {})
        if figs:
            lines += ["## Figures", ""] + [f"![{f.stem}]({f.name})" for f in figs] + [""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


# ---------------------------------------------------------------------------
# plots
# ---------------------------------------------------------------------------


def plot_all(out: Path, results: Sequence[Any], policies: Sequence[str], scenarios: Sequence[str],
             training_runs: Mapping[str, Path]) -> list[Path]:
    import matplotlib  # matplotlib: drawn only with figures (--no-plots skips them)

    matplotlib.use("Agg")
    traces = {(r.policy, r.scenario): r.trace for r in results if r.trace is not None}
    # Overlays compare the expert with the learned policies; continuous updating would swamp
    # the trigger plot and draws the same paths as the expert.
    shown = [p for p in policies if p == "expert" or p.startswith("ppo")]
    policies = shown if len(shown) > 1 else [p for p in policies if p != "expert_continuous"]
    figs = []
    # Error curves and triggers for every scenario; trajectories for the first two and paper.
    for scen in scenarios:
        tr = {p: traces[(p, scen)] for p in policies if (p, scen) in traces}
        if not tr:
            continue
        for kind, plot in (("errors", _plot_errors), ("triggers", _plot_triggers),
                           ("trajectories", _plot_trajectories)):
            figs.append(_drawn(plot, out / f"fig_{kind}_{scen}.png", tr, scen))
    for name, run in training_runs.items():
        figs.append(_drawn(_plot_training, out / f"fig_training_{name}.png", Path(run), name))
    return [f for f in figs if f is not None]


def _drawn(plot: Callable[..., Path | None], path: Path, *args: Any) -> Path | None:
    """``plot(path, *args)``, or ``None`` and a warning naming the file when drawing or writing it
    fails: the results and the report are written whatever becomes of a figure."""
    try:
        return plot(path, *args)
    except Exception as e:  # noqa: BLE001 - any failure of matplotlib or the file system
        try:
            import matplotlib.pyplot as plt  # matplotlib: drawn only with figures (--no-plots skips them)

            plt.close("all")
        except ImportError:  # matplotlib itself is what failed: nothing to close
            pass
        warnings.warn(f"figure {path} not written: {type(e).__name__}: {e}", RuntimeWarning, stacklevel=2)
        return None


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt  # matplotlib: drawn only with figures (--no-plots skips them)

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _plot_errors(path: Path, tr: Mapping[str, Mapping[str, np.ndarray]], scen: str) -> Path:
    import matplotlib.pyplot as plt  # matplotlib: drawn only with figures (--no-plots skips them)

    fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    for k, (pol, t) in enumerate(tr.items()):
        for i in range(t["z_d"].shape[1]):
            label = pol if i == 0 else None
            axes[0].plot(t["t"], t["z_d"][:, i], color=f"C{k}", lw=0.8, alpha=0.8, label=label)
            axes[1].plot(t["t"], t["z_phi"][:, i], color=f"C{k}", lw=0.8, alpha=0.8, label=label)
    axes[0].set_ylabel("z_d [m]")
    axes[1].set_ylabel("z_phi [rad]")
    axes[1].set_xlabel("t [s]")
    axes[0].set_title(f"{scen}: formation errors of every follower (first seed)")
    axes[0].legend(loc="upper right", fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    return _save(fig, path)


def _plot_triggers(path: Path, tr: Mapping[str, Mapping[str, np.ndarray]], scen: str) -> Path:
    import matplotlib.pyplot as plt  # matplotlib: drawn only with figures (--no-plots skips them)

    fig, ax = plt.subplots(figsize=(9, 3.8))
    for k, (pol, t) in enumerate(tr.items()):
        cum = np.cumsum(t["events"], axis=0)
        for i in range(cum.shape[1]):
            ax.plot(t["t"], cum[:, i], color=f"C{k}", lw=1.0, ls=("-", "--", "-.", ":")[i % 4],
                    label=f"{pol} f{i + 1}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("cumulative events (both channels)")
    ax.set_title(f"{scen}: trigger sequences per follower (first seed)")
    ax.legend(fontsize=7, ncol=len(tr))
    ax.grid(alpha=0.3)
    return _save(fig, path)


def _plot_trajectories(path: Path, tr: Mapping[str, Mapping[str, np.ndarray]], scen: str) -> Path:
    import matplotlib.pyplot as plt  # matplotlib: drawn only with figures (--no-plots skips them)

    fig, ax = plt.subplots(figsize=(6.5, 6))
    first = next(iter(tr.values()))
    ax.plot(first["xy"][:, 0, 0], first["xy"][:, 0, 1], "k-", lw=2, label="leader")
    for k, (pol, t) in enumerate(tr.items()):
        for i in range(1, t["xy"].shape[1]):
            ax.plot(t["xy"][:, i, 0], t["xy"][:, i, 1], color=f"C{k}", lw=0.9,
                    ls=("-", "--", "-.", ":")[k % 4], label=pol if i == 1 else None)
            ax.plot(*t["xy"][0, i], "o", color=f"C{k}", ms=3)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{scen}: paths (first seed)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def _plot_pareto(path: Path, points: Sequence[ParetoPoint], sweeps: Mapping[str, Mapping[str, float]],
                 scen: str, front: Front | None = None, lam_sweeps: Collection[str] = ("expert",),
                 floors: Mapping[str, float] | None = None) -> Path:
    """Every policy at (mean events, mean RMS z_d) with its 95% intervals as error bars, each sweep
    (owner -> {point name: swept value}) as a line in the order of its values: a classical family's
    λ sweep (an owner of ``lam_sweeps``; a point of ``floors`` is also labelled with its λ2) or a learned
    trigger at fixed exponents; the classical
    front (:mod:`training.reports.front`) as one thick line, or without one the Pareto front of all
    points as a dashed staircase."""
    import matplotlib  # matplotlib: drawn only with figures (--no-plots skips them)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # matplotlib: drawn only with figures (--no-plots skips them)

    floors = dict(floors or {})
    fig, ax = plt.subplots(figsize=(8, 5.2))
    by_name = {p.policy: p for p in points}
    swept = set()
    for k, (owner, sweep) in enumerate(sweeps.items()):
        curve = [by_name[name] for name in sorted((n for n in sweep if n in by_name), key=sweep.get)]
        swept |= {p.policy for p in curve if p.policy != owner}
        if not curve:
            continue
        color = ("0.45", "tab:olive", "tab:cyan", "tab:pink", "tab:brown", "tab:purple")[k % 6]
        kind = "λ sweep (labels: λ, or λ/λ2 [N m])" if owner in lam_sweeps else "fixed trigger action (labels: a)"
        label = f"{owner}, {kind}"
        ax.plot([p.events for p in curve], [p.rms_zd for p in curve], "-o", color=color, ms=4, lw=1.2,
                label=label, zorder=2)
        for j, p in enumerate(curve):  # labels above and below in turn: neighbours sit close on a log axis
            if p.policy != owner:
                text = f"{sweep[p.policy]:g}" + (f"/{floors[p.policy]:g}" if p.policy in floors else "")
                ax.annotate(text, (p.events, p.rms_zd), textcoords="offset points",
                            xytext=(3, 5 if j % 2 == 0 else -11), fontsize=7, color=color)
    others = [p for p in points if p.policy not in swept]
    for k, p in enumerate(others):
        ax.errorbar(p.events, p.rms_zd, xerr=_bar(p.events_ci), yerr=_bar(p.rms_zd_ci), fmt="s", ms=6,
                    color=f"C{k % 10}", capsize=3, label=p.policy, zorder=3)
    if front is not None:
        # sampled along its segments: a straight segment in events is a curve on a log axis
        last = front.vertices[-1].events
        right = max([last, *(p.events for p in points)])
        xs = np.concatenate([np.linspace(a.events, b.events, 32) for a, b in zip(front.vertices, front.vertices[1:],
                                                                               strict=False)] + [[last, right]])
        ax.plot(xs, [front.rms_zd_at(x) for x in xs], "-", color="k", lw=2.2, alpha=0.35,
                label=f"classical front (lower convex hull; means over its {len(front.seeds)} seeds)", zorder=1)
    else:
        pareto = sorted((d.point for d in dominance(points) if d.on_front), key=lambda p: p.events)
        if len(pareto) > 1:
            ax.step([p.events for p in pareto], [p.rms_zd for p in pareto], where="post", ls="--", color="k",
                    lw=0.8, alpha=0.6, label="Pareto front", zorder=1)
    if points and max(p.events for p in points) > 20 * min(p.events for p in points):
        ax.set_xscale("log")  # continuous updating sends 10-100x the events of any triggered policy
    ax.set_xlabel("trigger events per episode (both channels, all followers)")
    ax.set_ylabel("RMS z_d [m]")
    ax.set_title(f"{scen}: error vs trigger events (mean ± 95% CI over seeds)")
    ax.legend(fontsize=7, loc="best")
    ax.grid(alpha=0.3, which="both")
    return _save(fig, path)


def _bar(ci: float) -> float | None:
    return ci if math.isfinite(ci) and ci > 0 else None


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as f:
        rows = [r for r in csv.reader(f) if r and not r[0].startswith("#")]
    if len(rows) < 2:
        return {}
    head, body = rows[0], rows[1:]
    cols = {}
    for j, h in enumerate(head):
        vals = []
        for r in body:
            try:
                vals.append(float(r[j]))
            except (ValueError, IndexError):
                vals.append(np.nan)
        cols[h] = np.array(vals)
    return cols


def _plot_training(path: Path, run: Path, name: str) -> Path | None:
    """Monitor returns (per follower episode) vs agent steps, and the periodic evaluations."""
    import matplotlib.pyplot as plt  # matplotlib: drawn only with figures (--no-plots skips them)

    progress = sorted(run.glob("logs/segment_*/progress.csv"))
    evals = run / EVALUATIONS_FILE
    if not progress and not evals.exists():
        return None
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for p in progress:
        c = _read_csv(p)
        if "time/total_timesteps" in c and "rollout/ep_rew_mean" in c:
            axes[0].plot(c["time/total_timesteps"], c["rollout/ep_rew_mean"], "C0-", lw=1)
    axes[0].set_title("training return (stochastic, per follower)")
    if evals.exists():
        e = _read_csv(evals)
        if e:
            for ax, key, label in ((axes[1], "return", "eval return"),
                                   (axes[2], "rms_zd", "eval RMS z_d [m]")):
                ax.plot(e["timesteps"], e[key], "C1o-", ms=3, label=name)
                ax.axhline(e[f"expert_{key}"][0], color="k", ls="--", lw=1, label="expert")
                ax.set_title(label + " (deterministic, fixed seeds)")
                ax.legend(fontsize=8)
    for ax in axes:
        ax.set_xlabel("agent steps")
        ax.grid(alpha=0.3)
    return _save(fig, path)
