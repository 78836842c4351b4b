"""Reproduction of the paper's Section 4: Table 3, Figures 3-11 and the comparison runs.

Usage::

    python -m baselines.reproduce_paper --out docs/reproduction [--no-figures]

Runs the paper scenario (SPEC section 5: four followers in a chain, leader ``x0 = y0 = sin t``,
T = 20 s, dt = 1 ms) with the paper's controller and writes to ``--out``:

============================ ===============================================================
``results.json``             every number below (SPEC section 6 metric names), per follower
                             and team, for the paper controller and each comparison baseline
``table3.md``                our Table 3 beside the paper's counts and both saving ratios
``baselines.md``             paper / continuous / no-barrier / computed-torque / printed law
``robustness.md``            +-20 % plant parameters, parameter spread over seeds, 5 N m
                             wheel disturbance, for every comparison baseline
``sweep.md``                 Case 1 (Figure 9): error and control energy against k and c
``case2.md``                 Case 2 (Figures 10-11): with and without a wheel disturbance
``trigger_analysis.md``      where the events fall, threshold sensitivity, adaptation study,
                             the printed ``+sigma`` law's divergence
``fig03..fig11_*.png``       the paper's Figures 3-11; ``fig_zero_crossings.png`` extra
``index.md``                 what each file is
============================ ===============================================================

Every run is deterministic (fixed seeds, no wall-clock data in the files) and the whole command
takes a few seconds once numba's cache is warm (first run in a fresh environment: ~10 s more).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from nmr_env.detmath import log_array
from nmr_env.dynamics import RobotParams
from nmr_env.engine import BARRIER_EXIT, DIVERGED, LOG_FIELDS, RUNNING, VIOLATED, Engine
from nmr_env.formation import F_DCOL, F_DCON, F_KBD, F_KBPHI, F_PHICON
from nmr_env.scenario import Rollout, ScenarioConfig, simulate

from . import make_baseline
from .config import PaperControllerConfig
from .jsonable import jsonable

__all__ = [
    "COMPARISON_BASELINES",
    "PAPER_TABLE3",
    "ROBUSTNESS_CASES",
    "RobustnessCase",
    "main",
    "reproduce",
    "summarize_run",
]

# ---------------------------------------------------------------------------
# What the paper reports and what we compare against it.
# ---------------------------------------------------------------------------

PAPER_TABLE3: dict[str, Any] = {
    "n_v": (662, 1109, 1196, 212),
    "n_omega": (1608, 1745, 1733, 1196),
    "N": 20000,
    "saving": (0.8865, 0.8575, 0.8536, 0.9296),
    "total": {"n_v": 3179, "n_omega": 6282, "N": 80000, "saving": 0.8817},
}
"""Table 3 of the paper. Its "resource saving ratio" is ``1 - (n_v + n_omega) / N``."""

COMPARISON_BASELINES = ("paper", "paper_continuous", "paper_no_barrier", "computed_torque")
SETTLE_S = 1.0
"""Settling time after which the residual error band is measured [s]."""
STATUS_NAMES = {
    RUNNING: "ok", VIOLATED: "constraint_violated", DIVERGED: "diverged", BARRIER_EXIT: "barrier_exit",
}
SEED = 0
# A "small" held torque for the trigger analysis [N m]: ~10 % of the steady |tau_v| peaks
# (~90 N m) and ~100x the absolute threshold lambda2 for the mostly idle omega channel.
SMALL_TORQUE = {"v": 10.0, "omega": 1.0}
NEAR_SIGN_CHANGE_S = 0.1
CASE2_DISTURBANCE = {"disturbance_amplitude": 5.0, "disturbance_frequency": 0.5}
CASE2_LABEL = "5 N m, 0.5 Hz per wheel"

_ALL_PARAMS = tuple(f.name for f in fields(RobotParams))


@dataclass(frozen=True)
class RobustnessCase:
    """A perturbed world: ``overrides`` of :class:`~nmr_env.scenario.ScenarioConfig`, run for
    every seed in ``seeds`` (seeds only matter when the scenario draws something)."""

    name: str
    description: str
    overrides: Mapping[str, Any]
    seeds: tuple[int, ...] = (SEED,)


ROBUSTNESS_CASES: tuple[RobustnessCase, ...] = (
    RobustnessCase("nominal", "the paper scenario", {}),
    RobustnessCase("all_+20%", "every physical parameter x1.2", {"param_scale": dict.fromkeys(_ALL_PARAMS, 1.2)}),
    RobustnessCase("all_-20%", "every physical parameter x0.8", {"param_scale": dict.fromkeys(_ALL_PARAMS, 0.8)}),
    RobustnessCase("heavy_underdamped", "m_c, I_c x1.2; d11, d22 x0.8",
                   {"param_scale": {"m_c": 1.2, "I_c": 1.2, "d11": 0.8, "d22": 0.8}}),
    RobustnessCase("light_overdamped", "m_c, I_c x0.8; d11, d22 x1.2",
                   {"param_scale": {"m_c": 0.8, "I_c": 0.8, "d11": 1.2, "d22": 1.2}}),
    RobustnessCase("asymmetric_damping", "d11 x1.2, d22 x0.8", {"param_scale": {"d11": 1.2, "d22": 0.8}}),
    RobustnessCase("small_wheels_wide", "r x0.8, b x1.2", {"param_scale": {"r": 0.8, "b": 1.2}}),
    RobustnessCase("large_wheels_narrow", "r x1.2, b x0.8", {"param_scale": {"r": 1.2, "b": 0.8}}),
    RobustnessCase("spread_20%", "each parameter of each follower x U[0.8, 1.2]", {"param_spread": 0.2},
                   seeds=(0, 1, 2, 3, 4)),
    RobustnessCase("disturbance_5Nm", "5 N m sinusoid per wheel, 0.5 Hz, phases 0 and pi/2",
                   dict(CASE2_DISTURBANCE)),
    RobustnessCase("disturbance_5Nm_random+spread_20%",
                   "random amplitude in [0, 5] N m and phases per follower, with spread_20%",
                   {"disturbance_amplitude": 5.0, "disturbance_random": True, "param_spread": 0.2},
                   seeds=(0, 1, 2)),
)

SWEEP_GAINS = (3.0, 9.0, 15.0)
"""Case 1: ``k_d = k_phi`` values (paper: 9) with ``c_v = c_omega = 20``."""
SWEEP_C = (10.0, 20.0, 40.0)
"""Case 1: ``c_v = c_omega`` values (SPEC [choice]: 20) with ``k_d = k_phi = 9``."""
TRIGGER_SENSITIVITY: tuple[tuple[str, Mapping[str, float]], ...] = (
    ("paper (lam 0.01, lam2 0.049, eps 0.9)", {}),
    ("eps 0.09", {"eps": 0.09}),
    ("eps 9", {"eps": 9.0}),
    ("lam2 0.0049", {"lam2": 0.0049}),
    ("lam 0.005", {"lam": 0.005}),
    ("lam 0 (absolute threshold lam2 only)", {"lam": 0.0}),
    ("lam 0.02, lam2 0.04", {"lam": 0.02, "lam2": 0.04}),
)
ADAPTATION_GRID = ((1.0, 1.0), (1000.0, 1.0), (1.0, 0.001), (10.0, 0.001), (100.0, 0.001), (1000.0, 0.001))
"""``(Gamma, sigma)`` pairs of the adaptation study (paper/SPEC: Gamma 1, sigma 1)."""


# ---------------------------------------------------------------------------
# Running and summarising.
# ---------------------------------------------------------------------------


def paper_scenario(**overrides: Any) -> ScenarioConfig:
    """The SPEC section 5 scenario (the :class:`ScenarioConfig` defaults), with ``overrides``."""
    return ScenarioConfig(**overrides)


def run(name: str, scenario: ScenarioConfig, config: PaperControllerConfig | None = None,
        seed: int = SEED) -> Rollout:
    """One logged episode of baseline ``name`` (see :data:`baselines.BASELINES`)."""
    controller, trigger = make_baseline(name, config)
    return simulate(scenario, controller, trigger, seed=seed)


def error_band(rollout: Rollout, settle_s: float = SETTLE_S) -> dict[str, Any]:
    """Largest ``|z_d|`` [m] and ``|z_phi|`` [rad] after ``settle_s``, per follower and overall."""
    keep = rollout.t >= settle_s
    if not keep.any():
        return {"settle_s": settle_s, "max_abs_zd": None, "max_abs_zphi": None}
    zd = np.abs(rollout.log["z_d"][keep]).max(axis=0)
    zphi = np.abs(rollout.log["z_phi"][keep]).max(axis=0)
    return {"settle_s": settle_s, "max_abs_zd": float(zd.max()), "max_abs_zphi": float(zphi.max()),
            "per_follower_zd": zd.tolist(), "per_follower_zphi": zphi.tolist()}


def summarize_run(rollout: Rollout, dt: float, settle_s: float = SETTLE_S) -> dict[str, Any]:
    """Status, per-follower SPEC section 6 metrics, team totals and the settled error band."""
    team = dict(rollout.team)
    return {
        "status": STATUS_NAMES.get(rollout.status, str(rollout.status)),
        "status_code": int(rollout.status),
        "n_samples": int(rollout.n_samples),
        "stopped_at_s": rollout.n_samples * dt,
        "violations": int(team["violations"]),
        "constraints_kept": bool(rollout.status == RUNNING and team["violations"] == 0),
        "followers": [dict(m) for m in rollout.metrics],
        "team": team,
        "first_command": {"w_v": rollout.log["w_v"][0].tolist(), "w_omega": rollout.log["w_omega"][0].tolist()},
        "band": error_band(rollout, settle_s),
    }


# ---------------------------------------------------------------------------
# Studies.
# ---------------------------------------------------------------------------


def _sign_changes(w: np.ndarray) -> np.ndarray:
    return np.flatnonzero(np.sign(w[1:]) != np.sign(w[:-1])) + 1


def trigger_analysis(rollout: Rollout, dt: float) -> dict[str, Any]:
    """Where the events of each channel fall relative to the zero crossings of the command.

    For each follower and channel: events, sign changes of ``w``; the share of events and of
    time within ``NEAR_SIGN_CHANGE_S`` of a sign change; the share of events fired while the
    held torque is small (``SMALL_TORQUE``) against the share of time the command is that small;
    one-sample (1 ms) intervals and the minimum inter-event time.
    """
    out: dict[str, Any] = {"near_sign_change_s": NEAR_SIGN_CHANGE_S, "small_torque_nm": SMALL_TORQUE,
                           "channels": {}}
    win = int(round(NEAR_SIGN_CHANGE_S / dt))
    for ch in ("v", "omega"):
        w_all, u_all, ev_all = rollout.log[f"w_{ch}"], rollout.log[f"tau_{ch}"], rollout.log[f"event_{ch}"] > 0
        rows = []
        for i in range(w_all.shape[1]):
            w, u, ev = w_all[:, i], u_all[:, i], ev_all[:, i]
            idx = np.flatnonzero(ev)
            flips = _sign_changes(w)
            near = np.zeros(w.size, dtype=bool)
            for k in flips:
                near[max(k - win, 0): k + win + 1] = True
            gaps = np.diff(idx)
            small = SMALL_TORQUE[ch]
            rows.append({
                "events": int(idx.size),
                "sign_changes": int(flips.size),
                "events_near_sign_change": float(near[idx].mean()) if idx.size else None,
                "time_near_sign_change": float(near.mean()),
                "events_small_torque": float((np.abs(u[idx]) < small).mean()) if idx.size else None,
                "time_small_command": float((np.abs(w) < small).mean()),
                "one_sample_intervals": int((gaps == 1).sum()),
                "min_inter_event_s": float(gaps.min() * dt) if gaps.size else None,
                "events_first_second": int((idx < int(round(1.0 / dt))).sum()),
            })
        total_events = sum(r["events"] for r in rows)
        out["channels"][ch] = {
            "followers": rows,
            "events": total_events,
            "events_near_sign_change": float(
                sum(r["events_near_sign_change"] * r["events"] for r in rows if r["events"]) / total_events
            ),
            "time_near_sign_change": float(np.mean([r["time_near_sign_change"] for r in rows])),
            "events_small_torque": float(
                sum(r["events_small_torque"] * r["events"] for r in rows if r["events"]) / total_events
            ),
            "time_small_command": float(np.mean([r["time_small_command"] for r in rows])),
        }
    return out


def steady_state_check(rollout: Rollout, cfg: PaperControllerConfig) -> dict[str, Any]:
    """Predict the residual ``|z_d|`` band from the uncompensated damping drift and compare.

    At the leader's speed peaks (``|v| = sqrt 2`` m/s, ``v_dot = 0``) the torque must cancel
    ``f_v = -v (d11 + d22) / (2 (m11 + m12))``. Since ``w ~ -(1 + lambda)|rho| sign(z_v)`` and
    ``rho ~ -(c_v + 1/2 + q_v) z_v / m1bar`` (the fuzzy term ~ ``z_v |phi|^2`` adds < 1 to the gain
    and is neglected), that needs ``|z_v| = |f_v| / ((1 + lambda)(c_v + 1/2 + q_v))``; with ``v``
    following the leader, (16) gives ``z_v ~ -k_d z_d``, so ``|z_d| ~ |z_v| / k_d``.
    """
    p = cfg.nominal
    v_peak = math.sqrt(2.0)
    f_v = v_peak * (p.d11 + p.d22) / (2.0 * (p.m11 + p.m12))
    q_v = (p.m1bar * cfg.lambar / (1.0 - cfg.lam)) ** 2
    z_v = f_v / ((1.0 + cfg.lam) * (cfg.c_v + 0.5 + q_v))
    band = error_band(rollout)
    return {"v_peak": v_peak, "drift_f_v_at_peak": -f_v, "drift_gain_per_mps": -f_v / v_peak,
            "predicted_abs_zv": z_v, "predicted_abs_zd": z_v / cfg.k_d,
            "measured_max_abs_zd_after_settle": band["max_abs_zd"]}


def _printed_law_unconstrained(scenario: ScenarioConfig) -> dict[str, Any]:
    """The printed ``+sigma`` law with the constraint checks switched off, to see where it ends.

    The engine stops an episode at the first violation of (7)-(8), before the states overflow.
    To measure when the printed law actually diverges, this run widens the engine's constraint
    and barrier rows to infinity (kb = inf also zeroes the BLF terms, so the controller is the
    printed law without barrier) and lets the team run until a state is non-finite.
    """
    cfg = replace(PaperControllerConfig(), use_barrier=False)
    controller, trigger = make_baseline("paper_printed", cfg)
    episode = scenario.build(np.random.default_rng(SEED))
    engine = Engine(scenario.spec, controller, trigger, dt=scenario.dt)
    engine.formation[:, [F_DCOL]] = -np.inf  # the rows reset_team writes
    engine.formation[:, [F_DCON, F_PHICON, F_KBD, F_KBPHI]] = np.inf
    engine.reset_team(0, episode.states, episode.plant_rows, episode.dist_rows)
    K = scenario.n_steps
    log = np.full((1, K, scenario.n_followers, len(LOG_FIELDS)), np.nan)
    engine.advance(scenario.leader_track(), K, log=log)
    done = int(engine.step_count[0])
    w_v = np.abs(log[0, :done, :, LOG_FIELDS.index("w_v")])
    return {"status": STATUS_NAMES[int(engine.status[0])], "stopped_at_s": done * scenario.dt,
            "peak_abs_w_v_before_stop": float(np.nanmax(w_v))}


def _slope(x: np.ndarray, y: np.ndarray) -> float:
    """Least-squares slope of ``y`` over ``x`` from exactly rounded sums (``math.fsum``): the same
    bits on every machine, where a LAPACK fit's depend on the build and the CPU."""
    xm = math.fsum(x) / x.size
    ym = math.fsum(y) / y.size
    dx = x - xm
    return math.fsum(dx * (y - ym)) / math.fsum(dx * dx)


