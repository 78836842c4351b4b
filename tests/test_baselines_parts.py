"""Unit tests of the paper controller's parts: fuzzy basis and adaptive law, command filter,
backstepping controls and event-triggered law, configuration, and the composed kernel."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from baselines import BASELINES, PaperController, PaperControllerConfig, evaluate, make_baseline
from baselines.backstepping import et_command, rho_omega, rho_v, robust_gain
from baselines.filters import filter_step
from baselines.fuzzy import (
    FACTORED_MAX,
    SIGMA_CORRECTED,
    SIGMA_PAPER_PRINTED,
    adaptive_step,
    basis,
    fuzzy_basis,
    fuzzy_basis_into,
    fuzzy_estimate,
    memberships,
)
from baselines.paper_controller import PARAM_NAMES, STATE_SIZE
from nmr_env import controller as ctl
from nmr_env.controller import ComputedTorqueController, Controller
from nmr_env.dynamics import RobotParams
from nmr_env.trigger import TriggerConfig

ROOT = Path(__file__).resolve().parents[1]
NOMINAL = RobotParams()


# ---------------------------------------------------------------------------
# Fuzzy basis (Section 4) and adaptive law (36)-(37).
# ---------------------------------------------------------------------------


def test_memberships_at_known_points():
    # kappa = 0: the outer sigmoids sit 3 units from their centres, 1/(1 + e^7.5).
    outer = 1.0 / (1.0 + math.exp(7.5))
    np.testing.assert_allclose(
        memberships(0.0), [outer, math.exp(-2.0), 1.0, math.exp(-2.0), outer], rtol=1e-14
    )
    # kappa = -3: centre of the left sigmoid (0.5) and one unit from the mu2 centre.
    np.testing.assert_allclose(
        memberships(-3.0),
        [0.5, math.exp(-0.5), math.exp(-4.5), math.exp(-12.5), 1.0 / (1.0 + math.exp(15.0))],
        rtol=1e-14,
    )
    # kappa = 2: peak of mu4 (the factored form is exact to a few ulp, not bit for bit).
    m = memberships(2.0)
    assert m[3] == pytest.approx(1.0, rel=4e-16)
    assert m[2] == pytest.approx(math.exp(-2.0), rel=1e-14)
    assert m[4] == pytest.approx(1.0 / (1.0 + math.exp(2.5)), rel=1e-14)


def _definition(k):
    """Section 4's grades written out directly: five exponentials."""
    return np.array([1 / (1 + np.exp(2.5 * (3 + k))), np.exp(-(k + 2) ** 2 / 2), np.exp(-k**2 / 2),
                     np.exp(-(k - 2) ** 2 / 2), 1 / (1 + np.exp(-2.5 * (k - 3)))])


def test_factored_memberships_match_the_definitions_to_a_few_ulp():
    # The kernel combines three exponentials instead of five; on both sides of FACTORED_MAX
    # (where it switches to the definitions) it must agree with them.
    k = np.concatenate([np.linspace(-25.0, 25.0, 20001), [-FACTORED_MAX, FACTORED_MAX, 0.0, 2.0, -2.0]])
    with np.errstate(over="ignore"):
        expected = _definition(k)
    got = np.array([memberships(x) for x in k]).T
    # exp(-a) is only as exact as its argument a: both forms carry a relative error of about
    # |a| ulp, so the bound scales with each grade's exponent.
    a = np.abs([2.5 * (3 + k), (k + 2) ** 2 / 2, k**2 / 2, (k - 2) ** 2 / 2, 2.5 * (k - 3)])
    bound = 8 * np.finfo(float).eps * (1.0 + a) * expected + 1e-300
    assert np.all(np.abs(got - expected) <= bound)


def test_basis_is_a_partition_of_unity_over_a_grid():
    k = np.linspace(-50.0, 50.0, 4001)
    phi = basis(k)
    assert phi.shape == (k.size, 5)
    assert np.all(phi >= 0.0)
    np.testing.assert_allclose(phi.sum(axis=1), 1.0, rtol=0, atol=1e-14)


