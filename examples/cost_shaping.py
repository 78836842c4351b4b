"""A training variant through the SB3 run's hooks: a fixed penalty on the safety cost.

PPO on ``r - weight * c`` per follower step, ``c`` the env's ``info["cost"]``: the Lagrangian run
with its multiplier held constant. The variant fills two hooks of :class:`training.sb3.run.Hooks`
(the env below the monitor and normalisation, and an entry of ``train_info.json``); the checks,
checkpoints, evaluations, ``best/`` and resume are the run's.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from training.config import TrainConfig
from training.sb3.run import Hooks, train


class CostShaping(VecEnvWrapper):
    """Rewards ``r - weight * c`` per slot."""

    def __init__(self, venv: VecEnv, weight: float):
        super().__init__(venv)
        self.weight = weight

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        cost = np.array([info["cost"] for info in infos])
        return obs, (rewards - self.weight * cost).astype(rewards.dtype), dones, infos


class CostShapingHooks(Hooks):
    def __init__(self, weight: float):
        self.weight = weight
        self.label = f" (cost shaping, weight {weight:g})"

    def wrap_env(self, venv: VecEnv) -> VecEnv:
        return CostShaping(venv, self.weight)

    def finish(self, out: Path, model: Any) -> dict[str, Any]:
        return {"cost_shaping": {"weight": self.weight}}


def run(cfg: TrainConfig, out: str | Path, weight: float = 1.0) -> Path:
    """``python -m training.train``'s run of ``cfg`` into ``out``, on the shaped reward."""
    return train(cfg, out, hooks=CostShapingHooks(weight))
