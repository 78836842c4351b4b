"""The integrations users reach for (issue 21, item 8), as the files in ``examples/`` run them: a
few hundred steps each of SuperSuit + stable-baselines3, skrl's IPPO and MAPPO, and TorchRL's
collector with PPO. The libraries are the ``examples`` extra, which ``make test`` installs; a
missing one fails here (no skip)."""

from __future__ import annotations

import runpy
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _example(name: str) -> dict:
    return runpy.run_path(str(ROOT / "examples" / f"{name}.py"))


def test_supersuit_and_stable_baselines3_train_a_shared_policy():
    model = _example("supersuit_sb3")["main"](steps=256)
    assert model.num_timesteps >= 256
    assert model.observation_space.shape == (16,) and model.action_space.shape == (2,)


@pytest.mark.parametrize("mappo", [False, True], ids=["ippo", "mappo"])
def test_skrl_trains_every_follower(mappo):
    agent = _example("skrl_ippo")["main"](steps=160, mappo=mappo, episode_seconds=0.2)
    assert sorted(agent.possible_agents) == [f"follower_{i}" for i in range(1, 5)]


def test_torchrl_collector_and_ppo():
    returns = _example("torchrl_ppo")["main"](frames=1024, teams=4, episode_seconds=0.2)
    assert len(returns) >= 2 and np.all(np.isfinite(returns))