def printed_law_study(scenario: ScenarioConfig, rollout: Rollout) -> dict[str, Any]:
    """The adaptive law as printed (``+sigma G``): when the run ends and how fast ``w`` grows.

    The growth rate is the slope of ``log max_i |w_v,i|`` (running maximum) over 6-11 s; the
    linear part of ``G_dot = Gamma (z phi + sigma G)`` predicts ``Gamma sigma`` = 1 /s.
    """
    env = np.maximum.accumulate(np.abs(rollout.log["w_v"]).max(axis=1))
    fit = (rollout.t >= 6.0) & (rollout.t <= 11.0)
    rate = _slope(rollout.t[fit], log_array(env[fit])) if fit.sum() > 10 else None
    return {
        "engine_run": {"status": STATUS_NAMES.get(rollout.status, str(rollout.status)),
                       "stopped_at_s": rollout.n_samples * scenario.dt,
                       "peak_tau_v": max(m["peak_tau_v"] for m in rollout.metrics),
                       "peak_tau_omega": max(m["peak_tau_omega"] for m in rollout.metrics),
                       "peak_abs_w_v": float(np.abs(rollout.log["w_v"]).max())},
        "growth_rate_per_s": rate,
        "unconstrained_run": _printed_law_unconstrained(scenario),
    }


