"""Sweeps beside the policies: the expert at other trigger thresholds, a learned trigger held fixed."""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from nmr_env.trigger import TriggerConfig

from ..rollout.episodes import Act
from .policies import ALIASES, Policy, make_policy

__all__ = ["FIXED_NAME", "LAMBDA_SWEEP", "SWEEP_NAME", "TRIGGER_SWEEP", "expert_lambda", "fixed_point",
           "fixed_trigger_sweep", "lambda_point", "lambda_sweep"]

LAMBDA_SWEEP = (0.0025, 0.005, 0.02, 0.05, 0.1, 0.2, 0.4)
"""Relative trigger thresholds ``lambda`` at which the expert is evaluated beside its own 0.01
(``--lambda-sweep``): from a quarter of it to 40 times it. On the paper scenario the events fall
from 26,628 to 1,463 over that range (13,184 at 0.01) while RMS z_d stays within 0.0732-0.0743 m."""


SWEEP_NAME = "expert_lam"
"""Prefix of the sweep's policy names: ``expert_lam0.05`` is the expert with ``lambda = 0.05``."""


def lambda_sweep(lams: Iterable[float]) -> list[Policy]:
    """The expert (``ALIASES["expert"]``: the paper controller, zero residual) under the relative rule
    at each ``lambda``, named ``expert_lam<lambda>``.

    Only the trigger's ``lambda`` changes (``lambda2`` stays 0.049 N m); the controller keeps its
    own design constant ``lambda = 0.01`` of (32)-(33). That isolates the trigger rule, the part a
    learned trigger would replace, at the price of the paper's condition
    ``lambar >= lambda2 / (1 - lambda)``, which the design's ``lambda`` keeps but a sweep ``lambda``
    above 0.02 would not.
    """
    policies, seen = [], set()
    for lam in lams:
        if isinstance(lam, bool) or not isinstance(lam, (int, float)):
            raise ValueError(f"lambda sweep value {lam!r} is not a number; allowed: 0 <= lambda < 1")
        if not (math.isfinite(lam) and 0.0 <= lam < 1.0):
            raise ValueError(f"lambda sweep value {lam!r} is invalid; allowed: 0 <= lambda < 1")
        name = f"{SWEEP_NAME}{lam:g}"
        if name in seen:
            raise ValueError(f"lambda sweep value {lam!r} is given twice")
        seen.add(name)
        expert = ALIASES["expert"]
        policies.append(Policy(name, {**expert, "trigger": {**expert["trigger"], "lam": float(lam)}}))
    return policies


TRIGGER_SWEEP = (-1.0, -0.5, 0.5, 1.0)
"""Constant trigger exponents at which a learned trigger policy is also evaluated
(``--trigger-sweep``, :func:`fixed_trigger_sweep`): the same residual under a fixed threshold factor
``10**s`` (0.1 to 10), i.e. the relative rule with ``lambda`` and ``lambda2`` both scaled."""


FIXED_NAME = "_fixed"
"""Infix of a fixed-trigger point's name: ``ppo_trigger_fixed0.5`` is ``ppo_trigger`` with both
trigger exponents held at 0.5."""


def fixed_trigger_sweep(policy: Policy, exponents: Iterable[float]) -> list[Policy]:
    """``policy`` (a learned policy with ``trigger_action``) with its trigger entries replaced by each
    constant exponent: its own residual under the relative rule at a fixed threshold factor.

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


def expert_lambda() -> float:
    """The relative threshold of ``expert``'s trigger (the rule's default: the paper's 0.01)."""
    return TriggerConfig(**ALIASES["expert"]["trigger"]).lam


def lambda_point(lam: float) -> Policy:
    """The lambda sweep's point ``lam`` alone (a worker process rebuilds it)."""
    return lambda_sweep([lam])[0]


def fixed_point(spec: str, model_dir: str | Path | None, exponent: float) -> Policy:
    """The fixed-trigger point ``exponent`` of the policy ``spec`` alone (a worker process rebuilds it)."""
    return fixed_trigger_sweep(make_policy(spec, model_dir), [exponent])[0]
