"""Seeded determinism over long rollouts with every kind of randomisation switched on.

PettingZoo's own ``parallel_seed_test`` (see test_env_api.py) compares one step; these compare
whole trajectories: observations, rewards, infos and the engine's plant states.
"""

from __future__ import annotations

import numpy as np
import pytest

from nmr_env.controller import ComputedTorqueController
from nmr_env.dynamics import RobotParams
from nmr_env.engine import LOG_FIELDS
from nmr_env.scenario import ScenarioConfig, simulate

N_STEPS = 500


def rollout(env, seed: int, action_seed: int, n_steps: int = N_STEPS) -> dict[str, np.ndarray]:
    """Reset with ``seed`` and apply uniform random actions from ``action_seed``."""
    rng = np.random.default_rng(action_seed)
    obs, _ = env.reset(seed=seed)
    agents = env.possible_agents
    out = {"obs": [np.array([obs[a] for a in agents])], "reward": [], "states": [],
           "tau": [], "plant": env.engine.plant[0].copy(), "dist": env.engine.dist[0].copy()}
    for _ in range(n_steps):
        obs, rew, term, trunc, info = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
        assert not any(term.values()) and not any(trunc.values())  # the whole horizon is used
        out["obs"].append(np.array([obs[a] for a in agents]))
        out["reward"].append([rew[a] for a in agents])
        out["states"].append(env.engine.states[0].copy())
        out["tau"].append([[info[a]["tau_v"], info[a]["tau_omega"]] for a in agents])
    return {k: np.asarray(v) for k, v in out.items()}


def assert_same(a: dict, b: dict) -> None:
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


@pytest.fixture
def random_env(make_env, randomised):
    return make_env(**randomised)


def test_same_seed_same_trajectory(make_env, randomised):
    a = rollout(make_env(**randomised), seed=11, action_seed=1)
    b = rollout(make_env(**randomised), seed=11, action_seed=1)
    assert a["states"].shape == (N_STEPS, 4, 5)
    assert_same(a, b)
    # the randomisation really is on: perturbed plants, random disturbances
    nominal = RobotParams().as_array()
    assert np.all(np.abs(a["plant"] / nominal - 1.0).max(axis=1) > 0.0)
    primary = [0, 1, 5, 6]  # r, b, d11, d22 are scaled directly, by at most param_spread
    assert np.all(np.abs(a["plant"][:, primary] / nominal[primary] - 1.0) <= 0.2)
    assert np.all(a["dist"][:, 2] > 0.0) and np.ptp(a["dist"][:, 2]) > 0.0  # amplitudes differ


def test_different_seeds_differ(make_env, randomised):
    a = rollout(make_env(**randomised), seed=11, action_seed=1)
    b = rollout(make_env(**randomised), seed=12, action_seed=1)  # same actions, other world
    assert not np.array_equal(a["obs"][0], b["obs"][0])  # initial poses differ
    assert not np.allclose(a["plant"], b["plant"])
    assert not np.allclose(a["dist"], b["dist"])
    assert not np.allclose(a["states"][-1], b["states"][-1])
    assert not np.allclose(a["reward"], b["reward"])


def test_without_randomisation_the_seed_does_not_matter(make_env):
    """Guard: with every randomisation off, only the actions can change the outcome."""
    a = rollout(make_env(), seed=11, action_seed=1, n_steps=50)
    b = rollout(make_env(), seed=12, action_seed=1, n_steps=50)
    assert_same(a, b)


def test_reset_with_the_same_seed_twice_in_one_env(random_env):
    first = rollout(random_env, seed=7, action_seed=2)
    other = rollout(random_env, seed=8, action_seed=3)  # something else in between
    again = rollout(random_env, seed=7, action_seed=2)
    assert_same(first, again)
    assert not np.allclose(first["states"][-1], other["states"][-1])


def test_unseeded_resets_draw_new_worlds(random_env):
    random_env.reset(seed=7)
    plants = [random_env.engine.plant[0].copy()]
    for _ in range(2):
        random_env.reset()
        plants.append(random_env.engine.plant[0].copy())
    assert not np.allclose(plants[0], plants[1])
    assert not np.allclose(plants[1], plants[2])


def test_simulate_is_deterministic(randomised):
    scenario = ScenarioConfig(episode_seconds=3.0, **randomised)
    ctrl = ComputedTorqueController()
    a = simulate(scenario, ctrl, seed=4)
    b = simulate(scenario, ctrl, seed=4)
    c = simulate(scenario, ctrl, seed=5)
    assert a.status == b.status == 0 and a.n_samples == 3000
    for name in LOG_FIELDS:
        np.testing.assert_array_equal(a.log[name], b.log[name], err_msg=name)
    assert a.metrics == b.metrics and a.team == b.team
    assert not np.allclose(a.log["x"], c.log["x"])


def test_env_and_simulate_agree(make_env, randomised):
    """With a zero residual the env is the same sampled-data system as ``simulate``."""
    kwargs = dict(episode_seconds=2.0, **randomised)
    run = simulate(ScenarioConfig(**kwargs), ComputedTorqueController(), seed=9)
    env = make_env(**kwargs)
    env.reset(seed=9)
    for k in range(1, 100):
        env.step({a: np.zeros(2) for a in env.agents})
        s = env.engine.states[0]
        # the log holds the state at the start of each sample: sample 20 k is after 20 k steps
        np.testing.assert_array_equal(s[:, 0], run.log["x"][20 * k])
        np.testing.assert_array_equal(s[:, 2], run.log["psi"][20 * k])
