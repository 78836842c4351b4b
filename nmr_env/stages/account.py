"""Stage 5, account: the episode metrics (SPEC section 6) and the reward's and cost's sums of a call.

Each sample adds the errors at ``t_k`` and the held torque over ``[t_k, t_k+1)``; a lane whose
team does not run adds nothing (selected, so a NaN there cannot leak in). The BLF term of the
reward, ``V_11 + V_12`` (14)-(15), takes one logarithm for both terms (:func:`nmr_env.formation.blf_ratio`);
a lane at or past a cap (asymmetric constraints reach the barrier first) gets the capped sum.
"""

from __future__ import annotations

import math

from numba import njit

from ..formation import blf_capped_sum, blf_ratio
from ..jit import HOT, HOT_INLINE
from ..layout import L, R
from ..vecmath import map_log

__all__ = ["BLF_CAP", "account"]

BLF_CAP = 10.0
BLF_LIMIT = float.fromhex("0x1.ceb088b68e804p+28")
"""``blf_limit(BLF_CAP)``, written out: computing it here would compile a kernel at import, before
the cache holds the prebuilt kernels (:mod:`nmr_env.prebuilt`); ``tests/test_stages.py`` checks
that it is that value, bit for bit."""


@njit(**HOT_INLINE)
def _plus(acc, x, on):
    return acc + x if on else acc


@njit(**HOT_INLINE)
def _peak(acc, x, on):
    return max(acc, x) if on else acc


@njit(**HOT_INLINE)
def _count_event(ev, cnt, last, shortest, t):
    """An event's new ``(count, last time, shortest gap)`` (metrics)."""
    gap = t - last
    return (cnt + 1.0 if ev else cnt), (t if ev else last), (gap if (ev and cnt > 0.0 and gap < shortest) else shortest)


@njit(**HOT)
def _barrier(sc, nl):
    """``blf`` = the reward's capped ``V_11 + V_12`` of every running lane (times 2 while
    uncapped: the halving is in :func:`account`)."""
    n_capped = 0  # an integer count: a floating-point flag would keep the loop from vectorising
    for r in range(nl):
        q, uncapped = blf_ratio(sc[R.z_d_true * L + r], sc[R.kb_d * L + r], sc[R.z_phi_true * L + r],
                                sc[R.kb_phi * L + r], BLF_LIMIT)
        sc[R.blf_q * L + r] = q
        sc[R.blf_ok * L + r] = 1.0 if uncapped else 0.0
        n_capped += 0 if uncapped else 1
    map_log(sc, R.blf_q * L, R.blf * L, nl)
    if n_capped > 0:  # rare, and guarded: LLVM would vectorise the loop and take every lane's logs
        for r in range(nl):
            if sc[R.blf_ok * L + r] == 0.0 and sc[R.mask * L + r] > 0.0:
                sc[R.blf_q * L + r] = blf_capped_sum(sc[R.z_d_true * L + r], sc[R.kb_d * L + r],
                                                     sc[R.z_phi_true * L + r], sc[R.kb_phi * L + r], BLF_CAP)


@njit(**HOT)
def account(sc, nl):
    """Add the sample to the metrics and to the call's sums (after :func:`nmr_env.stages.actuate.actuate`)."""
    _barrier(sc, nl)
    for r in range(nl):
        alive = sc[R.mask * L + r] > 0.0
        t = sc[R.time * L + r]
        ev_v = sc[R.event_v * L + r] > 0.0
        ev_w = sc[R.event_omega * L + r] > 0.0
        k_n, k_last, k_min = R.n_ev_v * L + r, R.last_ev_v * L + r, R.min_iet_v * L + r
        sc[k_n], sc[k_last], sc[k_min] = _count_event(ev_v, sc[k_n], sc[k_last], sc[k_min], t)
        k_n, k_last, k_min = R.n_ev_omega * L + r, R.last_ev_omega * L + r, R.min_iet_omega * L + r
        sc[k_n], sc[k_last], sc[k_min] = _count_event(ev_w, sc[k_n], sc[k_last], sc[k_min], t)
        n_ev = (1.0 if ev_v else 0.0) + (1.0 if ev_w else 0.0)
        sc[R.call_events * L + r] += n_ev
        u_v = sc[R.u_v * L + r]
        u_w = sc[R.u_omega * L + r]
        z_d = sc[R.z_d_true * L + r]  # the true errors, whatever the sensors report
        z_phi = sc[R.z_phi_true * L + r]
        zd_n = z_d / sc[R.kb_d * L + r]
        zphi_n = z_phi / sc[R.kb_phi * L + r]
        blf = 0.5 * sc[R.blf * L + r] if sc[R.blf_ok * L + r] > 0.0 else sc[R.blf_q * L + r]
        one = 1.0 if alive else 0.0
        # written out: a loop over a tuple of rows would keep this loop from vectorising
        k = R.call_err * L + r
        sc[k] = _plus(sc[k], zd_n * zd_n + zphi_n * zphi_n, alive)
        k = R.call_blf * L + r
        sc[k] = _plus(sc[k], blf, alive)
        k = R.sum_zd2 * L + r
        sc[k] = _plus(sc[k], z_d * z_d, alive)
        k = R.sum_zphi2 * L + r
        sc[k] = _plus(sc[k], z_phi * z_phi, alive)
        k = R.sum_abs_zd * L + r
        sc[k] = _plus(sc[k], abs(z_d), alive)
        k = R.sum_abs_zphi * L + r
        sc[k] = _plus(sc[k], abs(z_phi), alive)
        k = R.sum_tau_v2 * L + r
        sc[k] = _plus(sc[k], u_v * u_v, alive)
        k = R.sum_tau_omega2 * L + r
        sc[k] = _plus(sc[k], u_w * u_w, alive)
        k = R.max_zd_ratio * L + r
        sc[k] = _peak(sc[k], abs(zd_n), alive)
        k = R.max_zphi_ratio * L + r
        sc[k] = _peak(sc[k], abs(zphi_n), alive)
        k = R.peak_tau_v * L + r
        sc[k] = _peak(sc[k], abs(u_v), alive)
        k = R.peak_tau_omega * L + r
        sc[k] = _peak(sc[k], abs(u_w), alive)
        over = max(abs(zd_n), abs(zphi_n)) > sc[R.cost_margin * L + r]
        sc[R.call_over * L + r] += 1.0 if (over and alive) else 0.0
        # the steady state (from sample steady_from) apart from the transient every episode starts with
        steady = alive and sc[R.sample * L + r] >= sc[R.steady_from * L + r]
        k = R.sum_zd2_ss * L + r
        sc[k] = _plus(sc[k], z_d * z_d, steady)
        k = R.sum_zphi2_ss * L + r
        sc[k] = _plus(sc[k], z_phi * z_phi, steady)
        sc[R.n_ss * L + r] += 1.0 if steady else 0.0
        sc[R.n_ev_ss * L + r] += n_ev if steady else 0.0
        # settling: the last time the normalised error was at least 10% of its start (1% of kb at least)
        e = math.sqrt(zd_n * zd_n + zphi_n * zphi_n)
        z0 = e if sc[R.first * L + r] > 0.0 else sc[R.z0_norm * L + r]
        sc[R.z0_norm * L + r] = z0 if alive else sc[R.z0_norm * L + r]
        unsettled = alive and e >= max(0.1 * z0, 0.01)
        k = R.t_unsettled * L + r
        sc[k] = sc[R.sample * L + r] * sc[R.dt * L + r] if unsettled else sc[k]
        sc[R.call_samples * L + r] += one
        sc[R.n_samples * L + r] += one
