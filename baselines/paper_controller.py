"""The paper's fuzzy-adaptive event-triggered formation controller as an engine kernel.

Block header (python-control style)
-----------------------------------
Inputs      the follower's measurement vector ``meas`` (layout ``M_*`` of
            :mod:`nmr_env.controller`): ``d`` [m], ``phi`` [rad], ``gamma`` [rad], own ``v`` [m/s]
            and ``omega`` [rad/s], parent's signed ``v_j`` [m/s], ``z_d`` [m], ``z_phi`` [rad],
            barrier bounds ``kb_d`` [m], ``kb_phi`` [rad], sample period ``dt`` [s] and the
            first-sample flag.
State       per follower, ``STATE_SIZE = 12`` floats (zeros at reset)::

                [0]     h1     filter output for alpha_v (10)            [m/s]
                [1]     h2     filter output for alpha_omega (11)        [rad/s]
                [2:7]   G1     fuzzy weights of f_v (21), (36)           [m/s^2]
                [7:12]  G2     fuzzy weights of f_omega (22), (37)       [rad/s^2]

Outputs     the event-triggered commands ``(w_v, w_omega)`` [N m] of (32)-(33). The trigger
            rule (28)-(29) that samples and holds them runs in the engine (:mod:`nmr_env.trigger`),
            as does the addition of any residual RL action.
Parameters  :class:`~baselines.config.PaperControllerConfig`, packed into the ``params`` vector
            (layout ``P_*`` below); nominal plant parameters only.

Sample order (SPEC section 1): measure; virtual controls (16)-(17); on the first sample set
``h = alpha`` and ``G = 0``; ``h_dot = (alpha - h) / delta`` with the current ``h``; ``rho``
(30)-(31) with the current ``h`` and ``G``; ``w`` (32)-(33); then advance ``h`` exactly over the
sample (:func:`~baselines.filters.filter_step`) and ``G`` by forward Euler
(:func:`~baselines.fuzzy.adaptive_step`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit

from nmr_env.controller import (
    M_COSGAMMA,
    M_COSPHI,
    M_D,
    M_DT,
    M_FIRST,
    M_KBD,
    M_KBPHI,
    M_OMEGA,
    M_SINGAMMA,
    M_SINPHI,
    M_V,
    M_VJ,
    M_ZD,
    M_ZPHI,
    MEAS_SIZE,
    OUT_SIZE,
    OUT_WOMEGA,
    OUT_WV,
    Controller,
    compile_kernel,
)
from nmr_env.formation import virtual_controls
from nmr_env.vecmath import exp4

from .backstepping import et_commands, rho_omega, rho_v, robust_gain
from .config import PaperControllerConfig
from .filters import filter_step
from .fuzzy import (
    N_RULES,
    SIGMA_CORRECTED,
    SIGMA_PAPER_PRINTED,
    adaptive_step,
    basis_from,
    exponents,
    fuzzy_estimate,
)

__all__ = ["PARAM_NAMES", "STATE_SIZE", "PaperController", "evaluate"]

# Controller state layout (per follower).
S_H1, S_H2, S_G1, S_G2 = 0, 1, 2, 2 + N_RULES
STATE_SIZE = 2 + 2 * N_RULES

# Parameter vector layout (shared by all followers).
PARAM_NAMES = (
    "k_d", "k_phi", "c_v", "c_omega", "sigma", "Gamma", "delta", "lam", "lambar", "eps",
    "m1bar", "m2bar", "q_v", "q_omega", "use_barrier", "sigma_sign",
)
(
    P_KD, P_KPHI, P_CV, P_COMEGA, P_SIGMA, P_GAIN, P_DELTA, P_LAM, P_LAMBAR, P_EPS,
    P_M1BAR, P_M2BAR, P_QV, P_QOMEGA, P_BARRIER, P_SIGMA_SIGN,
) = range(len(PARAM_NAMES))


def _paper_kernel(meas, params, state, out):
    alpha_v, alpha_omega = virtual_controls(
        meas[M_D], meas[M_COSPHI], meas[M_SINPHI], meas[M_COSGAMMA], meas[M_SINGAMMA], meas[M_V],
        meas[M_VJ], meas[M_ZD], meas[M_ZPHI], params[P_KD], params[P_KPHI],
    )
    # Initialise from the measurement rather than trusting the caller's reset: h(0) = alpha(0)
    # (10)-(11) and G(0) = 0 (SPEC section 4).
    if meas[M_FIRST] != 0.0:
        state[S_H1] = alpha_v
        state[S_H2] = alpha_omega
        for k in range(S_G1, S_G2 + N_RULES):
            state[k] = 0.0
    dt = meas[M_DT]
    # The seven exponentials of the sample in two vector calls: the fuzzy bases of both
    # channels (three each) and the filter decay exp(-dt / delta).
    v = meas[M_V]
    omega = meas[M_OMEGA]
    a1, b1, c1 = exponents(v)
    a2, b2, c2 = exponents(omega)
    e1 = exp4((a1, b1, c1, -dt / params[P_DELTA]))
    e2 = exp4((a2, b2, c2, 0.0))
    h1_next, h1_dot = filter_step(state[S_H1], alpha_v, params[P_DELTA], dt, e1[3])
    h2_next, h2_dot = filter_step(state[S_H2], alpha_omega, params[P_DELTA], dt, e1[3])
    z_v = v - state[S_H1]
    z_omega = omega - state[S_H2]

    phi1 = basis_from(v, e1[0], e1[1], e1[2])
    phi2 = basis_from(omega, e2[0], e2[1], e2[2])
    g1 = state[S_G1:S_G1 + N_RULES]
    g2 = state[S_G2:S_G2 + N_RULES]
    barrier = params[P_BARRIER] != 0.0
    r_v = rho_v(
        z_v, fuzzy_estimate(g1, phi1), h1_dot, meas[M_ZD], meas[M_COSPHI], meas[M_KBD],
        params[P_CV], params[P_QV], params[P_M1BAR], barrier,
    )
    r_omega = rho_omega(
        z_omega, fuzzy_estimate(g2, phi2), h2_dot, meas[M_ZPHI], meas[M_KBPHI],
        params[P_COMEGA], params[P_QOMEGA], params[P_M2BAR], barrier,
    )
    out[OUT_WV], out[OUT_WOMEGA] = et_commands(
        r_v, z_v, r_omega, z_omega, params[P_LAM], params[P_LAMBAR], params[P_EPS]
    )

    state[S_H1] = h1_next
    state[S_H2] = h2_next
    adaptive_step(g1, phi1, z_v, params[P_GAIN], params[P_SIGMA], params[P_SIGMA_SIGN], dt)
    adaptive_step(g2, phi2, z_omega, params[P_GAIN], params[P_SIGMA], params[P_SIGMA_SIGN], dt)


_paper_kernel_compiled = compile_kernel(_paper_kernel)


@dataclass(frozen=True, eq=False)
class PaperController:
    """The paper's controller (16)-(17), (10)-(11), (30)-(33), (36)-(37) for the engine.

    Satisfies :class:`nmr_env.controller.Controller`. Pair it with ``config.trigger()`` for the
    paper's event-triggered actuator, or ``config.trigger("every_sample")`` for continuous
    updating (see :func:`baselines.make_baseline`).

    Args:
        config: design constants and nominal plant parameters.
        name: identifier used in reports.
    """

    config: PaperControllerConfig = field(default_factory=PaperControllerConfig)
    name: str = "paper"
    state_size: int = field(default=STATE_SIZE, init=False)

    def __post_init__(self) -> None:
        if not isinstance(self.config, PaperControllerConfig):
            raise ValueError(
                f"PaperController.config must be a PaperControllerConfig, "
                f"got {type(self.config).__name__}"
            )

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


@njit(cache=True)
def _evaluate(kernel, meas, params, state, out):
    for i in range(meas.shape[0]):
        kernel(meas[i], params, state[i], out[i])


def evaluate(controller: Controller, meas: np.ndarray, state: np.ndarray) -> np.ndarray:
    """Call a controller's kernel once per row, outside the engine (tests, offline analysis).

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
    _evaluate(controller.kernel, meas, np.ascontiguousarray(controller.params), state, out)
    return out
