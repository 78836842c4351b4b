"""Event-triggered actuator channel (paper eqs. 26-29, SPEC section 4 [fix]).

Block header
------------
Inputs      the commanded torque ``w`` of a channel at each sample [N m].
State       the held torque ``u`` (zero-order hold between events) and, for a dynamic rule, its
            internal variable ``eta`` [N m s] (rows ``u_v``, ``u_omega``, ``eta_v``, ``eta_omega`` of
            :mod:`nmr_env.layout`).
Outputs     ``u``, and whether this sample is an event (a new value is sent).
Rules       with the static margin ``m = lambda |u| + lambda2 - |w - u|``:

            ``relative``      (the paper's, Xing et al. 2017): send when ``m <= 0``, i.e.
                              ``|w - u| >= lambda |u| + lambda2``;
            ``absolute``      send when ``|w - u| >= lambda2``;
            ``every_sample``  send at every sample (continuous updating);
            ``dynamic``       Girard's dynamic rule (IEEE TAC 60(7), 2015): an internal variable
                              follows ``eta_dot = -beta eta + m``, ``eta(0) = eta0``, and the
                              channel sends when ``eta + theta m < 0``.

            The send at ``t = 0`` always happens and counts. Each robot has two channels,
            ``tau_v`` and ``tau_omega``, each with its own hold (and ``eta``).

The dynamic rule at the physics rate: ``m`` is held over a sample, so ``eta`` advances exactly,
``eta_{k+1} = a eta_k + b m_k`` with ``a = exp(-beta dt)``, ``b = (1 - a) / beta`` and ``m_k`` the
margin after the sample's decision (``lambda |w| + lambda2 > 0`` after a send). Between sends
``eta_k + theta m_k >= 0``, so ``eta_{k+1} >= eta_k (a - b / theta)``: ``eta`` stays >= 0 when
``theta >= b / a = (exp(beta dt) - 1) / beta`` (about ``dt``), which the engine checks. Since a send
needs ``m < -eta / theta <= 0``, the dynamic rule sends only at samples where the relative rule
with the same ``lambda, lambda2`` would, given the same held value; ``theta -> inf`` is the
relative rule.

Rules are named in :mod:`nmr_env.registry` (``make_trigger("dynamic", beta=5.0)``). A rule is a
branch of :func:`decide`; adding one is a code here, its branch, and its registration
(``docs/architecture.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial

import numpy as np
from numba import njit

from . import detmath
from .jit import CACHED, HOT_INLINE
from .registry import register_trigger

__all__ = ["TRIGGER_MODES", "TriggerConfig", "apply_trigger", "inter_event_times"]

TRIGGER_MODES = ("relative", "every_sample", "absolute", "dynamic")
MODE_RELATIVE, MODE_EVERY_SAMPLE, MODE_ABSOLUTE, MODE_DYNAMIC = range(4)
# Layout of the engine's trigger parameter row (TriggerConfig.params).
T_LAMBDA, T_LAMBDA2, T_THETA, T_ETA0, T_DECAY, T_GAIN = range(6)
TRIGGER_NPARAM = 6


def _number(name: str, value, ok, allowed: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"trigger {name} must be a number, got {value!r}")
    value = float(value)
    if not (math.isfinite(value) and ok(value)):
        raise ValueError(f"trigger {name} must {allowed}, got {value!r}")
    return value


@dataclass(frozen=True)
class TriggerConfig:
    """Trigger rule and its parameters (module docstring).

    Args:
        mode: ``"relative"`` (the paper's rule), ``"every_sample"``, ``"absolute"`` or ``"dynamic"``.
        lam: relative threshold ``lambda`` in ``[0, 1)`` (paper: 0.01); used by ``relative`` and
            ``dynamic``.
        lam2: absolute threshold ``lambda2 > 0`` [N m] (SPEC [choice]: 0.049).
        beta: decay rate ``beta > 0`` of the dynamic rule's ``eta`` [1/s].
        theta: weight ``theta > 0`` of the margin in the dynamic rule [s]; at least
            ``(exp(beta dt) - 1) / beta`` (about ``dt``) so that ``eta`` stays >= 0.
        eta0: ``eta(0) >= 0`` [N m s], the dynamic rule's initial allowance.
    """

    mode: str = "relative"
    lam: float = 0.01
    lam2: float = 0.049
    beta: float = 10.0
    theta: float = 0.05
    eta0: float = 0.0

    def __post_init__(self):
        if self.mode not in TRIGGER_MODES:
            raise ValueError(f"unknown trigger mode {self.mode!r}; known: {TRIGGER_MODES}")
        _number("lam", self.lam, lambda v: 0.0 <= v < 1.0, "lie in [0, 1)")
        _number("lam2", self.lam2, lambda v: v > 0.0, "be > 0")
        _number("beta", self.beta, lambda v: v > 0.0, "be > 0")
        _number("theta", self.theta, lambda v: v > 0.0, "be > 0")
        _number("eta0", self.eta0, lambda v: v >= 0.0, "be >= 0")

    @property
    def code(self) -> int:
        """The rule's branch in :func:`decide`."""
        return TRIGGER_MODES.index(self.mode)

    def check_dt(self, dt: float) -> None:
        """Raise ``ValueError`` when the dynamic rule's ``eta`` could turn negative at sample period ``dt``."""
        if self.mode != "dynamic":
            return
        least = detmath.expm1(self.beta * dt) / self.beta
        if self.theta < least:
            raise ValueError(f"trigger theta={self.theta} is too small for dt={dt}: the dynamic rule keeps eta >= 0 "
                             f"only for theta >= (exp(beta dt) - 1) / beta = {least:.6g} s (beta={self.beta})")

    def params(self, dt: float) -> np.ndarray:
        """The engine's parameter row at sample period ``dt`` (layout ``T_*``)."""
        self.check_dt(dt)
        decay = detmath.exp(-self.beta * dt)
        return np.array([self.lam, self.lam2, self.theta, self.eta0, decay,
                         -detmath.expm1(-self.beta * dt) / self.beta])


for _mode in TRIGGER_MODES:
    register_trigger(_mode, partial(TriggerConfig, _mode))


@njit(**HOT_INLINE)
def threshold_of(u, code, lam, lam2):
    """The static event threshold for held torque ``u``: ``lam |u| + lam2`` (relative, dynamic),
    ``lam2`` (absolute), 0 (every sample)."""
    rel = lam * abs(u) + lam2
    return lam2 if code == MODE_ABSOLUTE else (0.0 if code == MODE_EVERY_SAMPLE else rel)


@njit(**HOT_INLINE)
def static_event(code, w, u, first, p):
    """Whether a stateless rule (``relative``, ``absolute``, ``every_sample``) sends command ``w``
    over the held ``u``: always at the first sample, then by the rule (26)-(29)."""
    lam2 = p[T_LAMBDA2]
    gap = abs(w - u)
    fired = gap >= p[T_LAMBDA] * abs(u) + lam2
    fired = (gap >= lam2) if code == MODE_ABSOLUTE else fired
    return first or code == MODE_EVERY_SAMPLE or fired


@njit(**HOT_INLINE)
def dynamic_event(w, u, eta, first, p, sent):
    """Girard's dynamic rule: ``(event, eta after the sample)`` for the compared point ``w``, held
    ``u``, the internal variable ``eta`` (``eta0`` at the first sample; module docstring) and
    ``sent``, what ``u`` becomes on an event. ``sent`` is ``w`` itself except for an agent that
    scales its thresholds (``stages.actuate``), where ``w`` is a point whose gap to ``u`` is the
    command's gap over the scale: after a send the gap is 0 and the margin is that of the command
    now held, ``lam |sent| + lam2``, not of the scaled point."""
    lam, lam2 = p[T_LAMBDA], p[T_LAMBDA2]
    eta_now = p[T_ETA0] if first else eta
    margin = lam * abs(u) + lam2 - abs(w - u)
    event = first or eta_now + p[T_THETA] * margin < 0.0
    margin_after = lam * abs(sent) + lam2 if event else margin
    return event, p[T_DECAY] * eta_now + p[T_GAIN] * margin_after


@njit(**HOT_INLINE)
def is_stateful(code):
    """Whether rule ``code`` keeps per-channel state (``eta``)."""
    return code == MODE_DYNAMIC


@njit(**HOT_INLINE)
def decide(code, w, u, eta, first, p):
    """One channel's sample under any rule: ``(event, eta_next)`` (``eta_next`` is 0 for the
    stateless rules)."""
    if code == MODE_DYNAMIC:
        return dynamic_event(w, u, eta, first, p, w)
    return static_event(code, w, u, first, p), 0.0


@njit(**CACHED)
def _apply(w, code, p, held, events, eta_log):
    for c in range(w.shape[1]):
        u = 0.0
        eta = 0.0
        for k in range(w.shape[0]):
            ev, eta = decide(code, w[k, c], u, eta, k == 0, p)
            if ev:
                u = w[k, c]
                events[k, c] = True
            held[k, c] = u
            eta_log[k, c] = eta


def apply_trigger(w: np.ndarray, config: TriggerConfig, dt: float = 1e-3, return_eta: bool = False):
    """Run the rule over a command sequence offline.

    Args:
        w: ``(T,)`` or ``(T, C)`` commanded torques, one column per channel, sample 0 first.
        config: the rule.
        dt: sample period [s] (the dynamic rule's ``eta`` depends on it).
        return_eta: also return the dynamic rule's ``eta`` after each sample.
    Returns:
        ``(held, events)`` (and ``eta``): the held torque the actuator applies and the event mask.
    """
    w = np.asarray(w, np.float64)
    squeeze = w.ndim == 1
    w2 = np.ascontiguousarray(w.reshape(w.shape[0], -1))
    held = np.zeros_like(w2)
    eta = np.zeros_like(w2)
    events = np.zeros(w2.shape, dtype=np.bool_)
    _apply(w2, config.code, config.params(dt), held, events, eta)
    out = (held, events, eta) if return_eta else (held, events)
    return tuple(a[:, 0] for a in out) if squeeze else out


def inter_event_times(events: np.ndarray, dt: float) -> np.ndarray:
    """Times between consecutive events of one channel's boolean mask [s]."""
    return np.diff(np.flatnonzero(np.asarray(events))) * dt
