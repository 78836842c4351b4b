"""The agents' observation: one table, and the kernel that writes it from the engine's rows.

:data:`OBSERVATION` is the single definition of the observation vector: each entry's key (its
index is ``O.<key>`` in compiled code), label, bounds, unit and meaning. The env's
``OBSERVATION_FIELDS``, its ``Box`` bounds and the table of its docstring come from it (a test
checks the docstring against :func:`observation_table`).

Entries are measured at the end of a control period. ``alpha`` are the virtual controls
(16)-(17) with the observation's gains ``obs_k_d``, ``obs_k_phi`` and ``kb`` the barrier bounds.
Bounded entries are clipped to their Box (the terminal observation of an ended episode may lie
just outside the barrier set) and unbounded ones to the float32 range; a non-finite value (a
diverged state) reads 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .formation import virtual_controls
from .jit import HOT
from .layout import R, named_constants
from .trigger import T_LAMBDA, T_LAMBDA2, threshold_of

__all__ = ["CHANNEL_FIELDS", "O", "OBSERVATION", "OBSERVATION_FIELDS", "OBS_DIM", "OBS_DIM_CHANNEL", "ObservationEntry",
           "bounds",
           "observation_table", "observe"]


@dataclass(frozen=True)
class ObservationEntry:
    key: str
    """Identifier: the entry's index is ``O.<key>``."""
    label: str
    """The entry as a formula (``OBSERVATION_FIELDS``)."""
    low: float
    high: float
    unit: str
    meaning: str
    channel: bool = False
    """Observed only with ``observe_channel=True`` (what the follower knows of its link)."""


_INF = math.inf
OBSERVATION: tuple[ObservationEntry, ...] = (
    ObservationEntry("z_d", "z_d/kb_d", -1.0, 1.0, "-", "distance error ``z_d / kb_d``"),
    ObservationEntry("z_phi", "z_phi/kb_phi", -1.0, 1.0, "-", "bearing error ``z_phi / kb_phi``"),
    ObservationEntry("e_v", "(v-alpha_v)/v_scale", -_INF, _INF, "-", "``(v - alpha_v) / v_scale``"),
    ObservationEntry("e_omega", "(omega-alpha_omega)/omega_scale", -_INF, _INF, "-",
                     "``(omega - alpha_omega) / omega_scale``"),
    ObservationEntry("v", "v/v_scale", -_INF, _INF, "-", "own ``v / v_scale``"),
    ObservationEntry("omega", "omega/omega_scale", -_INF, _INF, "-", "own ``omega / omega_scale``"),
    ObservationEntry("v_parent", "v_parent/v_scale", -_INF, _INF, "-", "parent's ``v_j / v_scale`` (signed)"),
    ObservationEntry("omega_parent", "omega_parent/omega_scale", -_INF, _INF, "-",
                     "parent's ``omega_j / omega_scale``"),
    ObservationEntry("sin_gamma", "sin(gamma)", -1.0, 1.0, "-", "``sin(gamma)``, ``gamma = phi + psi_i - psi_j``"),
    ObservationEntry("cos_gamma", "cos(gamma)", -1.0, 1.0, "-", "``cos(gamma)``"),
    ObservationEntry("w_v", "w_v/tau_scale", -_INF, _INF, "-", "expert command ``w_v / tau_scale`` (last sample)"),
    ObservationEntry("w_omega", "w_omega/tau_scale", -_INF, _INF, "-", "expert command ``w_omega / tau_scale``"),
    ObservationEntry("u_v", "u_v/tau_scale", -_INF, _INF, "-", "held torque ``u_v / tau_scale``"),
    ObservationEntry("u_omega", "u_omega/tau_scale", -_INF, _INF, "-", "held torque ``u_omega / tau_scale``"),
    ObservationEntry("margin_v", "margin_v", -1.0, 1.0, "-",
                     "``tau_v`` trigger margin ``1 - abs(w + res - u) / (lam abs(u) + lam2)``"),
    ObservationEntry("margin_omega", "margin_omega", -1.0, 1.0, "-",
                     "``tau_omega`` trigger margin (0 under ``every_sample``)"),
    ObservationEntry("parent_msg_age", "parent_msg_age", 0.0, _INF, "s",
                     "age of the parent information held (``observe_channel``)", channel=True),
    ObservationEntry("comm_events", "comm_events", 0.0, _INF, "-",
                     "messages sent to the follower in the period (``observe_channel``)", channel=True),
)
O = named_constants("nmr_env.observation.O", {e.key: k for k, e in enumerate(OBSERVATION)})
"""Index of every observation entry (a module-level constant in compiled code)."""
OBS_DIM = sum(1 for e in OBSERVATION if not e.channel)
"""Entries of the default observation; ``observe_channel=True`` appends the channel entries."""
OBS_DIM_CHANNEL = len(OBSERVATION)
OBSERVATION_FIELDS = tuple(e.label for e in OBSERVATION if not e.channel)
CHANNEL_FIELDS = tuple(e.label for e in OBSERVATION if e.channel)
# Observation parameter row: the virtual controls' gains and the scales.
P_KD, P_KPHI, P_VSCALE, P_WSCALE, P_TAUSCALE = range(5)
N_PARAMS = 5
F32_MAX = 3.0e38  # unbounded entries must survive the cast to float32


