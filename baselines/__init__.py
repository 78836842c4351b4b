"""Expert controllers for the formation engine: the paper's controller and comparison baselines.

Every baseline is a :class:`nmr_env.controller.Controller` that computes the command ``w`` at each
sample and carries the :class:`nmr_env.trigger.TriggerConfig` the engine's actuator applies to it
(its ``trigger``). The names are registered with :mod:`nmr_env.registry` through an entry point
(:mod:`baselines.registry` lists them): ``nmr_env.make_controller("paper")``, or
``base_controller="paper"`` in the env. :func:`make_baseline` is the ``(controller, trigger)``
pair of a name, for :func:`nmr_env.simulate`.
"""

from __future__ import annotations

from typing import Any

from nmr_env.controller import Controller
from nmr_env.registry import make_controller
from nmr_env.trigger import TriggerConfig

from .computed_torque_ff import ComputedTorqueFFController
from .config import PaperControllerConfig
from .paper_controller import STATE_SIZE, PaperController, evaluate

__all__ = [
    "BASELINES",
    "STATE_SIZE",
    "ComputedTorqueFFController",
    "PaperController",
    "PaperControllerConfig",
    "evaluate",
    "make_baseline",
]

BASELINES = ("paper", "paper_continuous", "paper_no_barrier", "paper_printed", "computed_torque")
"""The baselines the reproduction compares (registered names)."""


def make_baseline(name: str, config: PaperControllerConfig | None = None,
                  **kwargs: Any) -> tuple[Controller, TriggerConfig]:
    """The ``(controller, trigger)`` pair of the registered controller ``name``.

    Args:
        name: a name of :mod:`nmr_env.registry` (:data:`BASELINES`, or any registered one).
        config: design constants of the paper family (``config=`` of its factories).
        kwargs: the factory's other keywords (e.g. ``k_v=`` for ``computed_torque``).
    """
    if config is not None:
        kwargs["config"] = config
    controller = make_controller(name, **kwargs)
    trigger = getattr(controller, "trigger", None)
    return controller, trigger if isinstance(trigger, TriggerConfig) else TriggerConfig()