def test_basis_is_mirror_symmetric():
    # mu1(-k) = mu5(k) and mu2(-k) = mu4(k): the rule base is symmetric about 0.
    k = np.linspace(-6.0, 6.0, 241)
    np.testing.assert_allclose(basis(-k), basis(k)[:, ::-1], rtol=1e-13, atol=1e-15)


def test_basis_saturates_without_overflow_far_outside_the_universe():
    np.testing.assert_allclose(basis(-1e4), [1.0, 0.0, 0.0, 0.0, 0.0], atol=1e-300)
    np.testing.assert_allclose(basis(1e4), [0.0, 0.0, 0.0, 0.0, 1.0], atol=1e-300)


def test_basis_normalises_the_memberships_and_the_wrappers_agree():
    for kappa in (-3.7, -0.4, 0.0, 1.3, 2.9):
        m = np.array(memberships(kappa))
        expected = m / m.sum()
        np.testing.assert_allclose(fuzzy_basis(kappa), expected, rtol=1e-14)
        out = np.full(5, np.nan)
        fuzzy_basis_into(kappa, out)
        np.testing.assert_allclose(out, expected, rtol=1e-14)
        np.testing.assert_allclose(basis(kappa), expected, rtol=1e-14)
    assert basis(np.zeros((3, 2))).shape == (3, 2, 5)


def test_fuzzy_estimate_is_the_weighted_sum():
    g = np.array([1.0, -2.0, 3.0, 0.5, 4.0])
    phi = fuzzy_basis(0.7)
    assert fuzzy_estimate(g, phi) == pytest.approx(float(np.dot(g, phi)), rel=1e-14)


def test_adaptive_step_matches_hand_computation():
    g = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    phi = (0.1, 0.2, 0.3, 0.25, 0.15)
    z, gain, sigma, dt = 0.5, 2.0, 1.0, 0.01
    # G + dt Gamma (z phi - sigma G) = G + 0.02 (0.5 phi - G)
    expected = np.array([1.0, 2.0, 3.0, 4.0, 5.0]) * 0.98 + 0.01 * np.array(phi)
    corrected = g.copy()
    adaptive_step(corrected, phi, z, gain, sigma, SIGMA_CORRECTED, dt)
    np.testing.assert_allclose(corrected, expected, rtol=1e-14)
    printed = g.copy()
    adaptive_step(printed, phi, z, gain, sigma, SIGMA_PAPER_PRINTED, dt)
    np.testing.assert_allclose(printed, g * 1.02 + 0.01 * np.array(phi), rtol=1e-14)


def test_printed_adaptive_law_grows_where_the_corrected_one_decays():
    # With the velocity error at zero the weights follow G_dot = -+ sigma G: the printed sign
    # is an unstable linear ODE, the reason for SPEC's [fix].
    phi = fuzzy_basis(0.0)
    corrected = np.ones(5)
    printed = np.ones(5)
    for _ in range(2000):  # 2 s at 1 kHz
        adaptive_step(corrected, phi, 0.0, 1.0, 1.0, SIGMA_CORRECTED, 1e-3)
        adaptive_step(printed, phi, 0.0, 1.0, 1.0, SIGMA_PAPER_PRINTED, 1e-3)
    np.testing.assert_allclose(corrected, (1.0 - 1e-3) ** 2000, rtol=1e-12)
    np.testing.assert_allclose(printed, (1.0 + 1e-3) ** 2000, rtol=1e-12)
    assert corrected[0] < 0.14 and printed[0] > 7.3


# ---------------------------------------------------------------------------
# Command filter (10)-(11).
# ---------------------------------------------------------------------------


def test_filter_step_response_is_the_analytic_exponential():
    delta, dt, alpha = 0.02, 1e-3, 1.5
    h = 0.0
    for k in range(200):
        expected = alpha * (1.0 - math.exp(-k * dt / delta))
        assert h == pytest.approx(expected, rel=1e-12, abs=1e-15)
        h_next, h_dot = filter_step(h, alpha, delta, dt)
        assert h_dot == pytest.approx((alpha - expected) / delta, rel=1e-11, abs=1e-12)
        h = h_next
    assert h == pytest.approx(alpha * (1.0 - math.exp(-10.0)), rel=1e-12)


