"""What a follower's own sensors report: range, bearing and own velocities, with noise.

Block header
------------
Inputs      the true distance ``d`` [m] and bearing ``phi`` [rad] to the parent and the own ``v``
            [m/s], ``omega`` [rad/s] at each sample.
Outputs     the measured values the expert and the observation see: each true value plus
            Gaussian noise (standard deviations ``noise_d``, ``noise_phi``, ``noise_v``,
            ``noise_omega``), then range and bearing rounded to multiples of ``quant_d``,
            ``quant_phi`` (0: not quantised). Episode metrics, the constraint checks and the reward
            use the true values.
Parameters  :class:`SensingConfig`.

Noise is drawn at every sample from counter-based random numbers (:mod:`nmr_env.rng`), seeded
per team from the reset seed. Exact sensing (the defaults) is the engine's ``exact`` sense
variant and leaves every result as it was.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from .checks import real

__all__ = ["MIN_QUANT", "SensingConfig"]

# Layout of the engine's sensing parameter row (SensingConfig.params).
S_NOISE_D, S_NOISE_PHI, S_NOISE_V, S_NOISE_OMEGA, S_QUANT_D, S_QUANT_PHI = range(6)
N_PARAMS = 6
MIN_QUANT = 1e-12
"""The finest quantisation step [m, rad] other than 0. The sense stage rounds ``x`` to
``floor(x / q + 0.5) q``, which is a multiple of ``q`` only while ``|x| / q < 2**52`` (past that the
``+ 0.5`` is below one ulp and the result is ``x`` with rounding errors, not a quantised value);
``1e-12`` keeps that for ranges up to 4.5 km and every bearing, and ``x / q`` finite for any range
(a subnormal step such as ``1e-320`` made it ``inf``, and the episode a divergence). No sensor
resolves a picometre: a finer step is a typo for 0 or for a unit."""
# Streams of the counter-based draws (two uniforms per Box-Muller pair).
STREAM_RANGE, STREAM_BEARING, STREAM_SPEED, STREAM_TURN = 1, 2, 3, 4


@dataclass(frozen=True)
class SensingConfig:
    """Sensor noise and quantisation (module docstring); units m, rad, m/s, rad/s."""

    noise_d: float = 0.0
    noise_phi: float = 0.0
    noise_v: float = 0.0
    noise_omega: float = 0.0
    quant_d: float = 0.0
    quant_phi: float = 0.0

    def __post_init__(self):
        for f in fields(self):
            real(f"sensing.{f.name}", getattr(self, f.name), lambda v: v >= 0, "a finite number >= 0")
        for name, unit in (("quant_d", "m"), ("quant_phi", "rad")):
            real(f"sensing.{name}", getattr(self, name), lambda v: v == 0 or v >= MIN_QUANT,
                 f"0 (not quantised) or a step >= {MIN_QUANT:g} [{unit}] (sensing.MIN_QUANT: finer steps round "
                 "no value and can overflow)")

    @property
    def exact(self) -> bool:
        return all(getattr(self, f.name) == 0 for f in fields(self))

    def params(self) -> np.ndarray:
        """The engine's parameter row (layout ``S_*``)."""
        return np.array([float(getattr(self, f.name)) for f in fields(self)])
