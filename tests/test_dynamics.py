"""Plant of eq. 1 (nmr_env.dynamics): consistency with eq. 2, constraints, energy, RK4 order."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nmr_env.dynamics import (
    RobotParams,
    body_drift,
    body_velocities,
    kinetic_energy,
    plant_constants,
    state_derivative,
    step,
)

ASYMMETRIC = RobotParams(d11=5.0, d22=3.0)


def random_states(rng: np.random.Generator, n: int) -> np.ndarray:
    """Poses anywhere, wheel speeds up to 30 rad/s (4.5 m/s) of either sign."""
    s = np.empty((n, 5))
    s[:, :2] = rng.uniform(-10.0, 10.0, (n, 2))
    s[:, 2] = rng.uniform(-math.pi, math.pi, n)
    s[:, 3:] = rng.uniform(-30.0, 30.0, (n, 2))
    return s


def test_derived_parameters_match_spec(paper_params):
    p = paper_params
    assert p.m11 == pytest.approx(0.37955, abs=1e-5)
    assert p.m12 == pytest.approx(-0.01455, abs=1e-5)
    assert p.c == pytest.approx(0.135, abs=1e-5)
    assert p.m1bar == pytest.approx(0.20548, abs=1e-5)
    assert p.m2bar == pytest.approx(0.25374, abs=1e-5)
    assert p.m == 32.0
    assert abs(p.I - 19.455) < 1e-12
    # The kernel row is what the compiled plant reads: it must carry the same numbers.
    np.testing.assert_array_equal(p.as_array(), [p.r, p.b, p.m11, p.m12, p.c, p.d11, p.d22])


@pytest.mark.parametrize("params", [RobotParams(), ASYMMETRIC], ids=["paper", "d11!=d22"])
def test_eq1_matches_eq2(params):
    """Wheel accelerations of eq. 1 mapped to (v_dot, omega_dot) equal eq. 2 to ~1e-12."""
    rng = np.random.default_rng(12)
    states = random_states(rng, 500)
    tau = rng.uniform(-50.0, 50.0, (500, 2))
    der = state_derivative(states, tau, params)
    r, b = params.r, params.b
    v_dot = r * (der[:, 3] + der[:, 4]) / 2
    omega_dot = r * (der[:, 3] - der[:, 4]) / (2 * b)

    v, omega = body_velocities(states, params)
    f_v, f_omega = body_drift(v, omega, params)
    v_dot2 = f_v + params.m1bar * tau[:, 0]
    omega_dot2 = f_omega + params.m2bar * tau[:, 1]

    scale_v = np.max(np.abs(v_dot2))
    scale_w = np.max(np.abs(omega_dot2))
    assert scale_v > 1.0 and scale_w > 1.0  # the comparison is not between near-zeros
    np.testing.assert_allclose(v_dot, v_dot2, rtol=0, atol=1e-12 * scale_v)
    np.testing.assert_allclose(omega_dot, omega_dot2, rtol=0, atol=1e-12 * scale_w)
    # Kinematic rows of eq. 1: eta_dot = J(psi) w_bar.
    np.testing.assert_allclose(der[:, 0], v * np.cos(states[:, 2]), rtol=0, atol=1e-13)
    np.testing.assert_allclose(der[:, 1], v * np.sin(states[:, 2]), rtol=0, atol=1e-13)
    np.testing.assert_allclose(der[:, 2], omega, rtol=0, atol=1e-13)


def test_asymmetric_damping_changes_the_drift():
    """The d11 - d22 terms of eq. 2 are live: the d11 != d22 case above tests something new."""
    v, omega = np.array([1.0]), np.array([0.5])
    sym = np.array(body_drift(v, omega, RobotParams(d11=4.0, d22=4.0)))
    asym = np.array(body_drift(v, omega, ASYMMETRIC))
    assert np.all(np.abs(sym - asym) > 1e-3)


def simulate_plant(params, s0, tau_fn, dt, n_steps, tau_dist=None):
    states = [np.array(s0, dtype=np.float64)]
    for k in range(n_steps):
        states.append(step(states[-1], tau_fn(k * dt), params, dt, tau_dist=tau_dist))
    return np.array(states)


def test_nonholonomic_constraint_along_trajectory(paper_params):
    """x_dot sin psi - y_dot cos psi = 0: no sideways slip, exactly in eq. 1 and along RK4."""
    dt = 1e-3
    s0 = [[0.0, 0.0, 0.4, 20.0, 12.0], [1.0, -2.0, -2.0, -25.0, -15.0]]

    def tau(t):
        return np.array([[8.0 * math.sin(2 * t), 25.0 + 10.0 * math.cos(3 * t)],
                         [-4.0, 20.0 * math.sin(t) + 5.0]])

    traj = simulate_plant(paper_params, s0, tau, dt, 3000)
    psi = traj[:, :, 2]
    assert np.all(np.ptp(psi, axis=0) > 1.0)  # both robots really turn

    # Instantaneous velocity of eq. 1 at every visited state.
    for k in range(0, len(traj), 100):
        der = state_derivative(traj[k], tau(k * dt), paper_params)
        lateral = der[:, 0] * np.sin(psi[k]) - der[:, 1] * np.cos(psi[k])
        np.testing.assert_allclose(lateral, 0.0, atol=1e-13)

    # Central differences of the integrated path: lateral speed is O(dt^2) of the turning.
    xd = (traj[2:, :, 0] - traj[:-2, :, 0]) / (2 * dt)
    yd = (traj[2:, :, 1] - traj[:-2, :, 1]) / (2 * dt)
    lateral = xd * np.sin(psi[1:-1]) - yd * np.cos(psi[1:-1])
    speed = np.hypot(xd, yd)
    assert speed.max() > 2.0
    # The differencing error is O(dt^2 v omega_dot); a sideways-slipping plant would show an
    # O(v) lateral speed, four orders of magnitude above this bound.
    assert np.max(np.abs(lateral)) < 1e-4 * speed.max()


def test_zero_torque_kinetic_energy_decreases_strictly_with_damping(paper_params):
    rng = np.random.default_rng(3)
    states = random_states(rng, 8)
    energy = [kinetic_energy(states, paper_params)]
    for _ in range(3000):
        states = step(states, 0.0, paper_params, 1e-3)
        energy.append(kinetic_energy(states, paper_params))
    energy = np.array(energy)
    assert np.all(energy > 0)
    assert np.all(np.diff(energy, axis=0) < 0)
    # Damping ~ d / m11 ~ 13 1/s: after 3 s essentially nothing is left.
    assert np.all(energy[-1] < 1e-6 * energy[0])


def test_zero_torque_kinetic_energy_never_increases_without_damping():
    """With (almost) no damping the Coriolis term C must do no work: energy is conserved.

    RobotParams needs d > 0, so use 1e-9 N m s; over 5 s it may only remove ~1e-7 of the energy.
    """
    params = RobotParams(d11=1e-9, d22=1e-9)
    rng = np.random.default_rng(4)
    states = random_states(rng, 8)
    e0 = kinetic_energy(states, params)
    energy = [e0]
    for _ in range(5000):
        states = step(states, 0.0, params, 1e-3)
        energy.append(kinetic_energy(states, params))
    energy = np.array(energy)
    assert np.all(np.diff(energy, axis=0) <= 1e-12 * e0)
    np.testing.assert_allclose(energy[-1], e0, rtol=1e-6)
    # ... while the robots turned a lot, so the skew C really was exercised.
    assert np.max(np.abs(states[:, 3] - states[:, 4])) > 1.0


def test_rk4_convergence_order_is_four(paper_params):
    """Global error at dt, dt/2, dt/4 against a fine reference: slope ~4 in log-log."""
    s0 = np.array([[0.0, 0.0, 0.3, 8.0, -3.0]])
    tau = np.array([[4.0, -2.0]])
    horizon = 1.0

    def final_state(dt):
        s = s0
        for _ in range(int(round(horizon / dt))):
            s = step(s, tau, paper_params, dt)
        return s

    base = 0.01
    reference = final_state(base / 64)
    dts = np.array([base, base / 2, base / 4])
    errors = np.array([np.max(np.abs(final_state(dt) - reference)) for dt in dts])
    assert np.all(errors > 1e-12)  # above round-off, so the slope means something
    order = np.polyfit(np.log(dts), np.log(errors), 1)[0]
    assert 3.7 < order < 4.3, f"RK4 order {order:.3f}, errors {errors}"


def test_batch_rows_are_independent_and_input_untouched(paper_params):
    rng = np.random.default_rng(5)
    states = random_states(rng, 6)
    before = states.copy()
    tau = rng.uniform(-10, 10, (6, 2))
    rows = np.stack([paper_params.perturbed(rng, 0.2).as_array() for _ in range(6)])
    batch = step(states, tau, rows, 1e-3)
    np.testing.assert_array_equal(states, before)
    for i in range(6):
        single = step(states[i : i + 1], tau[i : i + 1], rows[i], 1e-3)
        np.testing.assert_array_equal(batch[i], single[0])
    # Perturbed plants do differ from the nominal one.
    assert not np.allclose(batch, step(states, tau, paper_params, 1e-3))


def test_torque_saturation_clips_wheel_torques(paper_params):
    """tau_max clips each wheel torque tau1 = (tau_v + tau_omega)/2, tau2 = (tau_v - tau_omega)/2."""
    s = np.array([[0.0, 0.0, 0.2, 1.0, 2.0]])
    # wheel torques (7, 3) clipped to (2, 2) == body torques (4, 0) unclipped.
    clipped = step(s, [[10.0, 4.0]], paper_params, 1e-3, tau_max=2.0)
    expected = step(s, [[4.0, 0.0]], paper_params, 1e-3)
    np.testing.assert_array_equal(clipped, expected)
    # negative side: wheels (-7, -3) -> (-2, -2)
    clipped = step(s, [[-10.0, -4.0]], paper_params, 1e-3, tau_max=2.0)
    np.testing.assert_array_equal(clipped, step(s, [[-4.0, 0.0]], paper_params, 1e-3))
    # below the limit nothing changes; the default is no saturation (the paper has none).
    np.testing.assert_array_equal(
        step(s, [[1.0, 0.5]], paper_params, 1e-3, tau_max=2.0),
        step(s, [[1.0, 0.5]], paper_params, 1e-3),
    )
    big = step(s, [[1e4, 0.0]], paper_params, 1e-3)
    assert not np.allclose(big, step(s, [[4.0, 0.0]], paper_params, 1e-3))


def test_disturbance_enters_like_a_wheel_torque(paper_params):
    s = np.array([[0.5, -0.5, 1.0, 3.0, -1.0]])
    d1, d2 = 1.5, -0.5
    disturbed = step(s, [[0.0, 0.0]], paper_params, 1e-3, tau_dist=[[d1, d2]])
    as_torque = step(s, [[d1 + d2, d1 - d2]], paper_params, 1e-3)
    np.testing.assert_allclose(disturbed, as_torque, rtol=0, atol=1e-15)
    assert not np.allclose(disturbed, step(s, [[0.0, 0.0]], paper_params, 1e-3))
    # Added after saturation: wheels (1, 1) clipped, plus (0.5, -0.5) -> wheels (1.5, 0.5).
    sat = step(s, [[10.0, 0.0]], paper_params, 1e-3, tau_dist=[[0.5, -0.5]], tau_max=1.0)
    np.testing.assert_allclose(sat, step(s, [[2.0, 1.0]], paper_params, 1e-3), atol=1e-15)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"b": 0.0}, r"RobotParams\.b must be > 0, got 0"),
        ({"r": -0.15}, r"RobotParams\.r must be > 0, got -0\.15"),
        ({"m_c": math.nan}, r"RobotParams\.m_c must be a finite number, got nan"),
        ({"I_c": math.inf}, r"RobotParams\.I_c must be a finite number"),
        ({"d22": 0}, r"RobotParams\.d22 must be > 0"),
        ({"a": -0.1}, r"RobotParams\.a must be >= 0, got -0\.1"),
        ({"m_w": "1"}, r"RobotParams\.m_w must be a finite number, got '1'"),
    ],
)
def test_robot_params_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RobotParams(**kwargs)


def test_robot_params_a_zero_is_allowed_and_removes_coriolis():
    assert RobotParams(a=0.0).c == 0.0


def test_robot_params_scaled_and_perturbed(paper_params):
    heavier = paper_params.scaled({"m_c": 1.2})
    assert heavier.m_c == pytest.approx(36.0)
    assert heavier.b == paper_params.b
    with pytest.raises(ValueError, match=r"unknown RobotParams field\(s\) \['mass'\]"):
        paper_params.scaled({"mass": 2.0})
    with pytest.raises(ValueError, match=r"RobotParams\.b must be > 0"):
        paper_params.scaled({"b": 0.0})
    with pytest.raises(ValueError, match=r"spread must lie in \[0, 1\), got 1\.0"):
        paper_params.perturbed(np.random.default_rng(0), 1.0)
    assert paper_params.perturbed(np.random.default_rng(0), 0.0) == paper_params
    p1 = paper_params.perturbed(np.random.default_rng(7), 0.2)
    p2 = paper_params.perturbed(np.random.default_rng(7), 0.2)
    assert p1 == p2 and p1 != paper_params
    ratio = p1.as_array() / paper_params.as_array()
    assert np.all(np.isfinite(ratio))
    assert 0.8 <= p1.m_c / paper_params.m_c <= 1.2


def test_step_rejects_bad_input(paper_params):
    with pytest.raises(ValueError, match=r"states must have shape \(N, 5\), got \(3,\)"):
        step(np.zeros(3), [0.0, 0.0], paper_params)
    with pytest.raises(ValueError, match=r"dt must be > 0, got 0"):
        step(np.zeros((1, 5)), [0.0, 0.0], paper_params, dt=0.0)


def test_series_rk4_equals_the_exact_step_up_to_the_series_limit(paper_params):
    # The engine's vectorised RK4 turns every stage by the series; lanes that turn further are
    # redone exactly (engine._fix_rk4). Below the limit both are the same step, bit for bit.
    from nmr_env.dynamics import SERIES_MAX, plant_constants, rk4, rk4_stages

    p = paper_params.as_array()
    consts = plant_constants(p[0], p[1], p[2], p[3])
    rng = np.random.default_rng(5)
    dt = 1e-3
    slow = fast = 0
    for _ in range(400):
        x, y, psi = rng.uniform(-5, 5, 3)
        w1, w2 = rng.uniform(-150, 150, 2)
        tau1, tau2 = rng.uniform(-50, 50, 2)
        args = ((x, y, psi, w1, w2), math.cos(psi), math.sin(psi), tau1, tau2)
        k = (*consts, p[4], p[5], p[6])
        *series, turn = rk4_stages(*args, k, dt, True)
        *exact, _ = rk4_stages(*args, k, dt, False)
        assert tuple(exact) == rk4(*args, p, dt)
        if turn <= SERIES_MAX:
            slow += 1
            assert tuple(series) == tuple(exact)
        else:
            fast += 1
            np.testing.assert_allclose(series, exact, rtol=1e-9, atol=1e-12)
    assert slow > 50 and fast > 50  # both branches exercised


def test_engine_fixes_fast_turning_lanes_exactly(paper_params):
    # one robot of a block spins fast enough to need the exact rotation, its neighbours do not:
    # each lane's state after the integrate stage equals dynamics.step
    from nmr_env.layout import N_ROWS, L, R
    from nmr_env.stages import integrate as I

    sc = np.zeros(N_ROWS * L)
    p = paper_params.as_array()
    hr, kp, m1d, m2d = plant_constants(p[0], p[1], p[2], p[3])
    states = np.array([[0.0, 0.0, 0.3, 1.0, 1.2], [1.0, 2.0, -0.5, 200.0, -200.0], [3.0, -1.0, 2.0, -4.0, 3.0]])
    tau = np.array([[3.0, 1.0], [0.0, 50.0], [-2.0, 0.5]])
    pose = (R.x, R.y, R.psi, R.w1, R.w2)
    for r, s in enumerate(states):
        for row, v in zip(pose, s, strict=True):
            sc[row * L + r] = v
        sc[R.cos_psi * L + r] = math.cos(s[2])
        sc[R.sin_psi * L + r] = math.sin(s[2])
        sc[R.mask * L + r] = 1.0
        sc[R.u_v * L + r], sc[R.u_omega * L + r] = tau[r]
        for row, v in ((R.r, p[0]), (R.b, p[1]), (R.half_r, hr), (R.k_psi, kp), (R.m11_det, m1d),
                       (R.m12_det, m2d), (R.c, p[4]), (R.d11, p[5]), (R.d22, p[6])):
            sc[row * L + r] = v
    for r in range(3):
        sc[R.tau_max * L + r] = math.inf
    before = sc.copy()
    assert I._rk4(sc, 3, 1e-3)
    assert list(sc[R.rk4_fix * L:R.rk4_fix * L + 3]) == [0.0, 1.0, 0.0]
    sc[:] = before
    I.integrate(sc, 3, 1e-3, False)
    want = step(states, tau, paper_params, dt=1e-3)
    got = np.array([[sc[row * L + r] for row in pose] for r in range(3)])
    np.testing.assert_array_equal(got, want)
