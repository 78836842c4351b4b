"""Procedural worlds (nmr_env.worlds, training.worlds) and their leader (nmr_env.leader.HarmonicLeader):
every world is feasible and runs with the paper expert, seeds reproduce, the bounds hold on what
is sampled, bad configurations name the field."""

from __future__ import annotations

import json
import math
from dataclasses import fields, replace

import numpy as np
import pytest

from nmr_env.dynamics import RobotParams
from nmr_env.formation import FormationSpec
from nmr_env.formation_v0 import parallel_env
from nmr_env.leader import HarmonicLeader, make_leader
from nmr_env.scenario import ScenarioConfig
from nmr_env.worlds import (
    HELD_OUT_SEEDS,
    TRAIN_SEEDS,
    VALIDATION_SEEDS,
    WORLD_KEYS,
    WORLD_SEEDS_STOP,
    ProceduralWorldConfig,
    draw_training_seed,
    held_out_worlds,
    main,
    make_world_config,
    sample_world,
    sample_world_kwargs,
    world_infeasibility,
)
from training.worlds import ProceduralFormationEnv, check_world_env, procedural_env

CONFIG = ProceduralWorldConfig()
SEEDS = [*range(200), *range(HELD_OUT_SEEDS.start, HELD_OUT_SEEDS.start + 50)]
H = 1e-3  # the physics step the env samples the leader at
TOL = 1e-9  # rounding slack of a bound

LEADER = HarmonicLeader(speed=0.8, speed_amplitudes=(0.3, 0.2), speed_frequencies=(0.4, 0.9), speed_phases=(0.1, 2.0),
                        turn_rate=0.05, turn_amplitudes=(0.1, 0.05, 0.04), turn_frequencies=(0.3, 0.7, 1.1),
                        turn_phases=(0.0, 1.0, 2.0), heading=1.0, start=(2.0, -1.0))


@pytest.fixture(scope="module")
def worlds() -> dict[int, ScenarioConfig]:
    return {s: sample_world(CONFIG, s) for s in SEEDS}


def _track(scenario: ScenarioConfig) -> np.ndarray:
    return scenario.leader_track()


# -- the leader --------------------------------------------------------------------------------


def test_harmonic_leader_is_a_consistent_unicycle():
    t = np.arange(-2.0, 30.0, H)
    x, y, psi, v, omega, v_dot = LEADER.sample(t).T
    d = lambda a: (a[2:] - a[:-2]) / (2 * H)  # noqa: E731
    mid = slice(1, -1)
    np.testing.assert_allclose(d(x), v[mid] * np.cos(psi[mid]), atol=1e-6)
    np.testing.assert_allclose(d(y), v[mid] * np.sin(psi[mid]), atol=1e-6)
    np.testing.assert_allclose(d(psi), omega[mid], atol=1e-6)
    np.testing.assert_allclose(d(v), v_dot[mid], atol=1e-6)
    assert LEADER.sample(0.0)[0, :3].tolist() == [2.0, -1.0, 1.0]  # the start and heading to the bit


def test_harmonic_leader_position_is_the_integral_of_its_velocity():
    # Composite Simpson on 2 million intervals: error ~1e-15 m for these frequencies.
    t = np.linspace(0.0, 20.0, 2_000_001)
    v, psi = LEADER._speed(t), LEADER._heading(t)
    w = np.ones_like(t)
    w[1:-1:2], w[2:-1:2] = 4.0, 2.0
    ref = (t[1] - t[0]) / 3.0 * np.array([np.dot(w, v * np.cos(psi)), np.dot(w, v * np.sin(psi))])
    np.testing.assert_allclose(LEADER.sample(20.0)[0, :2] - LEADER.start, ref, rtol=0, atol=1e-11)


