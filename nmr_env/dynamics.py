"""Wheel-level Euler-Lagrange dynamics of a differential-drive robot (paper eq. 1).

Block header (python-control style)
-----------------------------------
State per robot   ``s = (x, y, psi, w1, w2)``: position [m], heading [rad], wheel
                  angular velocities [rad/s].
Inputs            body-channel torques ``(tau_v, tau_omega)`` [N m] with
                  ``tau1 = (tau_v + tau_omega) / 2``, ``tau2 = (tau_v - tau_omega) / 2``,
                  plus wheel disturbance torques ``(tau_d1, tau_d2)`` [N m].
Outputs           pose and body velocities ``v = r (w1 + w2) / 2``,
                  ``omega = r (w1 - w2) / (2 b)``.
Parameters        :class:`RobotParams` (SPEC section 1, Table 2 as resolved there).

Equations::

    eta_dot = J(psi) w_bar                                    (1, kinematics)
    M w_bar_dot = -C(psi_dot) w_bar - D w_bar + tau + tau_d   (1, dynamics)

integrated with classical RK4 and the torque held constant over a step (SPEC [choice]).
The body-velocity form (eq. 2) is provided by :func:`body_drift` for the controllers and
for the consistency test; the plant always integrates eq. 1.

The scalar kernels (``@njit``) are the single source of truth; the batch functions
loop over a leading batch axis and are what Python callers use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np
from numba import njit

from . import detmath
from .jit import CACHED, HOT, HOT_INLINE

__all__ = [
    "PLANT_NPARAM",
    "RobotParams",
    "body_drift",
    "body_velocities",
    "kinetic_energy",
    "state_derivative",
    "step",
]

# Layout of the per-robot plant parameter row used by the compiled kernels.
P_R, P_B, P_M11, P_M12, P_C, P_D11, P_D22 = range(7)
PLANT_NPARAM = 7


@dataclass(frozen=True)
class RobotParams:
    """Physical parameters of one robot (SPEC section 1, Table 2 [fix]).

    Units: lengths in m, masses in kg, inertias in kg m^2, damping in N m s.
    """

    b: float = 0.75
    """Half of the wheel track."""
    a: float = 0.3
    """Distance from the axle centre to the mass centre."""
    r: float = 0.15
    """Wheel radius."""
    m_c: float = 30.0
    """Body mass."""
    m_w: float = 1.0
    """Mass of one wheel with its motor."""
    I_c: float = 15.625
    """Body inertia about the vertical axis."""
    I_w: float = 0.005
    """Wheel inertia about its axis."""
    I_m: float = 0.0025
    """Wheel inertia about a diameter."""
    d11: float = 5.0
    """Damping of wheel 1."""
    d22: float = 5.0
    """Damping of wheel 2."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise ValueError(f"RobotParams.{f.name} must be a finite number, got {value!r}")
            if f.name == "a":
                if value < 0:
                    raise ValueError(f"RobotParams.a must be >= 0, got {value}")
            elif value <= 0:
                raise ValueError(f"RobotParams.{f.name} must be > 0, got {value}")
        if self.m11 <= abs(self.m12):
            raise ValueError(
                f"inertia matrix not positive definite: m11={self.m11:.6g} <= |m12|={abs(self.m12):.6g}"
            )

    @classmethod
    def paper(cls) -> RobotParams:
        """The values of the paper's Table 2 in SPEC's consistent reading."""
        return cls()

    # Derived quantities (SPEC section 1).
    @property
    def m(self) -> float:
        return self.m_c + 2.0 * self.m_w

    @property
    def I(self) -> float:  # noqa: E743, N802 - the paper's symbol
        return self.m_c * self.a**2 + 2.0 * self.m_w * self.b**2 + self.I_c + 2.0 * self.I_m

    @property
    def m11(self) -> float:
        return self.r**2 / (4.0 * self.b**2) * (self.m * self.b**2 + self.I) + self.I_w

    @property
    def m12(self) -> float:
        return self.r**2 / (4.0 * self.b**2) * (self.m * self.b**2 - self.I)

    @property
    def c(self) -> float:
        return self.r**2 * self.m_c * self.a / (2.0 * self.b)

    @property
    def m1bar(self) -> float:
        """Input gain of the v channel in eq. 2: ``r / (2 (m11 + m12))``."""
        return self.r / (2.0 * (self.m11 + self.m12))

    @property
    def m2bar(self) -> float:
        """Input gain of the omega channel in eq. 2: ``r / (2 b (m11 - m12))``."""
        return self.r / (2.0 * self.b * (self.m11 - self.m12))

    def scaled(self, factors: dict[str, float]) -> RobotParams:
        """A copy with the named physical parameters multiplied by the given factors."""
        names = {f.name for f in fields(self)}
        unknown = sorted(set(factors) - names)
        if unknown:
            raise ValueError(f"unknown RobotParams field(s) {unknown}; known: {sorted(names)}")
        return replace(self, **{k: getattr(self, k) * float(v) for k, v in factors.items()})

    def perturbed(self, rng: np.random.Generator, spread: float) -> RobotParams:
        """Each physical parameter scaled by an independent factor in ``[1 - spread, 1 + spread]``."""
        if not 0.0 <= spread < 1.0:
            raise ValueError(f"perturbation spread must lie in [0, 1), got {spread}")
        if spread == 0.0:
            return self
        names = [f.name for f in fields(self)]
        factors = rng.uniform(1.0 - spread, 1.0 + spread, size=len(names))
        return self.scaled(dict(zip(names, factors, strict=True)))

    def as_array(self) -> np.ndarray:
        """The row the compiled kernels read: ``(r, b, m11, m12, c, d11, d22)``."""
        return np.array([self.r, self.b, self.m11, self.m12, self.c, self.d11, self.d22])


