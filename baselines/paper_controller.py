"""The paper's fuzzy-adaptive event-triggered formation controller as an engine kernel.

Block header (python-control style)
-----------------------------------
Inputs      each follower's measurements, one column (lane) per follower of a block: ``meas[k, j]``
            (the fields :data:`~nmr_env.controller.MEAS`): ``d`` [m], ``phi`` [rad] and the
            cosines and sines of ``phi`` and ``gamma`` [rad], own ``v`` [m/s]
            and ``omega`` [rad/s], parent's signed ``v_j`` [m/s], ``z_d`` [m], ``z_phi`` [rad],
            barrier bounds ``kb_d`` [m], ``kb_phi`` [rad], sample period ``dt`` [s] and the
            first-sample flag.
State       per follower (a column of ``state``), ``STATE_SIZE = 16`` floats::

                [0]     h1     filter output for alpha_v (10)            [m/s]
                [1]     h2     filter output for alpha_omega (11)        [rad/s]
                [2:7]   G1     fuzzy weights of f_v (21), (36)           [m/s^2]
                [7:12]  G2     fuzzy weights of f_omega (22), (37)       [rad/s^2]
                [12:16] this follower's gains k_d, k_phi, c_v, c_omega minus the shared ones
                        (``per_follower``; 0 = the shared gains)         [1/s]

            ``h`` and ``G`` start at the first sample whatever the state holds; the gain offsets
            are configuration, set at reset from :meth:`PaperController.initial_state`.

Outputs     the event-triggered commands ``(w_v, w_omega)`` [N m] of (32)-(33). The trigger
            rule (28)-(29) that samples and holds them runs in the engine (:mod:`nmr_env.trigger`),
            as does the addition of any residual RL action.
Parameters  :class:`~baselines.config.PaperControllerConfig`, packed into the ``params`` vector
            (layout ``P_*`` below); nominal plant parameters only.

Sample order (SPEC section 1): measure; virtual controls (16)-(17); on the first sample set
``h = alpha`` and ``G = 0``; ``h_dot = (alpha - h) / delta`` with the current ``h``; ``rho``
(30)-(31) with the current ``h`` and ``G``; ``w`` (32)-(33); then advance ``h`` exactly over the
sample (:func:`~baselines.filters.filter_step`) and ``G`` by forward Euler
(:func:`~baselines.fuzzy.adapted`). The kernel does this in three loops over the block's
followers, with the exponentials and ``tanh`` of whole rows in between (:mod:`nmr_env.vecmath`),
so that each loop vectorises.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numba import njit

from nmr_env.controller import (
    LANES,
    MEAS,
    MEAS_SIZE,
    OUT_SIZE,
    OUT_WOMEGA,
    OUT_WV,
    Controller,
    compile_kernel,
    controller_at,
    gain_offsets,
    kernel_handle,
    per_follower_gains,
)
from nmr_env.formation import virtual_controls
from nmr_env.jit import CACHED
from nmr_env.trigger import TriggerConfig
from nmr_env.vecmath import map_exp, map_tanh

from .backstepping import et_arguments, et_from_tanh, rho_omega, rho_v, robust_gain
from .config import PaperControllerConfig
from .filters import filter_decay, filter_rate, filter_step
from .fuzzy import (
    N_RULES,
    SIGMA_CORRECTED,
    SIGMA_PAPER_PRINTED,
    adapted,
    basis_from,
    exponents,
    fuzzy_estimate,
)

__all__ = ["PARAM_NAMES", "PER_FOLLOWER_GAINS", "STATE_SIZE", "PaperController", "evaluate"]

# Controller state layout (per follower).
S_H1, S_H2, S_G1, S_G2 = 0, 1, 2, 2 + N_RULES
S_DKD, S_DKPHI, S_DCV, S_DCOMEGA = range(2 + 2 * N_RULES, 6 + 2 * N_RULES)
STATE_SIZE = 6 + 2 * N_RULES
PER_FOLLOWER_GAINS = ("k_d", "k_phi", "c_v", "c_omega")
"""Gains a follower may have of its own (``PaperController(per_follower=...)``), in state order."""

# Parameter vector layout (shared by all followers).
PARAM_NAMES = (
    "k_d", "k_phi", "c_v", "c_omega", "sigma", "Gamma", "delta", "lam", "lambar", "eps",
    "m1bar", "m2bar", "q_v", "q_omega", "use_barrier", "sigma_sign",
)
(
    P_KD, P_KPHI, P_CV, P_COMEGA, P_SIGMA, P_GAIN, P_DELTA, P_LAM, P_LAMBAR, P_EPS,
    P_M1BAR, P_M2BAR, P_QV, P_QOMEGA, P_BARRIER, P_SIGMA_SIGN,
) = range(len(PARAM_NAMES))


# Scratch rows of one call (each LANES long): the exponentials' arguments and values, the
# tanh arguments and values, and what the last pass needs of the second.
(
    X_G1, X_Q1, X_P1, X_G2, X_Q2, X_P2, X_DECAY, X_T1, X_T2, X_T3, X_T4, X_AV, X_AW, X_HD1, X_HD2,
    X_ZV, X_ZW, X_H1, X_H2, X_RV, X_RW,
) = range(21)
X_PHI1, X_PHI2 = 21, 21 + N_RULES  # the two bases, N_RULES rows each
N_SCRATCH = 21 + 2 * N_RULES


def _paper_kernel(meas, params, state, out, n):
    # Three loops over the followers with the transcendentals of a whole row in between (see
    # nmr_env.vecmath): each loop is branch-free arithmetic that LLVM vectorises. Arrays are
    # indexed flat, row * LANES + lane, so the compiler knows rows never overlap.
    L = LANES
    m = meas.reshape(meas.size)
    st = state.reshape(state.size)
    o = out.reshape(out.size)
    x = np.empty(N_SCRATCH * L)
    delta = params[P_DELTA]
    for j in range(n):
        # Initialise from the measurement rather than trusting the caller's reset: h(0) =
        # alpha(0) (10)-(11) and G(0) = 0 (SPEC section 4).
        first = m[MEAS.first * L + j] != 0.0
        alpha_v, alpha_omega = virtual_controls(
            m[MEAS.d * L + j], m[MEAS.cos_phi * L + j], m[MEAS.sin_phi * L + j], m[MEAS.cos_gamma * L + j],
            m[MEAS.sin_gamma * L + j], m[MEAS.v * L + j], m[MEAS.v_j * L + j], m[MEAS.z_d * L + j],
            m[MEAS.z_phi * L + j], params[P_KD] + st[S_DKD * L + j], params[P_KPHI] + st[S_DKPHI * L + j],
        )
        h1 = alpha_v if first else st[S_H1 * L + j]
        h2 = alpha_omega if first else st[S_H2 * L + j]
        v = m[MEAS.v * L + j]
        omega = m[MEAS.omega * L + j]
        x[X_G1 * L + j], x[X_Q1 * L + j], x[X_P1 * L + j] = exponents(v)
        x[X_G2 * L + j], x[X_Q2 * L + j], x[X_P2 * L + j] = exponents(omega)
        x[X_H1 * L + j] = h1
        x[X_H2 * L + j] = h2
        x[X_AV * L + j] = alpha_v
        x[X_AW * L + j] = alpha_omega
        x[X_HD1 * L + j] = filter_rate(h1, alpha_v, delta)
        x[X_HD2 * L + j] = filter_rate(h2, alpha_omega, delta)
    for k in range(2 * N_RULES):  # row by row: the loop over lanes is the inner one
        for j in range(n):
            st[(S_G1 + k) * L + j] = 0.0 if m[MEAS.first * L + j] != 0.0 else st[(S_G1 + k) * L + j]
    for row in (X_G1, X_Q1, X_P1, X_G2, X_Q2, X_P2):
        map_exp(x, row * L, row * L, n)
    # the filter decay exp(-dt / delta) once per call (the engine's lanes share dt); a lane
    # with another sample period gets its own
    dt0 = m[MEAS.dt * L] if n > 0 else 0.0
    decay0 = filter_decay(delta, dt0)
    other = 0
    for j in range(n):
        other += 0 if m[MEAS.dt * L + j] == dt0 else 1
    for j in range(n):
        x[X_DECAY * L + j] = decay0
    if other > 0:  # guarded: LLVM would otherwise vectorise this loop and exponentiate every lane
        for j in range(n):
            if m[MEAS.dt * L + j] != dt0:
                x[X_DECAY * L + j] = filter_decay(delta, m[MEAS.dt * L + j])
    barrier = params[P_BARRIER] != 0.0
    lambar, eps = params[P_LAMBAR], params[P_EPS]
    for j in range(n):
        phi1 = basis_from(x[X_G1 * L + j], x[X_Q1 * L + j], x[X_P1 * L + j])
        phi2 = basis_from(x[X_G2 * L + j], x[X_Q2 * L + j], x[X_P2 * L + j])
        g1 = (st[(S_G1 + 0) * L + j], st[(S_G1 + 1) * L + j], st[(S_G1 + 2) * L + j], st[(S_G1 + 3) * L + j],
              st[(S_G1 + 4) * L + j])
        g2 = (st[(S_G2 + 0) * L + j], st[(S_G2 + 1) * L + j], st[(S_G2 + 2) * L + j], st[(S_G2 + 3) * L + j],
              st[(S_G2 + 4) * L + j])
        h1, h2 = x[X_H1 * L + j], x[X_H2 * L + j]
        alpha_v, alpha_omega = x[X_AV * L + j], x[X_AW * L + j]
        z_v = m[MEAS.v * L + j] - h1
        z_omega = m[MEAS.omega * L + j] - h2
        r_v = rho_v(z_v, fuzzy_estimate(g1, phi1), x[X_HD1 * L + j], m[MEAS.z_d * L + j], m[MEAS.cos_phi * L + j],
                    m[MEAS.kb_d * L + j], params[P_CV] + st[S_DCV * L + j], params[P_QV], params[P_M1BAR], barrier)
        r_omega = rho_omega(z_omega, fuzzy_estimate(g2, phi2), x[X_HD2 * L + j], m[MEAS.z_phi * L + j],
                            m[MEAS.kb_phi * L + j], params[P_COMEGA] + st[S_DCOMEGA * L + j], params[P_QOMEGA],
                            params[P_M2BAR], barrier)
        x[X_T1 * L + j], x[X_T2 * L + j] = et_arguments(r_v, z_v, lambar, eps)
        x[X_T3 * L + j], x[X_T4 * L + j] = et_arguments(r_omega, z_omega, lambar, eps)
        decay = x[X_DECAY * L + j]
        # h advances exactly over the sample (10)-(11): h_next = alpha + (h - alpha) exp(-dt / delta)
        x[X_H1 * L + j], _ = filter_step(h1, alpha_v, delta, m[MEAS.dt * L + j], decay)
        x[X_H2 * L + j], _ = filter_step(h2, alpha_omega, delta, m[MEAS.dt * L + j], decay)
        x[X_ZV * L + j] = z_v
        x[X_ZW * L + j] = z_omega
        x[X_RV * L + j] = r_v
        x[X_RW * L + j] = r_omega
        # (written out: a tuple indexed by a loop variable would not vectorise)
        x[X_PHI1 * L + j], x[(X_PHI1 + 1) * L + j], x[(X_PHI1 + 2) * L + j] = phi1[0], phi1[1], phi1[2]
        x[(X_PHI1 + 3) * L + j], x[(X_PHI1 + 4) * L + j] = phi1[3], phi1[4]
        x[X_PHI2 * L + j], x[(X_PHI2 + 1) * L + j], x[(X_PHI2 + 2) * L + j] = phi2[0], phi2[1], phi2[2]
        x[(X_PHI2 + 3) * L + j], x[(X_PHI2 + 4) * L + j] = phi2[3], phi2[4]
    for row in (X_T1, X_T2, X_T3, X_T4):
        map_tanh(x, row * L, row * L, n)
    lam, gain, sigma, sign = params[P_LAM], params[P_GAIN], params[P_SIGMA], params[P_SIGMA_SIGN]
    for j in range(n):
        o[OUT_WV * L + j] = et_from_tanh(x[X_RV * L + j], x[X_T1 * L + j], x[X_T2 * L + j], lam, lambar)
        o[OUT_WOMEGA * L + j] = et_from_tanh(x[X_RW * L + j], x[X_T3 * L + j], x[X_T4 * L + j], lam, lambar)
        st[S_H1 * L + j] = x[X_H1 * L + j]
        st[S_H2 * L + j] = x[X_H2 * L + j]
    for k in range(N_RULES):
        for j in range(n):
            dt = m[MEAS.dt * L + j]
            st[(S_G1 + k) * L + j] = adapted(st[(S_G1 + k) * L + j], x[(X_PHI1 + k) * L + j], x[X_ZV * L + j], gain,
                                             sigma, sign, dt)
            st[(S_G2 + k) * L + j] = adapted(st[(S_G2 + k) * L + j], x[(X_PHI2 + k) * L + j], x[X_ZW * L + j], gain,
                                             sigma, sign, dt)


_paper_kernel_compiled = compile_kernel(_paper_kernel)


@dataclass(frozen=True, eq=False)
class PaperController:
    """The paper's controller (16)-(17), (10)-(11), (30)-(33), (36)-(37) for the engine.

    Satisfies :class:`nmr_env.controller.Controller`; its ``trigger`` is the rule the engine's
    actuator applies (by default the paper's relative rule with the design's ``lambda``,
    ``lambda2``; ``config.trigger("every_sample")`` for continuous updating).

    Args:
        config: design constants and nominal plant parameters.
        name: identifier used in reports.
        trigger: the actuator's rule (``None``: ``config.trigger()``).
        per_follower: one mapping per follower of the gains it has of its own
            (:data:`PER_FOLLOWER_GAINS`: ``k_d``, ``k_phi``, ``c_v``, ``c_omega``), e.g.
            ``[{}, {"c_v": 40.0}, {}, {}]``; ``None``: every follower has ``config``'s.
    """

    config: PaperControllerConfig = field(default_factory=PaperControllerConfig)
    name: str = "paper"
    trigger: TriggerConfig | None = None
    per_follower: Any = None
    state_size: int = field(default=STATE_SIZE, init=False)

    def __post_init__(self) -> None:
        if not isinstance(self.config, PaperControllerConfig):
            raise ValueError(
                f"PaperController.config must be a PaperControllerConfig, "
                f"got {type(self.config).__name__}"
            )
        if self.trigger is None:
            object.__setattr__(self, "trigger", self.config.trigger())
        elif not isinstance(self.trigger, TriggerConfig):
            raise ValueError(f"PaperController.trigger must be a TriggerConfig, got {self.trigger!r}")
        if self.per_follower is not None:
            shared = {g: getattr(self.config, g) for g in PER_FOLLOWER_GAINS}
            object.__setattr__(self, "per_follower", per_follower_gains(self.per_follower, shared, "PaperController"))

    def initial_state(self, n_followers: int) -> np.ndarray:
        """``(n_followers, STATE_SIZE)``: zeros, and each follower's gain offsets (``per_follower``)."""
        state = np.zeros((n_followers, STATE_SIZE))
        state[:, S_DKD:S_DCOMEGA + 1] = gain_offsets(self.per_follower, n_followers, PER_FOLLOWER_GAINS,
                                                      {g: getattr(self.config, g) for g in PER_FOLLOWER_GAINS},
                                                      "PaperController")
        return state

    @property
    def kernel(self):
        return _paper_kernel_compiled

    @property
    def params(self) -> np.ndarray:
        """The packed parameter vector, layout :data:`PARAM_NAMES` (a fresh, writable copy)."""
        c = self.config
        m1bar, m2bar = c.nominal.m1bar, c.nominal.m2bar
        values = {
            "k_d": c.k_d, "k_phi": c.k_phi, "c_v": c.c_v, "c_omega": c.c_omega,
            "sigma": c.sigma, "Gamma": c.Gamma, "delta": c.delta, "lam": c.lam,
            "lambar": c.lambar, "eps": c.eps, "m1bar": m1bar, "m2bar": m2bar,
            "q_v": robust_gain(m1bar, c.lambar, c.lam),
            "q_omega": robust_gain(m2bar, c.lambar, c.lam),
            "use_barrier": 1.0 if c.use_barrier else 0.0,
            "sigma_sign": SIGMA_CORRECTED if c.adaptive_law == "corrected" else SIGMA_PAPER_PRINTED,
        }
        return np.array([values[k] for k in PARAM_NAMES], dtype=np.float64)


