"""Contact between any two robots (not only parent and child) and the per-step safety cost
(nmr_env.cost): detection at the right sample, the desired-geometry check, termination options."""

from __future__ import annotations

import numpy as np
import pytest

from nmr_env.env import FormationEnv
from nmr_env.named_scenarios import scenario
from nmr_env.scenario import ScenarioConfig

# Two siblings (followers 2 and 3 of follower 1) start 2 m apart and drive into each other; no
# expert, and the episode goes on past (7)-(8), so only contact can end it.
SIBLINGS = dict(n_followers=3, parents=(0, 1, 1), phi_des=(0.0, 0.3, -0.3), leader="straight",
                initial_poses=[(0, 0, 0), (-4, 0, 0), (-8, -1.0, 0.6), (-8, 1.0, -0.6)], base_controller=None,
                terminate_on_violation=False, residual_limit=(20.0, 20.0), decimation=1, episode_seconds=2.0)
PUSH = {"follower_1": np.zeros(2), "follower_2": np.array([1.0, 0.0]), "follower_3": np.array([1.0, 0.0])}
CONTACT = 2 * 0.75  # two half tracks, the default body radius


def _run(**kw):
    """Per step: every robot's position (leader first) and follower 2's info."""
    env = FormationEnv(**{**SIBLINGS, **kw})
    env.reset(seed=0)
    positions, infos = [], []
    while env.agents:
        _, _, _, _, info = env.step(PUSH)
        lead = env.scenario.leader_trajectory.sample(env.time)[0, :2]
        positions.append(np.vstack([lead, env.engine.states[0, :, :2]]))
        infos.append(info["follower_2"])
    return np.array(positions), infos


def test_a_sibling_collision_is_detected_at_the_right_sample():
    pos, infos = _run(terminate_on_collision=True)
    free, free_infos = _run()
    gap = np.hypot(*(free[:, 2] - free[:, 3]).T)  # followers 2 and 3 at samples 1, 2, ...
    first = int(np.argmax(gap < CONTACT))
    assert first > 0 and gap[first - 1] >= CONTACT  # they start apart and meet
    assert len(infos) == first + 1  # the episode ends at the agent step whose sample touches
    assert infos[-1]["status"] == "collided" and infos[-1]["contact"]
    assert infos[-1]["near"] == pytest.approx(gap[first], abs=1e-12)
    assert infos[-1]["cost"] >= 1.0  # the contact sample counted in the step that ends
    # every robot's nearest neighbour, from the positions, against the engine's
    others = np.linalg.norm(free[:, :, None] - free[:, None, :], axis=-1)
    others[:, np.arange(4), np.arange(4)] = np.inf
    nearest = others[:, 2].min(axis=1)
    np.testing.assert_allclose([i["near"] for i in free_infos], nearest, atol=1e-12)
    metrics = free_infos[-1]["episode_metrics"]
    assert metrics["min_distance"] == pytest.approx(nearest.min(), abs=1e-12)
    # samples 1 .. N-1 are accounted (the last one is the final observation of the episode)
    assert metrics["n_contact"] == int((nearest[:-1] < CONTACT).sum()) > 0
    assert free_infos[-1]["status"] == "truncated"  # without terminate_on_collision contact only costs


def test_the_paper_formation_never_touches_and_reports_its_spacing():
    env = FormationEnv(episode_seconds=2.0)
    env.reset(seed=0)
    while env.agents:
        _, _, _, _, info = env.step({a: np.zeros(2) for a in env.agents})
    team = info["follower_1"]["episode_team"]
    assert team["n_contact"] == 0 and 3.0 < team["min_distance"] <= 3.6  # followers start 3.6 m apart


def test_coincident_desired_positions_are_rejected_at_construction():
    """The issue's tree: every follower 4 m straight behind its parent puts siblings on one spot."""
    with pytest.raises(ValueError, match=r"desired positions of follower 2 and follower 3 are 0 m apart, closer "
                                         r"than two body radii \(1\.5 m; robot_radius\)"):
        ScenarioConfig(n_followers=7, parents=(0, 1, 1, 2, 2, 3, 3))
    with pytest.raises(ValueError, match=r"follower 2 and follower 3 are 1\.196 m apart"):
        ScenarioConfig(n_followers=3, parents=(0, 1, 1), phi_des=(0.0, 0.15, -0.15))
    ScenarioConfig(n_followers=3, parents=(0, 1, 1), phi_des=(0.0, 0.15, -0.15), robot_radius=0.5)  # small robots fit
    tree = scenario("tree_7")
    pos = tree.spec.desired_positions()
    gaps = np.linalg.norm(pos[:, None] - pos[None], axis=-1)[np.triu_indices(8, 1)]
    assert gaps.min() >= 2 * tree.radius