# ---------------------------------------------------------------------------
# Compiled scalar kernels (one robot). Every equation lives here exactly once.
# ---------------------------------------------------------------------------


@njit(**HOT_INLINE)
def wheel_torques(tau_v, tau_omega, tau_max):
    """Body channels to wheel torques, ``tau1 = (tau_v + tau_omega)/2``; optional saturation."""
    tau1 = 0.5 * (tau_v + tau_omega)
    tau2 = 0.5 * (tau_v - tau_omega)
    if tau1 > tau_max:
        tau1 = tau_max
    elif tau1 < -tau_max:
        tau1 = -tau_max
    if tau2 > tau_max:
        tau2 = tau_max
    elif tau2 < -tau_max:
        tau2 = -tau_max
    return tau1, tau2


@njit(**HOT_INLINE)
def body_rates(w1, w2, tau1, tau2, k):
    """``(v, psi_dot, w1_dot, w2_dot)`` of eq. 1 with the plant constants ``k`` pre-divided.

    ``k = (r / 2, r / (2 b), m11 / det M, m12 / det M, c, d11, d22)`` (:func:`plant_constants`):
    ``M`` is inverted in closed form (2x2, symmetric) and no division is left in an RK4 stage.
    ``C`` is skew, so it does no work (energy test).
    """
    half_r, k_psi, m11_det, m12_det, c, d11, d22 = k
    v = half_r * (w1 + w2)
    psi_dot = k_psi * (w1 - w2)
    rhs1 = -c * psi_dot * w2 - d11 * w1 + tau1
    rhs2 = c * psi_dot * w1 - d22 * w2 + tau2
    return v, psi_dot, m11_det * rhs1 - m12_det * rhs2, m11_det * rhs2 - m12_det * rhs1


@njit(**HOT_INLINE)
def plant_constants(r, b, m11, m12):
    """``(r / 2, r / (2 b), m11 / det M, m12 / det M)``: the divided part of :func:`body_rates`'s
    constants (``c, d11, d22`` complete them)."""
    det = m11 * m11 - m12 * m12
    return 0.5 * r, 0.5 * r / b, m11 / det, m12 / det


@njit(**HOT_INLINE)
def rate_constants(p):
    """:func:`body_rates`'s constants of a plant row ``p`` (:meth:`RobotParams.as_array`)."""
    hr, kp, m1d, m2d = plant_constants(p[P_R], p[P_B], p[P_M11], p[P_M12])
    return hr, kp, m1d, m2d, p[P_C], p[P_D11], p[P_D22]


@njit(**HOT)
def derivative_cs(cos_psi, sin_psi, w1, w2, tau1, tau2, p):
    """Right-hand side of eq. 1 for one robot given ``cos psi, sin psi`` and its plant row ``p``.

    Returns ``(x_dot, y_dot, psi_dot, w1_dot, w2_dot)`` (see :func:`body_rates`).
    """
    v, psi_dot, w1_dot, w2_dot = body_rates(w1, w2, tau1, tau2, rate_constants(p))
    return v * cos_psi, v * sin_psi, psi_dot, w1_dot, w2_dot


@njit(**CACHED)
def derivative(psi, w1, w2, tau1, tau2, p):
    """Right-hand side of eq. 1 at heading ``psi`` for a plant row ``p`` (see :func:`derivative_cs`)."""
    s, c = detmath.sincos(psi)
    return derivative_cs(c, s, w1, w2, tau1, tau2, p)


# An RK4 stage turns the heading by delta = h psi_dot, a few milliradians: up to SERIES_MAX the
# series of cos delta, sin delta is exact to about one ulp and replaces six of the eight
# trigonometric calls of a step.
SERIES_MAX = 0.01


