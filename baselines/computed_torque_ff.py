"""Computed torque with the virtual-control derivative as feed-forward (``computed_torque_ff``).

Block header (python-control style)
-----------------------------------
Inputs      each follower's measurement (:data:`nmr_env.controller.MEAS`): ``d`` [m], the
            cosines and sines of ``phi`` and ``gamma`` [rad], own ``v`` [m/s] and ``omega``
            [rad/s], the parent's signed ``v_j`` [m/s], ``z_d`` [m], ``z_phi`` [rad], the sample
            period ``dt`` [s] and the first-sample flag.
State       per follower, ``STATE_SIZE = 2`` floats (zeros at reset)::

                [0]  h1   command-filter output for alpha_v (10)       [m/s]
                [1]  h2   command-filter output for alpha_omega (11)   [rad/s]

Outputs     the commands ``(w_v, w_omega)`` [N m], which the engine's trigger rule samples and holds.
Parameters  kinematic gains ``k_d``, ``k_phi`` [1/s] of (16)-(17); velocity-loop gains ``k_v``,
            ``k_omega`` [1/s]; filter time constant ``delta`` [s] of (10)-(11); the *nominal*
            plant's drift coefficients and input gains ``m1bar`` [1/(kg m)], ``m2bar``
            [1/(kg m^2)] of eq. 2 (the true plant may differ).

Equations (the paper's numbers; SPEC section 4)::

    alpha_v     = (v_j cos gamma + k_d z_d) / cos phi                               (16)
    alpha_omega = (v sin phi - v_j sin gamma) / d + k_phi z_phi                     (17)
    delta h_dot + h = alpha,   h(0) = alpha(0)                                      (10)-(11)
    tau_v       = (k_v (alpha_v - v) + h1_dot - f_v(v, omega)) / m1bar              eq. 2 inverted
    tau_omega   = (k_omega (alpha_omega - omega) + h2_dot - f_omega(v, omega)) / m2bar

with ``f_v``, ``f_omega`` the drift of eq. 2 (:func:`nmr_env.dynamics.drift`) on the nominal
plant. On the nominal plant, with the torque applied at once, the velocity error ``e = alpha - v``
then obeys ``e_dot = -k_v e + (alpha_dot - h_dot)``.

Why the filter. ``computed_torque`` (:class:`nmr_env.controller.ComputedTorqueController`) has
``e_dot = -k_v e + alpha_dot``, so while the leader accelerates it lags by ``alpha_dot / k_v``.
The exact ``alpha_dot`` needs the parent's acceleration, which a follower does not measure; the
paper's command filter gives ``h_dot = (alpha - h) / delta = s / (1 + delta s) alpha``, i.e.
``alpha_dot - delta alpha_ddot + O(delta^2)``, from the measurement alone: the term (30)-(31)
add. What remains of the lag is ``delta alpha_ddot / k_v``. So the difference between
``computed_torque`` and this controller is exactly the ``h_dot / mbar`` of each channel (no barrier
term, no adaptation, no event-triggered law (32)-(33) around it).

What it improves, and what not (measured on the paper scenario, relative trigger): after the start
(t >= 2 s) RMS z_d falls from 0.0058 m (``computed_torque``) to 0.00033 m and max |z_d| from 0.0080
to 0.0007 m, with 4% fewer trigger events over the episode (14011 vs 14538). The whole-episode RMS
z_d rises, 0.0237 against 0.0215 m, because the first second dominates it (every follower starts
at rest, |z_d| = 0.4 m) and there the lag helps. Linearised (``cos phi = 1``,
``alpha_v = k_d z_d + const``), without feed-forward ``v_dot = k_v (k_d z_d + const - v)`` closes
a second-order loop ``s^2 + k_v s + k_v k_d`` (``omega_n = sqrt(k_v k_d) = 13.4`` rad/s, damping
0.75), while with it the loop is the designed cascade: ``e`` decays at ``k_v = 20`` /s and
``z_d`` at ``k_d = 9`` /s, the slower of the two. The same linear model gives 8-13% more RMS z_d
over 20 s for the three initial errors we tried, as measured (+10%). So the feed-forward does what
it is for (the lag while tracking); the transient is set by ``k_d``.

Sample order as in :mod:`baselines.paper_controller`: virtual controls, ``h = alpha`` on the first
sample, ``h_dot`` with the current ``h``, the commands, then ``h`` advanced exactly over the
sample (:func:`baselines.filters.filter_step`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from nmr_env.controller import MEAS, OUT_WOMEGA, OUT_WV, compile_kernel
from nmr_env.dynamics import RobotParams, drift
from nmr_env.formation import virtual_controls

from .filters import filter_step

__all__ = ["PARAM_NAMES", "STATE_SIZE", "ComputedTorqueFFController"]

S_H1, S_H2 = 0, 1
STATE_SIZE = 2

PARAM_NAMES = ("k_d", "k_phi", "k_v", "k_omega", "delta", "b", "m11", "m12", "c", "d11", "d22", "m1bar", "m2bar")
P_KD, P_KPHI, P_KV, P_KOMEGA, P_DELTA, P_B, P_M11, P_M12, P_C, P_D11, P_D22, P_M1BAR, P_M2BAR = range(
    len(PARAM_NAMES))


def _computed_torque_ff(meas, params, state, out, n):
    delta = params[P_DELTA]
    for j in range(n):
        v, omega = meas[MEAS.v, j], meas[MEAS.omega, j]
        alpha_v, alpha_omega = virtual_controls(
            meas[MEAS.d, j], meas[MEAS.cos_phi, j], meas[MEAS.sin_phi, j], meas[MEAS.cos_gamma, j],
            meas[MEAS.sin_gamma, j], v, meas[MEAS.v_j, j], meas[MEAS.z_d, j], meas[MEAS.z_phi, j],
            params[P_KD], params[P_KPHI],
        )
        # h(0) = alpha(0) from the measurement, not from the caller's reset (10)-(11)
        first = meas[MEAS.first, j] != 0.0
        h1 = alpha_v if first else state[S_H1, j]
        h2 = alpha_omega if first else state[S_H2, j]
        dt = meas[MEAS.dt, j]
        state[S_H1, j], h1_dot = filter_step(h1, alpha_v, delta, dt)
        state[S_H2, j], h2_dot = filter_step(h2, alpha_omega, delta, dt)
        f_v, f_omega = drift(v, omega, params[P_B], params[P_M11], params[P_M12], params[P_C], params[P_D11],
                             params[P_D22])
        out[OUT_WV, j] = (params[P_KV] * (alpha_v - v) + h1_dot - f_v) / params[P_M1BAR]
        out[OUT_WOMEGA, j] = (params[P_KOMEGA] * (alpha_omega - omega) + h2_dot - f_omega) / params[P_M2BAR]


_KERNEL = compile_kernel(_computed_torque_ff)


@dataclass(frozen=True, eq=False)
class ComputedTorqueFFController:
    """Computed torque on the nominal model of eq. 2 with the command filters' ``h_dot`` (10)-(11)
    as feed-forward (module docstring). Satisfies :class:`nmr_env.controller.Controller`; without a
    ``trigger`` of its own it runs under the env's rule (the paper's relative one by default).

    Args:
        k_d, k_phi: gains of the virtual controls (16)-(17) [1/s] (paper: 9).
        k_v, k_omega: velocity-loop gains [1/s] (those of ``computed_torque``: 20).
        delta: time constant of the command filters (10)-(11) [s] (SPEC [choice]: 0.02).
        nominal: the plant the controller knows (drift and input gains of eq. 2).
        name: identifier in reports.
    """

    k_d: float = 9.0
    k_phi: float = 9.0
    k_v: float = 20.0
    k_omega: float = 20.0
    delta: float = 0.02
    nominal: RobotParams = field(default_factory=RobotParams)
    name: str = "computed_torque_ff"
    state_size: int = field(default=STATE_SIZE, init=False)

    def __post_init__(self) -> None:
        for key in ("k_d", "k_phi", "k_v", "k_omega", "delta"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value)
                                                                                    and value > 0):
                raise ValueError(f"ComputedTorqueFFController.{key} must be a finite number > 0, got {value!r}")
        if not isinstance(self.nominal, RobotParams):
            raise TypeError(f"ComputedTorqueFFController.nominal must be a RobotParams, got {self.nominal!r}")
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"ComputedTorqueFFController.name must be a non-empty string, got {self.name!r}")

    @property
    def kernel(self):
        return _KERNEL

    @property
    def params(self) -> np.ndarray:
        """The packed parameter vector, layout :data:`PARAM_NAMES` (a fresh copy)."""
        p = self.nominal
        return np.array([self.k_d, self.k_phi, self.k_v, self.k_omega, self.delta, p.b, p.m11, p.m12, p.c, p.d11,
                         p.d22, p.m1bar, p.m2bar], dtype=np.float64)