def test_filter_started_at_alpha_stays_at_rest():
    h_next, h_dot = filter_step(-2.25, -2.25, 0.02, 1e-3)
    assert (h_next, h_dot) == (-2.25, 0.0)


def test_filter_step_is_stable_for_steps_longer_than_delta():
    # Forward Euler would oscillate/diverge for dt > 2 delta; the exact step lands on alpha.
    h_next, _ = filter_step(0.0, 1.0, 0.02, 1.0)
    assert 0.0 < h_next <= 1.0 and h_next == pytest.approx(1.0, abs=1e-20)


# ---------------------------------------------------------------------------
# Controls (30)-(31) and the event-triggered law (32)-(33).
# ---------------------------------------------------------------------------


def test_robust_gain_value():
    # (0.20548 * 0.05 / 0.99)^2
    assert robust_gain(NOMINAL.m1bar, 0.05, 0.01) == pytest.approx(1.07698e-4, rel=1e-4)
    assert robust_gain(2.0, 0.3, 0.5) == pytest.approx(1.44, rel=1e-14)


def test_barrier_terms_of_the_controls():
    # Everything but the BLF term is zero: rho_v = cos(phi) z_d / (kb^2 - z_d^2) / m1bar.
    # z_d = 0.5, kb = 1, phi = pi/3: 0.5 * 0.5 / 0.75 = 1/3.
    r = rho_v(0.0, 0.0, 0.0, 0.5, math.cos(math.pi / 3), 1.0, 20.0, 0.0, 0.5, True)
    assert r == pytest.approx((1.0 / 3.0) / 0.5, rel=1e-14)
    assert rho_v(0.0, 0.0, 0.0, 0.5, math.cos(math.pi / 3), 1.0, 20.0, 0.0, 0.5, False) == 0.0
    # z_phi = -0.5, kb = 1: -0.5 / 0.75 = -2/3.
    r = rho_omega(0.0, 0.0, 0.0, -0.5, 1.0, 20.0, 0.0, 0.25, True)
    assert r == pytest.approx((-2.0 / 3.0) / 0.25, rel=1e-14)
    assert rho_omega(0.0, 0.0, 0.0, -0.5, 1.0, 20.0, 0.0, 0.25, False) == 0.0
    # The term grows without bound as the error approaches the barrier.
    assert rho_omega(0.0, 0.0, 0.0, 0.999, 1.0, 20.0, 0.0, 1.0, True) > 499.0


def test_rho_at_a_hand_computed_point():
    # -(20 + 0.5 + 0.01) * 0.1 - 0.2 + 0.3 = -1.951; / 0.5 = -3.902 (no barrier: z_d = 0).
    assert rho_v(0.1, 0.2, 0.3, 0.0, math.cos(0.4), 1.0, 20.0, 0.01, 0.5, True) == pytest.approx(-3.902)
    assert rho_omega(0.1, 0.2, 0.3, 0.0, 1.0, 20.0, 0.01, 0.5, True) == pytest.approx(-3.902)


def test_et_command_at_hand_computed_points():
    lam, lambar, eps = 0.01, 0.05, 0.9
    # rho = -3.902, z = 0.1: tanh(-0.43356) = -0.40831, tanh(0.005556) = 0.0055555
    w = et_command(-3.902, 0.1, lam, lambar, eps)
    expected = -1.01 * (-3.902 * math.tanh(-0.3902 / 0.9) + 0.05 * math.tanh(0.005 / 0.9))
    assert w == pytest.approx(expected, rel=1e-14)
    assert w == pytest.approx(-1.6094, abs=1e-4)
    # |z rho| >> eps: w -> -(1 + lambda)(|rho| + lambar) sign(z).
    assert et_command(300.0, -2.0, lam, lambar, eps) == pytest.approx(
        1.01 * (300.0 + 0.05 * math.tanh(0.1 / 0.9)), rel=1e-12
    )
    assert et_command(123.0, 0.0, lam, lambar, eps) == 0.0