def test_harmonic_leader_sample_does_not_depend_on_the_other_times():
    t = np.arange(0, 20001) * H
    whole = LEADER.sample(t)
    picked = [0, 1, 4999, 12345, 20000]
    assert np.array_equal(LEADER.sample(t[picked]), whole[picked])
    assert np.array_equal(LEADER.sample(np.array([-3.0, 7.3]))[1], LEADER.sample(7.3)[0])


def test_harmonic_leader_bounds_are_bounds():
    s = LEADER.sample(np.arange(0.0, 200.0, 0.01))
    lo, hi = LEADER.speed_range()
    assert lo - TOL <= s[:, 3].min() and s[:, 3].max() <= hi + TOL
    assert np.abs(s[:, 4]).max() <= LEADER.max_turn_rate() + TOL
    assert np.abs(s[:, 5]).max() <= LEADER.max_speed_rate() + TOL


def test_harmonic_leader_by_name_and_from_lists():
    lead = make_leader("harmonic", speed=1.0, turn_amplitudes=[0.1], turn_frequencies=[0.5], turn_phases=[0.0])
    assert lead.turn_amplitudes == (0.1,) and isinstance(lead, HarmonicLeader)


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"speed": math.nan}, "HarmonicLeader.speed"),
    ({"speed_amplitudes": (1.0,), "speed_frequencies": (0.0,), "speed_phases": (0.0,)},
     r"HarmonicLeader.speed_frequencies\[0\]"),
    ({"turn_amplitudes": (1.0,)}, "turn_amplitudes, turn_frequencies, turn_phases"),
    ({"turn_phases": "0"}, "HarmonicLeader.turn_phases"),
    ({"start": (1.0,)}, "HarmonicLeader.start"),
    ({"heading": True}, "HarmonicLeader.heading"),
])
def test_harmonic_leader_rejects_bad_fields(kwargs, field):
    with pytest.raises(ValueError, match=field):
        HarmonicLeader(**kwargs)


# -- feasibility and bounds ----------------------------------------------------------------------


def test_every_world_is_feasible(worlds):
    for seed, scenario in worlds.items():
        assert world_infeasibility(scenario, CONFIG.min_separation) is None, seed
        spec = scenario.spec
        assert np.all(spec.kb_d >= CONFIG.min_kb_d - TOL) and np.all(spec.kb_phi >= CONFIG.min_kb_phi - TOL), seed
        rows = spec.rows
        assert np.all((CONFIG.d_col[0] <= rows[:, 2]) & (rows[:, 2] <= CONFIG.d_col[1]))
        assert np.all((CONFIG.d_con[0] <= rows[:, 3]) & (rows[:, 3] <= CONFIG.d_con[1]))
        assert np.all((CONFIG.bearing[0] <= rows[:, 1]) & (rows[:, 1] <= CONFIG.bearing[1]))


def test_initial_errors_are_inside_the_configured_part_of_the_barrier(worlds):
    from nmr_env.formation import geometry

    for seed, scenario in worlds.items():
        spec = scenario.spec
        poses = np.array(scenario.initial_poses)
        d, phi, _ = geometry(poses[1:], poses[list(spec.parents)])
        z_d, z_phi = spec.errors(d, phi)
        assert np.all(np.abs(z_d) <= CONFIG.initial_distance_error * spec.kb_d + TOL), seed
        assert np.all(np.abs(z_phi) <= CONFIG.initial_bearing_error * spec.kb_phi + TOL), seed
        turn = poses[1:, 2] - poses[list(spec.parents), 2]
        assert np.all(np.abs(turn) <= CONFIG.initial_heading_offset + TOL), seed


def test_desired_positions_of_a_straight_chain():
    spec = FormationSpec(4, None, d_des=(4.0, 3.5, 4.0, 4.5), phi_des=0.0, d_col=3.0, d_con=5.0)
    np.testing.assert_allclose(spec.desired_positions(), [[0, 0], [-4, 0], [-7.5, 0], [-11.5, 0], [-16, 0]])
    side = FormationSpec(2, (0, 0), d_des=4.0, phi_des=(0.5, -0.5), d_col=3.0, d_con=5.0)
    pos = side.desired_positions()
    np.testing.assert_allclose(np.hypot(*pos[1:].T), 4.0)
    assert pos[1, 1] < 0 < pos[2, 1]  # the leader ahead-left of follower 1: follower 1 sits to its right


