"""The worked example of docs/architecture.md, a training variant through the SB3 run's hooks, runs."""

from __future__ import annotations

import json
import runpy
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from training import config as C  # noqa: E402
from training.sb3.envs import make_vec_env  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "cost_shaping.py"

# 0.5 s episodes, 2 copies x 4 followers, every follower past its cost margin from the start
TINY = {"name": "tiny_shaping", "seed": 3, "total_timesteps": 256, "n_envs": 2,
        "env": {"base_controller": "paper", "cost_margin": 0.05, "episode_seconds": 0.5},
        "ppo": {"n_steps": 32, "batch_size": 64, "n_epochs": 1, "net_arch": [8]},
        "eval": {"freq": 0}, "checkpoint_freq": 128, "progress_bar": False}


def test_the_example_is_the_one_shown():
    assert EXAMPLE.read_text() in (ROOT / "docs" / "architecture.md").read_text()


def test_the_shaping_wrapper_subtracts_the_weighted_cost():
    shaping = runpy.run_path(str(EXAMPLE))
    cfg = C.from_dict(C.TrainConfig, TINY)
    plain, shaped = make_vec_env(cfg), shaping["CostShaping"](make_vec_env(cfg), 2.0)
    plain.seed(0)
    shaped.seed(0)
    plain.reset()
    shaped.reset()
    zero = np.zeros((plain.num_envs, 2), dtype=np.float32)
    plain.step_async(zero)
    shaped.step_async(zero)
    _, r, _, infos = plain.step_wait()
    _, r_shaped, _, _ = shaped.step_wait()
    cost = np.array([i["cost"] for i in infos])
    assert cost.max() > 0
    np.testing.assert_allclose(r_shaped, r - 2.0 * cost, rtol=1e-6)
    plain.close()
    shaped.close()


def test_the_example_trains_through_the_run(tmp_path):
    shaping = runpy.run_path(str(EXAMPLE))
    out = shaping["run"](C.from_dict(C.TrainConfig, TINY), tmp_path / "run", weight=2.0)
    info = json.loads((out / "train_info.json").read_text())
    assert info["cost_shaping"] == {"weight": 2.0} and info["timesteps"] >= 256
    assert (out / "model.zip").exists() and (out / "checkpoints" / "rl_model_128_steps.zip").exists()
