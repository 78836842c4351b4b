"""The PettingZoo env and its Gymnasium view: library conformance tests and documented semantics."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test

import nmr_env
from nmr_env import formation_v0
from nmr_env.controller import ComputedTorqueController, Controller, compile_kernel
from nmr_env.env import OBSERVATION_FIELDS, FormationEnv
from nmr_env.formation import barrier_value
from nmr_env.scenario import simulate
from nmr_env.single_agent import CentralizedFormationEnv

OBS_DIM = 16


@pytest.fixture
def strict_warnings():
    """Turn warnings into errors: the conformance tests report most problems as warnings.

    Infinite Box bounds are by design (documented as -Inf/Inf in the observation table).
    """
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=r".*observation space (minimum|maximum) value is")
        warnings.filterwarnings("ignore", message=r".*(minimum|maximum) observation space value is")
        yield


# ---------------------------------------------------------------------------
# PettingZoo conformance
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        # siblings need distinct bearings: at one (d_des, phi_des) they would stand on each other
        {"n_followers": 2, "parents": (0, 0), "spacing": (3.6, 4.4), "phi_des": (0.4, -0.4)},
        {"base_controller": None},
        {"episode_seconds": 1.0},  # the API test sets the horizon to its num_cycles (max_cycles)
        {"leader": "figure_eight", "n_followers": 3, "decimation": 7},
    ],
    ids=["default", "tree_n2", "no_expert", "short", "figure_eight_n3"],
)
def test_parallel_api(make_env, strict_warnings, kwargs):
    env = make_env(**kwargs)
    parallel_api_test(env, num_cycles=200)


def test_parallel_api_default_expert(require_make_baseline, strict_warnings):
    """The default expert (base_controller="paper", from baselines.make_baseline)."""
    env = formation_v0.parallel_env()
    assert env.controller.name == "paper"
    parallel_api_test(env, num_cycles=100)
    env.close()


def test_parallel_seed_test(randomised):
    parallel_seed_test(
        lambda: formation_v0.parallel_env(base_controller="computed_torque", **randomised),
        num_cycles=100,
    )


def test_aec_api(strict_warnings):
    env = formation_v0.env(base_controller="computed_torque", n_followers=2)
    api_test(env, num_cycles=50)
    env.close()


def test_agents_and_spaces(ct_env):
    env = ct_env
    assert env.possible_agents == ["follower_1", "follower_2", "follower_3", "follower_4"]
    assert env.agents == env.possible_agents
    for agent in env.possible_agents:
        obs_space = env.observation_space(agent)
        assert obs_space is env.observation_space(agent)
        assert obs_space is env.observation_space("follower_1")  # one layout for parameter sharing
        assert env.action_space(agent) is env.action_space(agent)
        assert obs_space.shape == (OBS_DIM,) and obs_space.dtype == np.float32
        act_space = env.action_space(agent)
        assert act_space.shape == (2,) and act_space.dtype == np.float32
        np.testing.assert_array_equal(act_space.low, -1.0)
        np.testing.assert_array_equal(act_space.high, 1.0)
    assert len(OBSERVATION_FIELDS) == OBS_DIM
    low, high = env.observation_space("follower_1").low, env.observation_space("follower_1").high
    np.testing.assert_array_equal(low[:2], [-1.0, -1.0])  # paper constraints: symmetric, kb = 1
    np.testing.assert_array_equal(high[:2], [1.0, 1.0])
    np.testing.assert_array_equal(low[8:10], -1.0)


def test_observation_layout_at_reset(make_env):
    """Paper start: followers 3.6, 4.4, 3.7, 4.3 m behind their parents, at rest, kb = 1."""
    env = make_env()
    obs, infos = env.reset(seed=0)
    assert set(obs) == set(infos) == set(env.possible_agents)
    rows = np.array([obs[a] for a in env.possible_agents])
    assert rows.dtype == np.float32
    np.testing.assert_allclose(rows[:, 0], [-0.4, 0.4, -0.3, 0.3], atol=1e-6)  # z_d / kb_d
    phi = math.pi / 4 - math.pi / 9  # parents along pi/4; followers 1, 2 head pi/9
    np.testing.assert_allclose(rows[:, 1], [phi, phi, 0.0, 0.0], atol=1e-6)  # z_phi / kb_phi
    np.testing.assert_allclose(rows[:, 4:6], 0.0)  # own v, omega: at rest
    # parent of follower 1 is the paper leader: v0(0) = sqrt(2)
    np.testing.assert_allclose(rows[:, 6], [math.sqrt(2), 0.0, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(rows[:, 8] ** 2 + rows[:, 9] ** 2, 1.0, atol=1e-6)
    np.testing.assert_allclose(rows[:, 12:14], 0.0)  # nothing held before the first sample


def test_observations_stay_in_space_during_rollout(make_env):
    env = make_env(leader="circle")
    obs, _ = env.reset(seed=1)
    space = env.observation_space("follower_1")
    rng = np.random.default_rng(1)
    for _ in range(400):
        assert all(space.contains(o) for o in obs.values())
        obs, rew, term, trunc, info = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
        assert not any(term.values())
        assert all(np.isfinite(r) and r <= 0.0 for r in rew.values())  # every term is a penalty
        for a in env.possible_agents:
            np.testing.assert_allclose(obs[a][0], info[a]["z_d"], atol=1e-6)  # kb_d = 1
            np.testing.assert_allclose(obs[a][1], info[a]["z_phi"], atol=1e-6)
            assert np.all(np.abs(obs[a][14:16]) <= 1.0)


def test_info_reports_held_torque_and_events(make_env):
    env = make_env(base_controller=None)
    env.reset(seed=0)
    _, _, _, _, info = env.step({"follower_1": [0.5, -0.2], "follower_2": [0.0, 0.0],
                                 "follower_3": [1.0, 1.0], "follower_4": [-1.0, 0.0]})
    # No expert: the held torque is the scaled action (residual_limit 5 N m), sent once.
    assert (info["follower_1"]["tau_v"], info["follower_1"]["tau_omega"]) == (2.5, -1.0)
    assert (info["follower_3"]["tau_v"], info["follower_3"]["tau_omega"]) == (5.0, 5.0)
    assert (info["follower_4"]["tau_v"], info["follower_4"]["tau_omega"]) == (-5.0, 0.0)
    # the first sample always sends on both channels, the constant command never again
    assert all(info[a]["events"] == 2.0 for a in env.possible_agents)
    assert all(info[a]["cost"] == 0.0 for a in env.possible_agents)


def test_zero_action_without_expert_leaves_robots_at_rest(make_env):
    env = make_env(base_controller=None)
    env.reset(seed=0)
    start = env.engine.states[0].copy()
    obs, *_ = env.step({a: np.zeros(2) for a in env.agents})
    np.testing.assert_array_equal(env.engine.states[0], start)
    np.testing.assert_array_equal(np.array([obs[a][4:6] for a in obs]), 0.0)


def test_residual_is_added_to_the_expert(make_env):
    """One physics sample per agent step: the held torque is w(0) + action * residual_limit."""
    a = make_env(residual_limit=(3.0, 2.0), decimation=1)
    b = make_env(residual_limit=(3.0, 2.0), decimation=1)
    a.reset(seed=0)
    b.reset(seed=0)
    obs_a, _, _, _, info_a = a.step({ag: [0.0, 0.0] for ag in a.agents})
    obs_b, _, _, _, info_b = b.step({ag: [1.0, -0.5] for ag in b.agents})
    for ag in a.possible_agents:
        # the expert's command at t = 0 is the same in both (obs 10-11: w without the residual)
        np.testing.assert_array_equal(obs_a[ag][10:12], obs_b[ag][10:12])
        assert info_a[ag]["tau_v"] != 0.0  # the expert does command something
        assert info_b[ag]["tau_v"] - info_a[ag]["tau_v"] == pytest.approx(3.0, abs=1e-9)
        assert info_b[ag]["tau_omega"] - info_a[ag]["tau_omega"] == pytest.approx(-1.0, abs=1e-9)
        np.testing.assert_allclose(obs_a[ag][12], info_a[ag]["tau_v"] / 10.0, rtol=1e-6)


def test_reward_matches_the_documented_formula(make_env):
    """Rewards of a zero-residual rollout recomputed from ``simulate``'s per-sample log."""
    weights = {"error": 1.0, "barrier": 0.1, "trigger": 0.01, "effort": 0.5, "violation": 10.0}
    env = make_env(episode_seconds=1.0, reward=weights)
    run = simulate(env.scenario, env.controller, env.trigger, seed=0)
    env.reset(seed=0)
    blf = np.vectorize(lambda z: min(barrier_value(z, 1.0), 10.0))  # kb = 1 in the paper set-up
    for k in range(50):
        _, rew, _, _, info = env.step({a: np.zeros(2) for a in env.agents})
        period = slice(20 * k, 20 * k + 20)
        z_d, z_phi = run.log["z_d"][period], run.log["z_phi"][period]
        events = run.log["event_v"][period].sum(axis=0) + run.log["event_omega"][period].sum(axis=0)
        expected = -(np.mean(z_d**2 + z_phi**2, axis=0)
                     + 0.1 * np.mean(blf(z_d) + blf(z_phi), axis=0) + 0.01 * events)
        got = [rew[a] for a in env.possible_agents]
        np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12)
        assert [info[a]["events"] for a in env.possible_agents] == events.tolist()


