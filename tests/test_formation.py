"""Formation geometry, errors, barriers and validation (nmr_env.formation, eqs. 4-17)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nmr_env import detmath
from nmr_env.dynamics import body_velocities, step
from nmr_env.formation import (
    F_DCOL,
    F_DCON,
    F_PHICON,
    FormationSpec,
    barrier_gradient,
    barrier_value,
    blf_capped_sum,
    constraint_violated,
    error_rates,
    geometry,
    place_behind,
    relative_geometry,
    relative_pose,
    virtual_controls,
)
from nmr_env.leader import FigureEightLeader
from nmr_env.scenario import ScenarioConfig

# ---------------------------------------------------------------------------
# Geometry (4)-(6)
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("follower", "parent", "d", "phi", "gamma"),
    [
        # parent straight ahead of a follower heading east
        ((0.0, 0.0, 0.0), (4.0, 0.0, 0.0), 4.0, 0.0, 0.0),
        # parent to the follower's left
        ((0.0, 0.0, 0.0), (0.0, 3.0, 0.0), 3.0, math.pi / 2, math.pi / 2),
        # parent to the right
        ((0.0, 0.0, 0.0), (0.0, -3.0, 0.0), 3.0, -math.pi / 2, -math.pi / 2),
        # follower heading north: a parent due north is straight ahead, one due west on its left
        ((1.0, 1.0, math.pi / 2), (1.0, 5.0, math.pi / 2), 4.0, 0.0, 0.0),
        ((1.0, 1.0, math.pi / 2), (-2.0, 1.0, math.pi / 2), 3.0, math.pi / 2, math.pi / 2),
        # parent at 45 deg left ahead, headings differ: gamma = phi + psi_i - psi_j
        ((0.0, 0.0, 0.0), (3.0, 3.0, -0.2), 3.0 * math.sqrt(2), math.pi / 4, math.pi / 4 + 0.2),
        ((0.0, 0.0, 0.3), (4.0, 0.0, 1.0), 4.0, -0.3, -1.0),
        # gamma wraps to [-pi, pi]: phi = 0, psi_i - psi_j = 6 rad
        ((0.0, 0.0, 3.0), (4 * math.cos(3.0), 4 * math.sin(3.0), -3.0), 4.0, 0.0,
         6.0 - 2 * math.pi),
    ],
)
def test_geometry_hand_computed(follower, parent, d, phi, gamma):
    got = geometry(np.array(follower), np.array(parent))
    np.testing.assert_allclose(got, (d, phi, gamma), atol=1e-12)
    # the compiled scalar the engine uses agrees with the batch function
    np.testing.assert_allclose(relative_geometry(*follower, *parent), (d, phi, gamma), atol=1e-12)


def test_geometry_batch_matches_scalar_kernel():
    rng = np.random.default_rng(0)
    f = rng.uniform(-5, 5, (200, 3))
    p = rng.uniform(-5, 5, (200, 3))
    d, phi, gamma = geometry(f, p)
    for k in range(200):
        np.testing.assert_allclose(relative_geometry(*f[k], *p[k]), (d[k], phi[k], gamma[k]),
                                   atol=1e-12)
    assert np.all(np.abs(gamma) <= math.pi)


def test_errors_use_the_desired_geometry():
    spec = FormationSpec(n_followers=2, d_des=(4.0, 3.5), phi_des=(0.0, 0.3))
    z_d, z_phi = spec.errors(np.array([4.5, 3.0]), np.array([0.1, 0.1]))
    np.testing.assert_allclose(z_d, [0.5, -0.5])
    np.testing.assert_allclose(z_phi, [0.1, -0.2])


# ---------------------------------------------------------------------------
# Error dynamics (12)-(13) against finite differences of simulated robots
# ---------------------------------------------------------------------------


def _check_error_rates(fol_pose, fol_v, fol_omega, par_pose, par_v, dt, stride=25):
    d, phi, gamma = geometry(fol_pose, par_pose)
    phi = np.unwrap(phi)

    def rate(f):  # five-point central difference, O(dt^4)
        return (-f[4:] + 8 * f[3:-1] - 8 * f[1:-3] + f[:-4]) / (12 * dt)

    d_dot, phi_dot = rate(d), rate(phi)
    assert np.ptp(d) > 0.5 and np.ptp(phi) > 0.2  # the geometry really changes
    assert np.max(np.abs(d_dot)) > 0.3 and np.max(np.abs(phi_dot)) > 0.1
    for k in range(2, len(d) - 2, stride):
        zd_dot, zphi_dot = error_rates(d[k], phi[k], gamma[k], fol_v[k], fol_omega[k], par_v[k])
        assert zd_dot == pytest.approx(d_dot[k - 2], abs=1e-6)
        assert zphi_dot == pytest.approx(phi_dot[k - 2], abs=1e-6)


def test_error_rates_match_finite_differences_leader_parent(paper_params):
    """Follower = the wheel-level plant under a varying torque, parent = a figure-eight leader."""
    dt, n = 1e-3, 4000
    leader = FigureEightLeader().sample(np.arange(n + 1) * dt)
    s = np.array([[leader[0, 0] - 4.0, leader[0, 1] - 0.5, 0.2, 6.0, 4.0]])
    traj = [s[0]]
    for k in range(n):
        t = k * dt
        s = step(s, [[6.0 * math.sin(t), 10.0 * math.cos(1.5 * t)]], paper_params, dt)
        traj.append(s[0])
    traj = np.array(traj)
    v, omega = body_velocities(traj, paper_params)
    _check_error_rates(traj[:, :3], v, omega, leader[:, :3], leader[:, 3], dt)


def test_error_rates_match_finite_differences_robot_parent(paper_params):
    """Parent is itself a plant robot: v_j is the parent's measured body speed."""
    dt, n = 1e-3, 3000
    s = np.array([[4.0, 0.0, 0.3, 10.0, 8.0], [0.0, 0.0, -0.2, 5.0, 7.0]])
    traj = [s]
    for k in range(n):
        t = k * dt
        tau = [[15.0, 8.0 * math.sin(2 * t)], [-5.0 * math.cos(t), -6.0]]
        s = step(s, tau, paper_params, dt)
        traj.append(s)
    traj = np.array(traj)
    par_v, _ = body_velocities(traj[:, 0], paper_params)
    fol_v, fol_omega = body_velocities(traj[:, 1], paper_params)
    _check_error_rates(traj[:, 1, :3], fol_v, fol_omega, traj[:, 0, :3], par_v, dt)