def test_tree_7_runs_with_the_expert_without_contact():
    env = FormationEnv(scenario="tree_7", episode_seconds=3.0)
    env.reset(seed=0)
    while env.agents:
        _, _, _, _, info = env.step({a: np.zeros(2) for a in env.agents})
    assert info["follower_1"]["status"] == "truncated"
    assert info["follower_1"]["episode_team"]["n_contact"] == 0


@pytest.mark.parametrize(("value", "match"), [(-0.1, r"robot_radius must be a number >= 0"),
                                              ("big", r"robot_radius must be a number >= 0"),
                                              (float("nan"), r"robot_radius")])
def test_bad_robot_radius_names_the_field(value, match):
    with pytest.raises(ValueError, match=match):
        ScenarioConfig(robot_radius=value)


def test_radius_zero_turns_contact_off_but_keeps_the_distance():
    pos, infos = _run(robot_radius=0.0)
    assert infos[-1]["episode_metrics"]["n_contact"] == 0 and infos[-1]["episode_metrics"]["min_distance"] < 1.5


# ---------------------------------------------------------------------------
# the safety cost
# ---------------------------------------------------------------------------


def _push_out(decimation=1, **kw):
    """Follower 1 reverses away from its parent until it leaves (7)-(8); per step its info."""
    env = FormationEnv(base_controller=None, residual_limit=(20.0, 20.0), decimation=decimation, **kw)
    env.reset(seed=0)
    infos = []
    for _ in range(10_000):
        act = {a: np.zeros(2) for a in env.agents}
        act["follower_1"] = np.array([-1.0, 0.0])
        _, _, _, _, info = env.step(act)
        infos.append(info["follower_1"])
        if not env.agents:
            break
    return env, infos


def test_cost_is_graded_per_step_and_summed_in_the_metrics():
    env, infos = _push_out(decimation=1)
    kb_d = env.scenario.spec.kb_d[0]
    cost = np.array([i["cost"] for i in infos])
    ratio = np.abs([i["z_d"] for i in infos]) / kb_d
    # step k accounts the sample the previous step observed: its cost is whether that one was past 0.8
    np.testing.assert_array_equal(cost[1:-1], (ratio[:-2] > 0.8).astype(float))
    assert cost[-1] == 2.0  # past the margin, and the violation
    assert infos[-1]["episode_metrics"]["cost"] == cost.sum()
    # periods of 20 samples: the period in which the margin is crossed costs a fraction
    _, coarse = _push_out(decimation=20)
    c = np.array([i["cost"] for i in coarse])
    assert ((c > 0) & (c < 1)).any() and c.max() == 2.0
    assert coarse[-1]["episode_metrics"]["cost"] == pytest.approx(c.sum(), abs=0)


def test_cost_margin_moves_where_cost_starts():
    _, tight = _push_out(cost_margin=0.5)
    _, loose = _push_out(cost_margin=0.95)
    first = [next(k for k, i in enumerate(run) if i["cost"] > 0) for run in (tight, loose)]
    assert first[0] < first[1]


def test_without_termination_a_violation_goes_on_and_keeps_costing():
    env, infos = _push_out(terminate_on_violation=False, episode_seconds=4.0)
    assert infos[-1]["status"] == "truncated"
    metrics = infos[-1]["episode_metrics"]
    assert metrics["violations"] == 1  # one entry into violation; it stays out
    cost = np.array([i["cost"] for i in infos])
    out = np.array([i["z_d"] for i in infos]) >= 1.0
    assert (cost[1:][out[:-1]] == 2.0).all() and out.sum() > 100
    assert metrics["cost"] == cost.sum() > 200