def test_et_command_opposes_the_velocity_error_and_is_odd_in_it():
    rng = np.random.default_rng(0)
    for rho, z in rng.normal(scale=[50.0, 1.0], size=(500, 2)):
        w = et_command(rho, z, 0.01, 0.05, 0.9)
        assert w * z <= 0.0
        assert et_command(rho, -z, 0.01, 0.05, 0.9) == -w
        assert et_command(-rho, z, 0.01, 0.05, 0.9) == w


# ---------------------------------------------------------------------------
# Configuration.
# ---------------------------------------------------------------------------


def test_config_defaults_are_the_paper_and_spec_values():
    c = PaperControllerConfig()
    assert (c.k_d, c.k_phi, c.c_v, c.c_omega) == (9.0, 9.0, 20.0, 20.0)
    assert (c.sigma, c.Gamma, c.delta) == (1.0, 1.0, 0.02)
    assert (c.lam, c.lambar, c.eps, c.lam2) == (0.01, 0.05, 0.9, 0.049)
    assert c.nominal == RobotParams() and c.use_barrier and c.adaptive_law == "corrected"
    assert c.trigger() == TriggerConfig(mode="relative", lam=0.01, lam2=0.049)
    assert c.trigger("every_sample").mode == "every_sample"
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.k_d = 1.0


def test_config_rejects_lambar_below_the_trigger_bound_naming_both_values():
    with pytest.raises(ValueError, match=r"lambar=0\.04 .*lam2=0\.049"):
        PaperControllerConfig(lambar=0.04)
    with pytest.raises(ValueError, match=r"lambar=0\.05 .*lam2=0\.05"):
        PaperControllerConfig(lam2=0.05)
    # The SPEC default lambda2 = 0.049 is admissible; 0.0495 (= 0.05 * 0.99) is the limit.
    PaperControllerConfig(lam2=0.0495)


@pytest.mark.parametrize(
    ("field", "value"),
    [("k_d", 0.0), ("c_omega", -1.0), ("sigma", math.nan), ("delta", 0.0), ("eps", math.inf),
     ("Gamma", -0.1), ("lam2", 0.0), ("k_phi", "9"), ("c_v", True)],
)
def test_config_rejects_bad_constants_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        PaperControllerConfig(**{field: value})


def test_config_rejects_bad_lambda_law_and_flags():
    with pytest.raises(ValueError, match=r"lam must lie in \[0, 1\), got 1.0"):
        PaperControllerConfig(lam=1.0)
    with pytest.raises(ValueError, match="adaptive_law"):
        PaperControllerConfig(adaptive_law="plus_sigma")
    with pytest.raises(ValueError, match="use_barrier"):
        PaperControllerConfig(use_barrier=1)
    with pytest.raises(ValueError, match="nominal"):
        PaperControllerConfig(nominal={"b": 0.75})


def test_config_from_dict_builds_nominal_and_rejects_unknown_keys():
    c = PaperControllerConfig.from_dict({"c_v": 10.0, "nominal": {"m_c": 36.0}})
    assert c.c_v == 10.0 and c.nominal == RobotParams(m_c=36.0)
    with pytest.raises(ValueError, match=r"unknown PaperControllerConfig key\(s\) \['cv'\]"):
        PaperControllerConfig.from_dict({"cv": 10.0})
    with pytest.raises(ValueError, match=r"unknown RobotParams key\(s\) \['mass'\]"):
        PaperControllerConfig.from_dict({"nominal": {"mass": 36.0}})


# ---------------------------------------------------------------------------
# The composed kernel against an independent numpy re-derivation of SPEC section 4.
# ---------------------------------------------------------------------------


def _meas(d, phi, gamma, v, omega, v_j, first, dt=1e-3, d_des=4.0, phi_des=0.0, kb=(1.0, 1.0)):
    m = np.zeros(ctl.MEAS_SIZE)
    m[ctl.MEAS.time], m[ctl.MEAS.dt] = 0.0, dt
    m[ctl.MEAS.d], m[ctl.MEAS.phi], m[ctl.MEAS.gamma] = d, phi, gamma
    m[ctl.MEAS.cos_phi], m[ctl.MEAS.sin_phi] = math.cos(phi), math.sin(phi)
    m[ctl.MEAS.cos_gamma], m[ctl.MEAS.sin_gamma] = math.cos(gamma), math.sin(gamma)
    m[ctl.MEAS.v], m[ctl.MEAS.omega], m[ctl.MEAS.v_j], m[ctl.MEAS.omega_j] = v, omega, v_j, 0.0
    m[ctl.MEAS.z_d], m[ctl.MEAS.z_phi] = d - d_des, phi - phi_des
    m[ctl.MEAS.kb_d], m[ctl.MEAS.kb_phi] = kb
    m[ctl.MEAS.first] = float(first)
    return m