def _metrics_row(r: Rollout) -> dict[str, Any]:
    t = r.team
    return {"status": STATUS_NAMES.get(r.status, str(r.status)), "n_v": t["n_v"], "n_omega": t["n_omega"],
            "saving_paper": t["saving_paper"], "saving_per_channel": t["saving_per_channel"],
            "rms_zd": t["rms_zd"], "rms_zphi": t["rms_zphi"], "max_zd_ratio": t["max_zd_ratio"],
            "max_zphi_ratio": t["max_zphi_ratio"], "violations": t["violations"], "energy": t["energy"]}


# ---------------------------------------------------------------------------
# Markdown.
# ---------------------------------------------------------------------------


def _md_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100.0 * x:.2f}%"


def _f(x: float | None, digits: int = 4) -> str:
    return "n/a" if x is None else f"{x:.{digits}f}"


_HEADER = "<!-- generated by `python -m baselines.reproduce_paper`; do not edit by hand -->\n\n"


def table3_markdown(summary: Mapping[str, Any]) -> str:
    """Our Table 3 beside the paper's, with both saving ratios (SPEC section 6 names)."""
    pt = PAPER_TABLE3
    N = pt["N"]
    rows = []
    for i, m in enumerate(summary["followers"]):
        pv, pw = pt["n_v"][i], pt["n_omega"][i]
        rows.append([f"Robot {i + 1}", pv, m["n_v"], pw, m["n_omega"], N, summary["n_samples"],
                     _pct(pt["saving"][i]), _pct(m["saving_paper"]),
                     _pct(1 - (pv + pw) / (2 * N)), _pct(m["saving_per_channel"])])
    tot, team = pt["total"], summary["team"]
    rows.append(["**Total**", tot["n_v"], team["n_v"], tot["n_omega"], team["n_omega"], tot["N"],
                 summary["n_samples"] * len(summary["followers"]), _pct(tot["saving"]),
                 _pct(team["saving_paper"]), _pct(1 - (tot["n_v"] + tot["n_omega"]) / (2 * tot["N"])),
                 _pct(team["saving_per_channel"])])
    headers = ["", "n_v paper", "n_v ours", "n_omega paper", "n_omega ours", "N paper", "N ours",
               "saving_paper (paper)", "saving_paper (ours)", "saving_per_channel (paper, recomputed)",
               "saving_per_channel (ours)"]
    text = _HEADER + "# Table 3: triggered times, the paper's and ours\n\n"
    text += (
        "Paper scenario (SPEC section 5), `paper` baseline, T = 20 s, dt = 1 ms, "
        f"status **{summary['status']}**, {summary['violations']} constraint violations.\n\n"
        "* `saving_paper = 1 - (n_v + n_omega) / N` is the paper's \"resource saving ratio\": two channels "
        "counted against one sample count, so continuous updating scores -100%.\n"
        "* `saving_per_channel = 1 - (n_v + n_omega) / (2 N)` counts every channel's samples; the paper "
        "column is recomputed from its own counts.\n"
        "* Both counts include the send at t = 0.\n\n"
    )
    return text + _md_table(headers, rows)


