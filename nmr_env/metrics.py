"""Episode metrics of SPEC section 6, from the engine's per-follower accumulators.

Definitions (N = physics samples of the episode):

- ``n_v``, ``n_omega``: trigger events per channel (the send at t = 0 counts);
- ``saving_paper = 1 - (n_v + n_omega) / N``: Table 3's "resource saving ratio" (two
  channels counted against one sample count, so continuous updating scores -100%);
- ``saving_per_channel = 1 - (n_v + n_omega) / (2 N)``;
- ``rms_zd``, ``rms_zphi``, ``iae_zd = sum |z_d| dt``, ``iae_zphi``; ``final_zd``,
  ``final_zphi`` (absolute values at the last measurement);
- ``max_zd_ratio = max |z_d| / kb_d``, ``max_zphi_ratio``; ``violations`` of (7)-(8);
- ``min_inter_event_s``: smallest time between two events of either channel;
- ``peak_tau_v``, ``peak_tau_omega``, ``rms_tau_v``, ``rms_tau_omega`` of the applied (held)
  torques; ``energy = sum (tau_v^2 + tau_omega^2) dt`` [N^2 m^2 s];
- ``n_comm``: messages the parent sent to the follower (:mod:`nmr_env.channel`; one per sample on
  the ideal channel);
- ``min_distance``: the smallest distance [m] between the follower and any other robot of the team
  (the team's: over every pair); ``n_contact``: samples at which it touched another robot (closer
  than two body radii);
- ``cost``: the episode's safety cost, the sum of ``info[agent]["cost"]`` (:mod:`nmr_env.cost`);
- ``rms_zd_ss``, ``rms_zphi_ss``, ``events_ss``: RMS errors and trigger events (both channels) of
  the steady state, from ``steady_after`` (ScenarioConfig, default 2 s; NaN for an episode that
  ended before); ``settling_s``: the time after which the normalised error
  ``|(z_d/kb_d, z_phi/kb_phi)|`` stays below 10% of its initial value (and below 0.01), 0 when it
  always was (the team's: the slowest follower). Every episode starts with the same transient,
  which dominates the whole-episode RMS.
"""

from __future__ import annotations

import math

import numpy as np

from .formation import FormationSpec
from .layout import R

__all__ = ["METRIC_NAMES", "summarize"]

METRIC_NAMES = (
    "n_v", "n_omega", "saving_paper", "saving_per_channel", "rms_zd", "rms_zphi", "iae_zd",
    "iae_zphi", "final_zd", "final_zphi", "max_zd_ratio", "max_zphi_ratio", "violations",
    "min_inter_event_s", "peak_tau_v", "peak_tau_omega", "rms_tau_v", "rms_tau_omega", "energy", "n_comm",
    "min_distance", "n_contact", "cost", "rms_zd_ss", "rms_zphi_ss", "events_ss", "settling_s",
)


def summarize(lanes: np.ndarray, spec: FormationSpec, dt: float) -> tuple[list[dict[str, float]], dict[str, float]]:
    """Per-follower metric dicts and team totals from one team's engine rows ``(n, N_PERSISTENT)``
    (:attr:`nmr_env.engine.Engine.lanes` of the team)."""
    per = []
    for i in range(lanes.shape[0]):
        m = lanes[i]
        N = max(m[R.n_samples], 1.0)  # errors are the true ones (z_*_true), whatever the sensors report
        n_ev = m[R.n_ev_v] + m[R.n_ev_omega]
        per.append({
            "n_v": int(m[R.n_ev_v]),
            "n_omega": int(m[R.n_ev_omega]),
            "saving_paper": 1.0 - n_ev / N,
            "saving_per_channel": 1.0 - n_ev / (2.0 * N),
            "rms_zd": float(np.sqrt(m[R.sum_zd2] / N)),
            "rms_zphi": float(np.sqrt(m[R.sum_zphi2] / N)),
            "iae_zd": float(m[R.sum_abs_zd] * dt),
            "iae_zphi": float(m[R.sum_abs_zphi] * dt),
            "final_zd": float(abs(m[R.z_d_true])),
            "final_zphi": float(abs(m[R.z_phi_true])),
            "max_zd_ratio": float(max(m[R.max_zd_ratio], abs(m[R.z_d_true]) / spec.kb_d[i])),
            "max_zphi_ratio": float(max(m[R.max_zphi_ratio], abs(m[R.z_phi_true]) / spec.kb_phi[i])),
            "violations": int(m[R.violations]),
            "min_inter_event_s": float(min(m[R.min_iet_v], m[R.min_iet_omega])),
            "peak_tau_v": float(m[R.peak_tau_v]),
            "peak_tau_omega": float(m[R.peak_tau_omega]),
            "rms_tau_v": float(np.sqrt(m[R.sum_tau_v2] / N)),
            "rms_tau_omega": float(np.sqrt(m[R.sum_tau_omega2] / N)),
            "energy": float((m[R.sum_tau_v2] + m[R.sum_tau_omega2]) * dt),
            "n_comm": int(m[R.n_comm]),
            "min_distance": float(min(m[R.min_near], m[R.near])),
            "n_contact": int(m[R.n_contact]),
            "cost": float(m[R.sum_cost]),
            "rms_zd_ss": float(np.sqrt(m[R.sum_zd2_ss] / m[R.n_ss])) if m[R.n_ss] > 0 else math.nan,
            "rms_zphi_ss": float(np.sqrt(m[R.sum_zphi2_ss] / m[R.n_ss])) if m[R.n_ss] > 0 else math.nan,
            "events_ss": int(m[R.n_ev_ss]),
            "settling_s": float(m[R.t_unsettled] + dt) if m[R.t_unsettled] >= 0 else 0.0,
        })
    N_team = float(sum(max(lanes[i, R.n_samples], 1.0) for i in range(lanes.shape[0])))
    n_v = sum(p["n_v"] for p in per)
    n_w = sum(p["n_omega"] for p in per)
    team = {
        "n_v": n_v,
        "n_omega": n_w,
        "saving_paper": 1.0 - (n_v + n_w) / N_team,
        "saving_per_channel": 1.0 - (n_v + n_w) / (2.0 * N_team),
        "rms_zd": float(np.sqrt(np.mean([p["rms_zd"] ** 2 for p in per]))),
        "rms_zphi": float(np.sqrt(np.mean([p["rms_zphi"] ** 2 for p in per]))),
        "max_zd_ratio": max(p["max_zd_ratio"] for p in per),
        "max_zphi_ratio": max(p["max_zphi_ratio"] for p in per),
        "violations": sum(p["violations"] for p in per),
        "min_inter_event_s": min(p["min_inter_event_s"] for p in per),
        "energy": sum(p["energy"] for p in per),
        "n_comm": sum(p["n_comm"] for p in per),
        "min_distance": min(p["min_distance"] for p in per),
        "n_contact": sum(p["n_contact"] for p in per),
        "cost": sum(p["cost"] for p in per),
        "rms_zd_ss": float(np.sqrt(np.mean([p["rms_zd_ss"] ** 2 for p in per]))),
        "rms_zphi_ss": float(np.sqrt(np.mean([p["rms_zphi_ss"] ** 2 for p in per]))),
        "events_ss": sum(p["events_ss"] for p in per),
        "settling_s": max(p["settling_s"] for p in per),
    }
    return per, team
