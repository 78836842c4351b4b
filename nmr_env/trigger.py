"""Event-triggered actuator channel (paper eqs. 26-29, SPEC section 4 [fix]).

Block header
------------
Inputs      the commanded torque ``w`` of a channel at each sample [N m].
State       the held torque ``u`` (zero-order hold between events) and event statistics.
Outputs     ``u``, and whether this sample is an event (a new value is sent).
Rule        relative threshold (Xing et al. 2017): at every sample after ``t = 0`` a new
            value is sent when ``|w - u| >= lambda |u| + lambda2``; the send at ``t = 0``
            always happens and counts. Two comparison rules: ``every_sample`` (continuous
            updating, an event at every sample) and ``absolute`` (``|w - u| >= lambda2``).

Each robot has two channels, ``tau_v`` and ``tau_omega``, each with its own hold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .jit import HOT_INLINE

__all__ = ["TRIGGER_MODES", "TriggerConfig", "apply_trigger", "inter_event_times"]

TRIGGER_MODES = ("relative", "every_sample", "absolute")
MODE_RELATIVE, MODE_EVERY_SAMPLE, MODE_ABSOLUTE = range(3)
T_MODE, T_LAMBDA, T_LAMBDA2 = range(3)
TRIGGER_NPARAM = 3


@dataclass(frozen=True)
class TriggerConfig:
    """Trigger rule and thresholds.

    Args:
        mode: ``"relative"`` (the paper's rule), ``"every_sample"`` or ``"absolute"``.
        lam: relative threshold ``lambda`` in ``[0, 1)`` (paper: 0.01); unused by ``absolute``.
        lam2: absolute threshold ``lambda2 > 0`` [N m] (SPEC [choice]: 0.049).
    """

    mode: str = "relative"
    lam: float = 0.01
    lam2: float = 0.049

    def __post_init__(self):
        if self.mode not in TRIGGER_MODES:
            raise ValueError(f"unknown trigger mode {self.mode!r}; known: {TRIGGER_MODES}")
        if not (math.isfinite(self.lam) and 0.0 <= self.lam < 1.0):
            raise ValueError(f"trigger lam must lie in [0, 1), got {self.lam}")
        if not (math.isfinite(self.lam2) and self.lam2 > 0.0):
            raise ValueError(f"trigger lam2 must be > 0, got {self.lam2}")

    def as_array(self) -> np.ndarray:
        return np.array([TRIGGER_MODES.index(self.mode), self.lam, self.lam2], dtype=np.float64)


@njit(**HOT_INLINE)
def threshold_of(u, mode, lam, lam2):
    """Event threshold for held torque ``u``: ``lam |u| + lam2`` (relative), ``lam2`` (absolute),
    0 (every sample)."""
    rel = lam * abs(u) + lam2
    return rel if mode == MODE_RELATIVE else (lam2 if mode == MODE_ABSOLUTE else 0.0)


@njit(**HOT_INLINE)
def event_of(w, u, first, mode, lam, lam2):
    """Whether a new value is sent: always at the first sample, then by the rule (26)-(29)."""
    return first or mode == MODE_EVERY_SAMPLE or abs(w - u) >= threshold_of(u, mode, lam, lam2)


@njit(**HOT_INLINE)
def threshold(u, tp):
    """Event threshold for held torque ``u`` under trigger parameters ``tp`` (:func:`threshold_of`)."""
    return threshold_of(u, int(tp[T_MODE]), tp[T_LAMBDA], tp[T_LAMBDA2])


@njit(**HOT_INLINE)
def is_event(w, u, first, tp):
    """Whether a new value is sent under trigger parameters ``tp`` (:func:`event_of`)."""
    return event_of(w, u, first, int(tp[T_MODE]), tp[T_LAMBDA], tp[T_LAMBDA2])


@njit(cache=True)
def _apply(w, tp, held, events):
    for c in range(w.shape[1]):
        u = 0.0
        for k in range(w.shape[0]):
            if is_event(w[k, c], u, k == 0, tp):
                u = w[k, c]
                events[k, c] = True
            held[k, c] = u


def apply_trigger(w: np.ndarray, config: TriggerConfig) -> tuple[np.ndarray, np.ndarray]:
    """Run the rule over a command sequence offline.

    Args:
        w: ``(T,)`` or ``(T, C)`` commanded torques, one column per channel, sample 0 first.
    Returns:
        ``(held, events)``: the held torque the actuator applies and the boolean event mask.
    """
    w = np.asarray(w, np.float64)
    squeeze = w.ndim == 1
    w2 = np.ascontiguousarray(w.reshape(w.shape[0], -1))
    held = np.zeros_like(w2)
    events = np.zeros(w2.shape, dtype=np.bool_)
    _apply(w2, config.as_array(), held, events)
    return (held[:, 0], events[:, 0]) if squeeze else (held, events)


def inter_event_times(events: np.ndarray, dt: float) -> np.ndarray:
    """Times between consecutive events of one channel's boolean mask [s]."""
    return np.diff(np.flatnonzero(np.asarray(events))) * dt
