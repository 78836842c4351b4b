"""Sensing noise (nmr_env.sensing) and heterogeneous teams: per-follower plants and torque limits."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nmr_env import dynamics
from nmr_env.dynamics import RobotParams
from nmr_env.env import FormationEnv
from nmr_env.named_scenarios import scenario
from nmr_env.registry import make_controller
from nmr_env.scenario import ScenarioConfig, simulate

NOISE = {"noise_d": 0.05, "noise_phi": 0.02, "noise_v": 0.03, "noise_omega": 0.04}


def _rows(env, n, names):
    out = {r: [] for r in names}
    for _ in range(n):
        env.step({a: np.zeros(2) for a in env.possible_agents})
        for r in names:
            out[r].append(env.engine.view(r)[0].copy())
    return {r: np.array(v) for r, v in out.items()}


def test_noise_has_the_configured_spread_and_the_truth_is_kept_apart():
    env = FormationEnv(sensing=NOISE, decimation=1, episode_seconds=3.0, base_controller="computed_torque")
    env.reset(seed=1)
    got = _rows(env, 2500, ("d", "d_true", "phi", "phi_true", "z_d", "z_d_true", "v", "omega"))
    n = got["d"].size
    for name, sigma in (("d", NOISE["noise_d"]), ("phi", NOISE["noise_phi"])):
        err = (got[name] - got[f"{name}_true"]).ravel()
        assert abs(err.mean()) < 4 * sigma / math.sqrt(n)
        assert abs(err.std() / sigma - 1) < 4 / math.sqrt(2 * n)
        assert abs(np.corrcoef(err[:-1], err[1:])[0, 1]) < 4 / math.sqrt(n)  # white: fresh every sample
    np.testing.assert_allclose(got["z_d"] - got["z_d_true"], got["d"] - got["d_true"], atol=1e-12)
    # own speeds: noisy against the wheel speeds' v = r (w1 + w2) / 2
    w = env.engine.states[0]
    assert got["v"].std() > 0 and np.isfinite(w).all()


def test_quantised_range_and_bearing_are_multiples_of_the_step():
    env = FormationEnv(sensing={"quant_d": 0.05, "quant_phi": 0.01}, decimation=1, episode_seconds=0.5)
    env.reset(seed=0)
    got = _rows(env, 200, ("d", "phi", "d_true"))
    np.testing.assert_allclose(got["d"] / 0.05, np.round(got["d"] / 0.05), atol=1e-9)
    np.testing.assert_allclose(got["phi"] / 0.01, np.round(got["phi"] / 0.01), atol=1e-9)
    assert np.abs(got["d"] - got["d_true"]).max() <= 0.025 + 1e-12


def test_metrics_score_the_true_errors_and_the_expert_sees_the_noisy_ones():
    """Without an expert the plant does not depend on what is sensed: the metrics of a noisy run equal
    those of an exact one, while its observations differ. With the expert, the noise moves the robots."""
    open_loop = dict(base_controller=None, residual_limit=(2.0, 2.0), episode_seconds=1.0)
    act = {f"follower_{i}": np.array([0.3, 0.1 * i]) for i in range(1, 5)}

    def run(**kw):
        env = FormationEnv(**open_loop, **kw)
        obs, _ = env.reset(seed=4)
        for _ in range(50):
            obs, _, _, _, info = env.step(act)
        return obs, info["follower_2"]["episode_metrics"]

    exact_obs, exact = run()
    noisy_obs, noisy = run(sensing=NOISE)
    for key in ("rms_zd", "rms_zphi", "max_zd_ratio", "iae_zd", "final_zd", "energy"):
        assert noisy[key] == exact[key], key
    assert not np.array_equal(exact_obs["follower_1"], noisy_obs["follower_1"])
    s = ScenarioConfig(episode_seconds=2.0)
    ideal = simulate(s, make_controller("paper"), seed=0)
    noisy_run = simulate(ScenarioConfig(episode_seconds=2.0, sensing=NOISE), make_controller("paper"), seed=0)
    assert not np.array_equal(ideal.log["x"], noisy_run.log["x"])


@pytest.mark.parametrize(
    ("sensing", "match"),
    [
        ({"noise_d": float("nan")}, r"sensing\.noise_d must be a finite number >= 0, got nan"),
        ({"noise_phi": -0.1}, r"sensing\.noise_phi must be a finite number >= 0, got -0\.1"),
        ({"quant_d": math.inf}, r"sensing\.quant_d"),
        # issue 21: a subnormal step made d / q infinite, and every episode a divergence
        ({"quant_d": 1e-320}, r"sensing\.quant_d must be 0 \(not quantised\) or a step >= 1e-12 \[m\] .*, got 1e-320"),
        ({"quant_phi": 1e-13}, r"sensing\.quant_phi must be 0 \(not quantised\) or a step >= 1e-12 \[rad\]"),
        ({"noise": 0.1}, r"unknown sensing field\(s\) \['noise'\]"),
        ({"noise_v": "0.1"}, r"sensing\.noise_v must be a finite number >= 0, got '0\.1' \(str\)"),
    ],
)
def test_bad_sensing_input_names_the_field(sensing, match):
    with pytest.raises(ValueError, match=match):
        ScenarioConfig(sensing=sensing)


HEAVY = RobotParams(m_c=60.0, I_c=31.25)
LIGHT = RobotParams(m_c=18.0, I_c=9.375, d11=4.0, d22=6.0)  # also asymmetric wheel damping


def test_heterogeneous_plants_integrate_their_own_parameters():
    plants = [HEAVY, RobotParams(), LIGHT, {"r": 0.2}]
    limits = (3.0, math.inf, math.inf, 1.5)
    env = FormationEnv(plants=plants, tau_max=limits, base_controller=None, residual_limit=(8.0, 4.0), decimation=1,
                       episode_seconds=0.2)
    env.reset(seed=0)
    rows = np.stack([RobotParams(r=0.2).as_array() if isinstance(p, dict) else p.as_array() for p in plants])
    np.testing.assert_array_equal(env.engine.plant[0], rows)
    act = np.array([[0.9, 0.4], [0.9, 0.4], [0.9, 0.4], [0.9, -0.4]])
    state = env.engine.states[0].copy()
    for _ in range(100):
        env.step({f"follower_{i + 1}": act[i] for i in range(4)})
        for i in range(4):
            state[i] = dynamics.step(state[i:i + 1], act[i] * (8.0, 4.0), rows[i:i + 1], tau_max=limits[i])[0]
        np.testing.assert_allclose(env.engine.states[0], state, rtol=1e-12, atol=1e-12)
    v = env.engine.view("v")[0]
    assert v[0] < v[1] < v[2]  # the same torque moves the heavy robot least, the light one most


def test_per_follower_torque_limits_saturate_each_robot():
    env = FormationEnv(tau_max=(0.5, 100.0, 100.0, 100.0), episode_seconds=0.5)
    env.reset(seed=0)
    for _ in range(20):
        _, _, _, _, info = env.step({a: np.ones(2) for a in env.possible_agents})
    tau1 = 0.5 * (info["follower_1"]["tau_v"] + info["follower_1"]["tau_omega"])
    assert abs(tau1) > 0.5  # the command: saturation acts on the wheels, after the trigger
    assert env.engine.view("tau_max")[0].tolist() == [0.5, 100.0, 100.0, 100.0]


def test_mixed_fleet_is_one_heavy_and_one_light_robot_and_the_expert_knows_only_the_nominal():
    s = scenario("mixed_fleet")
    masses = [p.m_c for p in s.plants]
    assert masses == [30.0, 60.0, 18.0, 30.0]
    assert [p.I_c for p in s.plants] == [15.625, 31.25, 9.375, 15.625]
    assert s.plant == RobotParams()  # the nominal model, what the expert is built from
    env = FormationEnv(scenario="mixed_fleet")
    env.reset(seed=0)
    rows = np.stack([p.as_array() for p in s.plants])  # (r, b, m11, m12, c, d11, d22)
    np.testing.assert_array_equal(env.engine.plant[0], rows)
    spread = FormationEnv(scenario="mixed_fleet", param_spread=0.1)
    spread.reset(seed=0)
    m11 = spread.engine.plant[0, :, 2]
    assert not np.array_equal(spread.engine.plant[0], rows)  # the spread applies on top ...
    assert m11[1] > max(m11[0], m11[3]) > min(m11[0], m11[3]) > m11[2]  # ... of each robot's own plant


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"plants": [RobotParams()] * 3}, r"plants must be a list of one RobotParams per follower \(4\), got 3"),
        ({"plants": RobotParams()}, r"plants must be a list of one RobotParams per follower \(4\), got RobotParams"),
        ({"plants": [{}, {}, {}, {"m_c": -1.0}]}, r"RobotParams\.m_c must be > 0, got -1\.0"),
        ({"plants": [{}, {}, {}, {"mass": 1.0}]}, r"unknown plants\[3\] field\(s\) \['mass'\]"),
        ({"tau_max": (1.0, 2.0)}, r"tau_max must be a number or one per follower \(4\), got 2"),
        ({"tau_max": (1.0, -2.0, 1.0, 1.0)}, r"tau_max\[1\] must be a number > 0"),
    ],
)
def test_bad_fleet_input_names_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FormationEnv(**kwargs)


def _run_expert(expert, seconds=3.0):
    from nmr_env.scenario import simulate as _simulate

    return _simulate(ScenarioConfig(episode_seconds=seconds), expert, seed=0)


@pytest.mark.parametrize("kind", ["paper", "computed_torque"])
def test_per_follower_gains_act_on_their_follower_only(kind):
    """A follower's own gains change its command and, through the chain, its children's; followers
    before it are untouched; all followers at one gain equal the shared gain."""
    from baselines.config import PaperControllerConfig
    from baselines.paper_controller import PaperController
    from nmr_env.controller import ComputedTorqueController

    gain, value = ("c_v", 40.0) if kind == "paper" else ("k_v", 40.0)

    def make(per_follower=None, **shared):
        if kind == "paper":
            return PaperController(PaperControllerConfig(**shared), per_follower=per_follower)
        return ComputedTorqueController(per_follower=per_follower, **shared)

    base = _run_expert(make())
    third = _run_expert(make([{}, {}, {gain: value}, {}]))
    x0, x1 = base.log["x"], third.log["x"]
    np.testing.assert_array_equal(x1[:, :2], x0[:, :2])  # followers 1, 2 do not see follower 3's gains
    assert not np.array_equal(x1[:, 2], x0[:, 2]) and not np.array_equal(x1[:, 3], x0[:, 3])
    every = _run_expert(make([{gain: value}] * 4))
    shared = _run_expert(make(**{gain: value}))
    np.testing.assert_allclose(every.log["x"], shared.log["x"], rtol=0, atol=1e-9)
    assert every.team["rms_zd"] == pytest.approx(shared.team["rms_zd"], rel=1e-9)


def test_bad_per_follower_gains_name_the_field():
    from baselines.paper_controller import PaperController
    from nmr_env.controller import ComputedTorqueController
    from nmr_env.env import FormationEnv as Env

    with pytest.raises(ValueError, match=r"PaperController\.per_follower\[1\]: unknown gain\(s\) \['sigma'\]"):
        PaperController(per_follower=[{}, {"sigma": 2.0}])
    with pytest.raises(ValueError, match=r"ComputedTorqueController\.per_follower\[0\]\['k_v'\] must be a finite "
                                         r"number > 0, got -1"):
        ComputedTorqueController(per_follower=[{"k_v": -1}])
    with pytest.raises(ValueError, match=r"PaperController\.per_follower has 2 entries; the team has 4 followers"):
        Env(base_controller=PaperController(per_follower=[{}, {}]))


def test_the_finest_quantisation_step_runs_the_sense_stage_finite_and_close():
    """Issue 21: a step of 1e-320 divided ranges into inf and the episode diverged at its first
    sample; at the finest step allowed the sense stage rounds every range and bearing to a whole
    step (x / q stays below 2^52), so the episode runs as the unquantised one does, to within the
    steps' effect on the closed loop."""
    from baselines import make_baseline
    from nmr_env.scenario import simulate as _simulate
    from nmr_env.sensing import MIN_QUANT

    with pytest.raises(ValueError, match=r"sensing\.quant_d"):
        ScenarioConfig(sensing={"quant_d": MIN_QUANT / 10})
    fine = {"quant_d": MIN_QUANT, "quant_phi": MIN_QUANT}
    runs = [_simulate(ScenarioConfig(episode_seconds=1.0, sensing=s), *make_baseline("paper"), seed=0)
            for s in (fine, {})]
    assert runs[0].status == runs[1].status and runs[0].team["violations"] == 0
    assert np.all(np.isfinite(runs[0].log["x"]))
    np.testing.assert_allclose(runs[0].log["x"], runs[1].log["x"], rtol=0, atol=1e-6)
