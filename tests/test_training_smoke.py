"""Tiny-budget PPO runs: save, reload, same actions and results; resume; reproducibility;
the zero-initialised residual is the expert; config validation."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import torch  # noqa: E402
import yaml  # noqa: E402

from nmr_env import ScenarioConfig, simulate  # noqa: E402
from nmr_env.env import resolve_controller  # noqa: E402
from training import config as C  # noqa: E402
from training.evaluate import load_model, run_episodes, sb3_act  # noqa: E402
from training.runs import NormStats  # noqa: E402
from training.train import build_model, make_vec_env, train, wrap  # noqa: E402

# 0.5 s episodes (25 agent steps: they end within the run), 2 copies x 4 followers = 8 slots, 2 PPO updates.
TINY = {
    "name": "tiny",
    "seed": 3,
    "total_timesteps": 256,
    "n_envs": 2,
    "env": {"base_controller": "computed_torque", "episode_seconds": 0.5,
            "residual_limit": [20.0, 5.0]},
    "train_scenarios": [{}, {"position_noise": 0.2}],
    "ppo": {"n_steps": 16, "batch_size": 64, "n_epochs": 2, "net_arch": [16, 16],
            "lr_schedule": "linear"},
    "eval": {"freq": 128, "n_seeds": 2},
    "checkpoint_freq": 128,
    "progress_bar": False,
}


def _same(a, b) -> bool:
    """Equal, NaN equal to NaN (the steady-state metrics of an episode shorter than steady_after)."""
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def tiny(**over) -> C.TrainConfig:
    return C.from_dict(C.TrainConfig, {**TINY, **over})


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    return train(tiny(), tmp_path_factory.mktemp("run") / "tiny")


def test_run_directory_holds_everything(run_dir):
    for name in ("model.zip", "vecnormalize.npz", "config.yaml", "train_info.json", "monitor.csv",
                 "evaluations.csv", "best/model.zip", "best/vecnormalize.npz", "best/best.json"):
        assert (run_dir / name).exists(), name
    assert list((run_dir / "checkpoints").glob("rl_model_*_steps.zip"))
    assert list((run_dir / "checkpoints").glob("rl_model_vecnormalize_*_steps.npz"))
    assert list(run_dir.glob("logs/segment_0/events.out.tfevents.*"))
    progress = (run_dir / "logs/segment_0/progress.csv").read_text()
    assert progress.count("\n") >= 2
    from nmr_env.reward import REWARD_TERMS

    header = progress.splitlines()[0].split(",")
    assert {f"reward/{term}" for term in REWARD_TERMS} <= set(header)  # each named term, logged
    assert C.load_config(run_dir / "config.yaml") == tiny()


def test_reload_gives_same_actions_and_results(run_dir):
    cfg, model, vecnorm = load_model(run_dir)
    saved = NormStats.load(run_dir / "vecnormalize.npz")
    np.testing.assert_array_equal(vecnorm.obs_rms.mean, saved.obs_mean)
    np.testing.assert_array_equal(vecnorm.obs_rms.var, saved.obs_var)
    assert not vecnorm.training
    obs = np.random.default_rng(0).normal(size=(32, 16)).astype(np.float32)
    _, model2, vecnorm2 = load_model(run_dir)
    a1, a2 = sb3_act(model, vecnorm)(obs), sb3_act(model2, vecnorm2)(obs)
    np.testing.assert_array_equal(a1, a2)
    assert np.abs(a1).max() > 0  # trained: no longer the zero residual
    kw = C.env_kwargs(cfg)
    r1 = run_episodes(kw, sb3_act(model, vecnorm), [5, 6])
    r2 = run_episodes(kw, sb3_act(model2, vecnorm2), [5, 6])
    assert _same([t for t, _, _ in r1], [t for t, _, _ in r2])


def test_resume_continues_from_a_checkpoint(run_dir, tmp_path):
    ckpt = sorted((run_dir / "checkpoints").glob("rl_model_*_steps.zip"))[0]
    out = train(tiny(total_timesteps=384), tmp_path / "resumed", resume=ckpt)  # its own config, longer
    _, model, _ = load_model(out)
    assert model.num_timesteps >= 384
    assert (out / "logs").exists()


def test_same_seed_same_parameters(tmp_path):
    cfg = tiny(eval={"freq": 0}, checkpoint_freq=0, total_timesteps=128)
    p = [load_model(train(cfg, tmp_path / f"r{k}"))[1].policy.state_dict() for k in range(2)]
    assert all(torch.equal(p[0][k], p[1][k]) for k in p[0])
    q = load_model(train(replace(cfg, seed=4), tmp_path / "other"))[1].policy.state_dict()
    assert not all(torch.equal(p[0][k], q[k]) for k in q)


def test_untrained_policy_is_exactly_the_expert():
    cfg = tiny(env={"base_controller": "paper", "episode_seconds": 2.0})
    torch.set_num_threads(1)
    venv = wrap(make_vec_env(cfg, n_envs=1), cfg, None)
    model = build_model(cfg, venv)
    obs = np.random.default_rng(1).normal(size=(64, 16)).astype(np.float32) * 5
    act = sb3_act(model, venv)
    assert np.array_equal(act(obs), np.zeros((64, 2), np.float32))
    # ... so its deterministic episodes are the expert's, and the expert's through the env
    # equal the compiled full-episode path nmr_env.simulate.
    kw = C.env_kwargs(cfg)
    learned = run_episodes(kw, act, [0])[0]
    expert = run_episodes(kw, None, [0])[0]
    assert _same(learned[0], expert[0]) and _same(learned[1], expert[1])
    scen = ScenarioConfig(episode_seconds=2.0)
    controller, trigger = resolve_controller("paper", nominal=scen.plant)
    roll = simulate(scen, controller, trigger, seed=0)
    assert _same(roll.metrics, expert[1])
    for k, v in roll.team.items():
        assert _same(expert[0][k], v), k


# ---------------------------------------------------------------------------
# config validation
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"ppo": {"lerning_rate": 1e-3}}, r"unknown key\(s\) \['ppo.lerning_rate'\]"),
        ({"totl_timesteps": 5}, r"unknown key\(s\) \['totl_timesteps'\]"),
        ({"ppo": {"n_steps": 1.5}}, "ppo.n_steps must be an integer"),
        ({"n_envs": True}, "n_envs must be an integer"),
        ({"progress_bar": "yes"}, "progress_bar must be true or false"),
        ({"ppo": {"net_arch": 64}}, "ppo.net_arch must be a list"),
        ({"ppo": {"gamma": 1.5}}, r"ppo.gamma = 1.5 is invalid; allowed: in \(0, 1\]"),
        ({"ppo": {"activation": "gelu"}}, "ppo.activation"),
        ({"ppo": {"lr_schedule": "cosine"}}, "ppo.lr_schedule = 'cosine' is invalid"),
        ({"n_envs": 0}, "n_envs = 0 is invalid"),
        ({"env": {"decimaton": 3}}, r"env: unknown argument\(s\) \['decimaton'\]"),
        ({"env": {"residual_limit": [-1, 2]}}, "env: residual_limit"),
        ({"train_scenarios": [{"leader": "moon"}]}, r"train_scenarios\[0\]: unknown leader 'moon'"),
        ({"eval": {"scenario": {"param_spread": 1.5}}}, "eval.scenario: param_spread"),
        ({"env": {"base_controller": 3}}, "base_controller"),
    ],
)
def test_config_errors_name_the_key(data, message):
    with pytest.raises(C.ConfigError, match=message):
        C.from_dict(C.TrainConfig, data)


def test_yaml_round_trip_and_overrides(tmp_path):
    path = tmp_path / "c.yaml"
    C.save_config(tiny(), path)
    assert C.load_config(path) == tiny()
    assert C.load_config(path, total_timesteps=99).total_timesteps == 99
    path.write_text(yaml.safe_dump({**TINY, "ppo": {"batchsize": 3}}))
    with pytest.raises(C.ConfigError, match=r"c.yaml: unknown key\(s\) \['ppo.batchsize'\]"):
        C.load_config(path)


def test_every_field_is_documented():
    for cls in (C.TrainConfig, C.PPOConfig, C.NormalizeConfig, C.EvalConfig):
        docs = C.field_docs(cls)
        missing = [f for f in cls.__dataclass_fields__ if not docs.get(f)]
        assert not missing, f"{cls.__name__}: undocumented {missing}"


def test_shipped_configs_load():
    root = Path(__file__).resolve().parents[1] / "configs"
    paths = sorted(root.glob("*.yaml"))
    assert paths
    for p in paths:
        C.load_config(p)


@pytest.mark.slow
def test_a_short_real_run_beats_the_expert(tmp_path):
    """The shipped config, 400k agent steps (~1 min): RMS z_d already drops below the expert's."""
    root = Path(__file__).resolve().parents[1]
    cfg = C.load_config(root / "configs" / "ppo_residual.yaml", total_timesteps=400_000,
                        checkpoint_freq=0, progress_bar=False, eval={"freq": 0})
    _, model, vecnorm = load_model(train(cfg, tmp_path / "short"))
    kw = C.env_kwargs(cfg, {"param_spread": 0.2})
    seeds = [100_000, 100_001]
    learned = [t for t, _, _ in run_episodes(kw, sb3_act(model, vecnorm), seeds)]
    expert = [t for t, _, _ in run_episodes(kw, None, seeds)]
    assert all(t["violations"] == 0 for t in learned)
    assert np.mean([t["rms_zd"] for t in learned]) < 0.9 * np.mean([t["rms_zd"] for t in expert])
    assert np.mean([t["return"] for t in learned]) > np.mean([t["return"] for t in expert])
