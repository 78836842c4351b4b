"""Fuzzy approximator of the drift terms and its adaptive law (paper Section 4, eqs. 21-22, 36-37).

Block header (python-control style)
-----------------------------------
Input       ``kappa``: the variable the rule base reads, ``v`` [m/s] for ``f_v`` and ``omega``
            [rad/s] for ``f_omega`` (eqs. 21-22).
State       the weight vector ``G`` (5 entries, one per rule) of one channel; ``G(0) = 0``.
Outputs     the normalised fuzzy basis ``phi(kappa)`` (5 entries, sums to 1) and the estimate
            ``f_hat = G . phi(kappa)`` of the channel's drift [m/s^2 or rad/s^2].
Parameters  the adaptation gain ``Gamma`` [-], the sigma-modification ``sigma`` [1/s], the
            sample period ``dt`` [s].

Memberships (Section 4, universe of discourse ``[-4, 4]``)::

    mu1 = 1 / (1 + exp(5 (3 + k) / 2))        mu2 = exp(-(k + 2)^2 / 2)
    mu3 = exp(-k^2 / 2)                       mu4 = exp(-(k - 2)^2 / 2)
    mu5 = 1 / (1 + exp(-5 (k - 3) / 2))       phi_l = mu_l / sum(mu)

Adaptive law (36)-(37), SPEC [fix]: ``G_dot = Gamma (z phi(kappa) - sigma G)``. The paper prints
``+ sigma G``, which makes ``G`` grow exponentially (NaN within 13 s on the paper scenario); it is
kept, selected by ``sign = +1``, only so that a regression test can show the divergence.
Discretised with forward Euler at the controller's sample rate (SPEC section 1 [choice]).

The scalar ``@njit`` kernels are the single source of truth; :func:`basis` is the vectorised
wrapper for tests and plots.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from nmr_env.jit import CACHED, HOT, HOT_INLINE
from nmr_env.vecmath import exp4

__all__ = [
    "N_RULES",
    "SIGMA_CORRECTED",
    "SIGMA_PAPER_PRINTED",
    "FACTORED_MAX",
    "adaptive_step",
    "adapted",
    "basis",
    "basis_from",
    "exponents",
    "fuzzy_basis",
    "fuzzy_basis_into",
    "fuzzy_estimate",
    "memberships",
    "memberships_from",
]

N_RULES = 5
# Sign in front of sigma G in (36)-(37): -1 is the sigma-modification the proof needs,
# +1 is what the paper prints.
SIGMA_CORRECTED = -1.0
SIGMA_PAPER_PRINTED = 1.0


# The grades are computed from three exponentials instead of five, with kappa clipped to
# |kappa| <= FACTORED_MAX so that none overflows (exp(2.5 * 280) ~ 1e304). Beyond the clip every
# grade but the saturated one is below 1e-300, as the definitions give.
FACTORED_MAX = 280.0
# detmath.exp(-2.0) and detmath.exp(7.5), written out so that importing compiles nothing (before the
# prebuilt kernels of nmr_env.prebuilt are in the cache); tests/test_baselines_parts.py checks the bits
_E2 = float.fromhex("0x1.152aaa3bf81ccp-3")
_E75 = float.fromhex("0x1.c402b6eb1f6adp+10")


@njit(**HOT_INLINE)
def exponents(kappa):
    """The arguments ``(-kappa^2 / 2, 2 kappa, 5 kappa / 2)`` whose exponentials
    :func:`memberships_from` combines (``kappa`` clipped to ``[-FACTORED_MAX, FACTORED_MAX]``, so
    they never overflow; outside it the definitions are used instead)."""
    k = min(max(kappa, -FACTORED_MAX), FACTORED_MAX)
    return -0.5 * k * k, 2.0 * k, 2.5 * k


@njit(**HOT_INLINE)
def memberships_from(g, q, p):
    """The five membership grades ``(mu1, ..., mu5)`` of Section 4 (not normalised), given
    ``(g, q, p) = exp(exponents(kappa))``.

    The definitions factor exactly: ``mu2 = g e^-2 / q``, ``mu3 = g``, ``mu4 = g e^-2 q``,
    ``mu1 = 1 / (1 + e^7.5 p)``, ``mu5 = 1 / (1 + e^7.5 / p)``: three exponentials instead of
    five, equal to the definitions to a few ulp (tested against them). Branch-free, so the
    batched controller's loop over followers vectorises.
    """
    ge = g * _E2
    return 1.0 / (1.0 + _E75 * p), ge / q, g, ge * q, 1.0 / (1.0 + _E75 / p)


@njit(**HOT)
def memberships(kappa):
    """The five membership grades ``(mu1, ..., mu5)`` of Section 4 at ``kappa`` (not normalised)."""
    a, b, c = exponents(kappa)
    g, q, p, _ = exp4((a, b, c, 0.0))
    return memberships_from(g, q, p)


@njit(**HOT_INLINE)
def basis_from(g, q, p):
    """Normalised fuzzy basis from :func:`memberships_from` (see :func:`fuzzy_basis`)."""
    m1, m2, m3, m4, m5 = memberships_from(g, q, p)
    inv = 1.0 / (m1 + m2 + m3 + m4 + m5)
    return (m1 * inv, m2 * inv, m3 * inv, m4 * inv, m5 * inv)


@njit(**HOT)
def fuzzy_basis(kappa):
    """Normalised fuzzy basis ``phi(kappa)`` of Lemma 1 as a 5-tuple summing to 1.

    The sum of the grades never falls below ~0.5 (the sigmoids take over outside [-3, 3]), so
    the division is always well conditioned.
    """
    a, b, c = exponents(kappa)
    g, q, p, _ = exp4((a, b, c, 0.0))
    return basis_from(g, q, p)


@njit(**CACHED)
def fuzzy_basis_into(kappa, out):
    """Write the normalised basis ``phi(kappa)`` into the 5-vector ``out``."""
    phi = fuzzy_basis(kappa)
    for k in range(N_RULES):
        out[k] = phi[k]


@njit(**HOT_INLINE)
def fuzzy_estimate(weights, phi):
    """FLS output ``G . phi`` (eqs. 21-22 with the estimated weights): the drift estimate.

    Written out for the five rules: indexing a tuple with a loop variable would keep the
    batched controller's loop over followers from vectorising.
    """
    return (weights[0] * phi[0] + weights[1] * phi[1] + weights[2] * phi[2] + weights[3] * phi[3]
            + weights[4] * phi[4])


@njit(**HOT_INLINE)
def adapted(g, phi_k, z, gain, sigma, sign, dt):
    """One forward-Euler step of (36)-(37) for one weight: ``g + dt Gamma (z phi_k + sign sigma g)``."""
    return g + dt * gain * (z * phi_k + sign * sigma * g)


@njit(**HOT)
def adaptive_step(weights, phi, z, gain, sigma, sign, dt):
    """One forward-Euler step of (36)-(37) on ``weights`` in place (:func:`adapted` per weight).

    ``sign`` = :data:`SIGMA_CORRECTED` (-1, SPEC [fix]) or :data:`SIGMA_PAPER_PRINTED` (+1, the
    printed law). ``z`` is the channel's velocity error ``z_v`` or ``z_omega``.
    """
    for k in range(N_RULES):
        weights[k] = adapted(weights[k], phi[k], z, gain, sigma, sign, dt)


@njit(**CACHED)
def _basis_batch(kappa, out):
    for i in range(kappa.shape[0]):
        fuzzy_basis_into(kappa[i], out[i])


def basis(kappa: np.ndarray | float) -> np.ndarray:
    """Vectorised :func:`fuzzy_basis`: shape ``kappa.shape + (5,)``, rows sum to 1."""
    k = np.asarray(kappa, dtype=np.float64)
    flat = np.ascontiguousarray(k.reshape(-1))
    out = np.empty((flat.size, N_RULES))
    _basis_batch(flat, out)
    return out.reshape(k.shape + (N_RULES,))
