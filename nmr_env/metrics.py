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
  torques; ``energy = sum (tau_v^2 + tau_omega^2) dt`` [N^2 m^2 s].
"""

from __future__ import annotations

import numpy as np

from . import engine as E
from .formation import FormationSpec

__all__ = ["METRIC_NAMES", "summarize"]

METRIC_NAMES = (
    "n_v", "n_omega", "saving_paper", "saving_per_channel", "rms_zd", "rms_zphi", "iae_zd",
    "iae_zphi", "final_zd", "final_zphi", "max_zd_ratio", "max_zphi_ratio", "violations",
    "min_inter_event_s", "peak_tau_v", "peak_tau_omega", "rms_tau_v", "rms_tau_omega", "energy",
)


def summarize(
    metrics: np.ndarray, record: np.ndarray, spec: FormationSpec, dt: float
) -> tuple[list[dict[str, float]], dict[str, float]]:
    """Per-follower metric dicts and team totals for one team's ``(n, N_METRICS)`` accumulators."""
    per = []
    for i in range(metrics.shape[0]):
        m = metrics[i]
        N = max(m[E.MT_NSAMP], 1.0)
        n_ev = m[E.MT_NEV_V] + m[E.MT_NEV_W]
        per.append({
            "n_v": int(m[E.MT_NEV_V]),
            "n_omega": int(m[E.MT_NEV_W]),
            "saving_paper": 1.0 - n_ev / N,
            "saving_per_channel": 1.0 - n_ev / (2.0 * N),
            "rms_zd": float(np.sqrt(m[E.MT_SUM_ZD2] / N)),
            "rms_zphi": float(np.sqrt(m[E.MT_SUM_ZPHI2] / N)),
            "iae_zd": float(m[E.MT_SUM_ABS_ZD] * dt),
            "iae_zphi": float(m[E.MT_SUM_ABS_ZPHI] * dt),
            "final_zd": float(abs(record[i, E.R_ZD])),
            "final_zphi": float(abs(record[i, E.R_ZPHI])),
            "max_zd_ratio": float(max(m[E.MT_MAX_ZD_RATIO], abs(record[i, E.R_ZD]) / spec.kb_d[i])),
            "max_zphi_ratio": float(
                max(m[E.MT_MAX_ZPHI_RATIO], abs(record[i, E.R_ZPHI]) / spec.kb_phi[i])
            ),
            "violations": int(m[E.MT_VIOL]),
            "min_inter_event_s": float(min(m[E.MT_MIN_IET_V], m[E.MT_MIN_IET_W])),
            "peak_tau_v": float(m[E.MT_PEAK_TV]),
            "peak_tau_omega": float(m[E.MT_PEAK_TW]),
            "rms_tau_v": float(np.sqrt(m[E.MT_SUM_TV2] / N)),
            "rms_tau_omega": float(np.sqrt(m[E.MT_SUM_TW2] / N)),
            "energy": float((m[E.MT_SUM_TV2] + m[E.MT_SUM_TW2]) * dt),
        })
    N_team = float(sum(max(metrics[i, E.MT_NSAMP], 1.0) for i in range(metrics.shape[0])))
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
    }
    return per, team