@njit(**CACHED)
def _evaluate(handle, meas, params, state, out):
    # rows in blocks of LANES lanes, transposed into the kernel's structure-of-arrays layout
    n_rows, ns = meas.shape[0], state.shape[1]
    m = np.zeros((MEAS_SIZE, LANES))
    st = np.zeros((ns, LANES))
    o = np.zeros((OUT_SIZE, LANES))
    for start in range(0, n_rows, LANES):
        n = min(LANES, n_rows - start)
        for j in range(n):
            for k in range(MEAS_SIZE):
                m[k, j] = meas[start + j, k]
            for k in range(ns):
                st[k, j] = state[start + j, k]
        controller_at(handle)(m, params, st, o, n)
        for j in range(n):
            for k in range(ns):
                state[start + j, k] = st[k, j]
            for k in range(OUT_SIZE):
                out[start + j, k] = o[k, j]


def evaluate(controller: Controller, meas: np.ndarray, state: np.ndarray) -> np.ndarray:
    """Call a controller's kernel on measurement rows, outside the engine (tests, offline analysis).

    Args:
        controller: any :class:`~nmr_env.controller.Controller`.
        meas: ``(N, MEAS_SIZE)`` measurement rows.
        state: ``(N, state_size)`` controller states, advanced **in place** (C-contiguous float64).
    Returns:
        ``(N, 2)`` commands ``(w_v, w_omega)`` [N m].
    """
    meas = np.ascontiguousarray(meas, dtype=np.float64)
    if meas.ndim != 2 or meas.shape[1] != MEAS_SIZE:
        raise ValueError(f"meas must have shape (N, {MEAS_SIZE}), got {meas.shape}")
    n = meas.shape[0]
    expected = (n, controller.state_size)
    if not (isinstance(state, np.ndarray) and state.shape == expected and state.dtype == np.float64
            and state.flags.c_contiguous):
        raise ValueError(f"state must be a C-contiguous float64 array of shape {expected}")
    out = np.zeros((n, OUT_SIZE))
    _evaluate(kernel_handle(controller.kernel), meas, np.ascontiguousarray(controller.params), state, out)
    return out
