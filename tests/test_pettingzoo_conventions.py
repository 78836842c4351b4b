"""PettingZoo's conventions beside its API test (issue 21, item 8): the ``observation_spaces`` /
``action_spaces`` dicts, and ``max_cycles`` (agent steps of an episode) as PettingZoo's own envs
take it, checked by the library's ``max_cycles_test``."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import max_cycles_test

from nmr_env import formation_v0
from nmr_env.vector_env import FormationVectorEnv

FAST = dict(base_controller="computed_torque")


def test_space_dicts_hold_the_cached_spaces():
    env = formation_v0.parallel_env(**FAST)
    assert list(env.observation_spaces) == env.possible_agents == list(env.action_spaces)
    for a in env.possible_agents:
        assert env.observation_spaces[a] is env.observation_space(a)
        assert env.action_spaces[a] is env.action_space(a)
    four = formation_v0.parallel_env(trigger_action=True, **FAST)
    assert all(s.shape == (4,) for s in four.action_spaces.values())


def test_the_procedural_training_env_has_the_space_dicts_too():
    from training.worlds import procedural_env

    env = procedural_env({"kind": "procedural"}, **FAST)
    assert list(env.observation_spaces) == env.possible_agents == list(env.action_spaces)
    for a in env.possible_agents:
        assert env.observation_spaces[a] is env.observation_space(a)
        assert env.action_spaces[a] is env.action_space(a)
    assert env.max_cycles == env.env.max_cycles > 0


def test_pettingzoos_max_cycles_test():
    max_cycles_test(formation_v0)


def test_max_cycles_is_episode_seconds_in_agent_steps():
    by_cycles = formation_v0.parallel_env(max_cycles=7, decimation=10, **FAST)
    by_seconds = formation_v0.parallel_env(episode_seconds=0.07, decimation=10, **FAST)
    assert by_cycles.scenario.episode_seconds == pytest.approx(0.07, abs=1e-15)
    assert by_cycles.scenario.n_steps == 70 and by_cycles.max_cycles == by_seconds.max_cycles == 7
    runs = []
    for env in (by_cycles, by_seconds):
        obs, _ = env.reset(seed=3)
        steps = [obs]
        while env.agents:
            obs, _, _, trunc, _ = env.step({a: np.full(2, 0.1) for a in env.agents})
            steps.append(obs)
        assert all(trunc.values()) and len(steps) == 8
        runs.append(steps)
    for a, b in zip(*runs, strict=True):
        assert all(np.array_equal(a[k], b[k]) for k in a)
    vec = FormationVectorEnv(2, max_cycles=5, decimation=4, **FAST)
    assert vec.scenario.n_steps == 20


def test_setting_max_cycles_sets_the_horizon_between_episodes():
    env = formation_v0.parallel_env(episode_seconds=1.0, **FAST)  # 50 agent steps
    env.max_cycles = 3  # what PettingZoo's parallel_api_test does
    assert env.max_cycles == 3 and env.scenario.episode_seconds == pytest.approx(0.06)
    env.reset(seed=0)
    steps = 0
    while env.agents:
        _, _, _, trunc, _ = env.step({a: np.zeros(2) for a in env.agents})
        steps += 1
    assert all(trunc.values()) and steps == 3
    env.reset(seed=0)
    with pytest.raises(RuntimeError, match="change it between episodes"):
        env.max_cycles = 10


@pytest.mark.parametrize(("kwargs", "error", "match"), [
    ({"max_cycles": 10, "episode_seconds": 5.0}, ValueError,
     r"max_cycles=10 and episode_seconds=5\.0 both set the episode's length; give one of them"),
    ({"max_cycles": 0}, ValueError, r"max_cycles must be an integer >= 1, got 0"),
    ({"max_cycles": 2.5}, ValueError, r"max_cycles must be an integer, got 2\.5"),
    ({"max_cycles": True}, ValueError, r"max_cycles must be an integer, got True"),
])
def test_bad_max_cycles_names_the_field(kwargs, error, match):
    with pytest.raises(error, match=match):
        formation_v0.parallel_env(**kwargs, **FAST)
