"""Stage 6, integrate: every running plant advances one RK4 step of eq. 1 with its held torque.

Wheel torques are the held body channels (optionally saturated at the lane's ``tau_max``) plus the wheel
disturbance ``bias + amp sin(2 pi f t + phase)``. The RK4 stages turn the heading by the series of
:func:`nmr_env.dynamics.rotate_series`, branch-free so the loop vectorises; a lane that turns by
more than ``SERIES_MAX`` in a stage is redone with exact rotations (rare, and guarded: the fix-up
loop must not run otherwise, LLVM would vectorise it and evaluate its trigonometry for every
lane).
"""

from __future__ import annotations

import math

from numba import njit

from ..dynamics import SERIES_MAX, rk4_stages, wheel_torques
from ..jit import HOT, HOT_INLINE
from ..layout import L, R
from ..vecmath import map_sin

__all__ = ["integrate", "shaking"]


@njit(**HOT)
def shaking(sc, nl):
    """Whether any lane of the block has a sinusoidal wheel disturbance."""
    on = False
    for r in range(nl):
        if sc[R.dist_amp1 * L + r] != 0.0 or sc[R.dist_amp2 * L + r] != 0.0:
            on = True
    return on


@njit(**HOT_INLINE)
def _wheel_torques(sc, r):
    tau1, tau2 = wheel_torques(sc[R.u_v * L + r], sc[R.u_omega * L + r], sc[R.tau_max * L + r])
    tau1 += sc[R.dist_bias1 * L + r] + sc[R.dist_amp1 * L + r] * sc[R.dist_sin1 * L + r]
    tau2 += sc[R.dist_bias2 * L + r] + sc[R.dist_amp2 * L + r] * sc[R.dist_sin2 * L + r]
    return tau1, tau2


@njit(**HOT_INLINE)
def _state(sc, r):
    return sc[R.x * L + r], sc[R.y * L + r], sc[R.psi * L + r], sc[R.w1 * L + r], sc[R.w2 * L + r]


@njit(**HOT_INLINE)
def _constants(sc, r):
    """The lane's :func:`nmr_env.dynamics.body_rates` constants."""
    return (sc[R.half_r * L + r], sc[R.k_psi * L + r], sc[R.m11_det * L + r], sc[R.m12_det * L + r],
            sc[R.c * L + r], sc[R.d11 * L + r], sc[R.d22 * L + r])


@njit(**HOT)
def _rk4(sc, nl, dt):
    """The series RK4 step of every running lane; returns whether a lane needs :func:`_fix_rk4`."""
    n_fix = 0  # an integer count: a floating-point max would keep the loop from vectorising
    for r in range(nl):
        alive = sc[R.mask * L + r] > 0.0
        tau1, tau2 = _wheel_torques(sc, r)
        x, y, psi, w1, w2, turn = rk4_stages(_state(sc, r), sc[R.cos_psi * L + r], sc[R.sin_psi * L + r], tau1, tau2,
                                        _constants(sc, r), dt, True)
        ok = alive and turn <= SERIES_MAX
        bad = alive and not ok
        sc[R.rk4_fix * L + r] = 1.0 if bad else 0.0
        n_fix += 1 if bad else 0
        sc[R.x * L + r] = x if ok else sc[R.x * L + r]
        sc[R.y * L + r] = y if ok else sc[R.y * L + r]
        sc[R.psi * L + r] = psi if ok else sc[R.psi * L + r]
        sc[R.w1 * L + r] = w1 if ok else sc[R.w1 * L + r]
        sc[R.w2 * L + r] = w2 if ok else sc[R.w2 * L + r]
    return n_fix > 0


@njit(**HOT)
def _fix_rk4(sc, nl, dt):
    """The RK4 step of the lanes :func:`_rk4` left (fast turns), with exact rotations."""
    for r in range(nl):
        if sc[R.rk4_fix * L + r] == 0.0:
            continue
        tau1, tau2 = _wheel_torques(sc, r)
        x, y, psi, w1, w2, _ = rk4_stages(_state(sc, r), sc[R.cos_psi * L + r], sc[R.sin_psi * L + r], tau1, tau2,
                                        _constants(sc, r), dt, False)
        sc[R.x * L + r] = x
        sc[R.y * L + r] = y
        sc[R.psi * L + r] = psi
        sc[R.w1 * L + r] = w1
        sc[R.w2 * L + r] = w2


@njit(**HOT)
def integrate(sc, nl, dt, shake):
    """One RK4 step of every running lane (``shake``: the block has sinusoidal disturbances); the
    wheel torques saturate at each lane's ``tau_max``."""
    if shake:
        for r in range(nl):
            ph = 2.0 * math.pi * sc[R.dist_freq * L + r] * sc[R.time * L + r]
            sc[R.dist_arg1 * L + r] = ph + sc[R.dist_phase1 * L + r]
            sc[R.dist_arg2 * L + r] = ph + sc[R.dist_phase2 * L + r]
        map_sin(sc, R.dist_arg1 * L, R.dist_sin1 * L, nl)
        map_sin(sc, R.dist_arg2 * L, R.dist_sin2 * L, nl)
    if _rk4(sc, nl, dt):
        _fix_rk4(sc, nl, dt)
