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

from .formation import FormationSpec
from .layout import R

__all__ = ["METRIC_NAMES", "summarize"]

METRIC_NAMES = (
    "n_v", "n_omega", "saving_paper", "saving_per_channel", "rms_zd", "rms_zphi", "iae_zd",
    "iae_zphi", "final_zd", "final_zphi", "max_zd_ratio", "max_zphi_ratio", "violations",
    "min_inter_event_s", "peak_tau_v", "peak_tau_omega", "rms_tau_v", "rms_tau_omega", "energy",
)


def summarize(lanes: np.ndarray, spec: FormationSpec, dt: float) -> tuple[list[dict[str, float]], dict[str, float]]:
    """Per-follower metric dicts and team totals from one team's engine rows ``(n, N_PERSISTENT)``
    (:attr:`nmr_env.engine.Engine.lanes` of the team)."""
    per = []
    for i in range(lanes.shape[0]):
        m = lanes[i]
        N = max(m[R.n_samples], 1.0)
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
            "final_zd": float(abs(m[R.z_d])),
            "final_zphi": float(abs(m[R.z_phi])),
            "max_zd_ratio": float(max(m[R.max_zd_ratio], abs(m[R.z_d]) / spec.kb_d[i])),
            "max_zphi_ratio": float(max(m[R.max_zphi_ratio], abs(m[R.z_phi]) / spec.kb_phi[i])),
            "violations": int(m[R.violations]),
            "min_inter_event_s": float(min(m[R.min_iet_v], m[R.min_iet_omega])),
            "peak_tau_v": float(m[R.peak_tau_v]),
            "peak_tau_omega": float(m[R.peak_tau_omega]),
            "rms_tau_v": float(np.sqrt(m[R.sum_tau_v2] / N)),
            "rms_tau_omega": float(np.sqrt(m[R.sum_tau_omega2] / N)),
            "energy": float((m[R.sum_tau_v2] + m[R.sum_tau_omega2]) * dt),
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
    }
    return per, team
