"""The strongest classical baselines: ``paper_tuned`` and ``computed_torque_ff`` by name, and the
feed-forward ``h_dot`` of ``computed_torque_ff`` checked against the virtual control it differentiates."""

from __future__ import annotations

import numpy as np
import pytest

from baselines import ComputedTorqueFFController, PaperControllerConfig, make_baseline
from baselines.registry import TUNED
from nmr_env import ScenarioConfig, make_controller, simulate
from nmr_env.registry import CONTROLLERS
from nmr_env.trigger import TriggerConfig

DT = 1e-3


def test_the_names_resolve_through_the_entry_points():
    assert {"paper_tuned", "computed_torque_ff"} <= set(CONTROLLERS.names())
    tuned = make_controller("paper_tuned")
    assert tuned.name == "paper_tuned" and tuned.trigger == TriggerConfig("relative", lam=0.01, lam2=0.049)
    assert (tuned.config.Gamma, tuned.config.sigma) == (TUNED["Gamma"], TUNED["sigma"]) == (1000.0, 0.001)
    # the tuned gains replace a given config's, a keyword still wins
    assert make_controller("paper_tuned", config=PaperControllerConfig(k_d=5.0)).config.k_d == 5.0
    assert make_controller("paper_tuned", config=PaperControllerConfig(Gamma=2.0)).config.Gamma == 1000.0
    assert make_controller("paper_tuned", Gamma=10.0).config.Gamma == 10.0
    ff = make_controller("computed_torque_ff", k_v=12.0, delta=0.01)
    assert isinstance(ff, ComputedTorqueFFController) and (ff.k_v, ff.delta, ff.name) == (12.0, 0.01,
                                                                                            "computed_torque_ff")
    assert make_baseline("computed_torque_ff")[1] == TriggerConfig()  # the env's (the paper's) rule


def test_bad_parameters_name_the_field_and_value():
    with pytest.raises(ValueError, match=r"ComputedTorqueFFController.delta must be a finite number > 0, got 0.0"):
        ComputedTorqueFFController(delta=0.0)
    with pytest.raises(ValueError, match=r"ComputedTorqueFFController.k_v .* got True"):
        ComputedTorqueFFController(k_v=True)
    with pytest.raises(ValueError, match=r"ComputedTorqueFFController.k_phi .* got nan"):
        ComputedTorqueFFController(k_phi=float("nan"))
    with pytest.raises(TypeError, match=r"ComputedTorqueFFController.nominal must be a RobotParams"):
        ComputedTorqueFFController(nominal={"r": 0.15})
    with pytest.raises(ValueError, match=r"unknown computed_torque_ff parameter\(s\) \['kv'\]; known: .*'k_v'"):
        make_controller("computed_torque_ff", kv=3.0)
    with pytest.raises(ValueError, match=r"unknown PaperControllerConfig field\(s\) \['gamma'\]"):
        make_controller("paper_tuned", gamma=3.0)


@pytest.fixture(scope="module")
def ff_run():
    """4 s of the paper scenario under computed_torque_ff, and the controller."""
    controller = make_controller("computed_torque_ff")
    return controller, simulate(ScenarioConfig(episode_seconds=4.0), controller, TriggerConfig("relative"))


def _virtual_controls_and_used_rates(controller, run):
    """From the logged trajectory alone: alpha (16)-(17) of every follower, and the h_dot the
    controller's commands imply, ``mbar w - k (alpha - v) + f`` (the control law solved for h_dot)."""
    log, K = run.log, run.n_samples
    lead = run.leader[:K]  # x, y, psi, v, omega, v_dot of the leader
    v, omega, psi = log["v"], log["omega"], log["psi"]
    psi_parent = np.column_stack([lead[:, 2], psi[:, :-1]])  # the chain: parent(i) = i - 1
    v_parent = np.column_stack([lead[:, 3], v[:, :-1]])
    phi, d = log["phi"], log["d"]
    gamma = phi + psi - psi_parent
    alpha_v = (v_parent * np.cos(gamma) + controller.k_d * log["z_d"]) / np.cos(phi)
    alpha_omega = (v * np.sin(phi) - v_parent * np.sin(gamma)) / d + controller.k_phi * log["z_phi"]
    p = controller.nominal  # the drift of eq. 2 (SPEC section 1)
    f_v = (2 * p.b * p.c * omega**2 - v * (p.d11 + p.d22) - p.b * omega * (p.d11 - p.d22)) / (2 * (p.m11 + p.m12))
    f_omega = -(2 * p.c * v * omega + v * (p.d11 - p.d22) + p.b * omega * (p.d11 + p.d22)) / (2 * p.b * (p.m11 - p.m12))
    h1_dot = p.m1bar * log["w_v"] - controller.k_v * (alpha_v - v) + f_v
    h2_dot = p.m2bar * log["w_omega"] - controller.k_omega * (alpha_omega - omega) + f_omega
    return (alpha_v, h1_dot), (alpha_omega, h2_dot)