@njit(**HOT_INLINE)
def rotate_series(cos_a, sin_a, delta):
    """``(cos(a + delta), sin(a + delta))`` from ``cos a, sin a`` by the series of ``delta``
    (exact to about one ulp for ``|delta| <= SERIES_MAX``)."""
    d2 = delta * delta
    cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0)))
    sd = delta * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0)))
    return cos_a * cd - sin_a * sd, sin_a * cd + cos_a * sd


@njit(**HOT_INLINE)
def rotate(cos_a, sin_a, delta):
    """``(cos(a + delta), sin(a + delta))`` from ``cos a, sin a``: :func:`rotate_series` up to
    ``SERIES_MAX``, ``math`` beyond."""
    if abs(delta) <= SERIES_MAX:
        return rotate_series(cos_a, sin_a, delta)
    sd, cd = detmath.sincos(delta)
    return cos_a * cd - sin_a * sd, sin_a * cd + cos_a * sd


@njit(**HOT_INLINE)
def rk4_stages(state, c0, s0, tau1, tau2, k, dt, series_only):
    """Classical RK4 of eq. 1 with held wheel torques and pre-divided plant constants ``k``
    (:func:`body_rates`) from ``state = (x, y, psi, w1, w2)``, ``c0, s0 = cos psi, sin psi``.

    Returns the new ``(x, y, psi, w1, w2)`` and the largest stage turn ``|delta|``.
    ``series_only`` (a literal at every call site) turns every stage with
    :func:`rotate_series`: branch-free, so a loop over robots vectorises; the result equals
    :func:`rk4`'s whenever the largest turn is at most ``SERIES_MAX``.
    """
    x, y, psi, w1, w2 = state
    v1, c1, d1, e1 = body_rates(w1, w2, tau1, tau2, k)
    h = 0.5 * dt
    if series_only:
        cs2, sn2 = rotate_series(c0, s0, h * c1)
    else:
        cs2, sn2 = rotate(c0, s0, h * c1)
    v2, c2, d2, e2 = body_rates(w1 + h * d1, w2 + h * e1, tau1, tau2, k)
    if series_only:
        cs3, sn3 = rotate_series(c0, s0, h * c2)
    else:
        cs3, sn3 = rotate(c0, s0, h * c2)
    v3, c3, d3, e3 = body_rates(w1 + h * d2, w2 + h * e2, tau1, tau2, k)
    if series_only:
        cs4, sn4 = rotate_series(c0, s0, dt * c3)
    else:
        cs4, sn4 = rotate(c0, s0, dt * c3)
    v4, c4, d4, e4 = body_rates(w1 + dt * d3, w2 + dt * e3, tau1, tau2, k)
    q = dt / 6.0
    turn = max(abs(h * c1), abs(h * c2), abs(dt * c3))
    return (
        x + q * (v1 * c0 + 2.0 * v2 * cs2 + 2.0 * v3 * cs3 + v4 * cs4),
        y + q * (v1 * s0 + 2.0 * v2 * sn2 + 2.0 * v3 * sn3 + v4 * sn4),
        psi + q * (c1 + 2.0 * c2 + 2.0 * c3 + c4),
        w1 + q * (d1 + 2.0 * d2 + 2.0 * d3 + d4),
        w2 + q * (e1 + 2.0 * e2 + 2.0 * e3 + e4),
        turn,
    )


@njit(**HOT)
def rk4(state, c0, s0, tau1, tau2, p, dt):
    """One classical RK4 step of eq. 1 with held wheel torques for a plant row ``p``; returns the new
    ``(x, y, psi, w1, w2)`` of ``state = (x, y, psi, w1, w2)``.

    ``c0, s0`` are ``cos psi, sin psi`` of the start state (the engine has them from the
    measurement of the same sample).
    """
    nx, ny, npsi, nw1, nw2, _ = rk4_stages(state, c0, s0, tau1, tau2, rate_constants(p), dt, False)
    return nx, ny, npsi, nw1, nw2


@njit(**CACHED)
def rk4_step(s, tau1, tau2, p, dt):
    """Advance one robot state row ``s`` in place by one RK4 step (:func:`rk4`) for a plant row ``p``."""
    psi = s[2]
    sn, cs = detmath.sincos(psi)
    s[0], s[1], s[2], s[3], s[4] = rk4((s[0], s[1], psi, s[3], s[4]), cs, sn, tau1, tau2,
                                       p, dt)


@njit(**HOT_INLINE)
def wheel_to_body(w1, w2, r, b):
    """``(v, omega)`` from wheel speeds: ``v = r (w1 + w2)/2``, ``omega = r (w1 - w2)/(2 b)``."""
    return 0.5 * r * (w1 + w2), 0.5 * r * (w1 - w2) / b