def test_virtual_controls_give_exponential_error_decay():
    """With v = alpha_v and omega = alpha_omega, (12)-(13) read z_dot = -k z (eqs. 16-17)."""
    rng = np.random.default_rng(1)
    for _ in range(200):
        d = rng.uniform(3.0, 5.0)
        phi, gamma = rng.uniform(-1.0, 1.0), rng.uniform(-math.pi, math.pi)
        v_j, z_d, z_phi = rng.uniform(-2, 2), rng.uniform(-1, 1), rng.uniform(-1, 1)
        k_d, k_phi = rng.uniform(0.5, 10), rng.uniform(0.5, 10)
        trig = (math.cos(phi), math.sin(phi), math.cos(gamma), math.sin(gamma))
        alpha_v, _ = virtual_controls(d, *trig, 0.0, v_j, z_d, z_phi, k_d, k_phi)
        # alpha_omega uses the actual speed v, which now equals alpha_v
        _, alpha_omega = virtual_controls(d, *trig, alpha_v, v_j, z_d, z_phi, k_d, k_phi)
        zd_dot, zphi_dot = error_rates(d, phi, gamma, alpha_v, alpha_omega, v_j)
        assert zd_dot == pytest.approx(-k_d * z_d, abs=1e-12)
        assert zphi_dot == pytest.approx(-k_phi * z_phi, abs=1e-12)


