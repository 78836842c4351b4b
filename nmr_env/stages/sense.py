"""Stage 1, sense: what a follower measures on board at ``t_k``.

Rows written: ``cos_psi``, ``sin_psi``, ``v``, ``omega`` (own state), ``x_rel``, ``y_rel``, ``d``
(4), (6), ``phi`` (5) with ``cos_phi``, ``sin_phi``, the errors ``z_d``, ``z_phi`` (9) and the
sample's ``stop_code``. The parent's position comes from the leader's rows (per team) or from the
parent follower's lane: followers are laid out follower-major (lane ``i * nb + t`` is follower
``i`` of the block's team ``t``), so a parent is a fixed number of lanes away.
"""

from __future__ import annotations

import math

from numba import njit

from ..dynamics import wheel_to_body
from ..formation import bearing_cos_sin, constraint_violated, parent_in_frame
from ..jit import HOT
from ..layout import L, R
from ..vecmath import COS, SIN, map_atan2, map_unary

__all__ = ["BARRIER_EXIT", "DIVERGED", "RUNNING", "VIOLATED", "sense"]

# Team status codes. BARRIER_EXIT: a follower left the barrier set |z| < kb while still inside
# (7)-(8) -- only possible with asymmetric constraints, where kb = min(...) is the tighter
# bound; the BLF laws are undefined there, so the episode ends (SPEC [choice], see docs).
RUNNING, VIOLATED, DIVERGED, BARRIER_EXIT = 0, 1, 2, 3


@njit(**HOT)
def sense(sc, parents, nb, n):
    """Measure every lane of a block of ``nb`` teams of ``n`` followers (parents ``parents``)."""
    nl = n * nb
    map_unary(COS, sc, R.psi * L, R.cos_psi * L, nl)
    map_unary(SIN, sc, R.psi * L, R.sin_psi * L, nl)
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
                sc[R.d * L + r] = d
        else:
            pbase = (j - 1) * nb
            for t in range(nb):
                r = base + t
                q = pbase + t
                xt, yt, d = parent_in_frame(sc[R.x * L + r], sc[R.y * L + r], sc[R.cos_psi * L + r],
                                            sc[R.sin_psi * L + r], sc[R.x * L + q], sc[R.y * L + q])
                sc[R.x_rel * L + r] = xt
                sc[R.y_rel * L + r] = yt
                sc[R.d * L + r] = d
    map_atan2(sc, R.y_rel * L, R.x_rel * L, R.phi * L, nl)
    for r in range(nl):
        d = sc[R.d * L + r]
        phi = sc[R.phi * L + r]
        v, w = wheel_to_body(sc[R.w1 * L + r], sc[R.w2 * L + r], sc[R.r * L + r], sc[R.b * L + r])
        sc[R.v * L + r] = v
        sc[R.omega * L + r] = w
        cp, sp = bearing_cos_sin(sc[R.x_rel * L + r], sc[R.y_rel * L + r], d)
        sc[R.cos_phi * L + r] = cp
        sc[R.sin_phi * L + r] = sp
        z_d = d - sc[R.d_des * L + r]
        z_phi = phi - sc[R.phi_des * L + r]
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
