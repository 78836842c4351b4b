"""Sweeps beside the policies: each classical family at other trigger thresholds (the classical
front's points), a learned trigger held fixed."""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from nmr_env.registry import CONTROLLERS
from nmr_env.trigger import TriggerConfig

from ..rollout.episodes import Act
from .policies import ALIASES, Policy, make_policy

__all__ = ["FIXED_NAME", "FRONT_FAMILIES", "LAMBDA_EXTENSION", "LAMBDA_SWEEP", "SWEEP_NAME", "TRIGGER_SWEEP",
           "family_env", "family_lambda", "family_point", "family_sweep", "fixed_point",
           "fixed_trigger_sweep", "lambda_sweep", "sweep_name"]

LAMBDA_SWEEP = (0.0025, 0.005, 0.02, 0.05, 0.1, 0.2, 0.4)
"""Relative trigger thresholds ``lambda`` at which each classical family is evaluated beside its own
0.01 (``--lambda-sweep``): from a quarter of it to 40 times it. On the paper scenario the expert's
events fall from 26,628 to 1,463 over that range (13,184 at 0.01) while RMS z_d stays within
0.0732-0.0743 m."""

LAMBDA_EXTENSION: tuple[tuple[float, float | None], ...] = (
    (0.6, None), (0.8, None), (0.9, None), (0.9, 0.25), (0.9, 0.5), (0.9, 1.0), (0.9, 2.5), (0.9, 5.0))
"""Coarser thresholds ``(lambda, lambda2)`` tried, in this order, on the scenarios where a policy of
the evaluation sends fewer events than every classical point (:func:`training.evaluation.suite.evaluate_main`):
the front must span the event counts it is compared at, or a policy could "win" by sending less than
the coarsest swept point. First a larger relative threshold; then, at ``lambda = 0.9``, a larger
absolute floor ``lambda2`` [N m] (``None``: the rule's 0.049), which is what a relative rule needs
where noise on the command, not the command, fires it (sensor noise: ``lambda |u|`` cannot grow
past the noise's jitter)."""

FRONT_FAMILIES = ("expert", "paper_tuned", "computed_torque", "computed_torque_ff")
"""The classical families every full evaluation sweeps (``--front``): the paper's design, its tuned
gains, computed torque without and with its feed-forward; any registered controller can be named."""

SWEEP_NAME = "expert_lam"
"""Prefix of the expert's sweep names: ``expert_lam0.05`` is the expert with ``lambda = 0.05``
(:func:`sweep_name`: ``<family>_lam<lambda>`` for every family)."""


def sweep_name(family: str, lam: float, lam2: float | None = None) -> str:
    """The policy name of ``family`` at the relative threshold ``lam`` (and the absolute floor ``lam2``
    [N m] when given): ``paper_tuned_lam0.2``, ``expert_lam0.9_floor2.5``."""
    return f"{family}_lam{lam:g}" + ("" if lam2 is None else f"_floor{lam2:g}")


def family_env(family: str) -> dict[str, Any]:
    """The env overrides of a classical family: an alias of :data:`ALIASES`, or any controller
    registered in :mod:`nmr_env.registry` under the relative rule; refused, naming it, when it is
    neither or its trigger is not the relative rule (there is no ``lambda`` to sweep)."""
    if isinstance(family, str) and family in ALIASES:
        env = dict(ALIASES[family])
    else:
        try:
            CONTROLLERS.factory(family)
        except (ValueError, TypeError) as e:
            raise ValueError(f"front family {family!r} is neither an alias {sorted(ALIASES)} nor a registered "
                             f"controller ({e})") from None
        env = {"base_controller": family, "trigger": {"mode": "relative"}}
    trigger = dict(env.get("trigger") or {"mode": "relative"})
    if trigger.get("mode", "relative") != "relative":
        raise ValueError(f"front family {family!r} uses the {trigger['mode']!r} trigger rule; only a family "
                         "under the relative rule has a lambda to sweep")
    if env.get("trigger_action"):
        raise ValueError(f"front family {family!r} chooses its own trigger (trigger_action); it is not classical")
    return {**env, "trigger": trigger}