# ---------------------------------------------------------------------------
# Barriers (14)-(15) and the constraint set (7)-(8)
# ---------------------------------------------------------------------------


def test_barrier_values():
    assert barrier_value(0.0, 1.0) == 0.0
    assert barrier_value(0.5, 1.0) == pytest.approx(0.5 * math.log(1.0 / 0.75), rel=1e-14)
    assert barrier_value(-0.5, 1.0) == barrier_value(0.5, 1.0)
    assert barrier_value(1.5, 2.0) == pytest.approx(0.5 * math.log(4.0 / 1.75), rel=1e-14)
    assert barrier_value(0.999, 1.0) > barrier_value(0.99, 1.0) > barrier_value(0.9, 1.0)
    assert barrier_value(1.0, 1.0) == math.inf
    assert barrier_value(-1.2, 1.0) == math.inf
    # the gradient used by the controls is the derivative of the barrier
    for z in (-0.7, -0.2, 0.3, 0.9):
        h = 1e-6
        num = (barrier_value(z + h, 1.0) - barrier_value(z - h, 1.0)) / (2 * h)
        assert barrier_gradient(z, 1.0) == pytest.approx(num, rel=1e-6)


def test_barrier_bounds_and_rows():
    spec = FormationSpec(n_followers=2, d_des=(3.5, 4.0), phi_des=(0.3, 0.0), d_col=3.0,
                         d_con=(5.0, 6.0), phi_con=1.0)
    np.testing.assert_allclose(spec.kb_d, [0.5, 1.0])  # min(d_con - d_des, d_des - d_col)
    np.testing.assert_allclose(spec.kb_phi, [0.7, 1.0])  # phi_con - |phi_des|
    paper = FormationSpec()
    np.testing.assert_array_equal(paper.kb_d, 1.0)
    np.testing.assert_array_equal(paper.kb_phi, 1.0)
    assert paper.parents == (0, 1, 2, 3)  # default chain
    assert not paper.rows.flags.writeable


def test_constraint_set_is_open_and_kernel_agrees():
    spec = FormationSpec(n_followers=1)
    row = spec.rows[0]
    cases = [(4.0, 0.0, False), (3.0, 0.0, True), (5.0, 0.0, True), (3.01, 0.99, False),
             (4.0, 1.0, True), (4.0, -1.0, True), (2.0, 0.0, True), (5.5, 0.0, True)]
    for d, phi, violated in cases:
        assert constraint_violated(d, phi, row[F_DCOL], row[F_DCON], row[F_PHICON]) is violated
        assert bool(spec.violations(np.array([d]), np.array([phi]))[0]) is violated


