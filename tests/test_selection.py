"""Choosing the shipped policy among training seeds on validation worlds (training.select): every
candidate scored on the same validation worlds, the highest return shipped whole, nothing a user
saved overwritten, runs of different rewards refused."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("stable_baselines3")

import torch  # noqa: E402

from nmr_env.worlds import VALIDATION_SEEDS  # noqa: E402
from training import config as C  # noqa: E402
from training.evaluation.selection import score_candidates  # noqa: E402
from training.select import SELECTION_FILE, main  # noqa: E402
from training.train import train  # noqa: E402

TINY = {
    "name": "tiny_select",
    "total_timesteps": 256,
    "n_envs": 2,
    "world": {"kind": "procedural", "episode_seconds": 0.4},
    "env": {"base_controller": "computed_torque", "residual_limit": [5.0, 1.0], "trigger_action": True,
            "trigger_exponents": [-1.0, 2.0]},
    "train_scenarios": [{}, {"world": {"kind": "procedural", "episode_seconds": 0.4, "n_followers": 5,
                                       "parents": [0, 1, 1, 2, 3]}}],
    "ppo": {"n_steps": 16, "batch_size": 72, "n_epochs": 1, "net_arch": [8, 8], "log_std_init": 0.0},
    "eval": {"freq": 128, "n_seeds": 2, "validation": True},
    "checkpoint_freq": 0,
    "progress_bar": False,
}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("select")
    return [train(C.from_dict(C.TrainConfig, {**TINY, "seed": s}), root / f"s{s}") for s in (0, 1)]


def test_every_candidate_runs_the_same_validation_worlds_and_the_best_return_is_chosen(runs):
    doc = score_candidates(runs, n_worlds=2, first=5, progress=False)
    labels = [r["candidate"] for r in doc["candidates"]]
    assert labels == ["s0", "s0/best", "s1", "s1/best"]
    assert doc["validation_worlds"]["first"] == 5 and doc["validation_worlds"]["n"] == 2
    best = max(doc["candidates"], key=lambda r: r["return"])
    assert doc["chosen"] == best["candidate"]
    # a seed's final model and its best/ differ (best/ was kept at an earlier evaluation) or tie
    assert all(r["timesteps"] is None or r["timesteps"] <= 288 for r in doc["candidates"])
    assert VALIDATION_SEEDS.start > 0


def test_the_chosen_model_is_shipped_whole_and_a_shipped_one_is_kept(runs, tmp_path, capsys):
    out = tmp_path / "shipped"
    doc = main([*map(str, runs), "--out", str(out), "--n-worlds", "2", "--first-world", "5"])
    assert {"model.zip", "vecnormalize.npz", "config.yaml", "train_info.json", SELECTION_FILE,
            "selection.md"} <= {p.name for p in out.iterdir()}
    assert json.loads((out / SELECTION_FILE).read_text())["chosen"] == doc["chosen"]
    assert "**yes**" in (out / "selection.md").read_text()
    before = (out / "model.zip").read_bytes()
    with pytest.raises(SystemExit):
        main([*map(str, runs), "--out", str(out), "--n-worlds", "2"])
    assert "holds a model" in capsys.readouterr().err and (out / "model.zip").read_bytes() == before


def test_runs_of_different_rewards_are_not_compared(runs, tmp_path):
    other = train(C.from_dict(C.TrainConfig, {**TINY, "seed": 2, "eval": {"freq": 0},
                                              "env": {**TINY["env"], "reward": {"trigger": 1.0}}}), tmp_path / "r")
    with pytest.raises(ValueError, match=r"env.reward = .* differs"):
        score_candidates([runs[0], other], n_worlds=2, progress=False)