@njit(**HOT_INLINE)
def drift(v, omega, b, m11, m12, c, d11, d22):
    """Drift terms ``(f_v, f_omega)`` of eq. 2 (with SPEC's [fix] of the f_omega denominator)."""
    f_v = (2.0 * b * c * omega * omega - v * (d11 + d22) - b * omega * (d11 - d22)) / (
        2.0 * (m11 + m12)
    )
    f_omega = -(2.0 * c * v * omega + v * (d11 - d22) + b * omega * (d11 + d22)) / (
        2.0 * b * (m11 - m12)
    )
    return f_v, f_omega


# ---------------------------------------------------------------------------
# Batch API (leading batch axis) for Python callers and tests.
# ---------------------------------------------------------------------------


def _param_rows(params: RobotParams | np.ndarray, n: int) -> np.ndarray:
    rows = params.as_array() if isinstance(params, RobotParams) else np.asarray(params, float)
    rows = np.ascontiguousarray(np.broadcast_to(rows, (n, PLANT_NPARAM)), dtype=np.float64)
    return rows


@njit(**CACHED)
def _step_batch(states, tau, dist, params, dt, tau_max):
    for i in range(states.shape[0]):
        tau1, tau2 = wheel_torques(tau[i, 0], tau[i, 1], tau_max)
        rk4_step(states[i], tau1 + dist[i, 0], tau2 + dist[i, 1], params[i], dt)


def step(
    states: np.ndarray,
    tau: np.ndarray,
    params: RobotParams | np.ndarray,
    dt: float = 1e-3,
    tau_dist: np.ndarray | None = None,
    tau_max: float = math.inf,
) -> np.ndarray:
    """Advance a batch of robots one RK4 step and return the new states (eq. 1).

    Args:
        states: ``(N, 5)`` rows ``(x, y, psi, w1, w2)``.
        tau: ``(N, 2)`` body-channel torques ``(tau_v, tau_omega)`` [N m], held over the step.
        params: one :class:`RobotParams` for all robots, or ``(N, 7)`` rows from
            :meth:`RobotParams.as_array` (perturbed plants).
        dt: step [s].
        tau_dist: ``(N, 2)`` wheel disturbance torques [N m] added after saturation.
        tau_max: wheel torque saturation [N m] (``inf`` = none, the paper's setting).
    """
    states = np.array(states, dtype=np.float64, order="C")
    if states.ndim != 2 or states.shape[1] != 5:
        raise ValueError(f"states must have shape (N, 5), got {states.shape}")
    n = states.shape[0]
    tau = np.ascontiguousarray(np.broadcast_to(np.asarray(tau, np.float64), (n, 2)))
    dist = np.zeros((n, 2)) if tau_dist is None else np.asarray(tau_dist, np.float64)
    dist = np.ascontiguousarray(np.broadcast_to(dist, (n, 2)))
    if not dt > 0:
        raise ValueError(f"dt must be > 0, got {dt}")
    _step_batch(states, tau, dist, _param_rows(params, n), float(dt), float(tau_max))
    return states


def state_derivative(
    states: np.ndarray, tau: np.ndarray, params: RobotParams | np.ndarray
) -> np.ndarray:
    """``(N, 5)`` time derivative of eq. 1 for body torques ``tau`` ``(N, 2)`` (no saturation)."""
    states = np.asarray(states, np.float64)
    n = states.shape[0]
    rows = _param_rows(params, n)
    tau = np.broadcast_to(np.asarray(tau, np.float64), (n, 2))
    out = np.empty((n, 5))
    for i in range(n):
        t1, t2 = wheel_torques(tau[i, 0], tau[i, 1], math.inf)
        out[i] = derivative(states[i, 2], states[i, 3], states[i, 4], t1, t2, rows[i])
    return out


def body_velocities(states: np.ndarray, params: RobotParams) -> tuple[np.ndarray, np.ndarray]:
    """``(v, omega)`` of a batch of states ``(N, 5)``."""
    states = np.asarray(states, np.float64)
    return wheel_to_body(states[:, 3], states[:, 4], params.r, params.b)


def body_drift(
    v: np.ndarray, omega: np.ndarray, params: RobotParams
) -> tuple[np.ndarray, np.ndarray]:
    """Drift ``(f_v, f_omega)`` of eq. 2, vectorised."""
    p = params
    return drift(np.asarray(v), np.asarray(omega), p.b, p.m11, p.m12, p.c, p.d11, p.d22)


def kinetic_energy(states: np.ndarray, params: RobotParams) -> np.ndarray:
    """``0.5 w^T M w`` per robot: the energy the wheel dynamics of eq. 1 conserve or dissipate."""
    states = np.asarray(states, np.float64)
    w1, w2 = states[:, 3], states[:, 4]
    return 0.5 * (params.m11 * (w1 * w1 + w2 * w2) + 2.0 * params.m12 * w1 * w2)
