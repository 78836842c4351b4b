"""A policy by name: an alias, a controller, or a trained run of either stack (``NAME=DIR``).

:func:`make_policy` turns ``NAME`` or ``NAME=DIR`` into a :class:`Policy` through the stacks'
loaders: an SB3 run directory (:func:`training.sb3.model.load_model`, a PPO-Lagrangian run's cost
limit read from its run files), a MARL run directory or checkpoint
(:func:`training.marl.checkpoint.load_agent`), or an expert.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from nmr_env.registry import CONTROLLERS

from ..config import env_kwargs
from ..marl.agent import marl_act
from ..marl.checkpoint import MODEL_FILE as MARL_MODEL_FILE
from ..marl.checkpoint import load_agent
from ..rollout.episodes import Act
from ..runs import INFO_FILE
from ..sb3.lagrangian import cost_limit_of
from ..sb3.model import load_model, sb3_act

__all__ = ["AGENT_INTERFACE_KEYS", "ALIASES", "CLASSICAL", "Policy", "is_marl", "make_policy", "marl_policy",
           "resolve_policy"]

# EnvConfig fields that define how an agent acts and sees; they come from the policy's own
# training config. The reward weights come from the evaluation's reference config instead.
AGENT_INTERFACE_KEYS = ("base_controller", "residual_limit", "decimation", "trigger", "tau_max",
                        "obs_k_d", "obs_k_phi", "v_scale", "omega_scale", "tau_scale", "trigger_action",
                        "trigger_exponents", "observe_channel", "terminate_on_violation")
"""``terminate_on_violation`` is the policy's too: a from-scratch policy trained to continue past a
violation and pay its cost is scored that way, not with an episode cut at the first violation."""


@dataclass
class Policy:
    """A named policy: env overrides that define its agent interface and an action function.

    ``act`` maps stacked observations ``(m, obs_dim)`` to actions ``(m, 2)``; ``None`` is the
    zero residual (the expert alone).
    """

    name: str
    env: dict[str, Any]
    act: Act | None = None
    model_dir: Path | None = None
    cost_limit: float | None = None
    """A PPO-Lagrangian model's limit on the mean episode cost per follower (its ``lagrangian.yaml``);
    the report checks it on every scenario."""


# Evaluation names with a fixed trigger rule: the paper's expert, and the classical baselines
# under the same relative rule (lambda 0.01, lambda2 0.049), so only the controllers differ.
ALIASES: dict[str, dict[str, Any]] = {
    "expert": {"base_controller": "paper", "trigger": {"mode": "relative"}},
    "expert_continuous": {"base_controller": "paper", "trigger": {"mode": "every_sample"}},
    "paper_tuned": {"base_controller": "paper_tuned", "trigger": {"mode": "relative"}},
    "computed_torque_ff": {"base_controller": "computed_torque_ff", "trigger": {"mode": "relative"}},
}


CLASSICAL = ("expert", "expert_continuous", "computed_torque", "computed_torque_ff", "paper_tuned")
"""The classical baselines every evaluation of a learned policy includes: the paper's design with
and without its event trigger, computed torque without and with the ``h_dot`` feed-forward, and the
paper's design with the adaptation study's gains."""


def _trained(name: str, path: str | Path) -> Policy:
    """The policy of a trained run of either stack."""
    return marl_policy(name, path)[0] if is_marl(Path(path)) else _learned(name, path)


def _learned(name: str, path: str | Path) -> Policy:
    cfg, model, vecnorm = load_model(path)
    iface = {k: v for k, v in env_kwargs(cfg).items() if k in AGENT_INTERFACE_KEYS}
    return Policy(name, iface, sb3_act(model, vecnorm), Path(path), cost_limit_of(Path(path)))


def make_policy(spec: str, model_dir: str | Path | None = None) -> Policy:
    """A policy from ``NAME`` or ``NAME=DIR`` (see the module table).

    ``NAME=DIR`` is a model trained by :mod:`training.train` (or :mod:`training.lagrangian`), or a
    :mod:`training.marl` run directory or checkpoint; a ``ppo*`` name without ``=DIR`` uses
    ``model_dir``. Otherwise ``NAME`` is an alias of :data:`ALIASES` or any controller name of
    :mod:`nmr_env.registry` (not a ``"module:factory"`` path), run with zero residual and its own
    trigger rule.
    """
    name, _, path = spec.partition("=")
    if path:
        return _trained(name, path)
    if name.startswith("ppo"):
        if not model_dir:
            raise ValueError(f"policy {name!r} needs a model directory: --model DIR or {name}=DIR")
        return _trained(name, model_dir)
    if name in ALIASES:
        return Policy(name, dict(ALIASES[name]))
    try:
        CONTROLLERS.factory(name)
    except (ValueError, TypeError) as e:
        raise ValueError(f"unknown policy {name!r}: not an alias {sorted(ALIASES)}, nor 'NAME=MODEL_DIR', nor a "
                         f"controller ({e})") from None
    return Policy(name, {"base_controller": name, "trigger": None})


def is_marl(path: Path) -> bool:
    """Whether ``path`` is a MARL run directory (its ``model.pt``) or checkpoint file."""
    return (path / MARL_MODEL_FILE).is_file() if path.is_dir() else path.suffix == ".pt"


def marl_policy(name: str, path: str | Path) -> tuple[Policy, dict[str, Any]]:
    """``(Policy, training facts)`` of a MARL run directory or checkpoint file.

    The policy's env overrides are the agent interface of its training config (expert, residual
    limit, decimation, ...); the reward weights come from the evaluation's reference config.
    """
    path = Path(path)
    cfg, agent, ckpt = load_agent(path)
    iface = {k: v for k, v in env_kwargs(cfg).items() if k in AGENT_INTERFACE_KEYS}
    facts = {"kind": "marl", "algo": cfg.algo, "path": str(path), "agent_steps": int(ckpt["frames"]),
             "wall_s": round(float(ckpt.get("wall_s", float("nan"))), 1)}
    return Policy(name, iface, marl_act(agent)), facts


def resolve_policy(spec: str) -> tuple[Policy, dict[str, Any]]:
    """``(policy, training facts)`` of ``NAME=PATH`` (MARL or SB3 run) or a name of :func:`make_policy`."""
    name, _, path = spec.partition("=")
    if path and is_marl(Path(path)):
        return marl_policy(name, path)
    policy = make_policy(spec)
    facts: dict[str, Any] = {"kind": "sb3" if path else "expert"}
    if path:
        facts["path"] = path
        info = Path(path) / INFO_FILE
        if info.exists():
            data = json.loads(info.read_text())
            facts.update(agent_steps=int(data["timesteps"]), wall_s=round(float(data["wall_s"]), 1))
    return policy, facts
