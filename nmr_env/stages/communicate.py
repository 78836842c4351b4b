"""Stage 2, communicate: what a follower knows of its parent at ``t_k``.

Rows written: ``v_j``, ``omega_j``, ``psi_j`` with ``cos_j``, ``sin_j`` (of the leader for its
followers), and the relative heading ``gamma = phi + psi_i - psi_j`` with its cosine and sine,
which need the parent heading the follower knows.

Variants (fixed when the engine is built, :data:`VARIANTS`; a variant may keep state in rows of its
own, see :func:`communicate` for when to advance it):

``ideal``  the parent's state at ``t_k``, exactly and at once (the paper's assumption).
"""

from __future__ import annotations

from numba import njit

from ..formation import relative_heading
from ..jit import HOT, HOT_INLINE
from ..layout import L, R

__all__ = ["IDEAL", "VARIANTS", "communicate"]

VARIANTS = ("ideal",)
IDEAL = 0


@njit(**HOT_INLINE)
def _heading(sc, r):
    """``gamma`` and its cosine and sine of lane ``r`` from the parent heading it knows."""
    gamma, cg, sg = relative_heading(
        sc[R.phi * L + r], sc[R.cos_phi * L + r], sc[R.sin_phi * L + r], sc[R.psi * L + r], sc[R.cos_psi * L + r],
        sc[R.sin_psi * L + r], sc[R.psi_j * L + r], sc[R.cos_j * L + r], sc[R.sin_j * L + r],
    )
    sc[R.gamma * L + r] = gamma
    sc[R.cos_gamma * L + r] = cg
    sc[R.sin_gamma * L + r] = sg


@njit(**HOT)
def _ideal(sc, parents, nb, n):
    for i in range(n):
        j = parents[i]
        base = i * nb
        if j == 0:
            for t in range(nb):
                r = base + t
                sc[R.psi_j * L + r] = sc[R.lead_psi * L + t]
                sc[R.cos_j * L + r] = sc[R.lead_cos * L + t]
                sc[R.sin_j * L + r] = sc[R.lead_sin * L + t]
                sc[R.v_j * L + r] = sc[R.lead_v * L + t]
                sc[R.omega_j * L + r] = sc[R.lead_omega * L + t]
        else:
            pbase = (j - 1) * nb
            for t in range(nb):
                r = base + t
                q = pbase + t
                sc[R.psi_j * L + r] = sc[R.psi * L + q]
                sc[R.cos_j * L + r] = sc[R.cos_psi * L + q]
                sc[R.sin_j * L + r] = sc[R.sin_psi * L + q]
                sc[R.v_j * L + r] = sc[R.v * L + q]
                sc[R.omega_j * L + r] = sc[R.omega * L + q]


@njit(**HOT)
def communicate(variant, sc, parents, nb, n, final):
    """The parent's state as known to each lane (``variant``: a code of :data:`VARIANTS`) and the
    relative heading. Runs after :func:`nmr_env.stages.sense.sense` of the same sample.

    ``final`` marks the measurement after a call's last sample, for the observation: the next
    call's first sample measures the same instant again, so a variant with state (a delay line,
    a channel) must read it then without advancing it."""
    if variant == IDEAL:
        _ideal(sc, parents, nb, n)
    for r in range(n * nb):  # a loop of its own over every lane: it vectorises better than per parent
        _heading(sc, r)
