"""First-order command filters of the backstepping design (paper eqs. 10-11).

Block header (python-control style)
-----------------------------------
Input       the virtual control ``alpha`` (16)-(17) of one channel, ``alpha_v`` [m/s] or
            ``alpha_omega`` [rad/s], sampled and held over each sample period.
State       the filter output ``h`` (``h1`` or ``h2`` of eq. 9), same unit as ``alpha``;
            ``h(0) = alpha(0)``, so the filter starts at rest (``h_dot(0) = 0``).
Outputs     ``h`` and its derivative ``h_dot = (alpha - h) / delta`` (the feed-forward term of
            the controls (30)-(31)).
Parameters  the time constant ``delta > 0`` [s] and the sample period ``dt`` [s].

Equation::

    delta h_dot + h = alpha,   h(0) = alpha(0)                                   (10)-(11)

Discretisation (SPEC section 1 [choice]): with ``alpha`` held over ``[t_k, t_k + dt)`` the filter
is solved exactly, ``h_{k+1} = alpha_k + (h_k - alpha_k) exp(-dt / delta)``; unlike forward
Euler this is stable for any ``dt / delta``.
"""

from __future__ import annotations

from numba import njit

from nmr_env import detmath
from nmr_env.jit import CACHED, HOT_INLINE

__all__ = ["filter_decay", "filter_rate", "filter_step"]


@njit(**HOT_INLINE)
def filter_rate(h, alpha, delta):
    """``h_dot = (alpha - h) / delta`` of (10)-(11) at the current sample."""
    return (alpha - h) / delta


@njit(**CACHED)
def filter_decay(delta, dt):
    """``exp(-dt / delta)``: the factor by which ``h - alpha`` shrinks over one held sample."""
    return detmath.exp(-dt / delta)


@njit(**HOT_INLINE)
def filter_step(h, alpha, delta, dt, decay=-1.0):
    """Advance (10)-(11) by one sample with ``alpha`` held: returns ``(h_next, h_dot)``.

    ``h_dot`` is the derivative at the start of the sample (with the current ``h``), which is
    what the controls (30)-(31) use at this sample; ``h_next`` is the exact solution at
    ``t + dt``. ``decay``: :func:`filter_decay` of ``(delta, dt)`` when the caller has it
    (both channels share it); computed here when left negative.
    """
    if decay < 0.0:
        decay = filter_decay(delta, dt)
    h_dot = filter_rate(h, alpha, delta)
    h_next = alpha + (h - alpha) * decay
    return h_next, h_dot
