"""Bad input to the env: every error is loud and names the problem; out-of-range actions clip."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from nmr_env import formation_v0
from nmr_env.controller import ComputedTorqueController, compile_kernel
from nmr_env.env import FormationEnv


def _actions(env, **override):
    acts = {a: np.zeros(2, dtype=np.float32) for a in env.agents}
    acts.update(override)
    return acts


# ---------------------------------------------------------------------------
# step()
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("bad", "shape"),
    [(np.zeros(3), r"\(3,\)"), (np.zeros((2, 2)), r"\(2, 2\)"), (np.zeros(1), r"\(1,\)"),
     (np.zeros((1, 2)), r"\(1, 2\)")],
    ids=["len3", "2x2", "len1", "1x2"],
)
def test_action_of_wrong_shape_for_every_agent(ct_env, bad, shape):
    acts = {a: bad for a in ct_env.agents}
    with pytest.raises(ValueError, match=r"each action must have shape \(2,\), got \{'follower_1': "
                       + shape):
        ct_env.step(acts)


@pytest.mark.parametrize(
    ("bad", "shape"),
    [(np.zeros(3), r"\(3,\)"), (np.zeros((2, 2)), r"\(2, 2\)"), (np.float32(0.5), r"\(\)"),
     (np.zeros(1), r"\(1,\)")],
    ids=["len3", "2x2", "scalar", "len1"],
)
def test_action_of_wrong_shape_for_one_agent_names_it(ct_env, bad, shape):
    """Regression: a ragged stack used to surface numpy's text, naming neither agent nor shape."""
    with pytest.raises(ValueError, match=r"shape \(2,\), got \{'follower_2': " + shape + r"\}"):
        ct_env.step(_actions(ct_env, follower_2=bad))


def test_action_of_wrong_shape_for_one_agent_is_a_value_error(ct_env):
    """Whatever the message, a ragged action is rejected before anything is simulated."""
    t0 = ct_env.time
    with pytest.raises(ValueError, match=r"each action must"):
        ct_env.step(_actions(ct_env, follower_2=np.zeros(3)))
    assert ct_env.time == t0


def test_non_numeric_action(ct_env):
    with pytest.raises(ValueError,
                       match=r"each action must be a sequence of 2 numbers; follower_2 got \['a'"):
        ct_env.step(_actions(ct_env, follower_2=["a", "b"]))


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_action(ct_env, value):
    with pytest.raises(ValueError, match=r"non-finite action for \['follower_3'\]"):
        ct_env.step(_actions(ct_env, follower_3=np.array([0.0, value])))


def test_unknown_agent_key(ct_env):
    acts = _actions(ct_env)
    acts["follower_9"] = np.zeros(2)
    with pytest.raises(ValueError, match=r"missing \[\], unknown \['follower_9'\]"):
        ct_env.step(acts)
    acts = _actions(ct_env)
    del acts["follower_1"]
    acts["leader"] = np.zeros(2)  # right count, wrong name
    with pytest.raises(ValueError, match=r"missing \['follower_1'\], unknown \['leader'\]"):
        ct_env.step(acts)


def test_missing_agent(ct_env):
    acts = _actions(ct_env)
    del acts["follower_3"]
    with pytest.raises(ValueError, match=r"cover exactly the live agents; missing \['follower_3'\]"):
        ct_env.step(acts)
    with pytest.raises(ValueError, match=r"missing \['follower_1', 'follower_2'"):
        ct_env.step({})


def test_actions_must_be_a_mapping(ct_env):
    with pytest.raises(TypeError, match="actions must be a dict agent -> action, got list"):
        ct_env.step([np.zeros(2)] * 4)


def test_rejected_step_does_not_advance_the_env(ct_env):
    t0 = ct_env.time
    with pytest.raises(ValueError):
        ct_env.step(_actions(ct_env, follower_1=np.array([math.nan, 0.0])))
    assert ct_env.time == t0
    ct_env.step(_actions(ct_env))  # still usable
    assert ct_env.time > t0


def test_step_after_the_episode_ended(make_env):
    env = make_env(episode_seconds=0.1)  # 5 agent steps
    env.reset(seed=0)
    for _ in range(5):
        env.step(_actions(env))
    assert env.agents == []
    with pytest.raises(RuntimeError, match=r"step\(\) called after the episode ended; call reset"):
        env.step(_actions(env))


def test_step_before_reset(make_env):
    env = make_env()
    with pytest.raises(RuntimeError, match=r"call reset\(\) first"):
        env.step({a: np.zeros(2) for a in env.possible_agents})


