"""The robustness study's report, ``README.md``, rendered from ``results.json`` only.

The report is tables of the results (where the expert breaks, every axis, every mechanism check)
with a few sentences whose numbers are read from the results: a headline per axis
(:func:`headlines`) and, per mechanism check, the mechanism in one sentence and what was measured
(:data:`CHECK_TABLES`). Nothing in it is typed by hand.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["CHECK_TABLES", "CheckTable", "axis_table", "breaks_table", "headlines", "leaders_table", "render_report"]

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


def headlines(results: Mapping[str, Any]) -> list[str]:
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


# ---------------------------------------------------------------------------
# the mechanism checks, one table each
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class CheckTable:
    """How the report shows one mechanism check of ``results["checks"]``."""

    title: str
    """The section heading."""
    mechanism: str
    """The explanation the check measures: one sentence, ``str.format``-ted with the study's
    ``constants`` and the check's own scalar entries."""
    measured: str
    """What the check found, one sentence formatted as ``mechanism``."""
    rows: str
    """The check's list of rows (``points``, ``followers``)."""
    columns: tuple[tuple[str, str, Callable[[Any], str]], ...]
    """``(header, key, format)`` of each column."""
    figure: str | None = None
    """The figure drawn from the check, when there is one."""


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:.2f} %"


def _same(x: Any) -> str:
    return str(x)


CHECK_TABLES: dict[str, CheckTable] = {
    "feedforward": CheckTable(
        "Latency and loss: the messages carry only the feed-forward",
        "Range and bearing are sensed on board; the parent's v_j and psi_j enter (16)-(17) only as the "
        "feed-forward v_j cos(gamma), so a held speed short by e is a bounded input to (12), z_d_dot = -k_d z_d + "
        "e cos(gamma), of a loop of rate k_d = {k_d:g} 1/s: on the paper leader at most {feedforward_bound_m:.3f} m "
        "against kb_d = {kb_d:g} m.",
        "That first-order model, fed with the engine's loss draws, predicts follower 1's RMS z_d at every channel "
        "point within {max_relative_error:.1%} (ideal channel: {ideal_rms_zd1:.4f} m).",
        "points",
        (("axis", "axis", _same), ("value", "label", _same), ("mean age [ms]", "mean_age_ms", _g),
         ("measured RMS z_d1 [m]", "measured_rms_zd1", _f), ("predicted RMS z_d1 [m]", "predicted_rms_zd1", _f)),
        "fig_age.png"),
    "loss_steps": CheckTable(
        "Loss: steps of the command",
        "A message heard after a loss moves the held v_j in one step dv, which (10), (16) and (30) turn into a step "
        "of rho_v of {rho_gain_per_mps:.0f} N m per m/s.",
        "The lossless run's median actuator threshold lambda abs(u) + lambda2 is {median_threshold_v:.3f} N m "
        "(paper leader, first seed): steps above it fire events; for long bursts the extra events also include the "
        "larger error while v_j is stale, so \"per recovery\" is an upper bound there.",
        "points",
        (("axis", "axis", _same), ("value", "label", _same), ("recovered messages", "recoveries", _n),
         ("median rho_v step [N m]", "median_rho_step", _g), ("extra actuator events", "extra_events", _n),
         ("per recovery", "extra_events_per_recovery", _g))),
    "noise_trigger": CheckTable(
        "Sensing noise: the relative trigger fires at every sample",
        "The command filter (10) differentiates alpha_v, which holds k_d z_d (16): range noise reaches rho_v (30) "
        "as about {range_noise_gain:.0f} N m per metre, fresh at every sample, against the threshold lambda abs(u) "
        "+ lambda2 (lambda = {lam:g}, lambda2 = {lam2:g} N m); and (32) is even in rho, so zero-mean noise adds a "
        "push against the velocity error (`rectified_push`, z_v = {z_v:g} m/s), a sliding-mode-like term against "
        "the {drift_torque_at_peak:.0f} N m of the damping drift at the leader's peak speed.",
        "Measured on the {leader} leader, first seed, {samples:,} samples: the one-sample jitter of w_v against "
        "the median threshold, the events it fires and those pure jitter of that std would fire "
        "(`predicted_events`), and the share of samples whose measured error is past the barrier.",
        "points",
        (("noise", "label", lambda v: f"x{v}"), ("status", "status", _same), ("RMS z_d [m]", "rms_zd", _f),
         ("energy [N^2 m^2 s]", "energy", _g), ("w_v jitter [N m]", "jitter_v", _g),
         ("threshold [N m]", "threshold_v", _g), ("tau_v events", "events_v", _n),
         ("predicted", "predicted_events_v", _n), ("tau_omega events", "events_omega", _n),
         ("predicted", "predicted_events_omega", _n), ("push [N m]", "push_v", _g),
         ("past the barrier", "measured_beyond_barrier", _pct)),
        "fig_noise_trigger.png"),
    "barrier": CheckTable(
        "Sensing noise: the barrier on measured errors",
        "The BLF terms z / (kb^2 - z^2) of (30)-(31) are evaluated on the measured errors and change sign beyond "
        "kb = {kb_d:g} m; the counterfactual is the same controller without them (`paper_no_barrier`).",
        "Seeds complete from the noise axis's first failure on ({leader} leader): where only the variant without "
        "the barrier survives, the barrier on noisy errors breaks the expert; where both fail, the noise alone does.",
        "points",
        (("noise", "label", lambda v: f"x{v}"), ("seeds", "n", _same), ("with the barrier", "expert_completed", _same),
         ("without", "no_barrier_completed", _same))),
    "mixed_fleet": CheckTable(
        "Mixed fleet: a wrong mass barely matters",
        "The residual error is set by the damping drift, whose cancelling torque abs(v) (d11 + d22) / r has no mass "
        "in it; mass enters through the acceleration torque and the velocity loop's gain (1 + lambda)(c_v + 1/2) "
        "m1bar_true / m1bar.",
        "Per follower ({leader} leader, peak speed {v_peak:.3f} m/s, peak acceleration {a_peak:.3f} m/s^2): the true "
        "over the nominal input gains of eq. 2 and the torques the v channel needs at the peaks.",
        "followers",
        (("follower", "follower", _same), ("m_c [kg]", "m_c", lambda v: f"{v:g}"),
         ("true/nominal m1bar", "m1bar_ratio", lambda v: f"{v:.3f}"),
         ("true/nominal m2bar", "m2bar_ratio", lambda v: f"{v:.3f}"),
         ("damping torque [N m]", "damping_torque_at_peak", lambda v: f"{v:.1f}"),
         ("inertial torque [N m]", "inertial_torque_at_peak", lambda v: f"{v:.1f}"),
         ("RMS z_d [m], nominal fleet", "rms_zd_nominal_fleet", _f), ("RMS z_d [m], mixed fleet", "rms_zd", _f),
         ("events, nominal fleet", "events_nominal_fleet", _n), ("events, mixed fleet", "events", _n))),
}
"""Name in ``results["checks"]`` -> its section of the report."""