def test_with_an_expert_the_episode_must_end_at_the_barrier():
    with pytest.raises(ValueError, match=r"terminate_on_violation=False needs base_controller=None"):
        FormationEnv(terminate_on_violation=False)


@pytest.mark.parametrize(("kwargs", "match"), [({"cost_margin": 0.0}, r"cost_margin must be a number in \(0, 1\]"),
                                               ({"cost_margin": 1.5}, r"cost_margin must be a number in \(0, 1\]"),
                                               ({"terminate_on_collision": 1}, r"terminate_on_collision must be true"),
                                               ({"terminate_on_violation": "no"}, r"terminate_on_violation must be")])
def test_bad_cost_options_name_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FormationEnv(**kwargs)


# ---------------------------------------------------------------------------
# the agent's trigger thresholds (EnvConfig.trigger_action)
# ---------------------------------------------------------------------------


def _events(trigger_exponent=None, seconds=2.0, **kw):
    env = FormationEnv(trigger_action=trigger_exponent is not None, episode_seconds=seconds, **kw)
    env.reset(seed=0)
    act = np.zeros(4 if trigger_exponent is not None else 2)
    if trigger_exponent is not None:
        act[2:] = trigger_exponent
    while env.agents:
        _, _, _, _, info = env.step({a: act for a in env.agents})
    return info["follower_1"]["episode_team"]


def test_trigger_action_scales_the_threshold_and_zero_keeps_the_rule():
    from nmr_env.trigger import TriggerConfig

    rule = _events()
    assert env_space_dim() == 4
    same = _events(0.0)
    for key in ("n_v", "n_omega", "rms_zd", "energy"):
        assert same[key] == pytest.approx(rule[key], rel=1e-12), key  # a factor 10**0 = 1
    fewer, more = _events(1.0), _events(-1.0)
    assert fewer["n_v"] + fewer["n_omega"] < rule["n_v"] + rule["n_omega"] < more["n_v"] + more["n_omega"]
    # 10x the threshold is the rule with 10x lambda and lambda2
    lam = TriggerConfig()
    ten = _events(trigger=TriggerConfig(lam=10 * lam.lam, lam2=10 * lam.lam2))
    assert fewer["n_v"] == ten["n_v"] and fewer["n_omega"] == ten["n_omega"]


def env_space_dim() -> int:
    env = FormationEnv(trigger_action=True)
    return env.action_space("follower_1").shape[0]


def test_trigger_action_rejects_two_entry_actions():
    env = FormationEnv(trigger_action=True)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"each action must have shape \(4,\)"):
        env.step({a: np.zeros(2) for a in env.agents})


def test_contact_ends_the_episode_of_a_follower_already_outside_the_constraints():
    """Issue 21: with terminate_on_violation off, followers 2 and 3 reverse out of (7)-(8) (d > 5 m
    from follower 1) and only then touch; terminate_on_collision must still end the episode there."""
    kw = {**SIBLINGS, "initial_poses": [(0, 0, 0), (-4, 0, 0), (-8.8, -1.0, -0.4), (-8.8, 1.0, 0.4)],
          "episode_seconds": 3.0}
    back = {**PUSH, "follower_2": np.array([-1.0, 0.0]), "follower_3": np.array([-1.0, 0.0])}
    steps = {}
    for stop in (False, True):
        env = FormationEnv(**kw, terminate_on_collision=stop)
        env.reset(seed=0)
        first_contact = first_violation = None
        k = 0  # agent steps (one sample each)
        while env.agents:
            _, _, _, _, info = env.step(back)
            k += 1
            if first_contact is None and info["follower_2"]["contact"]:
                first_contact = k
            if first_violation is None and env.engine.view("violations")[0, 1] > 0:
                first_violation = k
        steps[stop] = (k, first_contact, first_violation, info["follower_2"]["status"])
    end, contact, violation, status = steps[False]
    assert status == "truncated" and violation < contact < end  # outside (7)-(8) before the contact
    # the stopped run ends at the step whose last sample touches, which a run that goes on counts in
    # its next step (the observation's sample is counted by the next call, which repeats it)
    end, contact_stopped, violation_stopped, status = steps[True]
    assert status == "collided" and end == contact - 1 and contact_stopped == end
    assert violation_stopped == violation < end
