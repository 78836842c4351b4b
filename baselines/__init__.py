"""Expert controllers for the formation engine: the paper's controller and comparison baselines.

Every baseline is a ``(controller, trigger)`` pair: a :class:`nmr_env.controller.Controller`
that computes the command ``w`` at each sample and the :class:`nmr_env.trigger.TriggerConfig`
the engine's actuator applies to it. :func:`make_baseline` builds them by name:

================== ==================================================================
``paper``            fuzzy-adaptive ET controller (30)-(37), relative trigger (28)-(29)
``paper_continuous`` the same controller, updated at every sample (no event trigger)
``paper_no_barrier`` the paper controller without the BLF terms of (30)-(31)
``paper_printed``    the paper controller with the adaptive law as printed (``+ sigma``);
                     diverges, kept for the regression test of SPEC's [fix]
``computed_torque``  kinematic backstepping (16)-(17) + computed torque on the nominal
                     model of eq. 2 (non-adaptive), with the same relative trigger
================== ==================================================================
"""

from __future__ import annotations

from dataclasses import replace

from nmr_env.controller import ComputedTorqueController, Controller
from nmr_env.trigger import TriggerConfig

from .config import PaperControllerConfig
from .paper_controller import STATE_SIZE, PaperController, evaluate

__all__ = [
    "BASELINES",
    "STATE_SIZE",
    "PaperController",
    "PaperControllerConfig",
    "evaluate",
    "make_baseline",
]

BASELINES = ("paper", "paper_continuous", "paper_no_barrier", "paper_printed", "computed_torque")


def make_baseline(
    name: str, config: PaperControllerConfig | None = None
) -> tuple[Controller, TriggerConfig]:
    """The ``(controller, trigger)`` pair of the baseline ``name`` (see the module table).

    Args:
        name: one of :data:`BASELINES`.
        config: design constants (default: the paper's / SPEC's). For ``computed_torque`` its
            ``k_d, k_phi`` are the kinematic gains, ``c_v, c_omega`` the velocity-loop gains,
            ``nominal`` the model, and ``lam, lam2`` the trigger thresholds.
    """
    cfg = PaperControllerConfig() if config is None else config
    if name == "paper":
        return PaperController(cfg, name=name), cfg.trigger()
    if name == "paper_continuous":
        return PaperController(cfg, name=name), cfg.trigger("every_sample")
    if name == "paper_no_barrier":
        return PaperController(replace(cfg, use_barrier=False), name=name), cfg.trigger()
    if name == "paper_printed":
        return PaperController(replace(cfg, adaptive_law="paper_printed"), name=name), cfg.trigger()
    if name == "computed_torque":
        controller = ComputedTorqueController(
            k_d=cfg.k_d, k_phi=cfg.k_phi, k_v=cfg.c_v, k_omega=cfg.c_omega, nominal=cfg.nominal,
        )
        return controller, cfg.trigger()
    raise ValueError(f"unknown baseline {name!r}; known: {BASELINES}")
