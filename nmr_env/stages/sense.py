"""Stage 1, sense: what a follower measures on board at ``t_k``.

Rows written: ``cos_psi``, ``sin_psi`` (own heading), the true geometry ``d_true`` (4),
``phi_true`` (5), ``z_d_true``, ``z_phi_true`` (9) and the sample's ``stop_code`` (from the true
values: the constraints are physical), and what the follower's sensors report, the measurement
the expert and the observation read: ``d``, ``phi``, ``cos_phi``, ``sin_phi``, ``z_d``, ``z_phi``,
own ``v``, ``omega``. The parent's position comes from the leader's rows (per team) or from the
parent follower's lane: followers are laid out follower-major (lane ``i * nb + t`` is follower
``i`` of the block's team ``t``), so a parent is a fixed number of lanes away.

Every variant then finds each follower's nearest other robot of its team (:func:`proximity`: the
leader, siblings, anyone; the paper's ``d_col`` guards the parent only): row ``near``, the episode's
``min_near`` and the ``contact`` flag when it is closer than two body radii.

Variants (fixed when the engine is built, :data:`VARIANTS`):

``exact``  the sensors report the true values (the paper's assumption);
``noisy``  Gaussian noise and quantisation of :mod:`nmr_env.sensing` (row ``noise_seed``, the
           sample number and the follower index key the counter-based draws).
"""

from __future__ import annotations

import math

from numba import njit

from ..dynamics import wheel_to_body
from ..formation import bearing_cos_sin, constraint_violated, parent_in_frame
from ..jit import HOT, HOT_INLINE
from ..layout import L, R
from ..rng import counter, uniform_at
from ..sensing import (
    S_NOISE_D,
    S_NOISE_OMEGA,
    S_NOISE_PHI,
    S_NOISE_V,
    S_QUANT_D,
    S_QUANT_PHI,
    STREAM_BEARING,
    STREAM_RANGE,
    STREAM_SPEED,
    STREAM_TURN,
)
from ..vecmath import map_atan2, map_log, map_sincos

__all__ = ["BARRIER_EXIT", "COLLIDED", "DIVERGED", "EXACT", "NOISY", "RUNNING", "VARIANTS", "VIOLATED", "proximity",
           "sense"]

VARIANTS = ("exact", "noisy")
EXACT, NOISY = 0, 1

# Team status codes. BARRIER_EXIT: a follower left the barrier set |z| < kb while still inside
# (7)-(8) -- only possible with asymmetric constraints, where kb = min(...) is the tighter
# bound; the BLF laws are undefined there, so the episode ends (SPEC [choice], see docs).
# COLLIDED: two robots closer than two body radii, where the episode ends on contact.
RUNNING, VIOLATED, DIVERGED, BARRIER_EXIT, COLLIDED = 0, 1, 2, 3, 4


@njit(**HOT)
def sense(variant, sc, parents, nb, n, sp):
    """Measure every lane of a block of ``nb`` teams of ``n`` followers (parents ``parents``; the
    sensing parameters ``sp`` of :class:`nmr_env.sensing.SensingConfig` for ``noisy``)."""
    nl = n * nb
    map_sincos(sc, R.psi * L, R.sin_psi * L, R.cos_psi * L, nl)
    for i in range(n):
        j = parents[i]
        base = i * nb
        if j == 0:
            for t in range(nb):
                r = base + t
                xt, yt, d = parent_in_frame(sc[R.x * L + r], sc[R.y * L + r], sc[R.cos_psi * L + r],
                                            sc[R.sin_psi * L + r], sc[R.lead_x * L + t], sc[R.lead_y * L + t])
                sc[R.x_rel * L + r] = xt
                sc[R.y_rel * L + r] = yt
                sc[R.d_true * L + r] = d
        else:
            pbase = (j - 1) * nb
            for t in range(nb):
                r = base + t
                q = pbase + t
                xt, yt, d = parent_in_frame(sc[R.x * L + r], sc[R.y * L + r], sc[R.cos_psi * L + r],
                                            sc[R.sin_psi * L + r], sc[R.x * L + q], sc[R.y * L + q])
                sc[R.x_rel * L + r] = xt
                sc[R.y_rel * L + r] = yt
                sc[R.d_true * L + r] = d
    map_atan2(sc, R.y_rel * L, R.x_rel * L, R.phi_true * L, nl)
    for r in range(nl):
        d = sc[R.d_true * L + r]
        phi = sc[R.phi_true * L + r]
        v, w = wheel_to_body(sc[R.w1 * L + r], sc[R.w2 * L + r], sc[R.r * L + r], sc[R.b * L + r])
        cp, sp_ = bearing_cos_sin(sc[R.x_rel * L + r], sc[R.y_rel * L + r], d)
        z_d = d - sc[R.d_des * L + r]
        z_phi = phi - sc[R.phi_des * L + r]
        sc[R.z_d_true * L + r] = z_d
        sc[R.z_phi_true * L + r] = z_phi
        # what the sensors report (the noisy variant replaces it below)
        sc[R.d * L + r] = d
        sc[R.phi * L + r] = phi
        sc[R.v * L + r] = v
        sc[R.omega * L + r] = w
        sc[R.cos_phi * L + r] = cp
        sc[R.sin_phi * L + r] = sp_
        sc[R.z_d * L + r] = z_d
        sc[R.z_phi * L + r] = z_phi
        finite = math.isfinite(d) and math.isfinite(phi) and math.isfinite(v) and math.isfinite(w)
        violated = constraint_violated(d, phi, sc[R.d_col * L + r], sc[R.d_con * L + r], sc[R.phi_con * L + r])
        outside = abs(z_d) >= sc[R.kb_d * L + r] or abs(z_phi) >= sc[R.kb_phi * L + r]
        code = RUNNING
        code = BARRIER_EXIT if outside else code
        code = VIOLATED if violated else code
        code = DIVERGED if not finite else code
        sc[R.stop_code * L + r] = code
    if variant == NOISY:
        _noisy(sc, nb, nl, sp)


