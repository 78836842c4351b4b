"""PettingZooVecEnv follows SB3 VecEnv semantics: slots, auto-reset, terminal_observation,
truncation flags, seeding and the attribute/method plumbing."""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize  # noqa: E402

from nmr_env.formation_v0 import parallel_env  # noqa: E402
from training.sb3.vec_adapter import PettingZooVecEnv  # noqa: E402

# 0.2 s at 20 ms per agent step: a 10-step episode.
SHORT = {"base_controller": "computed_torque", "episode_seconds": 0.2}
HORIZON = 10


def make(n_copies: int = 2, **kwargs) -> PettingZooVecEnv:
    kw = {**SHORT, **kwargs}
    return PettingZooVecEnv([partial(parallel_env, **kw) for _ in range(n_copies)])


def rollout(venv: PettingZooVecEnv, steps: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    obs = [venv.reset()]
    rews, dones, infos = [], [], []
    for _ in range(steps):
        o, r, d, i = venv.step(rng.uniform(-1, 1, (venv.num_envs, 2)).astype(np.float32))
        obs.append(o)
        rews.append(r)
        dones.append(d)
        infos.append(i)
    return np.array(obs), np.array(rews), np.array(dones), infos


def test_slots_and_spaces():
    venv = make(3)
    assert isinstance(venv, VecEnv)
    assert venv.num_envs == 3 * 4
    assert venv.observation_space.shape == (16,)
    assert venv.action_space.shape == (2,)
    obs = venv.reset()
    assert obs.shape == (12, 16) and obs.dtype == np.float32
    # slot c * n + i is agent i of copy c: the observations of copy 0 are its agents' in order.
    ref, _ = parallel_env(**SHORT).reset()
    np.testing.assert_array_equal(obs[:4], np.stack([ref[f"follower_{i}"] for i in range(1, 5)]))


def test_truncation_auto_reset_and_terminal_observation():
    venv = make(2)
    first = venv.reset()
    for k in range(HORIZON):
        obs, rew, done, infos = venv.step(np.zeros((venv.num_envs, 2), np.float32))
        assert rew.shape == (8,) and rew.dtype == np.float32
        if k < HORIZON - 1:
            assert not done.any()
            assert all(not i["TimeLimit.truncated"] and "terminal_observation" not in i for i in infos)
    assert done.all()
    for slot, info in enumerate(infos):
        assert info["TimeLimit.truncated"] is True
        term = info["terminal_observation"]
        assert term.shape == (16,)
        assert not np.array_equal(term, obs[slot])  # the returned obs is the next episode's
        assert "episode_metrics" in info
    # no randomisation: the auto-reset start equals the first start
    np.testing.assert_array_equal(obs, first)
    # the next step runs the new episode
    _, _, done, _ = venv.step(np.zeros((venv.num_envs, 2), np.float32))
    assert not done.any()


def test_termination_is_not_truncation():
    # Full torque turning in place: a follower leaves |phi| < phi_con within 17 agent steps.
    venv = make(1, base_controller=None, residual_limit=(200.0, 200.0), episode_seconds=2.0)
    venv.reset()
    act = np.tile([0.0, 1.0], (venv.num_envs, 1)).astype(np.float32)
    for _ in range(100):
        obs, rew, done, infos = venv.step(act)
        if done.any():
            break
    assert done.all()
    assert all(i["TimeLimit.truncated"] is False for i in infos)
    assert all("terminal_observation" in i for i in infos)
    assert sum(i["cost"] for i in infos) >= 1.0
    assert rew.min() <= -10.0  # the violation penalty


def test_seeding_gives_identical_rollouts_across_auto_resets():
    noisy = {"position_noise": 0.2, "heading_noise": 0.1}
    a, b, c = make(2, **noisy), make(2, **noisy), make(2, **noisy)
    assert list(a.seed(7)) == [7] * 4 + [8] * 4
    b.seed(7)
    c.seed(8)
    steps = 2 * HORIZON + 3  # crosses two auto-resets
    ra, rb, rc = rollout(a, steps), rollout(b, steps), rollout(c, steps)
    for x, y in zip(ra[:3], rb[:3], strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(ra[0], rc[0])
    # copies get different seeds, so their randomised starts differ
    assert not np.array_equal(ra[0][0, :4], ra[0][0, 4:])
    # copy 1 of seed 7 starts like copy 0 of seed 8
    np.testing.assert_array_equal(ra[0][0, 4:], rc[0][0, :4])


def test_attr_and_method_plumbing():
    venv = make(2)
    assert venv.get_attr("render_mode") == [None] * 8
    assert len(venv.get_attr("possible_agents", indices=[0, 5])) == 2
    venv.set_attr("tag", "x", indices=[4])
    assert venv.get_attr("tag", indices=4) == ["x"]
    assert not hasattr(venv.envs[0], "tag")
    venv.reset()
    per_slot = venv.env_method("episode_metrics")
    assert len(per_slot) == 8 and per_slot[0] is per_slot[3]  # one call per copy
    assert venv.env_is_wrapped(object) == [False] * 8


def test_sb3_wrappers_and_bad_actions():
    venv = VecNormalize(VecMonitor(make(2)))
    venv.seed(0)
    venv.reset()
    for _ in range(HORIZON):
        _, _, done, infos = venv.step(np.zeros((8, 2), np.float32))
    assert done.all() and "episode" in infos[0] and infos[0]["episode"]["l"] == HORIZON
    with pytest.raises(ValueError, match="one per slot"):
        venv.step(np.zeros((3, 2), np.float32))


def test_same_instance_rejected():
    env = parallel_env(**SHORT)
    with pytest.raises(ValueError, match="same env instance"):
        PettingZooVecEnv([lambda: env, lambda: env])