# ---------------------------------------------------------------------------
# FormationSpec validation
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"d_des": 5.5}, r"follower 1: infeasible distance .* d_des=5\.5"),
        ({"d_des": 2.0}, r"d_col=3\.0, d_des=2\.0, d_con=5\.0"),
        ({"d_des": 3.0}, r"infeasible distance constraint.*d_des=3\.0"),
        ({"d_des": (4.0, 4.0, 5.0, 4.0)}, r"follower 3: infeasible distance .* d_des=5\.0"),
        ({"d_col": 5.0, "d_con": 3.0}, r"d_col=5\.0, d_des=4\.0, d_con=3\.0"),
        ({"d_col": -1.0}, r"0 <= d_col .* d_col=-1\.0"),
        ({"phi_con": math.pi / 2}, r"phi_con must lie in \(0, pi/2\), got 1\.5707963"),
        ({"phi_con": 2.0}, r"follower 1: phi_con must lie in \(0, pi/2\), got 2\.0"),
        ({"phi_con": 0.0}, r"phi_con must lie in \(0, pi/2\), got 0\.0"),
        ({"phi_des": 1.0}, r"\|phi_des\| < phi_con, got phi_des=1\.0, phi_con=1\.0"),
        ({"phi_des": -1.2}, r"phi_des=-1\.2"),
        ({"d_des": (4.0, 4.0)}, r"d_des must be a scalar or have one entry per follower \(4\)"),
        ({"phi_con": math.nan}, r"phi_con must be finite"),
        ({"parents": (0, 2, 1, 2)}, r"follower 2 has invalid parent 2"),
        ({"parents": (0, 1, 2, 7)}, r"follower 4 has invalid parent 7; parents must be in 0\.\.4"),
        ({"parents": (0, -1, 1, 2)}, r"follower 2 has invalid parent -1"),
        ({"parents": (0, 3, 2, 3)}, r"parents \(0, 3, 2, 3\) contain a cycle"),
        ({"parents": (2, 1, 0, 0)}, r"contain a cycle"),
        ({"parents": (0, 1, 2)}, r"one entry per follower \(4\), got 3: \(0, 1, 2\)"),
        ({"parents": (0, 1, 2, 3, 4)}, r"one entry per follower \(4\), got 5"),
        ({"n_followers": 0}, r"n_followers must be a positive integer, got 0"),
        ({"n_followers": 2.5}, r"n_followers must be a positive integer, got 2\.5"),
    ],
)
def test_formation_spec_rejects_infeasible_settings(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FormationSpec(**kwargs)


def test_formation_spec_rejects_non_integer_parents():
    """Regression: parents used to be truncated with int(), so 1.5 silently meant 1."""
    with pytest.raises(ValueError, match=r"parents must be integers, got \[1\.5\]"):
        FormationSpec(parents=(0, 1.5, 2, 3))
    assert FormationSpec(parents=(0, 1.0, 2, np.int64(3))).parents == (0, 1, 2, 3)


def test_trees_are_accepted_and_ordered():
    spec = FormationSpec(n_followers=5, parents=(0, 0, 1, 5, 2))
    order = spec.topological_order()
    assert sorted(order) == [1, 2, 3, 4, 5]
    for i in order:
        p = spec.parents[i - 1]
        assert p == 0 or order.index(p) < order.index(i)


def test_place_behind_tree():
    spec = FormationSpec(n_followers=3, parents=(0, 0, 2))
    poses = place_behind(spec, (1.0, 2.0, math.pi / 2), (3.5, 4.5, 4.0), (1.5, 1.6, 1.7))
    np.testing.assert_allclose(poses[0], [1.0, 2.0, math.pi / 2])
    np.testing.assert_allclose(poses[1], [1.0, -1.5, 1.5], atol=1e-12)
    np.testing.assert_allclose(poses[2], [1.0, -2.5, 1.6], atol=1e-12)
    np.testing.assert_allclose(poses[3], [1.0, -6.5, 1.7], atol=1e-12)  # behind follower 2
    spec.check_poses(poses)


def _paper_poses():
    spec = FormationSpec()
    return spec, place_behind(spec, (0.0, 0.0, math.pi / 4), (3.6, 4.4, 3.7, 4.3),
                              (math.pi / 9, math.pi / 9, math.pi / 4, math.pi / 4))


def test_check_poses_accepts_the_paper_start():
    spec, poses = _paper_poses()
    spec.check_poses(poses)
    d, phi, _ = geometry(poses[1:], poses[list(spec.parents)])
    np.testing.assert_allclose(d, [3.6, 4.4, 3.7, 4.3])
    # each parent lies along psi0 = pi/4; followers 1, 2 head pi/9, followers 3, 4 head pi/4
    np.testing.assert_allclose(phi, [math.pi / 4 - math.pi / 9] * 2 + [0.0] * 2, atol=1e-12)


def test_check_poses_rejects_infeasible_poses():
    spec, poses = _paper_poses()
    close = poses.copy()
    back = -np.array([math.cos(math.pi / 4), math.sin(math.pi / 4)])
    close[2, :2] = close[1, :2] + 2.9 * back  # follower 2 only 2.9 m behind follower 1
    close[3:, :2] += (close[2, :2] - poses[2, :2])  # keep 3 and 4 at their spacing
    with pytest.raises(ValueError, match=r"initial pose of follower 2 .* d=2\.9 m \(need 3 < d < 5\)"):
        spec.check_poses(close)
    turned = poses.copy()
    turned[4, 2] += 1.2  # follower 4 looks 1.2 rad away from its parent
    with pytest.raises(ValueError, match=r"follower 4 .*phi=-1\.2 rad \(need \|phi\| < 1\)"):
        spec.check_poses(turned)
    with pytest.raises(ValueError, match=r"poses must have shape \(5, 3\), got \(4, 3\)"):
        spec.check_poses(poses[:4])


def test_scenario_paper_literal_is_rejected():
    with pytest.raises(ValueError, match=r"follower 1 .*d=0\.1 m"):
        ScenarioConfig(paper_literal=True)


def test_scenario_rejects_infeasible_explicit_poses():
    _, poses = _paper_poses()
    bad = poses.copy()
    bad[3, :2] = bad[2, :2]  # follower 3 on top of follower 2
    with pytest.raises(ValueError, match=r"initial pose of follower 3 .* d=0 m"):
        ScenarioConfig(initial_poses=bad)
    ScenarioConfig(initial_poses=poses)  # the feasible one is accepted


def test_noisy_starts_stay_in_the_barrier_set():
    cfg = ScenarioConfig(d_des=3.5, spacing=(3.6, 3.4, 3.7, 3.3), position_noise=0.3)
    spec = cfg.spec
    for seed in range(20):
        ep = cfg.build(np.random.default_rng(seed))
        lead = cfg.leader_trajectory.sample(0.0)[0, :3]
        poses = np.vstack([lead, ep.states[:, :3]])
        spec.check_poses(poses)  # raises for a start outside the barrier set


def test_relative_pose_gives_the_cosines_and_sines_of_its_own_angles():
    # The engine hands the controllers cos/sin of phi and gamma built from the rotation that
    # defines phi, not from trigonometric calls: they must be those angles' cos/sin.
    cos_, sin_ = detmath.cos_array, detmath.sin_array  # the engine's own functions
    rng = np.random.default_rng(3)
    for _ in range(500):
        xi, yi, xj, yj = rng.uniform(-10, 10, 4)
        psii, psij = rng.uniform(-7, 7, 2)
        d, phi, gamma, cp, sp, cg, sg = relative_pose(
            xi, yi, psii, cos_(psii), sin_(psii), xj, yj, psij, cos_(psij), sin_(psij))
        assert (d, phi, gamma) == pytest.approx(relative_geometry(xi, yi, psii, xj, yj, psij), abs=1e-15)
        np.testing.assert_allclose([cp, sp, cg, sg], [cos_(phi), sin_(phi), cos_(gamma), sin_(gamma)],
                                   rtol=0, atol=2e-15)
    # coincident robots: atan2(0, 0) = 0, so cos phi = 1
    assert relative_pose(1.0, 2.0, 0.3, cos_(0.3), sin_(0.3), 1.0, 2.0, 0.3, cos_(0.3),
                         sin_(0.3))[:5] == (0.0, 0.0, 0.0, 1.0, 0.0)


def test_blf_capped_sum_is_the_sum_of_capped_barrier_values():
    rng = np.random.default_rng(4)
    cap = 10.0
    cases = [(rng.uniform(-1.2, 1.2), 1.0, rng.uniform(-0.6, 0.6), 0.5) for _ in range(2000)]
    cases += [(1.0 - 1e-12, 1.0, 0.0, 1.0), (0.0, 1.0, 0.5, 0.5), (1.0, 1.0, 1.0, 1.0), (0.0, 1.0, 0.0, 1.0)]
    for z_d, kb_d, z_phi, kb_phi in cases:
        want = min(barrier_value(z_d, kb_d), cap) + min(barrier_value(z_phi, kb_phi), cap)
        assert blf_capped_sum(z_d, kb_d, z_phi, kb_phi, cap) == pytest.approx(want, rel=1e-14, abs=1e-15)