def test_effort_term_is_the_squared_normalised_action(make_env):
    env = make_env(base_controller=None,
                   reward={"error": 0.0, "barrier": 0.0, "trigger": 0.0, "effort": 2.0})
    env.reset(seed=0)
    _, rew, *_ = env.step({"follower_1": [0.5, -0.2], "follower_2": [0.0, 0.0],
                           "follower_3": [3.0, 0.0], "follower_4": [-1.0, 1.0]})
    assert rew["follower_1"] == pytest.approx(-2.0 * 0.29, rel=1e-12)
    assert rew["follower_2"] == 0.0
    assert rew["follower_3"] == pytest.approx(-2.0, rel=1e-12)  # clipped to 1 first
    assert rew["follower_4"] == pytest.approx(-4.0, rel=1e-12)


def _constant_torque(meas, params, state, out, n):
    for j in range(n):  # one lane per follower (structure of arrays)
        out[0, j] = params[0]
        out[1, j] = params[1] * meas[3, j]  # w_omega = gain * phi: the kernel sees the measurement
        state[0, j] += 1.0


@dataclass(frozen=True, eq=False)
class ConstantExpert:
    """A user controller satisfying the Controller protocol (name, kernel, params, state_size)."""

    name: str = "constant"
    kernel: object = field(default_factory=lambda: compile_kernel(_constant_torque))
    params: np.ndarray = field(default_factory=lambda: np.array([1.5, 2.0]))
    state_size: int = 1