def _check_leader_bounds(config: ProceduralWorldConfig, scenario: ScenarioConfig) -> tuple[float, float, float]:
    """Assert the config's bounds on the leader track the env samples; return the worst speed margin,
    curvature and acceleration, measured both from the track's columns and from its positions."""
    x, y, psi, v, omega, v_dot = _track(scenario).T
    assert config.speed[0] - TOL <= v.min() and v.max() <= config.speed[1] + TOL
    curvature = np.abs(omega) / v
    accel = np.hypot(v_dot, v * omega)
    assert curvature.max() <= config.max_curvature + TOL
    assert accel.max() <= config.max_acceleration + TOL
    # From the positions alone (finite differences: O(h^2) ~ 1e-7 m/s^2): the columns describe the path.
    xd, yd = (np.gradient(a, H) for a in (x, y))
    xdd, ydd = ((a[2:] - 2 * a[1:-1] + a[:-2]) / H**2 for a in (x, y))
    speed = np.hypot(xd, yd)
    assert speed.min() >= config.speed[0] - 1e-6 and speed.max() <= config.speed[1] + 1e-6
    assert np.hypot(xdd, ydd).max() <= config.max_acceleration + 1e-4
    path_curvature = np.abs(xd[1:-1] * ydd - yd[1:-1] * xdd) / speed[1:-1] ** 3
    assert path_curvature.max() <= config.max_curvature + 1e-4
    return v.min(), curvature.max(), accel.max()


def test_leader_bounds_hold_on_the_sampled_track(worlds):
    seen = np.array([_check_leader_bounds(CONFIG, worlds[s]) for s in SEEDS[:60]])
    # ... and the distribution reaches towards them (the bounds are not vacuous)
    assert seen[:, 0].min() < 0.3 and seen[:, 1].max() > 0.5 * CONFIG.max_curvature
    assert max(worlds[s].leader_trajectory.speed_range()[1] for s in SEEDS) > 1.4


def test_acceleration_bound_binds_when_tight():
    tight = replace(CONFIG, max_acceleration=0.05, max_curvature=1.0, frequency=(0.5, 2.0))
    worst = [_check_leader_bounds(tight, sample_world(tight, s))[2] for s in range(10)]
    assert max(worst) > 0.5 * tight.max_acceleration


def test_plants_stay_in_their_ranges(worlds):
    nominal = RobotParams()
    s, asym = CONFIG.param_spread, CONFIG.damping_asymmetry
    ratios = []
    for scenario in worlds.values():
        assert len(scenario.plants) == scenario.n_followers and scenario.param_spread == 0.0
        for p in scenario.plants:
            for f in fields(RobotParams):
                if f.name not in ("d11", "d22"):
                    factor = getattr(p, f.name) / getattr(nominal, f.name)
                    assert 1 - s - TOL <= factor <= 1 + s + TOL, f.name
            mean = 0.5 * (p.d11 + p.d22) / nominal.d11
            assert 1 - s - TOL <= mean <= 1 + s + TOL
            ratios.append((p.d11 - p.d22) / (p.d11 + p.d22))
    assert np.abs(ratios).max() <= asym + TOL and np.abs(ratios).max() > 0.9 * asym  # asymmetric, within bounds


