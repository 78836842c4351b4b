"""Configuration of the paper's controller: every design constant in one validated, frozen place.

Defaults are the paper's (Section 4) where it gives a value and SPEC section 4's [choice]s where it
is silent. The controller only ever sees the *nominal* plant parameters held here; the plant may
be perturbed independently (the paper treats the dynamics as uncertain).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from nmr_env.dynamics import RobotParams
from nmr_env.trigger import TriggerConfig

__all__ = ["ADAPTIVE_LAWS", "PaperControllerConfig"]

ADAPTIVE_LAWS = ("corrected", "paper_printed")


@dataclass(frozen=True)
class PaperControllerConfig:
    """Design constants of the fuzzy-adaptive event-triggered formation controller.

    Raises ``ValueError`` naming the offending value when a constant is out of range, including
    the paper's condition ``lambar >= lambda2 / (1 - lambda)`` (below (37)).
    """

    k_d: float = 9.0
    """Distance gain ``k_d1`` of the virtual control (16) [1/s] (paper: 9)."""
    k_phi: float = 9.0
    """Bearing gain ``k_phi1`` of the virtual control (17) [1/s] (paper: 9)."""
    c_v: float = 20.0
    """Velocity-error gain ``c_v`` of (30) [1/s] (SPEC [choice]: 20)."""
    c_omega: float = 20.0
    """Angular-velocity-error gain ``c_omega`` of (31) [1/s] (SPEC [choice]: 20)."""
    sigma: float = 1.0
    """Sigma-modification ``sigma`` of the adaptive laws (36)-(37) [1/s] (paper: 1)."""
    Gamma: float = 1.0
    """Adaptation gain ``Gamma`` of (36)-(37) [-] (SPEC [choice]: 1; the paper has none)."""
    delta: float = 0.02
    """Time constant of the command filters (10)-(11) [s] (SPEC [choice]: 0.02)."""
    lam: float = 0.01
    """Relative trigger threshold ``lambda`` of (28)-(29), (32)-(33), in [0, 1) (paper: 0.01)."""
    lambar: float = 0.05
    """Offset ``lambar`` of the event-triggered law (32)-(33) [N m] (paper: 0.05)."""
    eps: float = 0.9
    """Smoothing ``eps`` of the tanh terms of (32)-(33), units of ``z rho`` (paper: 0.9)."""
    lam2: float = 0.049
    """Absolute trigger threshold ``lambda2`` of (28)-(29) [N m] (SPEC [choice]: 0.049)."""
    nominal: RobotParams = field(default_factory=RobotParams)
    """Nominal plant parameters: the controller's ``m1bar``, ``m2bar`` come from here."""
    use_barrier: bool = True
    """Keep the BLF terms of (30)-(31); ``False`` is the no-barrier comparison baseline."""
    adaptive_law: str = "corrected"
    """``"corrected"``: ``G_dot = Gamma (z phi - sigma G)`` (SPEC [fix]); ``"paper_printed"``:
    ``+ sigma G`` as printed in (36)-(37), which diverges (kept for the regression test)."""

    def __post_init__(self) -> None:
        for name in ("k_d", "k_phi", "c_v", "c_omega", "sigma", "Gamma", "delta", "lambar", "eps",
                     "lam2"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"PaperControllerConfig.{name} must be a number, got {value!r}")
            if not (math.isfinite(value) and value > 0):
                raise ValueError(
                    f"PaperControllerConfig.{name} must be finite and > 0, got {value}"
                )
        if isinstance(self.lam, bool) or not isinstance(self.lam, (int, float)) or not (
            math.isfinite(self.lam) and 0.0 <= self.lam < 1.0
        ):
            raise ValueError(f"PaperControllerConfig.lam must lie in [0, 1), got {self.lam!r}")
        bound = self.lam2 / (1.0 - self.lam)
        if self.lambar < bound:
            raise ValueError(
                f"PaperControllerConfig needs lambar >= lam2 / (1 - lam) (paper, below (37)): "
                f"lambar={self.lambar} < {bound:.6g} = lam2={self.lam2} / (1 - lam={self.lam})"
            )
        if not isinstance(self.nominal, RobotParams):
            raise ValueError(
                f"PaperControllerConfig.nominal must be a RobotParams, "
                f"got {type(self.nominal).__name__}"
            )
        if not isinstance(self.use_barrier, bool):
            raise ValueError(
                f"PaperControllerConfig.use_barrier must be a bool, got {self.use_barrier!r}"
            )
        if self.adaptive_law not in ADAPTIVE_LAWS:
            raise ValueError(
                f"PaperControllerConfig.adaptive_law must be one of {ADAPTIVE_LAWS}, "
                f"got {self.adaptive_law!r}"
            )

    def trigger(self, mode: str = "relative") -> TriggerConfig:
        """The trigger rule matching this design: same ``lambda`` and ``lambda2`` as (32)-(33).

        ``mode="every_sample"`` gives continuous updating with the same controller.
        """
        return TriggerConfig(mode=mode, lam=self.lam, lam2=self.lam2)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PaperControllerConfig:
        """Build from a mapping (e.g. parsed YAML); ``nominal`` may be a mapping of
        :class:`~nmr_env.dynamics.RobotParams` fields. Unknown keys raise ``ValueError``."""
        data = dict(data)
        _check_keys(data)
        nominal = data.get("nominal")
        if isinstance(nominal, Mapping):
            known = {f.name for f in fields(RobotParams)}
            unknown = sorted(set(nominal) - known)
            if unknown:
                raise ValueError(f"unknown RobotParams key(s) {unknown}; known: {sorted(known)}")
            data["nominal"] = RobotParams(**nominal)
        return cls(**data)


def _check_keys(data: Mapping[str, Any]) -> None:
    known = {f.name for f in fields(PaperControllerConfig)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(f"unknown PaperControllerConfig key(s) {unknown}; known: {sorted(known)}")