def baselines_markdown(runs: Mapping[str, Mapping[str, Any]], printed: Mapping[str, Any]) -> str:
    headers = ["baseline", "status", "violations", "n_v", "n_omega", "saving_paper", "saving_per_channel",
               "rms z_d [m]", "rms z_phi [rad]", f"max abs z_d, t>={SETTLE_S:g}s [m]",
               f"max abs z_phi, t>={SETTLE_S:g}s [rad]", "max z_d/kb", "max z_phi/kb",
               "peak tau_v [N m]", "peak tau_omega [N m]", "energy [N^2 m^2 s]"]
    rows = []
    for name, s in runs.items():
        t = s["team"]
        rows.append([f"`{name}`", s["status"] + ("" if s["status"] == "ok" else f" at {s['stopped_at_s']:.3f} s"),
                     s["violations"], t["n_v"], t["n_omega"], _pct(t["saving_paper"]),
                     _pct(t["saving_per_channel"]), _f(t["rms_zd"]), _f(t["rms_zphi"]),
                     _f(s["band"]["max_abs_zd"]), _f(s["band"]["max_abs_zphi"]), _f(t["max_zd_ratio"], 3),
                     _f(t["max_zphi_ratio"], 3), f"{max(m['peak_tau_v'] for m in s['followers']):.4g}",
                     f"{max(m['peak_tau_omega'] for m in s['followers']):.4g}", f"{t['energy']:.4g}"])
    ref = runs["paper_continuous"]["team"]
    et = runs["paper"]["team"]
    text = _HEADER + "# Comparison baselines on the paper scenario\n\n" + _md_table(headers, rows)
    text += (
        f"\nEvent-triggered vs continuous updating: rms z_d {et['rms_zd']:.5f} vs {ref['rms_zd']:.5f} m "
        f"({100 * (et['rms_zd'] / ref['rms_zd'] - 1):+.2f}%), rms z_phi {et['rms_zphi']:.5f} vs "
        f"{ref['rms_zphi']:.5f} rad ({100 * (et['rms_zphi'] / ref['rms_zphi'] - 1):+.2f}%).\n\n"
        "`paper_printed` is the adaptive law exactly as printed (`+ sigma G`). The engine ends the "
        f"episode at the first violation of (7)-(8): {printed['engine_run']['status']} at "
        f"{printed['engine_run']['stopped_at_s']:.3f} s with |w_v| up to "
        f"{printed['engine_run']['peak_abs_w_v']:.3g} N m, growing at "
        f"{printed['growth_rate_per_s']:.3f} /s (Gamma sigma = 1 /s). With the constraint checks "
        f"removed (and hence no barrier term) the run ends {printed['unconstrained_run']['status']} at "
        f"{printed['unconstrained_run']['stopped_at_s']:.3f} s.\n"
    )
    return text