def test_disturbances_stay_in_their_ranges(worlds):
    for scenario in worlds.values():
        assert CONFIG.disturbance_amplitude[0] <= scenario.disturbance_amplitude <= CONFIG.disturbance_amplitude[1]
        assert CONFIG.disturbance_frequency[0] <= scenario.disturbance_frequency <= CONFIG.disturbance_frequency[1]
        assert CONFIG.disturbance_bias[0] <= scenario.disturbance_bias <= CONFIG.disturbance_bias[1]
        assert scenario.disturbance_random
    scenario = worlds[0]
    ep = scenario.build(np.random.default_rng(0))
    amp = ep.dist_rows[:, 2:4]  # dist_amp1, dist_amp2 (nmr_env.layout, group "disturbance")
    assert np.all((amp >= 0.0) & (amp <= scenario.disturbance_amplitude))


# -- seeds -----------------------------------------------------------------------------------------


def test_seeds_reproduce_bit_for_bit():
    a, b = sample_world_kwargs(CONFIG, 7), sample_world_kwargs(CONFIG, 7)
    assert json.dumps(a) == json.dumps(b)
    assert json.dumps(a) != json.dumps(sample_world_kwargs(CONFIG, 8))
    assert np.array_equal(_track(sample_world(CONFIG, 7)), _track(sample_world(CONFIG, 7)))
    # the kwargs survive a results file: the same world after a JSON round trip
    again = ScenarioConfig(**json.loads(json.dumps(a)))
    assert np.array_equal(_track(again), _track(sample_world(CONFIG, 7)))
    assert again.plants == sample_world(CONFIG, 7).plants


def test_held_out_seeds_are_never_training_seeds():
    assert TRAIN_SEEDS.stop <= HELD_OUT_SEEDS.start
    rng = np.random.default_rng(0)
    assert all(draw_training_seed(rng) in TRAIN_SEEDS for _ in range(1000))
    held = held_out_worlds(CONFIG, 3, first=5)
    assert list(held) == ["procedural_0005", "procedural_0006", "procedural_0007"]
    assert held["procedural_0005"] == sample_world_kwargs(CONFIG, HELD_OUT_SEEDS.start + 5)
    assert held["procedural_0005"] != sample_world_kwargs(CONFIG, 5)
    assert set(held["procedural_0006"]) == set(WORLD_KEYS)
    # past the held-out seeds lie the validation ones (nmr_env.worlds.VALIDATION_SEEDS), then nothing
    assert HELD_OUT_SEEDS.stop <= VALIDATION_SEEDS.start and VALIDATION_SEEDS.stop == WORLD_SEEDS_STOP
    assert set(sample_world_kwargs(CONFIG, VALIDATION_SEEDS.start)) == set(WORLD_KEYS)
    with pytest.raises(ValueError, match="world seed"):
        sample_world_kwargs(CONFIG, WORLD_SEEDS_STOP)


# -- the env -----------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2, 3, HELD_OUT_SEEDS.start, HELD_OUT_SEEDS.start + 1])
def test_world_runs_with_the_paper_expert(seed):
    env = parallel_env(**sample_world_kwargs(CONFIG, seed), base_controller="paper")
    obs, _ = env.reset(seed=0)
    assert all(np.all(np.abs(o[:2]) < 1.0) for o in obs.values())  # inside the barrier set at t = 0
    for _ in range(10):
        obs, _, term, trunc, infos = env.step({a: np.zeros(2, np.float32) for a in env.agents})
        assert not any(term.values()) and not any(trunc.values())
        assert all(info["cost"] == 0.0 for info in infos.values())


def test_procedural_env_draws_a_world_per_reset_and_reproduces():
    from pettingzoo.test import parallel_api_test

    env = procedural_env({"kind": "procedural"}, base_controller="paper")
    parallel_api_test(env, num_cycles=20)

    def rollout(seed):
        obs, infos = env.reset(seed=seed)
        out = [np.stack(list(obs.values()))]
        for _ in range(20):
            obs, *_ = env.step({a: np.full(2, 0.3, np.float32) for a in env.agents})
            out.append(np.stack(list(obs.values())))
        return infos["follower_1"]["world_seed"], np.stack(out)

    w1, o1 = rollout(11)
    w2, o2 = rollout(11)
    assert w1 == w2 and w1 in TRAIN_SEEDS and np.array_equal(o1, o2)
    drawn = {env.reset()[1]["follower_1"]["world_seed"] for _ in range(3)}
    assert len(drawn) == 3 and w1 not in drawn
    _, infos = env.reset(seed=0, options={"world_seed": HELD_OUT_SEEDS.start})
    assert infos["follower_2"]["world_seed"] == HELD_OUT_SEEDS.start
    assert env.scenario.d_des == sample_world(CONFIG, HELD_OUT_SEEDS.start).d_des
    assert env.observation_space("follower_1") is env.observation_space("follower_1")
    with pytest.raises(ValueError, match="world_seed"):
        env.reset(options={"world_seed": -1})


