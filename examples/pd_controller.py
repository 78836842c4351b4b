"""A controller of one's own, in one file: a lane law, its Controller object, its registered name.

    python examples/pd_controller.py

The law runs for one follower at a time (``nmr_env.compile_kernel`` wraps it in the engine's
loop over lanes): the kinematic virtual controls (16)-(17) tracked by proportional velocity loops,
no model, no adaptation. Registered as ``"pd"``, it is an expert by name for the env
(``base_controller="pd"``), the evaluation (``--policies pd``) and training configs. A package
would declare the name in its ``pyproject.toml`` instead of calling ``register_controller``::

    [project.entry-points."nmr_env.controllers"]
    pd = "my_package.pd_controller:PDController"
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nmr_env import compile_kernel, register_controller
from nmr_env.controller import MEAS
from nmr_env.formation import virtual_controls

K_D, K_PHI, K_V, K_OMEGA = range(4)


def _pd(m, params, state):
    """``(w_v, w_omega)`` [N m] for one follower's measurement ``m``."""
    alpha_v, alpha_omega = virtual_controls(m[MEAS.d], m[MEAS.cos_phi], m[MEAS.sin_phi], m[MEAS.cos_gamma],
                                            m[MEAS.sin_gamma], m[MEAS.v], m[MEAS.v_j], m[MEAS.z_d],
                                            m[MEAS.z_phi], params[K_D], params[K_PHI])
    return params[K_V] * (alpha_v - m[MEAS.v]), params[K_OMEGA] * (alpha_omega - m[MEAS.omega])


_KERNEL = compile_kernel(_pd)


@dataclass(frozen=True, eq=False)
class PDController:
    """Virtual controls (16)-(17) with gains ``k_d``, ``k_phi`` [1/s], tracked by velocity loops of
    gains ``k_v`` [N s] and ``k_omega`` [N m s]."""

    k_d: float = 9.0
    k_phi: float = 9.0
    k_v: float = 400.0
    k_omega: float = 400.0
    name: str = "pd"
    state_size: int = 1

    def __post_init__(self):
        for key in ("k_d", "k_phi", "k_v", "k_omega"):
            if not (math.isfinite(getattr(self, key)) and getattr(self, key) > 0):
                raise ValueError(f"PDController.{key} must be > 0, got {getattr(self, key)!r}")

    @property
    def kernel(self):
        return _KERNEL

    @property
    def params(self) -> np.ndarray:
        return np.array([self.k_d, self.k_phi, self.k_v, self.k_omega])


register_controller("pd", lambda nominal=None, **gains: PDController(**gains), replace=True)


def run() -> dict:
    """One paper-scenario episode with the PD expert; its team metrics."""
    from nmr_env.formation_v0 import parallel_env

    env = parallel_env(base_controller="pd")
    env.reset(seed=0)
    while env.agents:
        env.step({a: np.zeros(2) for a in env.agents})
    return env.episode_metrics()[1]


if __name__ == "__main__":
    team = run()
    print(f"pd: rms z_d {team['rms_zd']:.4f} m, events {team['n_v'] + team['n_omega']}, "
          f"violations {team['violations']}")