def robustness_markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    cases = list(dict.fromkeys(r["case"] for r in rows))
    summary = []
    for case in cases:
        sel = [r for r in rows if r["case"] == case]
        line = [f"`{case}`", sel[0]["description"], len({r["seed"] for r in sel})]
        for b in COMPARISON_BASELINES:
            rb = [r for r in sel if r["baseline"] == b]
            kept = sum(r["status"] == "ok" and r["violations"] == 0 for r in rb)
            worst = max(r["rms_zd"] for r in rb)
            line.append(f"{kept}/{len(rb)} kept, rms z_d <= {worst:.3f}")
        summary.append(line)
    text = _HEADER + "# Robustness: perturbed plants and wheel disturbances\n\n"
    text += ("The controllers use the nominal parameters; the plant is perturbed (`param_scale`, "
             "`param_spread`) or disturbed (`disturbance_*`). \"kept\" = the 20 s run ended with no "
             "violation of (7)-(8).\n\n")
    text += _md_table(["case", "perturbation", "seeds"] + [f"`{b}`" for b in COMPARISON_BASELINES], summary)
    detail = [[f"`{r['case']}`", r["seed"], f"`{r['baseline']}`", r["status"], r["violations"],
               _f(r["max_zd_ratio"], 3), _f(r["max_zphi_ratio"], 3), _f(r["rms_zd"]), _f(r["rms_zphi"]),
               r["n_v"], r["n_omega"], _pct(r["saving_per_channel"])] for r in rows]
    text += "\n## Every run\n\n" + _md_table(
        ["case", "seed", "baseline", "status", "violations", "max z_d/kb", "max z_phi/kb", "rms z_d [m]",
         "rms z_phi [rad]", "n_v", "n_omega", "saving_per_channel"], detail)
    return text


