"""The residual policy: SB3's actor-critic MLP whose action head starts at exactly zero.

A residual agent adds its action to the expert's torque command, so a policy whose mean is 0
*is* the expert. Zeroing the final layer of the action head (weights and bias) makes the
initial deterministic action exactly 0 for every observation: training starts from the
expert rather than from a random perturbation of it, and a deterministic evaluation of the
untrained policy reproduces the expert bit for bit. The hidden layers keep SB3's orthogonal
initialisation, so the gradient reaches them from the first update on.
"""

from __future__ import annotations

from typing import Any

import torch
from stable_baselines3.common.policies import ActorCriticPolicy
from torch import nn

__all__ = ["ACTIVATIONS", "RESIDUAL_DIM", "ResidualActorCriticPolicy"]

ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU}


RESIDUAL_DIM = 2
"""Action entries of the residual torque; an agent that chooses its trigger (``EnvConfig.trigger_action``)
has two more, the threshold exponents, after them."""


class ResidualActorCriticPolicy(ActorCriticPolicy):
    """``ActorCriticPolicy`` with ``zero_init_residual``: the action head's last layer zeroed.

    With four action entries (the env's ``trigger_action``) the zeroed head also outputs action 0 for
    both trigger thresholds: the middle of the env's ``trigger_exponents``, which on the default
    range (-1, 1) is the factor ``10**0 = 1``, so the untrained policy is the expert with its own
    trigger rule; on a wider range it is the expert at the middle factor (``ppo_trigger_ctff``'s
    (-1, 2): ``10**0.5``, about x3.2). ``trigger_log_std_init`` sets the initial exploration noise
    of those two entries apart from the residual's (``log_std_init``): the residual explores in
    torque, where 0.08 of a 100 N m limit is already large, the exponents in decades of the
    threshold.
    """

    def __init__(self, *args: Any, zero_init_residual: bool = True, trigger_log_std_init: float | None = None,
                 **kwargs: Any):
        # _build runs inside the parent constructor and reads these.
        self.zero_init_residual = zero_init_residual
        self.trigger_log_std_init = trigger_log_std_init
        super().__init__(*args, **kwargs)

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        with torch.no_grad():
            if self.zero_init_residual:
                self.action_net.weight.zero_()
                self.action_net.bias.zero_()
            if self.trigger_log_std_init is not None and self.log_std.shape[0] > RESIDUAL_DIM:
                self.log_std[RESIDUAL_DIM:] = self.trigger_log_std_init

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["zero_init_residual"] = self.zero_init_residual
        data["trigger_log_std_init"] = self.trigger_log_std_init
        return data
