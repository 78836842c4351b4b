"""The baselines' controller names, registered with :mod:`nmr_env.registry` through the entry point
group ``nmr_env.controllers`` (``pyproject.toml``), so ``make_controller("paper")`` and
``base_controller="paper"`` work while ``nmr_env`` never imports this package.

Every factory takes the nominal plant the env knows (``nominal=``). Those of the paper family
(``paper*``) also take the design constants as a :class:`~baselines.config.PaperControllerConfig`
(``config=``; ``nominal=`` replaces its ``nominal``) and any field of the config as a keyword
(``make_controller("paper", Gamma=1000.0, sigma=0.001)``); ``computed_torque_ff`` takes its gains
as keywords:

====================== ================================================================
``paper``              fuzzy-adaptive ET controller (30)-(37), relative trigger (28)-(29)
``paper_continuous``   the same controller, updated at every sample (no event trigger)
``paper_no_barrier``   the paper controller without the BLF terms of (30)-(31)
``paper_printed``      the adaptive law as printed (``+ sigma``); diverges, kept for the
                       regression test of SPEC's [fix]
``paper_tuned``        the paper controller with the adaptation study's gains (:data:`TUNED`:
                       ``Gamma = 1000``, ``sigma = 0.001``), relative trigger (28)-(29)
``computed_torque_ff`` computed torque on the nominal model with the command filters'
                       ``h_dot`` (10)-(11) as feed-forward
                       (:class:`~baselines.computed_torque_ff.ComputedTorqueFFController`)
====================== ================================================================

``computed_torque`` (kinematic backstepping + computed torque on the nominal model, no
feed-forward) is ``nmr_env``'s own (:class:`nmr_env.controller.ComputedTorqueController`).
"""

from __future__ import annotations

from dataclasses import fields, replace
from types import MappingProxyType
from typing import Any

from nmr_env.dynamics import RobotParams

from .computed_torque_ff import ComputedTorqueFFController
from .config import PaperControllerConfig
from .paper_controller import PaperController

__all__ = ["TUNED", "computed_torque_ff", "paper", "paper_continuous", "paper_no_barrier", "paper_printed",
           "paper_tuned"]

TUNED = MappingProxyType({"Gamma": 1000.0, "sigma": 0.001})
"""The adaptation study's gains (``docs/paper_deviations.md`` section 4.4): with the paper's
``sigma = 1`` the fuzzy weights only follow ``z phi / sigma`` and learn nothing; a small ``sigma``
lets them integrate the damping drift, and ``Gamma = 1000`` makes that fast (RMS z_d 0.0217 m on
the paper scenario against 0.0734 m)."""


def _design(config: PaperControllerConfig | None, nominal: RobotParams | None,
            overrides: dict[str, Any]) -> PaperControllerConfig:
    cfg = PaperControllerConfig() if config is None else config
    if not isinstance(cfg, PaperControllerConfig):
        raise TypeError(f"config must be a PaperControllerConfig, got {type(cfg).__name__}")
    known = {f.name for f in fields(PaperControllerConfig)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(f"unknown PaperControllerConfig field(s) {unknown}; known: {sorted(known)}")
    if nominal is not None:
        overrides = {**overrides, "nominal": nominal}
    return replace(cfg, **overrides) if overrides else cfg


def paper(*, config: PaperControllerConfig | None = None, nominal: RobotParams | None = None,
          **overrides: Any) -> PaperController:
    """The paper's controller with its relative event trigger."""
    cfg = _design(config, nominal, overrides)
    return PaperController(cfg, name="paper")


def paper_continuous(*, config: PaperControllerConfig | None = None, nominal: RobotParams | None = None,
                     **overrides: Any) -> PaperController:
    """The paper's controller, its command sent at every sample."""
    cfg = _design(config, nominal, overrides)
    return PaperController(cfg, name="paper_continuous", trigger=cfg.trigger("every_sample"))


def paper_no_barrier(*, config: PaperControllerConfig | None = None, nominal: RobotParams | None = None,
                     **overrides: Any) -> PaperController:
    """The paper's controller without the BLF terms of (30)-(31)."""
    cfg = _design(config, nominal, {**overrides, "use_barrier": False})
    return PaperController(cfg, name="paper_no_barrier")


def paper_printed(*, config: PaperControllerConfig | None = None, nominal: RobotParams | None = None,
                  **overrides: Any) -> PaperController:
    """The paper's controller with the adaptive law as printed (``+ sigma``; diverges)."""
    cfg = _design(config, nominal, {**overrides, "adaptive_law": "paper_printed"})
    return PaperController(cfg, name="paper_printed")


def paper_tuned(*, config: PaperControllerConfig | None = None, nominal: RobotParams | None = None,
                **overrides: Any) -> PaperController:
    """The paper's controller with :data:`TUNED` (replacing ``config``'s ``Gamma`` and ``sigma``;
    a keyword override still wins), relative event trigger."""
    cfg = _design(config, nominal, {**TUNED, **overrides})
    return PaperController(cfg, name="paper_tuned")


def computed_torque_ff(*, nominal: RobotParams | None = None, **gains: Any) -> ComputedTorqueFFController:
    """Computed torque with the ``h_dot`` feed-forward; ``gains``: fields of
    :class:`~baselines.computed_torque_ff.ComputedTorqueFFController` (``k_v=``, ``delta=``, ...)."""
    known = {f.name for f in fields(ComputedTorqueFFController) if f.init and f.name != "nominal"}
    unknown = sorted(set(gains) - known)
    if unknown:
        raise ValueError(f"unknown computed_torque_ff parameter(s) {unknown}; known: {sorted(known)}")
    if nominal is not None:
        gains["nominal"] = nominal
    return ComputedTorqueFFController(**gains)