def sweep_markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    text = _HEADER + "# Case 1 (Figure 9): design parameters against error and control energy\n\n"
    text += ("`zbar_d = sum_i |z_d,i|` as in the paper; mean and max over t >= 5 s. Energy = "
             "sum over followers of the integral of tau_v^2 + tau_omega^2 [N^2 m^2 s].\n\n")
    body = [[r["label"], r["status"], _f(r["mean_zbar_d_after_5s"]), _f(r["max_zbar_d_after_5s"]),
             _f(r["rms_zd"]), _f(r["rms_zphi"]), f"{r['energy']:.4g}", r["n_v"], r["n_omega"]] for r in rows]
    return text + _md_table(["parameters", "status", "mean zbar_d [m]", "max zbar_d [m]", "rms z_d [m]",
                             "rms z_phi [rad]", "energy", "n_v", "n_omega"], body)


def case2_markdown(case2: Mapping[str, Any]) -> str:
    text = _HEADER + f"# Case 2 (Figures 10-11): external wheel disturbance ({CASE2_LABEL})\n\n"
    rows = []
    for key, label in (("nominal", "no disturbance"), ("disturbed", CASE2_LABEL)):
        s = case2[key]
        t = s["team"]
        rows.append([label, s["status"], s["violations"], _f(t["rms_zd"]), _f(t["rms_zphi"]),
                     _f(s["band"]["max_abs_zd"]), _f(s["band"]["max_abs_zphi"]), t["n_v"], t["n_omega"],
                     _pct(t["saving_per_channel"])])
    return text + _md_table(["run", "status", "violations", "rms z_d [m]", "rms z_phi [rad]",
                             f"max abs z_d, t>={SETTLE_S:g}s [m]", f"max abs z_phi, t>={SETTLE_S:g}s [rad]",
                             "n_v", "n_omega", "saving_per_channel"], rows)


def trigger_markdown(analysis: Mapping[str, Any], sensitivity: Sequence[Mapping[str, Any]],
                     adaptation: Sequence[Mapping[str, Any]], steady: Mapping[str, Any]) -> str:
    text = _HEADER + "# Trigger analysis, adaptation study and the steady error band\n\n"
    text += (f"## Where the events fall (paper run)\n\nNear = within +-{NEAR_SIGN_CHANGE_S * 1e3:.0f} ms of a "
             "sign change of the command w; small = held torque below "
             f"{SMALL_TORQUE['v']:g} N m (tau_v) / {SMALL_TORQUE['omega']:g} N m (tau_omega).\n\n")
    rows = []
    for ch, data in analysis["channels"].items():
        for i, r in enumerate(data["followers"]):
            rows.append([f"tau_{ch}", i + 1, r["events"], r["sign_changes"], _pct(r["events_near_sign_change"]),
                         _pct(r["time_near_sign_change"]), _pct(r["events_small_torque"]),
                         _pct(r["time_small_command"]), r["one_sample_intervals"], r["events_first_second"]])
        rows.append([f"tau_{ch}", "all", data["events"], "", _pct(data["events_near_sign_change"]),
                     _pct(data["time_near_sign_change"]), _pct(data["events_small_torque"]),
                     _pct(data["time_small_command"]), "", ""])
    text += _md_table(["channel", "robot", "events", "sign changes of w", "events near", "time near",
                       "events at small torque", "time at small command", "1 ms intervals",
                       "events in first 1 s"], rows)
    text += "\n## Threshold sensitivity (event-triggered vs continuous with the same constants)\n\n"
    text += _md_table(
        ["setting", "status", "n_v", "n_omega", "saving_per_channel", "rms z_d ET [m]", "rms z_d continuous [m]"],
        [[r["label"], r["status"], r["n_v"], r["n_omega"], _pct(r["saving_per_channel"]), _f(r["rms_zd"], 5),
          _f(r["rms_zd_continuous"], 5)] for r in sensitivity])
    text += "\n## Adaptation study: Gamma and sigma of (36)-(37)\n\n"
    text += _md_table(
        ["Gamma", "sigma", "status", "rms z_d [m]", "rms z_phi [rad]", f"max abs z_d, t>={SETTLE_S:g}s [m]",
         "n_v", "n_omega", "energy"],
        [[f"{r['Gamma']:g}", f"{r['sigma']:g}", r["status"], _f(r["rms_zd"]), _f(r["rms_zphi"]),
          _f(r["max_abs_zd_after_settle"]), r["n_v"], r["n_omega"], f"{r['energy']:.4g}"] for r in adaptation])
    text += (
        "\n## Steady error band from the uncompensated drift\n\n"
        f"At |v| = {steady['v_peak']:.3f} m/s the damping drift is f_v = {steady['drift_f_v_at_peak']:.2f} m/s^2 "
        f"({steady['drift_gain_per_mps']:.2f} v). Cancelling it with w ~ -(1 + lambda)|rho| sign(z_v) needs "
        f"|z_v| = {steady['predicted_abs_zv']:.3f} m/s, i.e. |z_d| ~ |z_v| / k_d = "
        f"{steady['predicted_abs_zd']:.4f} m; measured max |z_d| after {SETTLE_S:g} s: "
        f"{steady['measured_max_abs_zd_after_settle']:.4f} m.\n"
    )
    return text