@njit(**HOT)
def proximity(sc, nb, n, contact):
    """Row ``near`` of every lane: the distance [m] to the nearest other robot of its team (the
    leader and every other follower); ``contact`` = 1 below ``contact`` m (two body radii); the
    episode's ``min_near`` of running lanes. Squared distances until the end: one root a lane.

    Each pair of followers is measured once, for both (n(n-1)/2 distances, not n(n-1)); follower
    ``i`` still takes its minimum over the leader, then followers ``0 .. n-1`` in that order
    (pairs ``(k, i)`` for ``k < i`` come first in the loop), so a NaN falls where it always did."""
    nl = n * nb
    for i in range(n):
        base = i * nb
        for t in range(nb):
            r = base + t
            dx = sc[R.x * L + r] - sc[R.lead_x * L + t]
            dy = sc[R.y * L + r] - sc[R.lead_y * L + t]
            sc[R.near * L + r] = dx * dx + dy * dy
    for i in range(n):
        base = i * nb
        for k in range(i + 1, n):
            other = k * nb
            for t in range(nb):
                dx = sc[R.x * L + base + t] - sc[R.x * L + other + t]
                dy = sc[R.y * L + base + t] - sc[R.y * L + other + t]
                d2 = dx * dx + dy * dy
                sc[R.near * L + base + t] = min(sc[R.near * L + base + t], d2)
                sc[R.near * L + other + t] = min(sc[R.near * L + other + t], d2)
    c2 = contact * contact
    for r in range(nl):
        d2 = sc[R.near * L + r]
        sc[R.contact * L + r] = 1.0 if d2 < c2 else 0.0
        near = math.sqrt(d2)
        sc[R.near * L + r] = near
        if sc[R.mask * L + r] > 0.0:
            sc[R.min_near * L + r] = min(sc[R.min_near * L + r], near)


@njit(**HOT_INLINE)
def _quantised(x, q):
    return math.floor(x / q + 0.5) * q if q > 0.0 else x


@njit(**HOT)
def _noisy(sc, nb, nl, sp):
    """The sensors' report: true values plus Gaussian noise, range and bearing quantised."""
    tau = 2.0 * math.pi
    for key in range(nl // nb):  # the follower: follower-major lanes (no division per lane)
        for t in range(nb):
            r = key * nb + t
            c = counter(int(sc[R.noise_seed * L + r]), key, int(sc[R.sample * L + r]))  # once for four streams
            sc[R.noise_u1 * L + r] = 1.0 - uniform_at(c, STREAM_RANGE)
            sc[R.noise_t1 * L + r] = tau * uniform_at(c, STREAM_BEARING)
            sc[R.noise_u2 * L + r] = 1.0 - uniform_at(c, STREAM_SPEED)
            sc[R.noise_t2 * L + r] = tau * uniform_at(c, STREAM_TURN)
    map_log(sc, R.noise_u1 * L, R.noise_u1 * L, nl)
    map_log(sc, R.noise_u2 * L, R.noise_u2 * L, nl)
    map_sincos(sc, R.noise_t1 * L, R.noise_s1 * L, R.noise_c1 * L, nl)
    map_sincos(sc, R.noise_t2 * L, R.noise_s2 * L, R.noise_c2 * L, nl)
    for r in range(nl):
        rad1 = math.sqrt(-2.0 * sc[R.noise_u1 * L + r])
        rad2 = math.sqrt(-2.0 * sc[R.noise_u2 * L + r])
        d = _quantised(sc[R.d_true * L + r] + sp[S_NOISE_D] * rad1 * sc[R.noise_c1 * L + r], sp[S_QUANT_D])
        phi = _quantised(sc[R.phi_true * L + r] + sp[S_NOISE_PHI] * rad1 * sc[R.noise_s1 * L + r], sp[S_QUANT_PHI])
        sc[R.d * L + r] = d
        sc[R.phi * L + r] = phi
        sc[R.z_d * L + r] = d - sc[R.d_des * L + r]
        sc[R.z_phi * L + r] = phi - sc[R.phi_des * L + r]
        sc[R.v * L + r] += sp[S_NOISE_V] * rad2 * sc[R.noise_c2 * L + r]
        sc[R.omega * L + r] += sp[S_NOISE_OMEGA] * rad2 * sc[R.noise_s2 * L + r]
    map_sincos(sc, R.phi * L, R.sin_phi * L, R.cos_phi * L, nl)
