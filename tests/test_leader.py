"""Leader trajectories (nmr_env.leader): every sample is a consistent unicycle state."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nmr_env.leader import (
    LEADER_COLUMNS,
    CallableLeader,
    CircleLeader,
    FigureEightLeader,
    PaperLeader,
    SampledLeader,
    StraightLeader,
    make_leader,
)

H = 1e-3


def assert_unicycle_consistent(leader, t_end: float, h: float = H, tol: float = 1e-5):
    """Central differences of (x, y), psi and v match (v cos psi, v sin psi), omega, v_dot."""
    t = np.arange(0.0, t_end, h)
    s = leader.sample(t)
    x, y, psi, v, omega, v_dot = s.T
    mid = slice(1, -1)
    xd = (x[2:] - x[:-2]) / (2 * h)
    yd = (y[2:] - y[:-2]) / (2 * h)
    psid = (psi[2:] - psi[:-2]) / (2 * h)  # no unwrap: the heading must be continuous in t
    vd = (v[2:] - v[:-2]) / (2 * h)
    np.testing.assert_allclose(xd, v[mid] * np.cos(psi[mid]), rtol=0, atol=tol)
    np.testing.assert_allclose(yd, v[mid] * np.sin(psi[mid]), rtol=0, atol=tol)
    np.testing.assert_allclose(psid, omega[mid], rtol=0, atol=tol)
    np.testing.assert_allclose(vd, v_dot[mid], rtol=0, atol=tol)
    return s


@pytest.mark.parametrize(
    ("leader", "t_end"),
    [
        (PaperLeader(), 20.0),
        (PaperLeader(amplitude=2.5), 10.0),
        (CircleLeader(), 70.0),
        (CircleLeader(radius=4.0, speed=-2.0), 20.0),
        (FigureEightLeader(), 70.0),  # the heading crosses +-pi near t = 23.6 s
        (StraightLeader(speed=1.5, heading=2.5, start=(1.0, -2.0)), 10.0),
        (make_leader("circle", radius=8.0, speed=2.0), 30.0),
    ],
    ids=["paper", "paper_amp", "circle", "circle_reverse", "figure_eight", "straight", "named"],
)
def test_named_trajectories_are_self_consistent(leader, t_end):
    s = assert_unicycle_consistent(leader, t_end)
    assert s.shape[1] == len(LEADER_COLUMNS) == 6
    assert np.all(np.isfinite(s))


def test_figure_eight_heading_is_continuous_across_pi():
    s = FigureEightLeader().sample(np.arange(0.0, 70.0, 0.01))
    assert np.max(np.abs(np.diff(s[:, 2]))) < 0.05
    assert s[:, 2].min() < -math.pi  # it really went past the branch cut


def test_paper_leader_matches_sin():
    t = np.linspace(0.0, 20.0, 2001)
    s = PaperLeader().sample(t)
    np.testing.assert_allclose(s[:, 0], np.sin(t), atol=1e-15)
    np.testing.assert_allclose(s[:, 1], np.sin(t), atol=1e-15)
    np.testing.assert_allclose(s[:, 2], math.pi / 4)
    np.testing.assert_allclose(s[:, 3], math.sqrt(2) * np.cos(t), atol=1e-15)  # signed
    np.testing.assert_allclose(s[:, 4], 0.0)
    assert s[:, 3].min() < -1.4  # it reverses instead of flipping its heading


def test_circle_and_straight_values():
    c = CircleLeader(radius=10.0, speed=1.0).sample([0.0, 5 * math.pi])
    np.testing.assert_allclose(c[0], [10.0, 0.0, math.pi / 2, 1.0, 0.1, 0.0], atol=1e-12)
    np.testing.assert_allclose(c[1, :3], [0.0, 10.0, math.pi], atol=1e-12)  # a quarter turn
    s = StraightLeader(speed=2.0, heading=math.pi / 2, start=(1.0, 1.0)).sample(3.0)
    np.testing.assert_allclose(s[0], [1.0, 7.0, math.pi / 2, 2.0, 0.0, 0.0], atol=1e-12)


def test_scalar_time_gives_one_row():
    assert PaperLeader().sample(0.5).shape == (1, 6)
    with pytest.raises(ValueError, match=r"scalar or 1-D array, got shape \(2, 2\)"):
        PaperLeader().sample(np.zeros((2, 2)))


def _spiral(t):
    """A unicycle with v = 1 + 0.5 t, omega = 0.3, started at the origin heading east."""
    v = 1.0 + 0.5 * t
    psi = 0.3 * t
    # x, y by quadrature-free closed form of int (1 + 0.5 s)(cos, sin)(0.3 s) ds
    w = 0.3
    x = (v * np.sin(psi) + 0.5 / w * np.cos(psi) - 0.5 / w) / w
    y = (-v * np.cos(psi) + 0.5 / w * np.sin(psi) + 1.0) / w
    return x, y, psi, v, np.full_like(t, w)


def test_callable_leader_differentiates_v():
    leader = CallableLeader(_spiral, name="spiral")
    s = assert_unicycle_consistent(leader, 10.0)
    np.testing.assert_allclose(s[:, 5], 0.5, atol=1e-8)  # v_dot from the numerical derivative
    assert "spiral" in repr(leader)


def test_callable_leader_with_v_dot_and_via_make_leader():
    def fn(t):
        return (*_spiral(t), np.full_like(t, 0.5))

    leader = make_leader(fn, name="with_vdot")
    assert isinstance(leader, CallableLeader)
    np.testing.assert_array_equal(leader.sample([1.0, 2.0])[:, 5], 0.5)


def test_callable_leader_rejects_bad_input():
    with pytest.raises(TypeError, match="needs a callable, got int"):
        CallableLeader(3)
    with pytest.raises(ValueError, match=r"must return 5 or 6 values .* got 3 values"):
        CallableLeader(lambda t: (t, t, t)).sample([0.0, 1.0])
    bad = CallableLeader(lambda t: (t, t, np.where(t > 1.5, np.nan, 0.0), 1.0, 0.0))
    with pytest.raises(ValueError, match=r"non-finite state at t=2 s"):
        bad.sample([0.0, 1.0, 2.0])


def test_sampled_leader_interpolates_waypoints():
    t = np.linspace(0.0, 10.0, 21)
    leader = SampledLeader(t, 2.0 * t, 1.0 * t + 3.0)
    s = leader.sample([0.25, 5.1, 9.9])
    np.testing.assert_allclose(s[:, 0], [0.5, 10.2, 19.8])
    np.testing.assert_allclose(s[:, 1], [3.25, 8.1, 12.9])
    np.testing.assert_allclose(s[:, 2], math.atan2(1.0, 2.0))
    np.testing.assert_allclose(s[:, 3], math.sqrt(5.0))
    np.testing.assert_allclose(s[:, 4:], 0.0, atol=1e-12)
    # Outside the waypoints: held at the end points, at rest.
    out = leader.sample([-1.0, 11.0])
    np.testing.assert_allclose(out[:, :2], [[0.0, 3.0], [20.0, 13.0]])
    np.testing.assert_array_equal(out[:, 3:], 0.0)


def test_sampled_leader_follows_a_circle():
    t = np.linspace(0.0, 20.0, 4001)
    ref = CircleLeader(radius=5.0, speed=1.0)
    s = ref.sample(t)
    leader = SampledLeader(t, s[:, 0], s[:, 1])
    tq = np.linspace(1.0, 19.0, 50)
    np.testing.assert_allclose(leader.sample(tq)[:, :5], ref.sample(tq)[:, :5], atol=1e-3)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (([0.0, 1.0], [0.0, 1.0], [0.0, 1.0]), r">= 3 samples"),
        (([0.0, 1.0, 2.0], [0.0, 1.0], [0.0, 1.0, 2.0]), r"three equal 1-D arrays"),
        (([0.0, 2.0, 1.0], [0.0, 1.0, 2.0], [0.0, 1.0, 2.0]), r"strictly increasing"),
        (([0.0, 1.0, 1.0], [0.0, 1.0, 2.0], [0.0, 1.0, 2.0]), r"strictly increasing"),
    ],
)
def test_sampled_leader_rejects_bad_waypoints(args, match):
    with pytest.raises(ValueError, match=match):
        SampledLeader(*args)


def test_make_leader_rejects_unknown_names_and_bad_arguments():
    with pytest.raises(ValueError, match=r"unknown leader 'spiral'; known: \['circle'"):
        make_leader("spiral")
    with pytest.raises(ValueError, match=r"bad arguments for leader 'circle'.*diameter"):
        make_leader("circle", diameter=3.0)
    with pytest.raises(ValueError, match=r"keyword arguments \['radius'\] given with a Leader"):
        make_leader(CircleLeader(), radius=3.0)
    with pytest.raises(TypeError, match="must be a name, a Leader or a callable, got int"):
        make_leader(7)
    leader = CircleLeader()
    assert make_leader(leader) is leader
    assert isinstance(make_leader("figure_eight"), FigureEightLeader)


def test_leader_parameter_validation():
    with pytest.raises(ValueError, match="circle radius must be > 0, got 0"):
        CircleLeader(radius=0.0)
    with pytest.raises(ValueError, match="zero-speed point"):
        FigureEightLeader(ax=0.0, ay=0.0).sample([0.0, 1.0])