def test_user_controller_through_the_protocol(make_env):
    expert = ConstantExpert()
    assert isinstance(expert, Controller)
    assert isinstance(ComputedTorqueController(), Controller)
    env = make_env(base_controller=expert, decimation=1)
    obs, _ = env.reset(seed=0)
    _, _, _, _, info = env.step({a: np.zeros(2) for a in env.agents})
    for i, a in enumerate(env.possible_agents):
        assert info[a]["tau_v"] == 1.5  # sent at the first sample
        phi = obs[a][1]  # z_phi / kb_phi = phi here (phi_des = 0, kb_phi = 1)
        assert info[a]["tau_omega"] == pytest.approx(2.0 * phi, abs=1e-6)
        assert env.engine.ctrl_state[0, i, 0] == 1.0  # one update per follower and sample
    env.reset(seed=0)
    assert np.all(env.engine.ctrl_state == 0.0)  # controller state is zeroed at reset


def test_render_rgb_array(make_env):
    env = make_env(render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(3):
        env.step({a: np.zeros(2) for a in env.agents})
    frame = env.render()
    assert isinstance(frame, np.ndarray)
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.shape[0] > 100 and frame.shape[1] > 100
    assert frame.std() > 1.0  # something is drawn
    env.close()


def test_render_without_mode_warns_and_returns_none(ct_env):
    with pytest.warns(UserWarning, match="without a render_mode"):
        assert ct_env.render() is None


def test_truncation_after_1000_agent_steps(make_env):
    env = make_env()
    env.reset(seed=0)
    for k in range(1, 1001):
        _, _, term, trunc, info = env.step({a: np.zeros(2) for a in env.agents})
        assert not any(term.values()), k
        if k < 1000:
            assert not any(trunc.values()), k
            assert env.agents == env.possible_agents
    assert all(trunc.values()) and set(trunc) == set(env.possible_agents)
    assert env.agents == []
    assert env.time == pytest.approx(20.0)
    for a in env.possible_agents:
        assert info[a]["status"] == "truncated"
        assert info[a]["episode_metrics"]["violations"] == 0
    with pytest.raises(RuntimeError, match="after the episode ended"):
        env.step({})


def test_decimation_sets_the_control_period(make_env):
    env = make_env(decimation=50, episode_seconds=1.0)
    env.reset(seed=0)
    for k in range(1, 21):
        _, _, _, trunc, _ = env.step({a: np.zeros(2) for a in env.agents})
        assert env.time == pytest.approx(0.05 * k)
        assert all(trunc.values()) == (k == 20)


def _force_violation(env, push):
    """Drive follower_1 with a constant action (others zero) until the episode ends."""
    env.reset(seed=0)
    for k in range(1, 1001):
        actions = {a: np.zeros(2) for a in env.agents}
        actions["follower_1"] = np.array(push)
        obs, rew, term, trunc, info = env.step(actions)
        if not env.agents:
            return k, obs, rew, term, trunc, info
    raise AssertionError("the push never ended the episode")


def test_termination_when_a_follower_leaves_the_constraint_set(make_env):
    env = make_env(base_controller=None, residual_limit=(20.0, 20.0))
    k, obs, rew, term, trunc, info = _force_violation(env, (-1.0, 0.0))  # full reverse torque
    assert k < 100
    assert all(term.values()) and set(term) == set(env.possible_agents)
    assert not any(trunc.values())
    assert env.agents == []
    # the whole last period beyond the cost margin (1.0) and a violation (1.0); the others stay safe
    assert info["follower_1"]["cost"] == 2.0
    assert [info[a]["cost"] for a in ("follower_2", "follower_3", "follower_4")] == [0.0] * 3
    # follower 1 is just past d_con = 5 (z_d = 1): the check runs at every physics sample
    assert 1.0 <= info["follower_1"]["z_d"] < 1.01
    assert all(info[a]["status"] == "violated" for a in env.possible_agents)
    assert info["follower_1"]["episode_metrics"]["violations"] == 1
    assert info["follower_2"]["episode_metrics"]["violations"] == 0
    # the violation penalty (10 by default) goes to the violating follower only
    others = [rew[a] for a in ("follower_2", "follower_3", "follower_4")]
    assert rew["follower_1"] < -10.0 < min(others)
    with pytest.raises(RuntimeError, match="after the episode ended"):
        env.step({a: np.zeros(2) for a in env.possible_agents})
    # reset revives every agent
    env.reset(seed=0)
    assert env.agents == env.possible_agents


def test_barrier_exit_ends_the_episode_with_asymmetric_constraints(make_env):
    """d_des = 3.5 in (3, 5): kb_d = 0.5, so the barrier set ends at d = 4, inside (7)."""
    env = make_env(base_controller=None, residual_limit=(20.0, 20.0), d_des=3.5,
                   spacing=(3.6, 3.4, 3.7, 3.3))
    _, _, _, term, _, info = _force_violation(env, (-1.0, 0.0))
    assert all(term.values())
    assert info["follower_1"]["status"] == "barrier_exit"
    assert 0.0 < info["follower_1"]["cost"] <= 1.0  # past the cost margin, but inside (7)-(8)
    assert 0.5 <= info["follower_1"]["z_d"] < 0.51  # d just past 4, well inside d_con = 5


def test_terminal_observation_is_in_the_observation_space(make_env):
    """Regression: the terminal sample lies just past (7)-(8); its z_d/kb_d used to leave the Box."""
    env = make_env(base_controller=None, residual_limit=(20.0, 20.0))
    _, obs, _, _, _, info = _force_violation(env, (-1.0, 0.0))
    assert info["follower_1"]["z_d"] > 1.0  # the raw error is outside ...
    space = env.observation_space("follower_1")
    assert all(space.contains(o) for o in obs.values())  # ... the observation is not
    assert obs["follower_1"][0] == space.high[0]


def _force_divergence(make_env):
    """A torque so large (1e308 N m) that follower_1's wheel speeds overflow in one RK4 step."""
    env = make_env(base_controller=None, residual_limit=(1e308, 1e308))
    env.reset(seed=0)
    actions = {a: np.zeros(2) for a in env.agents}
    actions["follower_1"] = np.array([1.0, 0.0])
    return env, *env.step(actions)


def test_divergence_terminates_with_status_diverged(make_env):
    env, _, rew, term, trunc, info = _force_divergence(make_env)
    assert all(term.values()) and not any(trunc.values())
    assert all(info[a]["status"] == "diverged" for a in env.possible_agents)
    assert [info[a]["cost"] for a in env.possible_agents] == [1.0, 0.0, 0.0, 0.0]  # the divergence
    assert rew["follower_1"] < -10.0 and np.isfinite(rew["follower_1"])


def test_diverged_terminal_observation_is_finite_and_in_space(make_env):
    env, obs, *_ = _force_divergence(make_env)
    space = env.observation_space("follower_1")
    for a in env.possible_agents:
        assert np.all(np.isfinite(obs[a])), a
        assert space.contains(obs[a]), a


# ---------------------------------------------------------------------------
# Gymnasium view
# ---------------------------------------------------------------------------


def _gym_kwargs(env_id: str) -> dict:
    """Reference expert unless the registered id fixes its own (e.g. no expert)."""
    if "base_controller" in gym.spec(env_id).kwargs:
        return {}
    return {"base_controller": "computed_torque"}


@pytest.mark.parametrize("env_id", nmr_env.REGISTERED_IDS)
def test_check_env_on_every_registered_id(env_id, strict_warnings):
    env = gym.make(env_id, **_gym_kwargs(env_id))
    check_env(env.unwrapped)
    env.close()


def test_registry_contains_the_documented_ids():
    assert "nmr_env/Formation-v0" in nmr_env.REGISTERED_IDS
    for env_id in nmr_env.REGISTERED_IDS:
        assert env_id in gym.registry
    no_expert = gym.make("nmr_env/FormationNoExpert-v0").unwrapped
    assert no_expert.par.controller is None
    no_expert.close()


def test_check_env_default_expert(require_make_baseline, strict_warnings):
    env = gym.make("nmr_env/Formation-v0")
    assert env.unwrapped.par.controller.name == "paper"
    check_env(env.unwrapped)
    env.close()


def test_centralised_view_sums_rewards(make_env):
    central = gym.make("nmr_env/Formation-v0", base_controller="computed_torque").unwrapped
    par = make_env()
    n = len(par.possible_agents)
    assert central.observation_space.shape == (OBS_DIM * n,)
    assert central.action_space.shape == (2 * n,)
    obs_c, _ = central.reset(seed=5)
    obs_p, _ = par.reset(seed=5)
    np.testing.assert_array_equal(obs_c, np.concatenate([obs_p[a] for a in par.possible_agents]))
    rng = np.random.default_rng(5)
    for _ in range(50):
        action = rng.uniform(-1, 1, 2 * n).astype(np.float32)
        obs_c, rew_c, term_c, trunc_c, info_c = central.step(action)
        obs_p, rew_p, term_p, trunc_p, info_p = par.step(
            {a: action[2 * i : 2 * i + 2] for i, a in enumerate(par.possible_agents)}
        )
        np.testing.assert_array_equal(
            obs_c, np.concatenate([obs_p[a] for a in par.possible_agents])
        )
        assert rew_c == pytest.approx(sum(rew_p.values()), rel=1e-12, abs=1e-12)
        assert rew_c != 0.0
        assert info_c["cost"] == sum(i["cost"] for i in info_p.values())
        assert term_c is False and trunc_c is False
    central.close()


def test_centralised_view_takes_the_trigger_action(strict_warnings):
    """Issue 21: with trigger_action each follower's action has four entries; the view stacks them
    (it sliced two, which the env refused)."""
    kw = dict(base_controller="computed_torque", trigger_action=True, episode_seconds=0.2)
    central = gym.make("nmr_env/Formation-v0", **kw).unwrapped
    par = formation_v0.parallel_env(**kw)
    n = len(par.possible_agents)
    assert central.action_space.shape == (4 * n,)
    check_env(central)
    central.reset(seed=1)
    par.reset(seed=1)
    action = np.random.default_rng(1).uniform(-1, 1, 4 * n).astype(np.float32)
    obs_c, rew_c, *_ = central.step(action)
    obs_p, rew_p, *_ = par.step({a: action[4 * i : 4 * i + 4] for i, a in enumerate(par.possible_agents)})
    np.testing.assert_array_equal(obs_c, np.concatenate([obs_p[a] for a in par.possible_agents]))
    assert rew_c == pytest.approx(sum(rew_p.values()), rel=1e-12, abs=1e-12)
    central.close()


def test_centralised_view_rejects_wrong_action_shape():
    central = gym.make("nmr_env/Formation-v0", base_controller="computed_torque").unwrapped
    central.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must have shape \(8,\), got \(2,\)"):
        central.step(np.zeros(2))
    central.close()


def test_env_docstring_documents_the_contract():
    doc = FormationEnv.__doc__
    for section in ("## Description", "## Action Space", "## Observation Space", "## Rewards",
                    "## Starting State", "## Episode End", "## Arguments", "## Version History"):
        assert section in doc
    assert "clipped" in doc  # out-of-range actions are clipped, and that is documented
    assert isinstance(formation_v0.parallel_env(base_controller=None), FormationEnv)
    assert CentralizedFormationEnv.metadata["render_modes"] == ["human", "rgb_array"]


def test_smoothness_term_penalises_residual_changes(make_env):
    weights = {"error": 0.0, "barrier": 0.0, "trigger": 0.0, "effort": 0.0, "violation": 0.0, "smoothness": 2.0}
    env = make_env(reward=weights)
    env.reset(seed=0)
    actions = [np.array([0.5, -0.2]), np.array([0.5, -0.2]), np.array([-0.5, 0.3])]
    prev = np.zeros(2)
    for a in actions:
        _, rew, *_ = env.step({ag: a for ag in env.agents})
        assert rew["follower_1"] == pytest.approx(-2.0 * np.sum((a - prev) ** 2), abs=1e-12)
        prev = a
    env.reset(seed=0)  # a new episode starts from a_prev = 0 again
    _, rew, *_ = env.step({ag: actions[2] for ag in env.agents})
    assert rew["follower_2"] == pytest.approx(-2.0 * np.sum(actions[2] ** 2), abs=1e-12)


def test_the_readme_controller_example_runs(make_env, tmp_path, monkeypatch):
    # the README's controller snippet, run as written (as a module of its own, so that numba's
    # on-disk cache of it lives in tmp_path), drives an env
    import importlib
    import re
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    code = next(b for b in re.findall(r"```python\n(.*?)```", readme, re.S) if "def my_kernel" in b)
    (tmp_path / "readme_controller.py").write_text(code)
    monkeypatch.syspath_prepend(str(tmp_path))
    ns = vars(importlib.import_module("readme_controller"))

    @dataclass(frozen=True, eq=False)
    class Damper:
        kernel: object
        name: str = "damper"
        params: np.ndarray = field(default_factory=lambda: np.array([2.0, 3.0]))
        state_size: int = 1

    for kernel in (ns["kernel"], ns["lane_kernel"]):  # the block kernel and the lane law
        env = make_env(base_controller=Damper(kernel), decimation=1)
        obs, _ = env.reset(seed=0)
        _, _, _, _, info = env.step({a: np.zeros(2) for a in env.agents})
        for a in env.possible_agents:
            assert info[a]["tau_omega"] == pytest.approx(-3.0 * obs[a][1], abs=1e-6)  # phi = z_phi here


def test_reward_terms_add_up_to_the_return(make_env):
    from nmr_env.reward import REWARD_TERMS

    env = make_env(episode_seconds=2.0, position_noise=0.2, reward={"smoothness": 0.5})
    env.reset(seed=4)
    rng = np.random.default_rng(0)
    returns = dict.fromkeys(env.possible_agents, 0.0)
    while env.agents:
        _, rew, _, _, infos = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
        for a, r in rew.items():
            returns[a] += r
    for a in env.possible_agents:
        terms = infos[a]["reward_terms"]
        assert tuple(terms) == REWARD_TERMS
        assert all(v <= 0.0 for v in terms.values())
        assert terms["smoothness"] < 0.0 and terms["violation"] == 0.0
        assert sum(terms.values()) == pytest.approx(returns[a], rel=1e-12)


def test_reward_terms_of_a_violation(make_env):
    env = make_env()
    env.reset(seed=0)
    env.engine.states[0, 0, 0] += 50.0
    _, rew, _, _, infos = env.step({a: np.zeros(2) for a in env.agents})
    assert infos["follower_1"]["reward_terms"]["violation"] == -200.0 and rew["follower_1"] <= -200.0
    assert infos["follower_2"]["reward_terms"]["violation"] == 0.0


def test_state_is_in_its_space_and_matches_the_vector_env(make_env):
    from nmr_env.state import state_size, state_table
    from nmr_env.vector_env import FormationVectorEnv

    assert state_table() in "\n".join(line.strip() for line in FormationEnv.__doc__.splitlines())
    kw = {"position_noise": 0.2, "param_spread": 0.2, "episode_seconds": 1.0}
    env = make_env(**kw)
    vec = FormationVectorEnv(3, base_controller="computed_torque", parallel=False, **kw)
    vec.reset(seed=7)
    env.reset(seed=7)
    assert env.state_space.shape == (state_size(4),) and vec.state().shape == (3, state_size(4))
    rng = np.random.default_rng(0)
    for _ in range(60):  # past the end of an episode (autoreset in the vector env)
        act = rng.uniform(-1, 1, (3, 4, 2)).astype(np.float32)
        assert env.state_space.contains(env.state())  # also the terminal state
        if not env.agents:
            env.reset()  # the vector env reset the team already (autoreset)
        np.testing.assert_array_equal(env.state(), vec.state()[0])
        assert vec.state_space.contains(vec.state())
        env.step({a: act[0, i] for i, a in enumerate(env.agents)})
        vec.step(act)
    with pytest.raises(RuntimeError, match=r"state\(\) called before reset"):
        make_env().state()


def test_the_state_of_a_diverged_team_stays_in_its_space(make_env):
    env, *_ = _force_divergence(make_env)
    assert env.state_space.contains(env.state())
