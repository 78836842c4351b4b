"""Barrier-Lyapunov backstepping controls and the event-triggered law (paper eqs. 30-33).

Block header (python-control style)
-----------------------------------
Inputs      velocity errors ``z_v = v - h1`` [m/s], ``z_omega = omega - h2`` [rad/s] (eq. 9);
            filter rates ``h1_dot`` [m/s^2], ``h2_dot`` [rad/s^2] (10)-(11); fuzzy drift
            estimates ``G1 . phi1(v)`` [m/s^2], ``G2 . phi2(omega)`` [rad/s^2] (21)-(22);
            formation errors ``z_d`` [m], ``z_phi`` [rad] and bearing ``phi`` [rad].
Outputs     the stabilising controls ``rho_v``, ``rho_omega`` [N m] (30)-(31) and the
            commands ``w_v``, ``w_omega`` [N m] of the event-triggered law (32)-(33), which the
            trigger rule of :mod:`nmr_env.trigger` samples and holds.
Parameters  gains ``c_v, c_omega > 0`` [1/s]; nominal input gains ``m1bar, m2bar`` of eq. 2
            [1/(kg m)] and [1/(kg m^2)]; barrier bounds ``kb_d`` [m], ``kb_phi`` [rad];
            trigger constants ``lambda`` in [0, 1), ``lambar`` [N m]; smoothing ``eps`` (units of
            ``z rho``).

Equations::

    rho_v     = (-(c_v + 1/2 + q_v) z_v - G1.phi1(v) + h1_dot
                 + cos(phi) z_d / (kb_d^2 - z_d^2)) / m1bar                       (30)
    rho_omega = (-(c_omega + 1/2 + q_omega) z_omega - G2.phi2(omega) + h2_dot
                 + z_phi / (kb_phi^2 - z_phi^2)) / m2bar                          (31)
    q         = (mbar lambar / (1 - lambda))^2                                   SPEC [choice]
    w         = -(1 + lambda) (rho tanh(z rho / eps) + lambar tanh(z lambar / eps))  (32)-(33)

The barrier terms cancel the cross terms ``-z_d z_v cos(phi) / (kb_d^2 - z_d^2)`` and
``-z_phi z_omega / (kb_phi^2 - z_phi^2)`` that the BLFs (14)-(15) leave in (41)-(42). ``q``
replaces the paper's ``(mbar lambar delta2 / (1 + lambda delta1))^2`` whose time-varying
``|delta1|, |delta2| <= 1`` the controller cannot know: it is that term's upper bound. Note the
sign structure of (32)-(33): ``w ~ -(1 + lambda) |rho| sign(z)`` once ``|z rho| >> eps``, i.e.
the command always opposes the velocity error and its magnitude is ``|rho|`` -- this is what
makes the trigger counts depend on how the command crosses zero.
"""

from __future__ import annotations

from numba import njit

from nmr_env.formation import barrier_gradient
from nmr_env.jit import CACHED, HOT, HOT_INLINE
from nmr_env.vecmath import tanh4

__all__ = ["et_arguments", "et_command", "et_commands", "et_from_tanh", "rho_omega", "rho_v", "robust_gain"]


@njit(**CACHED)
def robust_gain(mbar, lambar, lam):
    """``q = (mbar lambar / (1 - lambda))^2``: bound of the trigger-error term of (30)-(31)."""
    x = mbar * lambar / (1.0 - lam)
    return x * x


@njit(**HOT_INLINE)
def rho_v(z_v, f_hat, h_dot, z_d, cos_phi, kb_d, c_v, q_v, m1bar, use_barrier):
    """Linear-velocity control ``rho_v`` of (30) [N m].

    ``f_hat = G1 . phi1(v)``; ``cos_phi = cos(phi)``; ``use_barrier`` (bool) drops the BLF term
    ``cos(phi) z_d / (kb_d^2 - z_d^2)`` for the no-barrier comparison baseline.
    """
    u = -(c_v + 0.5 + q_v) * z_v - f_hat + h_dot
    if use_barrier:
        u += cos_phi * barrier_gradient(z_d, kb_d)
    return u / m1bar


@njit(**HOT_INLINE)
def rho_omega(z_omega, f_hat, h_dot, z_phi, kb_phi, c_omega, q_omega, m2bar, use_barrier):
    """Angular-velocity control ``rho_omega`` of (31) [N m]; ``f_hat = G2 . phi2(omega)``."""
    u = -(c_omega + 0.5 + q_omega) * z_omega - f_hat + h_dot
    if use_barrier:
        u += barrier_gradient(z_phi, kb_phi)
    return u / m2bar


@njit(**HOT_INLINE)
def et_arguments(rho, z, lambar, eps):
    """The two ``tanh`` arguments of (32)-(33): ``(z rho / eps, z lambar / eps)``."""
    return z * rho / eps, z * lambar / eps


@njit(**HOT_INLINE)
def et_from_tanh(rho, tanh_rho, tanh_bar, lam, lambar):
    """(32)-(33) given the ``tanh`` of :func:`et_arguments`:
    ``w = -(1 + lambda)(rho tanh(z rho / eps) + lambar tanh(z lambar / eps))``."""
    return -(1.0 + lam) * (rho * tanh_rho + lambar * tanh_bar)


@njit(**HOT)
def et_commands(rho_v, z_v, rho_omega, z_omega, lam, lambar, eps):
    """Event-triggered law (32)-(33) for both channels: ``(w_v, w_omega)`` [N m].

    The four ``tanh`` are evaluated in one call (:mod:`nmr_env.vecmath`).
    """
    a1, a2 = et_arguments(rho_v, z_v, lambar, eps)
    a3, a4 = et_arguments(rho_omega, z_omega, lambar, eps)
    t = tanh4((a1, a2, a3, a4))
    return et_from_tanh(rho_v, t[0], t[1], lam, lambar), et_from_tanh(rho_omega, t[2], t[3], lam, lambar)


@njit(**HOT)
def et_command(rho, z, lam, lambar, eps):
    """Event-triggered law (32)-(33) for one channel: the command ``w`` the trigger samples [N m]."""
    return et_commands(rho, z, 0.0, 0.0, lam, lambar, eps)[0]