def index_markdown(files: Mapping[str, str]) -> str:
    text = _HEADER + "# Reproduction of Section 4 (Appl. Sci. 2025, 15, 2827)\n\n"
    text += "Regenerate with `python -m baselines.reproduce_paper --out docs/reproduction`. " \
            "Discussion: [`docs/paper_deviations.md`](../paper_deviations.md).\n\n"
    return text + _md_table(["file", "content"], [[f"[`{k}`]({k})", v] for k, v in files.items()])


# ---------------------------------------------------------------------------
# The command.
# ---------------------------------------------------------------------------


def reproduce(out: Path | str, figures: bool = True, progress: Callable[[str], None] = print
              ) -> dict[str, Any]:
    """Run every study, write the files to ``out`` and return the results dictionary."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    scenario = paper_scenario()
    dt = scenario.dt
    cfg = PaperControllerConfig()
    written: dict[str, str] = {}
    started = time.perf_counter()

    def note(msg: str) -> None:
        progress(f"[{time.perf_counter() - started:6.2f} s] {msg}")

    # Paper scenario with every baseline (the first call also loads numba's cache).
    note("paper scenario: paper, paper_continuous, paper_no_barrier, computed_torque, paper_printed")
    rollouts = {name: run(name, scenario) for name in (*COMPARISON_BASELINES, "paper_printed")}
    runs = {name: summarize_run(r, dt) for name, r in rollouts.items()}
    main_run = rollouts["paper"]

    note("printed +sigma law: growth rate and unconstrained run")
    printed = printed_law_study(scenario, rollouts["paper_printed"])

    note(f"robustness: {len(ROBUSTNESS_CASES)} cases x {len(COMPARISON_BASELINES)} baselines")
    robustness = []
    for case in ROBUSTNESS_CASES:
        case_scenario = paper_scenario(**case.overrides)
        for seed in case.seeds:
            for name in COMPARISON_BASELINES:
                r = rollouts[name] if not case.overrides else run(name, case_scenario, seed=seed)
                robustness.append({"case": case.name, "description": case.description, "seed": seed,
                                   "baseline": name, **_metrics_row(r)})

    note("Case 1 sweep (Figure 9): k_d = k_phi and c_v = c_omega")
    sweep_runs: dict[str, list[tuple[str, Rollout, float]]] = {"k": [], "c": []}
    sweep_rows = []
    for key, values, build in (("k", SWEEP_GAINS, lambda x: replace(cfg, k_d=x, k_phi=x)),
                               ("c", SWEEP_C, lambda x: replace(cfg, c_v=x, c_omega=x))):
        for x in values:
            label = f"k_d = k_phi = {x:g}" if key == "k" else f"c_v = c_omega = {x:g}"
            r = main_run if x == (cfg.k_d if key == "k" else cfg.c_v) else run("paper", scenario, build(x))
            zbar = np.abs(r.log["z_d"]).sum(axis=1)
            late = r.t >= 5.0
            sweep_runs[key].append((label, r, r.team["energy"]))
            sweep_rows.append({"label": label, **_metrics_row(r), "mean_zbar_d_after_5s": float(zbar[late].mean()),
                               "max_zbar_d_after_5s": float(zbar[late].max())})

    note(f"Case 2: wheel disturbance {CASE2_LABEL}")
    disturbed = run("paper", paper_scenario(**CASE2_DISTURBANCE))
    case2 = {"disturbance": CASE2_DISTURBANCE, "nominal": runs["paper"], "disturbed": summarize_run(disturbed, dt)}

    note("trigger analysis, threshold sensitivity, adaptation study")
    analysis = trigger_analysis(main_run, dt)
    sensitivity = []
    for label, overrides in TRIGGER_SENSITIVITY:
        c = replace(cfg, **overrides)
        r_et = main_run if not overrides else run("paper", scenario, c)
        r_ct = rollouts["paper_continuous"] if not overrides else run("paper_continuous", scenario, c)
        sensitivity.append({"label": label, "overrides": dict(overrides), **_metrics_row(r_et),
                            "rms_zd_continuous": r_ct.team["rms_zd"]})
    adaptation = []
    for gain, sigma in ADAPTATION_GRID:
        r = main_run if (gain, sigma) == (cfg.Gamma, cfg.sigma) else run(
            "paper", scenario, replace(cfg, Gamma=gain, sigma=sigma))
        adaptation.append({"Gamma": gain, "sigma": sigma, **_metrics_row(r),
                           "max_abs_zd_after_settle": error_band(r)["max_abs_zd"]})
    steady = steady_state_check(main_run, cfg)

    results = jsonable({
        "command": "python -m baselines.reproduce_paper --out DIR",
        "scenario": {"n_followers": scenario.n_followers, "leader": "paper (x0 = y0 = sin t)",
                     "episode_seconds": scenario.episode_seconds, "dt": dt, "n_samples": scenario.n_steps,
                     "spacing": scenario.spacing, "d_des": scenario.d_des, "d_col": scenario.d_col,
                     "d_con": scenario.d_con, "phi_con": scenario.phi_con, "kb_d": scenario.spec.kb_d.tolist(),
                     "kb_phi": scenario.spec.kb_phi.tolist(), "seed": SEED},
        "controller_config": asdict(cfg),
        "settle_s": SETTLE_S,
        "paper_table3": PAPER_TABLE3,
        "runs": runs,
        "printed_law": printed,
        "robustness": robustness,
        "sweep": sweep_rows,
        "case2": case2,
        "trigger_analysis": analysis,
        "trigger_sensitivity": sensitivity,
        "adaptation": adaptation,
        "steady_state": steady,
    })

    note(f"writing tables to {out}")
    docs = {
        "results.json": ("every number (SPEC section 6 names)", json.dumps(results, indent=1, sort_keys=False) + "\n"),
        "table3.md": ("Table 3, the paper's counts beside ours, both saving ratios", table3_markdown(runs["paper"])),
        "baselines.md": ("comparison baselines on the paper scenario", baselines_markdown(runs, printed)),
        "robustness.md": ("perturbed plants and wheel disturbances", robustness_markdown(results["robustness"])),
        "sweep.md": ("Case 1: design parameters, error and energy", sweep_markdown(results["sweep"])),
        "case2.md": ("Case 2: external wheel disturbance", case2_markdown(results["case2"])),
        "trigger_analysis.md": ("event locations, threshold sensitivity, adaptation study, steady band",
                                trigger_markdown(results["trigger_analysis"], results["trigger_sensitivity"],
                                                 results["adaptation"], results["steady_state"])),
    }
    for name, (what, content) in docs.items():
        (out / name).write_text(content)
        written[name] = what

    if figures:
        from . import plots

        note("figures")
        kb_d, kb_phi = float(scenario.spec.kb_d[0]), float(scenario.spec.kb_phi[0])
        fig_jobs = {
            "fig03_trajectories.png": ("Figure 3: trajectories", lambda p: plots.plot_trajectories(main_run, p)),
            "fig04_zd.png": ("Figure 4: z_d [m]", lambda p: plots.plot_errors(main_run, "z_d", kb_d, p)),
            "fig05_zphi.png": ("Figure 5: z_phi [rad]", lambda p: plots.plot_errors(main_run, "z_phi", kb_phi, p)),
            "fig06_torques.png": ("Figure 6: tau_v, tau_omega [N m]", lambda p: plots.plot_torques(main_run, p)),
            "fig07_trigger_tau_v.png": ("Figure 7: triggering sequence of tau_v",
                                        lambda p: plots.plot_trigger_sequence(main_run, "v", p)),
            "fig08_trigger_tau_omega.png": ("Figure 8: triggering sequence of tau_omega",
                                            lambda p: plots.plot_trigger_sequence(main_run, "omega", p)),
            "fig09_sweep.png": ("Figure 9 / Case 1: sum |z_d| for several k and c",
                                lambda p: plots.plot_sweep([("k_d = k_phi (c = 20)", sweep_runs["k"]),
                                                            ("c_v = c_omega (k = 9)", sweep_runs["c"])], p)),
            "fig10_case2_zd.png": ("Figure 10 / Case 2: z_d with and without disturbance",
                                   lambda p: plots.plot_disturbance(main_run, disturbed, "z_d", p, CASE2_LABEL)),
            "fig11_case2_zphi.png": ("Figure 11 / Case 2: z_phi with and without disturbance",
                                     lambda p: plots.plot_disturbance(main_run, disturbed, "z_phi", p, CASE2_LABEL)),
            "fig_zero_crossings.png": ("extra: tau_v events of robot 1 cluster at zero crossings of w_v",
                                       lambda p: plots.plot_zero_crossings(main_run, 0, p)),
        }
        for name, (what, job) in fig_jobs.items():
            job(out / name)
            written[name] = what

    (out / "index.md").write_text(index_markdown(written))
    written["index.md"] = "this index"
    note("done")
    for name in written:
        progress(f"  wrote {out / name}")
    return results


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m baselines.reproduce_paper", description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="output directory (created if missing)")
    parser.add_argument("--no-figures", action="store_true", help="write the JSON and tables only")
    args = parser.parse_args(argv)
    results = reproduce(args.out, figures=not args.no_figures)
    team = results["runs"]["paper"]["team"]
    print(f"paper run: {results['runs']['paper']['status']}, n_v={team['n_v']}, n_omega={team['n_omega']}, "
          f"saving_paper={_pct(team['saving_paper'])}, saving_per_channel={_pct(team['saving_per_channel'])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