def _filter_rate(alpha, delta):
    """(10)-(11) solved sample by sample, independently of baselines.filters: h_dot = (alpha - h) / delta."""
    h = np.empty_like(alpha)
    h[0] = alpha[0]
    decay = np.exp(-DT / delta)
    for k in range(len(alpha) - 1):
        h[k + 1] = alpha[k] + (h[k] - alpha[k]) * decay
    return (alpha - h) / delta


def test_the_feed_forward_is_the_filter_rate_of_the_virtual_control(ff_run):
    controller, run = ff_run
    assert run.status == 0 and run.n_samples == 4000
    for alpha, used in _virtual_controls_and_used_rates(controller, run):
        expected = _filter_rate(alpha, controller.delta)
        assert np.abs(used - expected).max() <= 1e-9 * np.abs(expected).max()
        assert np.abs(expected).max() > 1.0  # the feed-forward is not trivially zero


def test_the_feed_forward_is_the_derivative_of_the_virtual_control_lagged_by_delta(ff_run):
    # h_dot = s / (1 + delta s) alpha: the derivative of alpha, delayed by about delta. Against a
    # finite difference of alpha along the trajectory, the delay that fits best is delta (20 ms)
    # and the fit there is within a few percent; measured: v 24 ms, 4.2%; omega 25 ms, 0.4%
    # (at no delay 14% and 22%). omega's is noisier at no delay: alpha_omega contains v, whose
    # derivative jumps at every tau_v event; the filter smooths what the difference keeps.
    controller, run = ff_run
    t = np.arange(run.n_samples) * DT
    after = np.nonzero(t >= 0.2)[0]  # past the start from rest, where alpha_ddot is largest
    for alpha, used in _virtual_controls_and_used_rates(controller, run):
        derivative = np.gradient(alpha, DT, axis=0)
        scale = np.sqrt(np.mean(derivative[after] ** 2))
        assert scale > 0.5  # the virtual controls move [m/s^2], [rad/s^2]
        misfit = np.array([np.sqrt(np.mean((used[after] - derivative[after - lag]) ** 2)) / scale
                           for lag in range(60)])
        best = int(np.argmin(misfit))
        assert 15 <= best <= 30, (best, misfit[best])
        assert misfit[best] < 0.08
        assert misfit[0] < 0.3


def test_the_feed_forward_removes_the_steady_lag_of_computed_torque():
    # computed torque without h_dot lags alpha by alpha_dot / k_v; with it the lag is of order
    # delta alpha_ddot / k_v. On the paper scenario after 2 s: RMS z_d 0.0058 vs 0.00033 m measured.
    # (The first second is another matter: from rest the ff loop is the designed cascade,
    # z_d ~ exp(-k_d t), slower than the lagging loop's s^2 + k_v s + k_v k_d; see the docstring
    # of baselines.computed_torque_ff.)
    scenario = ScenarioConfig()
    steady = {}
    for name in ("computed_torque", "computed_torque_ff"):
        controller, trigger = make_baseline(name)
        run = simulate(scenario, controller, trigger)
        assert run.status == 0
        z = run.log["z_d"][run.t >= 2.0]
        steady[name] = float(np.sqrt(np.mean(z**2)))
    assert steady["computed_torque_ff"] < steady["computed_torque"] / 5, steady


def test_paper_tuned_reaches_the_adaptation_study_error():
    # docs/paper_deviations.md 4.4: Gamma 1000, sigma 0.001 gives RMS z_d 0.0217 m (the paper's 0.0734)
    controller, trigger = make_baseline("paper_tuned")
    run = simulate(ScenarioConfig(), controller, trigger)
    assert run.status == 0 and run.team["violations"] == 0
    assert run.team["rms_zd"] == pytest.approx(0.0217, abs=5e-4)