def test_unknown_agent_for_spaces(ct_env):
    with pytest.raises(KeyError, match=r"unknown agent 'follower_0'"):
        ct_env.observation_space("follower_0")
    with pytest.raises(KeyError, match=r"unknown agent 'leader'"):
        ct_env.action_space("leader")


def test_out_of_range_actions_are_clipped(make_env):
    """Action 5.0 behaves exactly like 1.0 (and -7 like -1): the documented clipping."""
    runs = []
    for scale in (1.0, 5.0):
        env = make_env()
        env.reset(seed=3)
        trace = []
        for k in range(30):
            sign = 1.0 if k % 2 == 0 else -1.0
            acts = {a: np.array([sign * scale, -sign * (7.0 if scale > 1 else 1.0)])
                    for a in env.agents}
            obs, rew, _, _, info = env.step(acts)
            trace.append((np.array([obs[a] for a in env.possible_agents]), list(rew.values()),
                          [info[a]["tau_v"] for a in env.possible_agents]))
        runs.append(trace)
    for (o1, r1, t1), (o5, r5, t5) in zip(*runs, strict=True):
        np.testing.assert_array_equal(o1, o5)
        assert r1 == r5 and t1 == t5
    assert "clipped" in FormationEnv.__doc__


def test_clipping_differs_from_a_smaller_action(make_env):
    """Guard for the clipping test: the action does matter below the limit."""
    a, b = make_env(), make_env()
    a.reset(seed=3)
    b.reset(seed=3)
    oa, *_ = a.step({ag: np.array([1.0, 0.0]) for ag in a.agents})
    ob, *_ = b.step({ag: np.array([0.5, 0.0]) for ag in b.agents})
    assert not np.array_equal(oa["follower_1"], ob["follower_1"])


# ---------------------------------------------------------------------------
# Construction
# ---------------------------------------------------------------------------


def test_unknown_keyword_argument():
    with pytest.raises(TypeError, match=r"unknown argument\(s\) \['n_follower'\]"):
        formation_v0.parallel_env(n_follower=3, base_controller="computed_torque")
    with pytest.raises(TypeError, match=r"unknown argument\(s\) \['colour', 'speed'\]"):
        formation_v0.parallel_env(speed=1.0, colour="red", base_controller="computed_torque")
    with pytest.raises(TypeError, match=r"unknown argument\(s\) \['max_cycle'\]"):
        formation_v0.env(max_cycle=10, base_controller="computed_torque")  # max_cycles is PettingZoo's


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"d_des": 6.0}, ValueError, r"d_des=6\.0"),
        ({"d_col": 4.5}, ValueError, r"d_col=4\.5, d_des=4\.0"),
        ({"phi_con": 1.6}, ValueError, r"phi_con must lie in \(0, pi/2\), got 1\.6"),
        ({"phi_des": (0.0, 0.0, 1.1, 0.0)}, ValueError, r"follower 3: infeasible bearing"),
        ({"parents": (0, 1, 4, 3)}, ValueError, r"cycle"),
        ({"parents": (0, 1)}, ValueError, r"one entry per follower \(4\), got 2"),
        ({"paper_literal": True}, ValueError, r"initial pose of follower 1 .*d=0\.1 m"),
        ({"spacing": (3.6, 5.5)}, ValueError, r"initial pose of follower 2 .*d=5\.5 m"),
        ({"heading_offsets": (1.2,)}, ValueError, r"follower 1 .*phi=-1\.2 rad"),
        ({"initial_poses": np.zeros((3, 3))}, ValueError, r"initial_poses must have shape \(5, 3\)"),
        ({"leader": "spiral"}, ValueError, r"unknown leader 'spiral'"),
        ({"dt": 0.0}, ValueError, r"dt must be a number in \(0, 0\.1\] s, got 0\.0"),
        ({"episode_seconds": -1.0}, ValueError, r"episode_seconds must be a number >= dt = 0\.001 s, got -1\.0"),
        ({"param_spread": 1.5}, ValueError, r"param_spread must be a number in \[0, 1\), got 1\.5"),
        ({"position_noise": -0.1}, ValueError, r"position_noise must be a finite number >= 0"),
        ({"param_scale": {"mass": 2.0}}, ValueError, r"unknown RobotParams field\(s\) \['mass'\]"),
        ({"decimation": 0}, ValueError, r"decimation must be a positive integer, got 0"),
        ({"residual_limit": (5.0, -1.0)}, ValueError, r"residual_limit must be a positive number or two of them"),
        ({"render_mode": "ascii"}, ValueError, r"render_mode must be None, 'human' or 'rgb_array'"),
        ({"reward": {"error": -1.0}}, ValueError, r"reward weight error must be .* got -1\.0"),
        ({"trigger": {"mode": "often"}}, ValueError, r"unknown trigger rule 'often'"),
        ({"base_controller": 42}, TypeError, r"base_controller must be None, a name or a Controller"),
    ],
)
def test_infeasible_or_invalid_configuration(kwargs, error, match):
    kwargs.setdefault("base_controller", "computed_torque")
    with pytest.raises(error, match=match):
        formation_v0.parallel_env(**kwargs)