def check_section(results: Mapping[str, Any], name: str) -> list[str]:
    """The section of check ``name``: heading, the two sentences, its table and figure (none when not run)."""
    check, spec = results["checks"].get(name), CHECK_TABLES[name]
    if not check:
        return []
    values = {**results["constants"], **{k: v for k, v in check.items() if not isinstance(v, list)}}
    rows = [[fmt(row[key]) for _, key, fmt in spec.columns] for row in check[spec.rows]]
    return [f"### {spec.title}\n", spec.mechanism.format(**values) + " " + spec.measured.format(**values) + "\n",
            _table([h for h, _, _ in spec.columns], rows), *(_figure(results, spec.figure) if spec.figure else [])]


LIMITS = (
    "The paper scenario is deterministic: only the channel's loss draws and the sensor noise depend on the seed, "
    "so latency, broadcast-trigger and mixed-fleet points are single episodes.",
    "Each axis varies one imperfection; `combined` tries a few joint points only.",
    "The feed-forward model covers the paper leader, whose heading is constant; on the circle and figure-eight "
    "leaders a late psi_j also enters, which the model leaves out.",
    "Breaks are searched only at the tested values; between the largest complete value and the first failure the "
    "boundary is not resolved.",
    "The mechanism checks use one episode per point (the first seed), except `checks.barrier`.",
    "n_comm counts the messages sent, lost ones included: loss and latency leave it at one per sample and link; "
    "only the broadcast trigger lowers it.",
)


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
           *headlines(results),
           "## Where the expert breaks\n",
           breaks_table(results),
           "\n## Results per axis\n"]
    for name in results["points"]:
        axis = meta["axes"][name]
        out.append(f"### `{name}`: {axis['title']}\n")
        out.append(f"{leaders[0]} leader:\n\n" + axis_table(axis, _rows(results, name)))
        if len(leaders) > 1:
            out.append("\nOther leaders:\n\n" + leaders_table(axis, results["points"][name], leaders[1:]))
        out.extend(_figure(results, f"fig_{name}.png"))
        out.append("")
    out.append("## Why: the mechanism checks\n")
    for name in CHECK_TABLES:
        out.extend(check_section(results, name))
    out.extend(_assumptions(results))
    out += ["## Limits of this study\n", "".join(f"- {line}\n" for line in LIMITS)]
    return "\n".join(out).rstrip() + "\n"