def bounds(channel: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` of one agent's observation, float32 (the same for every follower: the
    errors are normalised by its barrier bounds); with ``channel`` the channel entries too."""
    entries = [e for e in OBSERVATION if channel or not e.channel]
    return np.array([e.low for e in entries], np.float32), np.array([e.high for e in entries], np.float32)


def _bound(x: float) -> str:
    return "Inf" if x == _INF else ("-Inf" if x == -_INF else f"{x:g}")


def observation_table() -> str:
    """The markdown table of :class:`nmr_env.env.FormationEnv`'s docstring."""
    width = max(len(e.meaning) for e in OBSERVATION)
    lines = [f"| Num | {'Observation'.ljust(width)} | Min  | Max | Unit |",
             f"|-----|{'-' * (width + 2)}|------|-----|------|"]
    for k, e in enumerate(OBSERVATION):
        lines.append(f"| {k:<3d} | {e.meaning.ljust(width)} | {_bound(e.low):<4s} | {_bound(e.high):<3s} | "
                     f"{e.unit:<4s} |")
    return "\n".join(lines)


@njit(**HOT)
def _clip_finite(x, lo, hi):
    """``x`` clipped to ``[lo, hi]``; 0 when not finite (a diverged state)."""
    if not math.isfinite(x):
        return 0.0
    return min(hi, max(lo, x))


@njit(**HOT)
def observe(lanes, params, code, tp, obs):
    """Write one team's observation ``obs`` ``(n, OBS_DIM)`` from its rows ``lanes`` ``(n, W)``
    (observation parameters ``params``, trigger rule ``code`` with parameters ``tp``)."""
    vs = params[P_VSCALE]
    ws = params[P_WSCALE]
    ts = params[P_TAUSCALE]
    for i in range(lanes.shape[0]):
        q = lanes[i]
        o = obs[i]
        a_v, a_w = virtual_controls(q[R.d], q[R.cos_phi], q[R.sin_phi], q[R.cos_gamma], q[R.sin_gamma], q[R.v],
                                    q[R.v_j], q[R.z_d], q[R.z_phi], params[P_KD], params[P_KPHI])
        o[O.z_d] = _clip_finite(q[R.z_d] / q[R.kb_d], -1.0, 1.0)
        o[O.z_phi] = _clip_finite(q[R.z_phi] / q[R.kb_phi], -1.0, 1.0)
        o[O.e_v] = _clip_finite((q[R.v] - a_v) / vs, -F32_MAX, F32_MAX)
        o[O.e_omega] = _clip_finite((q[R.omega] - a_w) / ws, -F32_MAX, F32_MAX)
        o[O.v] = _clip_finite(q[R.v] / vs, -F32_MAX, F32_MAX)
        o[O.omega] = _clip_finite(q[R.omega] / ws, -F32_MAX, F32_MAX)
        o[O.v_parent] = _clip_finite(q[R.v_j] / vs, -F32_MAX, F32_MAX)
        o[O.omega_parent] = _clip_finite(q[R.omega_j] / ws, -F32_MAX, F32_MAX)
        o[O.sin_gamma] = _clip_finite(q[R.sin_gamma], -1.0, 1.0)
        o[O.cos_gamma] = _clip_finite(q[R.cos_gamma], -1.0, 1.0)
        o[O.w_v] = _clip_finite(q[R.w_v] / ts, -F32_MAX, F32_MAX)
        o[O.w_omega] = _clip_finite(q[R.w_omega] / ts, -F32_MAX, F32_MAX)
        o[O.u_v] = _clip_finite(q[R.u_v] / ts, -F32_MAX, F32_MAX)
        o[O.u_omega] = _clip_finite(q[R.u_omega] / ts, -F32_MAX, F32_MAX)
        o[O.margin_v] = _margin(q[R.cmd_v], q[R.u_v], code, tp, q[R.th_scale_v])
        o[O.margin_omega] = _margin(q[R.cmd_omega], q[R.u_omega], code, tp, q[R.th_scale_omega])
        if o.shape[0] > O.comm_events:
            o[O.parent_msg_age] = _clip_finite((q[R.sample] - q[R.msg_sent]) * q[R.dt], 0.0, F32_MAX)
            o[O.comm_events] = _clip_finite(q[R.call_comm], 0.0, F32_MAX)


@njit(**HOT)
def _margin(cmd, u, code, tp, scale):
    th = threshold_of(u, code, tp[T_LAMBDA], tp[T_LAMBDA2]) * scale  # scale 1 unless the agent sets it
    if th > 0.0:
        return _clip_finite(1.0 - abs(cmd - u) / th, -1.0, 1.0)
    return 0.0