def test_procedural_env_refuses_world_fields():
    with pytest.raises(TypeError, match="leader"):
        ProceduralFormationEnv({}, leader="circle")
    with pytest.raises(TypeError, match="unknown argument"):
        ProceduralFormationEnv({}, not_a_field=1)
    with pytest.raises(ValueError, match="set by the procedural world"):
        sample_world(CONFIG, 0, d_des=4.0)
    check_world_env({"speed": [0.3, 1.0]}, {"base_controller": "paper", "position_noise": 0.01})


# -- configuration errors ------------------------------------------------------------------------------


@pytest.mark.parametrize(("field", "value"), [
    ("n_followers", 0), ("n_followers", 2.0), ("parents", (0, 0, 5, 1)), ("harmonics", -1),
    ("episode_seconds", 0.0), ("dt", 0.5), ("speed", (0.0, 1.5)), ("speed", (1.5, 0.2)), ("speed", (0.2,)),
    ("max_curvature", -0.1), ("max_acceleration", math.inf), ("frequency", (0.0, 1.0)), ("param_spread", 1.0),
    ("damping_asymmetry", -0.1), ("disturbance_amplitude", (-1.0, 1.0)), ("disturbance_bias", ("a", 1.0)),
    ("phi_con", (0.5, 2.0)), ("bearing", (-1.6, 0.0)), ("min_kb_d", 0.0), ("min_separation", math.nan),
    ("initial_distance_error", 1.0), ("initial_bearing_error", -0.5), ("initial_heading_offset", 4.0),
])
def test_bad_config_values_name_the_field(field, value):
    with pytest.raises(ValueError, match=rf"ProceduralWorldConfig.{field}"):
        ProceduralWorldConfig(**{field: value})


@pytest.mark.parametrize(("kwargs", "names"), [
    ({"d_col": (2.5, 4.3), "d_con": (4.5, 6.0)}, "d_con"),
    ({"bearing": (-0.6, 0.6), "phi_con": (0.8, 1.2), "min_kb_phi": 0.3}, "bearing"),
])
def test_inconsistent_ranges_are_refused(kwargs, names):
    with pytest.raises(ValueError, match=names):
        ProceduralWorldConfig(**kwargs)


def test_make_world_config_from_a_yaml_section():
    config = make_world_config({"kind": "procedural", "speed": [0.3, 1.0], "parents": [0, 1, 1, 2]})
    assert config.speed == (0.3, 1.0) and config.parents == (0, 1, 1, 2)
    with pytest.raises(ValueError, match="world.kind"):
        make_world_config({"kind": "maze"})
    with pytest.raises(ValueError, match="unknown world field"):
        make_world_config({"sped": [0.3, 1.0]})
    assert world_infeasibility(sample_world(config, 0), config.min_separation) is None


def test_an_unreachable_separation_fails_loudly():
    with pytest.raises(ValueError, match="min_separation"):
        sample_world_kwargs(replace(CONFIG, min_separation=50.0), 0)


def test_statistics_script_runs(capsys):
    rows = main(["--n", "2"])
    assert len(rows) == 2 and "completed without a stop" in capsys.readouterr().out


