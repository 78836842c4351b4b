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

__all__ = ["ACTIVATIONS", "ResidualActorCriticPolicy"]

ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU}


class ResidualActorCriticPolicy(ActorCriticPolicy):
    """``ActorCriticPolicy`` with ``zero_init_residual``: the action head's last layer zeroed."""

    def __init__(self, *args: Any, zero_init_residual: bool = True, **kwargs: Any):
        # _build runs inside the parent constructor and reads this flag.
        self.zero_init_residual = zero_init_residual
        super().__init__(*args, **kwargs)

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        if self.zero_init_residual:
            with torch.no_grad():
                self.action_net.weight.zero_()
                self.action_net.bias.zero_()

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["zero_init_residual"] = self.zero_init_residual
        return data
