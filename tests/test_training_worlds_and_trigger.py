"""Training on procedural worlds and with a learned trigger: the ``world`` config section, a real
(tiny) run of each interface that saves, reloads and evaluates, the fixed-trigger sweep, the
held-out procedural set of the evaluation, and batch-size-independent actions."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import torch  # noqa: E402

from nmr_env.worlds import HELD_OUT_SEEDS  # noqa: E402
from training import config as C  # noqa: E402
from training.evaluate import (  # noqa: E402
    HELD_OUT,
    MIN_BATCH,
    HeldOutWorlds,
    evaluate_suite,
    fixed_trigger_sweep,
    load_model,
    make_policy,
    run_episodes,
    sb3_act,
)
from training.train import train  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

# 0.5 s episodes of procedural worlds, 2 copies x 4 followers, 2 PPO updates
TINY = {
    "name": "tiny_world",
    "seed": 5,
    "total_timesteps": 256,
    "n_envs": 2,
    "world": {"kind": "procedural", "episode_seconds": 0.5},
    "env": {"base_controller": "computed_torque", "residual_limit": [20.0, 5.0], "trigger_action": True},
    "ppo": {"n_steps": 16, "batch_size": 64, "n_epochs": 2, "net_arch": [16, 16], "trigger_log_std_init": -0.5},
    "eval": {"freq": 0},
    "checkpoint_freq": 0,
    "progress_bar": False,
}


@pytest.mark.parametrize(
    ("over", "message"),
    [
        ({"world": {"kind": "procedural", "speed": [1.5, 0.2]}}, r"world: world\.speed"),
        ({"world": {"kind": "dungeon"}}, "dungeon"),
        ({"world": {"kind": "procedural", "sped": [0.2, 1.0]}}, "sped"),
        ({"train_scenarios": [{}, {"leader": "circle"}]}, r"world with train_scenarios\[1\]: .*leader"),
        ({"env": {**TINY["env"], "episode_seconds": 2.0}}, r"world with env: .*episode_seconds.* procedural world"),
        ({"batched": True}, r"batched = True is invalid; allowed: false with a world"),
        ({"ppo": {**TINY["ppo"], "trigger_log_std_init": math.nan}}, "ppo.trigger_log_std_init"),
        ({"env": {**TINY["env"], "trigger_action": False}}, r"ppo.trigger_log_std_init = -0.5 is invalid; allowed: nu"),
    ],
)
def test_world_section_errors_name_the_key(over, message):
    with pytest.raises(C.ConfigError, match=message):
        C.from_dict(C.TrainConfig, {**TINY, **over})


def test_shipped_world_configs_draw_procedural_worlds():
    for name in ("ppo_trigger", "ppo_residual_procedural"):
        cfg = C.load_config(ROOT / "configs" / f"{name}.yaml")
        assert cfg.world == {"kind": "procedural"} and not cfg.batched
    assert C.load_config(ROOT / "configs" / "ppo_trigger.yaml").env["trigger_action"] is True


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    torch.set_num_threads(1)
    return train(C.from_dict(C.TrainConfig, TINY), tmp_path_factory.mktemp("world") / "run")


def test_a_world_and_trigger_run_saves_reloads_and_evaluates(run_dir):
    cfg, model, vecnorm = load_model(run_dir)
    assert cfg.world == {"kind": "procedural", "episode_seconds": 0.5}
    assert model.action_space.shape == (4,)  # residual, then the two trigger exponents
    log_std = model.policy.log_std.detach().numpy()
    assert not np.allclose(log_std[2:], log_std[:2])  # the trigger's own exploration noise
    policy = make_policy(f"learned={run_dir}")
    assert policy.env["trigger_action"] is True
    team, per, _ = run_episodes({**policy.env, "episode_seconds": 0.5}, policy.act, [1])[0]
    assert len(per) == 4 and math.isfinite(team["rms_zd"]) and team["length"] == 25


def test_fixed_trigger_sweep_holds_the_exponents(run_dir):
    policy = make_policy(f"learned={run_dir}")
    points = fixed_trigger_sweep(policy, [-1.0, 0.5])
    assert [p.name for p in points] == ["learned_fixed-1", "learned_fixed0.5"]
    obs = np.random.default_rng(0).normal(size=(8, 16)).astype(np.float32)
    own = policy.act(obs)
    fixed = points[1].act(obs)
    np.testing.assert_array_equal(fixed[:, :2], own[:, :2])  # the same residual
    assert np.all(fixed[:, 2:] == 0.5)
    with pytest.raises(ValueError, match=r"exponent 2\.0 is invalid; allowed: a number in \[-1, 1\]"):
        fixed_trigger_sweep(policy, [2.0])
    with pytest.raises(ValueError, match="given twice"):
        fixed_trigger_sweep(policy, [0.5, 0.5])
    with pytest.raises(ValueError, match="does not choose its trigger"):
        fixed_trigger_sweep(make_policy("expert"), [0.5])


def test_actions_do_not_depend_on_the_batch_size(run_dir):
    # a deterministic episode must not change with how many seeds run in lockstep (sb3_act pads)
    _, model, vecnorm = load_model(run_dir)
    act = sb3_act(model, vecnorm)
    obs = np.random.default_rng(2).normal(size=(MIN_BATCH + 6, 16)).astype(np.float32)
    alone = np.concatenate([act(obs[k:k + 1]) for k in range(4)])
    np.testing.assert_array_equal(alone, act(obs[:4]))
    np.testing.assert_array_equal(act(obs[:4]), act(obs[:MIN_BATCH])[:4])
    np.testing.assert_array_equal(act(obs[:4]), act(obs)[:4])  # a batch above the padding, not padded


def test_held_out_set_is_one_world_per_seed_outside_training():
    held = HeldOutWorlds()
    worlds = held.worlds(3)
    assert len(worlds) == 3 and len({repr(w) for w in worlds}) == 3
    desc = held.describe(3)
    assert desc["world_seeds"] == [HELD_OUT_SEEDS.start, HELD_OUT_SEEDS.start + 2]
    assert HeldOutWorlds(first=1).worlds(2) == worlds[1:]
    expert = make_policy("expert")
    short = {"episode_seconds": 1.0}
    a = evaluate_suite([expert], {HELD_OUT: held}, [0, 1], short, progress=False)
    again = evaluate_suite([expert], {HELD_OUT: held}, [0, 1], short, progress=False)
    assert a[0].team["rms_zd"] != a[1].team["rms_zd"]  # two worlds
    assert [r.scenario for r in a] == [HELD_OUT, HELD_OUT]
    assert [r.team["rms_zd"] for r in a] == [r.team["rms_zd"] for r in again]  # reproducible


@pytest.mark.slow
def test_the_shipped_trigger_config_learns_to_send_fewer_updates(tmp_path):
    """configs/ppo_trigger.yaml for 300k agent steps (about a minute): the learned thresholds already
    cut the trigger events on the paper scenario below the expert's, without losing the error."""
    torch.set_num_threads(1)
    cfg = C.load_config(ROOT / "configs" / "ppo_trigger.yaml", total_timesteps=300_000, checkpoint_freq=0,
                        progress_bar=False, eval={"freq": 0})
    _, model, vecnorm = load_model(train(cfg, tmp_path / "trigger"))
    kw = C.env_kwargs(cfg)
    learned = run_episodes(kw, sb3_act(model, vecnorm), [100_000])[0][0]
    expert = run_episodes({k: v for k, v in kw.items() if k != "trigger_action"}, None, [100_000])[0][0]
    assert learned["violations"] == 0
    assert learned["events"] < expert["events"]
    assert learned["rms_zd"] < 1.05 * expert["rms_zd"]