def _reference(meas, h, G1, G2, cfg):
    """SPEC section 4 written out again with numpy: returns w, next (h, G1, G2)."""
    d, phi, gamma = meas[ctl.MEAS.d], meas[ctl.MEAS.phi], meas[ctl.MEAS.gamma]
    v, omega, v_j = meas[ctl.MEAS.v], meas[ctl.MEAS.omega], meas[ctl.MEAS.v_j]
    z_d, z_phi, kb_d, kb_phi = meas[ctl.MEAS.z_d], meas[ctl.MEAS.z_phi], meas[ctl.MEAS.kb_d], meas[ctl.MEAS.kb_phi]
    dt = meas[ctl.MEAS.dt]
    alpha = np.array([
        (v_j * np.cos(gamma) + cfg.k_d * z_d) / np.cos(phi),
        (v * np.sin(phi) - v_j * np.sin(gamma)) / d + cfg.k_phi * z_phi,
    ])
    if meas[ctl.MEAS.first]:
        h, G1, G2 = alpha.copy(), np.zeros(5), np.zeros(5)
    h_dot = (alpha - h) / cfg.delta
    z = np.array([v, omega]) - h

    def mu(k):
        m = np.array([
            1 / (1 + np.exp(5 * (3 + k) / 2)), np.exp(-(2 + k) ** 2 / 2), np.exp(-k**2 / 2),
            np.exp(-(k - 2) ** 2 / 2), 1 / (1 + np.exp(-5 * (k - 3) / 2)),
        ])
        return m / m.sum()

    phi1, phi2 = mu(v), mu(omega)
    mbar = np.array([cfg.nominal.m1bar, cfg.nominal.m2bar])
    q = (mbar * cfg.lambar / (1 - cfg.lam)) ** 2
    blf = np.array([np.cos(phi) * z_d / (kb_d**2 - z_d**2), z_phi / (kb_phi**2 - z_phi**2)])
    blf = blf if cfg.use_barrier else np.zeros(2)
    c = np.array([cfg.c_v, cfg.c_omega])
    rho = (-(c + 0.5 + q) * z - np.array([G1 @ phi1, G2 @ phi2]) + h_dot + blf) / mbar
    w = -(1 + cfg.lam) * (rho * np.tanh(z * rho / cfg.eps)
                          + cfg.lambar * np.tanh(z * cfg.lambar / cfg.eps))
    s = -1.0 if cfg.adaptive_law == "corrected" else 1.0
    h_next = alpha + (h - alpha) * np.exp(-dt / cfg.delta)
    G1_next = G1 + dt * cfg.Gamma * (z[0] * phi1 + s * cfg.sigma * G1)
    G2_next = G2 + dt * cfg.Gamma * (z[1] * phi2 + s * cfg.sigma * G2)
    return w, h_next, G1_next, G2_next, alpha


def test_paper_controller_satisfies_the_protocol():
    c = PaperController()
    assert isinstance(c, Controller)
    assert c.name == "paper" and c.state_size == STATE_SIZE == 16
    p = c.params
    assert p.dtype == np.float64 and p.flags.c_contiguous and p.shape == (len(PARAM_NAMES),)
    named = dict(zip(PARAM_NAMES, p, strict=True))
    assert named["m1bar"] == NOMINAL.m1bar and named["m2bar"] == NOMINAL.m2bar
    assert named["use_barrier"] == 1.0 and named["sigma_sign"] == -1.0
    with pytest.raises(ValueError, match="PaperControllerConfig"):
        PaperController(config={"k_d": 9.0})


