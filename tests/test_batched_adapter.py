"""The batched SB3 adapter behaves exactly like the PettingZoo adapter over the same worlds."""

from functools import partial

import numpy as np
import pytest

from nmr_env.formation_v0 import parallel_env
from nmr_env.vector_env import FormationVectorEnv
from training.sb3.batched_adapter import BatchedVecEnv
from training.sb3.vec_adapter import PettingZooVecEnv

KW = dict(base_controller="computed_torque", episode_seconds=0.5, param_spread=0.2, position_noise=0.1)
KW_CIRCLE = dict(KW, leader="circle")


def test_slot_for_slot_equal_to_the_pettingzoo_adapter_across_resets():
    batched = BatchedVecEnv([FormationVectorEnv(2, **KW), FormationVectorEnv(1, **KW_CIRCLE)])
    ref = PettingZooVecEnv([partial(parallel_env, **KW), partial(parallel_env, **KW),
                            partial(parallel_env, **KW_CIRCLE)])
    assert batched.num_envs == ref.num_envs == 12
    assert batched.observation_space == ref.observation_space
    batched.seed(5)
    ref.seed(5)
    np.testing.assert_array_equal(batched.reset(), ref.reset())
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(60):  # 25 agent steps per episode: two resets per team
        act = rng.uniform(-1, 1, (12, 2)).astype(np.float32)
        batched.step_async(act)
        ref.step_async(act)
        (o1, r1, d1, i1), (o2, r2, d2, i2) = batched.step_wait(), ref.step_wait()
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_allclose(r1, r2, rtol=0, atol=1e-6)
        np.testing.assert_array_equal(d1, d2)
        for a, b in zip(i1, i2, strict=True):
            assert a["TimeLimit.truncated"] == b["TimeLimit.truncated"]
            assert ("terminal_observation" in a) == ("terminal_observation" in b)
            if "terminal_observation" in b:
                ends += 1
                np.testing.assert_array_equal(a["terminal_observation"], b["terminal_observation"])
                assert a["episode_metrics"] == b["episode_metrics"]
    assert ends >= 2 * 12


def test_bad_input():
    env = BatchedVecEnv([FormationVectorEnv(2, **KW)])
    env.reset()
    with pytest.raises(ValueError, match="expected 8 actions"):
        env.step_async(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="same number of followers"):
        BatchedVecEnv([FormationVectorEnv(1, **KW), FormationVectorEnv(1, n_followers=2, **KW)])
    assert env.get_attr("num_envs") == [2] * 8


def test_batched_training_run_saves_and_reloads(tmp_path):
    """``batched: true`` trains through the batched env (one vector env per scenario) end to end."""
    from tests.test_training_smoke import TINY
    from training import config as C
    from training.evaluate import load_model
    from training.train import make_vec_env, train

    cfg = C.from_dict(C.TrainConfig, {**TINY, "batched": True, "n_envs": 3})
    venv = make_vec_env(cfg)
    assert isinstance(venv, BatchedVecEnv)
    assert [v.num_envs for v in venv.vec_envs] == [2, 1]  # copies 0, 2 -> scenario 0; copy 1 -> 1
    run = train(cfg, tmp_path / "batched")
    loaded_cfg, model, vecnorm = load_model(run)
    assert loaded_cfg.batched and model.num_timesteps >= cfg.total_timesteps
    assert vecnorm.obs_rms.count > 1