def test_unknown_expert_name(require_make_baseline):
    with pytest.raises(ValueError, match=r"unknown controller 'no_such_expert'; known: \[.*'paper'"):
        formation_v0.parallel_env(base_controller="no_such_expert")


def test_infeasible_noise_is_reported_at_reset(make_env):
    env = make_env(position_noise=5.0)
    with pytest.raises(ValueError, match=r"position_noise=5\.0.*no feasible initial pose"):
        env.reset(seed=0)


def test_centralised_view_reports_the_same_errors():
    import gymnasium as gym

    with pytest.raises(TypeError, match=r"unknown argument\(s\) \['n_follower'\]"):
        gym.make("nmr_env/Formation-v0", n_follower=2, base_controller="computed_torque")
    env = gym.make("nmr_env/Formation-v0", base_controller="computed_torque").unwrapped
    env.reset(seed=0)
    bad = np.zeros(8)
    bad[3] = math.nan
    with pytest.raises(ValueError, match=r"non-finite action for \['follower_2'\]"):
        env.step(bad)
    env.close()


@pytest.mark.parametrize("name", ["k_d", "k_phi", "k_v", "k_omega"])
def test_reference_controller_rejects_non_positive_gains(name):
    with pytest.raises(ValueError, match=rf"ComputedTorqueController\.{name} must be > 0, got -1"):
        ComputedTorqueController(**{name: -1.0})


# ---------------------------------------------------------------------------
# User controllers are checked before anything is compiled against them
# ---------------------------------------------------------------------------


def _user_controller(**over):
    from dataclasses import dataclass

    from nmr_env.controller import ZERO_KERNEL

    @dataclass
    class UserController:
        name: str = "user"
        kernel: object = ZERO_KERNEL
        params: object = (1.0,)
        state_size: object = 1

    return UserController(**over)


def test_a_valid_user_controller_is_accepted(make_env):
    env = make_env(base_controller=_user_controller())
    env.reset(seed=0)
    env.step({a: np.zeros(2) for a in env.agents})


@pytest.mark.skipif(os.environ.get("NUMBA_DISABLE_JIT") == "1", reason="any callable is a kernel without JIT")
def test_a_plain_njit_kernel_is_rejected_with_the_fix(make_env):
    from numba import njit

    @njit
    def kernel(meas, params, state, out, n):
        out[0, 0] = 0.0

    with pytest.raises(TypeError, match="compile_kernel"):
        make_env(base_controller=_user_controller(kernel=kernel))


def test_a_kernel_of_the_wrong_arity_is_rejected_when_compiled():
    def old_style(meas, params, state, out):  # the per-follower protocol of earlier versions
        out[0] = 0.0

    with pytest.raises(TypeError, match=r"kernel\(meas, params, state, out, n\).*old_style.*4"):
        compile_kernel(old_style)


@pytest.mark.parametrize(("over", "exc", "match"), [
    ({"params": (1.0, float("nan"))}, ValueError, "params must be"),
    ({"params": ()}, ValueError, "params must be"),
    ({"state_size": 0}, ValueError, "state_size must be"),
    ({"state_size": True}, ValueError, "state_size must be"),
])
def test_bad_user_controller_fields(make_env, over, exc, match):
    with pytest.raises(exc, match=match):
        make_env(base_controller=_user_controller(**over))


def test_kernels_defined_without_a_source_file_compile_uncached():
    # a controller typed into a REPL or `python -c` has no file for numba's cache to key on
    import subprocess
    import sys

    code = ("from nmr_env import compile_kernel\nfrom nmr_env.controller import MEAS\n"
            "def law(m, params, state):\n    return -params[0] * m[MEAS.v], -params[1] * m[MEAS.phi]\n"
            "def block(meas, params, state, out, n):\n    out[0, 0] = 0.0\n"
            "print(compile_kernel(law).address > 0, compile_kernel(block).address > 0)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["True", "True"]
