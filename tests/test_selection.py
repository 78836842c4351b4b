"""Choosing the shipped policy among training seeds on validation worlds (training.select): every
candidate scored on the same validation worlds, the highest return shipped whole, nothing a user
saved overwritten, runs of different rewards refused."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import torch  # noqa: E402

from nmr_env.worlds import make_world_config, validation_worlds  # noqa: E402
from training import config as C  # noqa: E402
from training.evaluation.policies import make_policy  # noqa: E402
from training.evaluation.selection import EPISODE_SEED, score_candidates  # noqa: E402
from training.rollout.episodes import run_episodes  # noqa: E402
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


def _validation_return(path, first: int, n: int) -> float:
    """A candidate's mean return on validation worlds first .. first + n - 1, run here directly."""
    policy = make_policy(f"x={path}")
    cfg = C.load_config(path / "config.yaml")
    worlds = validation_worlds(make_world_config(dict(cfg.world)), n, first)
    seeds = [EPISODE_SEED + first + k for k in range(n)]
    kwargs = {"reward": C.env_kwargs(cfg).get("reward"), **policy.env} if "reward" in cfg.env else dict(policy.env)
    return float(np.mean([t["return"] for t, _, _ in run_episodes(kwargs, policy.act, seeds, worlds=worlds)]))


def test_every_candidate_runs_the_same_validation_worlds_and_the_best_return_is_chosen(runs):
    doc = score_candidates(runs, n_worlds=2, first=5, progress=False)
    labels = [r["candidate"] for r in doc["candidates"]]
    assert labels == ["s0", "s0/best", "s1", "s1/best"]
    assert doc["validation_worlds"]["first"] == 5 and doc["validation_worlds"]["n"] == 2
    # each row is its candidate on validation worlds 5 and 6 (VALIDATION_SEEDS.start + 5, + 6)
    for row in doc["candidates"]:
        assert row["return"] == _validation_return(Path(row["path"]), 5, 2), row["candidate"]
    returns = {r["candidate"]: r["return"] for r in doc["candidates"]}
    assert len(set(returns.values())) > 1  # the seeds differ, so the choice is a choice
    assert doc["chosen"] == max(returns, key=returns.get)


def test_the_runs_best_is_chosen_on_validation_worlds(runs):
    # eval.validation: the first row of evaluations.csv is the untrained policy on validation worlds
    # 0 .. n_seeds - 1, with the eval seeds
    cfg = C.load_config(runs[0] / "config.yaml")
    worlds = validation_worlds(make_world_config(dict(cfg.world)), cfg.eval.n_seeds)
    seeds = list(range(cfg.eval.first_seed, cfg.eval.first_seed + cfg.eval.n_seeds))
    expert = run_episodes(C.env_kwargs(cfg, copy=None), None, seeds, worlds=worlds)
    first = (runs[0] / "evaluations.csv").read_text().splitlines()[1].split(",")
    header = (runs[0] / "evaluations.csv").read_text().splitlines()[0].split(",")
    assert float(first[header.index("expert_return")]) == pytest.approx(np.mean([t["return"] for t, _, _ in expert]))


def test_worlds_a_run_chose_its_best_on_are_not_chosen_on_again(runs):
    with pytest.raises(ValueError, match=r"--first-world 1 is invalid: .* validation worlds 0 \.\. 1"):
        score_candidates(runs, n_worlds=2, first=1, progress=False)


def test_a_directory_that_is_not_a_shipped_model_is_never_replaced(runs, tmp_path, capsys):
    models = tmp_path / "models"
    (models / "other").mkdir(parents=True)
    (models / "other" / "model.zip").write_bytes(b"a user's model")
    for force, why in (([], "is not empty"), (["--force"], "which is not a shipped model's")):
        with pytest.raises(SystemExit):
            main([*map(str, runs), "--out", str(models), "--n-worlds", "2", *force])
        assert why in capsys.readouterr().err
    assert (models / "other" / "model.zip").read_bytes() == b"a user's model"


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
    assert "not empty" in capsys.readouterr().err and (out / "model.zip").read_bytes() == before
    main([*map(str, runs), "--out", str(out), "--n-worlds", "2", "--first-world", "7", "--force"])  # replaced
    assert json.loads((out / SELECTION_FILE).read_text())["validation_worlds"]["first"] == 7


def test_runs_of_different_rewards_and_lagrangian_runs_are_not_compared(runs, tmp_path):
    other = train(C.from_dict(C.TrainConfig, {**TINY, "seed": 2, "eval": {"freq": 0},
                                              "env": {**TINY["env"], "reward": {"trigger": 1.0}}}), tmp_path / "r")
    with pytest.raises(ValueError, match=r"env.reward = .* differs"):
        score_candidates([runs[0], other], n_worlds=2, progress=False)
    (other / "lagrangian.yaml").write_text("cost_limit: 5.0\n")
    with pytest.raises(ValueError, match="PPO-Lagrangian run"):
        score_candidates([runs[0], other], n_worlds=2, progress=False)