def test_worlds_keep_two_body_radii_apart_whatever_min_separation_says():
    """Issue 21: with a star and min_separation 1.4 (below two body radii, 1.5 m), 188 of 300
    worlds were refused by ScenarioConfig and training stopped at the autoreset that met one. The
    draws keep robots max(min_separation, two body radii) apart, and a stream that finds no such
    formation is drawn again: every world is valid."""
    from nmr_env.worlds import acceptance, sample_world_kwargs, world_kwargs

    star = ProceduralWorldConfig(parents=(0, 0, 0, 0), min_separation=1.4)
    rate = acceptance(star, range(100))
    # four followers 1.5 m apart within +-0.5 rad of bearing are rare draws: some streams find none
    # in their 1000 formation draws and the world is drawn again from the next stream
    assert rate["infeasible"] == 0 and rate["first_draw"] + rate["redrawn"] == 100 and rate["first_draw"] > 70
    assert rate["reason"] is None or "desired positions 1.5 m apart" in rate["reason"]
    for seed in range(10):
        scenario = sample_world(star, seed)
        assert scenario.spec.n_followers == 4  # and valid: ScenarioConfig accepted it
    # wider robots (1.8 m): the same star is often impossible, which is measured, and refused before
    # training starts
    wide = acceptance(star, range(3), robot_radius=0.9)
    assert wide["infeasible"] == 1 and "desired positions 1.8 m apart" in wide["reason"]
    default = ProceduralWorldConfig()
    assert world_kwargs(default, 7) == sample_world_kwargs(default, 7)  # the worlds as before (min_separation 2)


def test_a_draw_the_scenario_refuses_is_drawn_again_from_the_seeds_next_stream(monkeypatch):
    from nmr_env import worlds

    real = worlds.ScenarioConfig
    refused = {tuple(map(tuple, worlds.sample_world_kwargs(CONFIG, 5, 0, 1.5)["initial_poses"]))}

    def flaky(**kwargs):
        if tuple(map(tuple, kwargs.get("initial_poses") or ())) in refused:
            raise ValueError("refused: draw 0 of world 5")
        return real(**kwargs)

    monkeypatch.setattr(worlds, "ScenarioConfig", flaky)
    assert worlds.world_kwargs(CONFIG, 5) == worlds.sample_world_kwargs(CONFIG, 5, 1, 1.5)
    assert worlds.world_kwargs(CONFIG, 5) == worlds.world_kwargs(CONFIG, 5)  # reproducible
    rate = worlds.acceptance(CONFIG, [4, 5, 6])
    assert (rate["first_draw"], rate["redrawn"], rate["infeasible"], rate["max_draws"]) == (2, 1, 0, 2)
    assert rate["reason"] == "refused: draw 0 of world 5"
    refused |= {tuple(map(tuple, worlds.sample_world_kwargs(CONFIG, 5, k, 1.5)["initial_poses"]))
                for k in range(worlds.MAX_WORLD_DRAWS)}
    with pytest.raises(ValueError, match=r"world seed 5: none of 16 draws is a valid scenario \(the last: refused"):
        worlds.sample_world(CONFIG, 5)
    assert worlds.acceptance(CONFIG, [4, 5])["infeasible"] == 1


def test_training_refuses_worlds_it_cannot_draw_before_it_starts():
    from training.worlds import check_world_env

    with pytest.raises(ValueError, match=r"world: training world 0 \(sample 1 of 64\) is infeasible: .*no formation "
                                         r"with desired positions 10\.0 m apart"):
        check_world_env({"kind": "procedural"}, {"robot_radius": 5.0, "base_controller": "computed_torque"})
    with pytest.raises(ValueError, match=r"robot_radius"):  # a bad override: its own error, at once
        check_world_env({"kind": "procedural"}, {"robot_radius": -1.0, "base_controller": "computed_torque"})
    check_world_env({"kind": "procedural", "parents": [0, 0, 0, 0], "min_separation": 1.4},
                    {"base_controller": "computed_torque"})