def test_first_sample_sets_h_to_alpha_and_clears_the_weights():
    cfg = PaperControllerConfig()
    c = PaperController(cfg)
    # Paper scenario, follower 1 at t = 0: at rest 3.6 m behind the leader, heading pi/9.
    phi0 = math.pi / 4 - math.pi / 9
    m = _meas(3.6, phi0, 0.0, 0.0, 0.0, math.sqrt(2.0), first=True)
    state = np.full((1, STATE_SIZE), 7.0)  # garbage: the first-sample flag must override it ...
    state[0, 12:] = 0.0  # ... except the gain offsets, which are configuration (PaperController.initial_state)
    w = evaluate(c, m[None], state)[0]
    w_ref, h_next, G1, G2, alpha = _reference(m, None, None, None, cfg)
    # h(0) = alpha(0) and the exact step leaves it there; h_dot(0) = 0.
    np.testing.assert_array_equal(state[0, :2], alpha)
    np.testing.assert_allclose(state[0, 2:7], G1, rtol=1e-13, atol=1e-300)
    np.testing.assert_allclose(state[0, 7:12], G2, rtol=1e-13, atol=1e-300)
    np.testing.assert_allclose(w, w_ref, rtol=1e-13)
    # Hand check of the magnitudes: alpha_v = (sqrt 2 - 9 * 0.4) / cos(phi0) ~ -2.41 m/s, so
    # z_v = +2.41 and |z rho| >> eps: w_v ~ -(1.01) |rho_v| ~ -245 N m.
    assert alpha[0] == pytest.approx((math.sqrt(2.0) - 3.6) / math.cos(phi0), rel=1e-14)
    assert w[0] == pytest.approx(-245.15, abs=0.01)
    assert w[1] == pytest.approx(322.59, abs=0.01)


@pytest.mark.parametrize("variant", [{}, {"use_barrier": False}, {"adaptive_law": "paper_printed"},
                                     {"c_v": 5.0, "delta": 0.05, "Gamma": 3.0, "sigma": 0.2}])
def test_kernel_matches_numpy_rederivation_over_a_sequence(variant):
    cfg = dataclasses.replace(PaperControllerConfig(), **variant)
    c = PaperController(cfg)
    rng = np.random.default_rng(1)
    state = np.zeros((1, STATE_SIZE))
    h = G1 = G2 = None
    for k in range(40):
        m = _meas(
            d=4.0 + rng.uniform(-0.8, 0.8), phi=rng.uniform(-0.8, 0.8), gamma=rng.uniform(-3, 3),
            v=rng.normal(scale=2.0), omega=rng.normal(scale=2.0), v_j=rng.normal(scale=1.5),
            first=(k == 0),
        )
        w = evaluate(c, m[None], state)[0]
        w_ref, h, G1, G2, _ = _reference(m, h, G1, G2, cfg)
        np.testing.assert_allclose(w, w_ref, rtol=1e-11, atol=1e-11)
        np.testing.assert_allclose(state[0, :12], np.concatenate([h, G1, G2]), rtol=1e-11, atol=1e-14)
    # Non-trivial sequence: the filters lag and the weights moved.
    assert np.all(np.abs(G1) > 1e-6) and np.all(np.abs(state[0, :2]) > 1e-3)


def test_kernel_followers_are_independent_in_a_batch():
    c = PaperController()
    rows = np.stack([
        _meas(3.6, 0.4, 0.0, 0.0, 0.0, 1.4, True),
        _meas(4.3, -0.2, 0.1, 0.5, 0.1, 1.0, True),
    ])
    state = np.zeros((2, STATE_SIZE))
    w_batch = evaluate(c, rows, state)
    for i in range(2):
        s = np.zeros((1, STATE_SIZE))
        np.testing.assert_array_equal(evaluate(c, rows[i : i + 1], s)[0], w_batch[i])
        np.testing.assert_array_equal(s[0], state[i])


def test_evaluate_rejects_bad_shapes():
    c = PaperController()
    with pytest.raises(ValueError, match="meas must have shape"):
        evaluate(c, np.zeros((1, 3)), np.zeros((1, STATE_SIZE)))
    with pytest.raises(ValueError, match="state must be"):
        evaluate(c, np.zeros((2, ctl.MEAS_SIZE)), np.zeros((1, STATE_SIZE)))