def family_sweep(family: str, lams: Iterable[float], lam2: float | None = None) -> list[Policy]:
    """``family`` (:func:`family_env`, zero residual) under the relative rule at each ``lambda`` (and
    the absolute floor ``lam2`` [N m], when given), named :func:`sweep_name`.

    Only the trigger's ``lambda`` changes (``lambda2`` stays 0.049 N m); the controller keeps its
    own design constants (the paper's ``lambda = 0.01`` of (32)-(33)). That isolates the trigger rule,
    the part a learned trigger would replace, at the price of the paper's condition
    ``lambar >= lambda2 / (1 - lambda)``, which the design's ``lambda`` keeps but a sweep ``lambda``
    above 0.02 would not.
    """
    env = family_env(family)
    if lam2 is not None:
        if isinstance(lam2, bool) or not isinstance(lam2, (int, float)) or not (math.isfinite(lam2) and lam2 > 0):
            raise ValueError(f"lambda2 sweep value {lam2!r} is invalid; allowed: a number > 0 [N m]")
        env = {**env, "trigger": {**env["trigger"], "lam2": float(lam2)}}
    policies, seen = [], set()
    for lam in lams:
        if isinstance(lam, bool) or not isinstance(lam, (int, float)):
            raise ValueError(f"lambda sweep value {lam!r} is not a number; allowed: 0 <= lambda < 1")
        if not (math.isfinite(lam) and 0.0 <= lam < 1.0):
            raise ValueError(f"lambda sweep value {lam!r} is invalid; allowed: 0 <= lambda < 1")
        name = sweep_name(family, lam, lam2)
        if name in seen:
            raise ValueError(f"lambda sweep value {lam!r} is given twice")
        seen.add(name)
        policies.append(Policy(name, {**env, "trigger": {**env["trigger"], "lam": float(lam)}}))
    return policies


def lambda_sweep(lams: Iterable[float]) -> list[Policy]:
    """The expert's sweep (:func:`family_sweep` of ``expert``, names ``expert_lam<lambda>``)."""
    return family_sweep("expert", lams)


TRIGGER_SWEEP = (-1.0, -0.5, 0.5, 1.0)
"""Constant trigger actions at which a learned trigger policy is also evaluated (``--trigger-sweep``,
:func:`fixed_trigger_sweep`): the same residual under a fixed threshold factor ``10**s``, i.e. the
relative rule with ``lambda`` and ``lambda2`` both scaled. The values are the action entries in
[-1, 1], which the env maps onto the policy's ``trigger_exponents``: the exponent itself on the
default range (-1, 1), ``s = 0.5 + 1.5 a`` on ``ppo_trigger_ctff``'s (-1, 2), so its ``_fixed1`` is
x100. Results files call them "fixed trigger exponent" (the name of the default range)."""


FIXED_NAME = "_fixed"
"""Infix of a fixed-trigger point's name: ``ppo_trigger_fixed0.5`` is ``ppo_trigger`` with both
trigger actions held at 0.5 (:data:`TRIGGER_SWEEP`)."""


def fixed_trigger_sweep(policy: Policy, exponents: Iterable[float]) -> list[Policy]:
    """``policy`` (a learned policy with ``trigger_action``) with its trigger entries replaced by each
    constant action (:data:`TRIGGER_SWEEP`): its own residual under the relative rule at a fixed
    threshold factor.

    The learned trigger answers "at the same error, fewer updates than the relative rule?" only
    against a rule that runs beside the *same* controller: the expert's lambda sweep has the
    expert's error, these points have the learned residual's.
    """
    if not policy.env.get("trigger_action"):
        raise ValueError(f"policy {policy.name!r} does not choose its trigger (trigger_action is off); "
                         "a fixed-trigger sweep needs a policy trained with trigger_action")
    if policy.act is None:
        raise ValueError(f"policy {policy.name!r} has no action function to sweep")
    points, seen = [], set()
    for s in exponents:
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not (math.isfinite(s) and -1.0 <= s <= 1.0):
            raise ValueError(f"trigger sweep exponent {s!r} is invalid; allowed: a number in [-1, 1]")
        name = f"{policy.name}{FIXED_NAME}{s:g}"
        if name in seen:
            raise ValueError(f"trigger sweep exponent {s!r} is given twice")
        seen.add(name)
        points.append(Policy(name, dict(policy.env), _with_trigger(policy.act, float(s)), policy.model_dir))
    return points


def _with_trigger(act: Act, exponent: float) -> Act:
    def fixed(obs: np.ndarray) -> np.ndarray:
        out = np.array(act(obs), dtype=np.float32)
        out[:, 2:] = exponent
        return out

    return fixed


def family_lambda(family: str) -> float:
    """The relative threshold of ``family``'s own trigger (the rule's default: the paper's 0.01)."""
    trigger = family_env(family)["trigger"]
    return TriggerConfig(**trigger).lam


def family_point(family: str, lam: float, lam2: float | None = None) -> Policy:
    """The sweep point ``lam`` (``lam2``) of ``family`` alone (a worker process rebuilds it)."""
    return family_sweep(family, [lam], lam2)[0]


def fixed_point(spec: str, model_dir: str | Path | None, exponent: float) -> Policy:
    """The fixed-trigger point ``exponent`` of the policy ``spec`` alone (a worker process rebuilds it)."""
    return fixed_trigger_sweep(make_policy(spec, model_dir), [exponent])[0]