# ---------------------------------------------------------------------------
# Baseline registry.
# ---------------------------------------------------------------------------


def test_make_baseline_pairs():
    pairs = {name: make_baseline(name) for name in BASELINES}
    for controller, trigger in pairs.values():
        assert isinstance(controller, Controller) and isinstance(trigger, TriggerConfig)
        assert (trigger.lam, trigger.lam2) == (0.01, 0.049)
    assert pairs["paper"][1].mode == "relative"
    assert pairs["paper_continuous"][1].mode == "every_sample"
    assert pairs["paper_no_barrier"][0].config.use_barrier is False
    assert pairs["paper_printed"][0].config.adaptive_law == "paper_printed"
    assert isinstance(pairs["computed_torque"][0], ComputedTorqueController)
    assert pairs["computed_torque"][1].mode == "relative"
    assert {pairs[n][0].name for n in BASELINES} == set(BASELINES)
    with pytest.raises(ValueError, match=r"unknown controller 'fuzzy'.*computed_torque.*paper"):
        make_baseline("fuzzy")


def test_make_baseline_passes_the_design_through():
    cfg = PaperControllerConfig(c_v=12.0, lam=0.02, nominal=RobotParams(m_c=33.0))
    paper, trig = make_baseline("paper_no_barrier", cfg)
    assert paper.config.c_v == 12.0 and not paper.config.use_barrier and trig.lam == 0.02
    tuned, _ = make_baseline("paper", cfg, Gamma=1000.0)  # any config field as a keyword
    assert (tuned.config.Gamma, tuned.config.c_v) == (1000.0, 12.0)
    ct, _ = make_baseline("computed_torque", k_v=12.0, nominal=RobotParams(m_c=33.0))
    assert (ct.k_v, ct.nominal.m_c) == (12.0, 33.0)
    with pytest.raises(ValueError, match=r"unknown PaperControllerConfig field\(s\) \['Gama'\]"):
        make_baseline("paper", Gama=1000.0)


def test_kernel_runs_with_jit_disabled():
    # The pure-Python path (NUMBA_DISABLE_JIT=1) must give the same command as the cfunc.
    m = _meas(3.6, 0.4, 0.1, 0.3, -0.2, 1.4, True)
    state = np.zeros((1, STATE_SIZE))
    w_jit = evaluate(PaperController(), m[None], state)[0]
    script = (
        "import json\n"
        "import numpy as np\n"
        "from baselines import PaperController, evaluate\n"
        f"m = np.array({m.tolist()!r})[None]\n"
        f"s = np.zeros((1, {STATE_SIZE}))\n"
        "print(json.dumps(evaluate(PaperController(), m, s)[0].tolist()))\n"
    )
    env = dict(os.environ, NUMBA_DISABLE_JIT="1", PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", script], env=env, cwd=ROOT, capture_output=True,
                         text=True, check=True, timeout=120)
    np.testing.assert_allclose(json.loads(out.stdout), w_jit, rtol=1e-13)


def test_evaluate_runs_more_rows_than_a_block_holds():
    # evaluate() feeds the batched kernel LANES rows at a time; rows are independent, so 300 rows
    # at once give what each row gives alone
    rng = np.random.default_rng(11)
    rows = np.array([_meas(rng.uniform(3.2, 4.8), rng.uniform(-0.5, 0.5), rng.uniform(-1, 1), rng.uniform(-1, 1),
                           rng.uniform(-1, 1), rng.uniform(0, 2), k % 3 == 0) for k in range(300)])
    together = np.zeros((300, STATE_SIZE))
    w = evaluate(PaperController(), rows, together)
    for k in (0, 1, 63, 64, 255, 299):
        alone = np.zeros((1, STATE_SIZE))
        np.testing.assert_array_equal(evaluate(PaperController(), rows[k:k + 1], alone)[0], w[k])
        np.testing.assert_array_equal(alone[0], together[k])


def test_the_written_out_exponentials_are_detmaths():
    from baselines import fuzzy
    from nmr_env import detmath

    assert (detmath.exp(-2.0), detmath.exp(7.5)) == (fuzzy._E2, fuzzy._E75)  # equal floats: the same bits
