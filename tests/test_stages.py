"""Each stage of a sample (nmr_env.stages) on a block of lanes, against the scalar equations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nmr_env.channel import ChannelConfig  # noqa: E402
from nmr_env.controller import MEAS, compile_kernel, kernel_handle
from nmr_env.dynamics import RobotParams, plant_constants, step, wheel_to_body
from nmr_env.formation import (
    FormationSpec,
    blf_capped_sum,
    blf_limit,
    constraint_violated,
    relative_geometry,
    wrap_angle,
)
from nmr_env.layout import N_ROWS, L, R, group_fields
from nmr_env.sensing import SensingConfig  # noqa: E402
from nmr_env.stages.account import BLF_CAP, BLF_LIMIT, account
from nmr_env.stages.actuate import actuate
from nmr_env.stages.communicate import IDEAL, communicate
from nmr_env.stages.control import control, measurement
from nmr_env.stages.integrate import integrate
from nmr_env.stages.sense import BARRIER_EXIT, DIVERGED, EXACT, RUNNING, VIOLATED, sense
from nmr_env.trigger import TriggerConfig, apply_trigger

NB, N = 3, 3  # three teams of three followers: a tree, follower 3's parent is follower 1
PARENTS = np.array([0, 1, 1], dtype=np.int64)
NL = NB * N
_NO_CHANNEL = np.zeros((NB, N, 1, 7))
_IDEAL_CP = ChannelConfig().params(1e-3)
SPEC = FormationSpec(N, parents=tuple(PARENTS), d_des=(4.0, 3.5, 4.5), phi_des=(0.0, 0.2, -0.2))


def _put(sc, name, values):
    values = np.broadcast_to(np.asarray(values, np.float64), (NL,))
    sc[getattr(R, name) * L:getattr(R, name) * L + NL] = values


def _get(sc, name, n=NL):
    return sc[getattr(R, name) * L:getattr(R, name) * L + n].copy()


def _lane(i, t):
    return i * NB + t  # follower-major lanes


@pytest.fixture
def block():
    """A block with formation and plant rows, random poses near the formation, the leaders' rows."""
    rng = np.random.default_rng(3)
    sc = np.zeros(N_ROWS * L)
    for c, name in enumerate(group_fields("formation")):
        _put(sc, name, [SPEC.rows[i, c] for i in range(N) for _ in range(NB)])
    p = RobotParams().as_array()
    for c, name in enumerate(group_fields("plant")):
        _put(sc, name, p[c])
    for c, name in enumerate(group_fields("plant_constants")):
        _put(sc, name, plant_constants(p[0], p[1], p[2], p[3])[c])
    lead = np.stack([rng.uniform(-2, 2, NB), rng.uniform(-2, 2, NB), rng.uniform(-1, 1, NB)], axis=1)
    for t in range(NB):
        sc[R.lead_x * L + t], sc[R.lead_y * L + t], sc[R.lead_psi * L + t] = lead[t]
        sc[R.lead_cos * L + t], sc[R.lead_sin * L + t] = math.cos(lead[t, 2]), math.sin(lead[t, 2])
        sc[R.lead_v * L + t], sc[R.lead_omega * L + t] = 1.0 + t, 0.1 * t
    pose = np.zeros((NL, 3))
    for t in range(NB):
        at = {0: lead[t]}
        for i in range(N):
            parent = at[PARENTS[i]]
            back = SPEC.rows[i, 0] + rng.uniform(-0.2, 0.2)  # inside the barrier set: |z_d| < kb_d = 0.5
            ahead = parent[2] + rng.uniform(-0.3, 0.3)
            pose[_lane(i, t)] = (parent[0] - back * math.cos(ahead), parent[1] - back * math.sin(ahead),
                                 parent[2] + rng.uniform(-0.2, 0.2))
            at[i + 1] = pose[_lane(i, t)]
    for c, name in enumerate(("x", "y", "psi")):
        _put(sc, name, pose[:, c])
    _put(sc, "w1", rng.uniform(-8, 8, NL))
    _put(sc, "w2", rng.uniform(-8, 8, NL))
    _put(sc, "mask", 1.0)
    _put(sc, "tau_max", math.inf)
    return sc, lead


def _parent_pose(sc, lead, i, t):
    j = PARENTS[i]
    if j == 0:
        return lead[t]
    q = _lane(j - 1, t)
    return sc[R.x * L + q], sc[R.y * L + q], sc[R.psi * L + q]


def test_sense_measures_distance_bearing_errors_and_velocities(block):
    sc, lead = block
    sense(EXACT, sc, PARENTS, NB, N, SensingConfig().params())
    p = RobotParams()
    for t in range(NB):
        for i in range(N):
            r = _lane(i, t)
            xj, yj, psij = _parent_pose(sc, lead, i, t)
            d, phi, _ = relative_geometry(sc[R.x * L + r], sc[R.y * L + r], sc[R.psi * L + r], xj, yj, psij)
            assert sc[R.d * L + r] == pytest.approx(d, rel=1e-15)
            assert sc[R.phi * L + r] == pytest.approx(phi, rel=1e-14, abs=1e-15)
            assert sc[R.cos_phi * L + r] == pytest.approx(math.cos(phi), abs=1e-15)
            assert sc[R.z_d * L + r] == sc[R.d * L + r] - SPEC.rows[i, 0]
            assert sc[R.z_phi * L + r] == sc[R.phi * L + r] - SPEC.rows[i, 1]
            v, w = wheel_to_body(sc[R.w1 * L + r], sc[R.w2 * L + r], p.r, p.b)
            assert (sc[R.v * L + r], sc[R.omega * L + r]) == (v, w)
            assert sc[R.cos_psi * L + r] == pytest.approx(math.cos(sc[R.psi * L + r]), abs=1e-15)
            assert sc[R.stop_code * L + r] == RUNNING


def test_sense_stop_codes(block):
    sc, lead = block
    r_far, r_nan = _lane(0, 0), _lane(2, 2)
    sc[R.x * L + r_far] += 40.0  # follower 1 of team 0 far outside (7)
    sc[R.w1 * L + r_nan] = math.nan
    sense(EXACT, sc, PARENTS, NB, N, SensingConfig().params())
    codes = _get(sc, "stop_code")
    assert codes[r_far] == VIOLATED and codes[r_nan] == DIVERGED
    assert constraint_violated(sc[R.d * L + r_far], sc[R.phi * L + r_far], 3.0, 5.0, 1.0)
    # its children (followers 2 and 3) measure against the moved parent, in its own team only
    assert codes[_lane(1, 0)] == VIOLATED and codes[_lane(2, 0)] == VIOLATED
    assert codes[_lane(1, 1)] == RUNNING and codes[_lane(2, 1)] == RUNNING
    # asymmetric constraints: inside (7)-(8), outside the barrier set
    r = _lane(0, 1)
    sc[R.d_col * L + r], sc[R.d_con * L + r], sc[R.kb_d * L + r] = 0.5, 10.0, 0.01
    sense(EXACT, sc, PARENTS, NB, N, SensingConfig().params())
    assert sc[R.stop_code * L + r] == BARRIER_EXIT


def test_communicate_ideal_hands_over_the_parents_state_and_the_relative_heading(block):
    sc, lead = block
    sense(EXACT, sc, PARENTS, NB, N, SensingConfig().params())
    communicate(IDEAL, sc, PARENTS, NB, N, False, _NO_CHANNEL, 0, _IDEAL_CP)
    for t in range(NB):
        for i in range(N):
            r = _lane(i, t)
            if PARENTS[i] == 0:
                want = (sc[R.lead_v * L + t], sc[R.lead_omega * L + t], lead[t, 2])
            else:
                q = _lane(PARENTS[i] - 1, t)
                want = (sc[R.v * L + q], sc[R.omega * L + q], sc[R.psi * L + q])
            assert (sc[R.v_j * L + r], sc[R.omega_j * L + r], sc[R.psi_j * L + r]) == want
            gamma = wrap_angle(sc[R.phi * L + r] + sc[R.psi * L + r] - want[2])
            assert sc[R.gamma * L + r] == gamma
            assert sc[R.cos_gamma * L + r] == pytest.approx(math.cos(gamma), abs=1e-14)
            assert sc[R.sin_gamma * L + r] == pytest.approx(math.sin(gamma), abs=1e-14)


def _echo_law(m, params, state):  # a lane law: reads named fields, counts its calls in its state
    state[0] += 1.0
    return m[MEAS.d] + params[0] * m[MEAS.z_phi], m[MEAS.time]


ECHO = compile_kernel(_echo_law)


def test_control_calls_the_kernel_on_the_measurement_rows_and_spares_stopped_lanes(block):
    sc, _ = block
    sense(EXACT, sc, PARENTS, NB, N, SensingConfig().params())
    communicate(IDEAL, sc, PARENTS, NB, N, False, _NO_CHANNEL, 0, _IDEAL_CP)
    _put(sc, "time", np.arange(NL) * 0.5)
    dead = _lane(1, 2)
    sc[R.mask * L + dead] = 0.0
    me = measurement(sc)
    assert me.shape == (len(MEAS._fields), L) and me[MEAS.d, 4] == sc[R.d * L + 4]  # a view of the rows
    ctl = np.full((1, L), 7.0)
    saved, out = np.zeros((1, L)), np.zeros((2, L))
    control(kernel_handle(ECHO), np.array([10.0]), sc, me, ctl, saved, out, NL, True)
    for r in range(NL):
        alive = r != dead
        assert ctl[0, r] == (8.0 if alive else 7.0)  # the stopped lane keeps its controller state
        want = (sc[R.d * L + r] + 10.0 * sc[R.z_phi * L + r], 0.5 * r) if alive else (0.0, 0.0)
        assert (sc[R.w_v * L + r], sc[R.w_omega * L + r]) == want


@pytest.mark.parametrize("rule", [TriggerConfig(), TriggerConfig("absolute", lam2=0.3), TriggerConfig("every_sample"),
                                  TriggerConfig("dynamic", beta=5.0, theta=0.02, eta0=0.1)], ids=lambda c: c.mode)
def test_actuate_is_the_trigger_rule_on_command_plus_residual(rule):
    rng = np.random.default_rng(1)
    K = 300
    w = np.cumsum(rng.normal(0.0, 0.3, (K, NL)), axis=0)
    res = rng.normal(0.0, 0.2, NL)
    held_want, events_want = apply_trigger(w + res, rule, dt=1e-3)
    sc = np.zeros(N_ROWS * L)
    _put(sc, "mask", 1.0)
    _put(sc, "res_v", res)
    _put(sc, "res_omega", -res)
    tp = rule.params(1e-3)
    for k in range(K):
        _put(sc, "first", 1.0 if k == 0 else 0.0)
        _put(sc, "w_v", w[k])
        _put(sc, "w_omega", -w[k])
        actuate(sc, rule.code, tp, NL)
        np.testing.assert_array_equal(_get(sc, "u_v"), held_want[k])
        np.testing.assert_array_equal(_get(sc, "event_v") > 0, events_want[k])
        np.testing.assert_array_equal(_get(sc, "u_omega"), -held_want[k])
        np.testing.assert_array_equal(_get(sc, "cmd_v"), w[k] + res)


def test_actuate_leaves_stopped_lanes_alone():
    sc = np.zeros(N_ROWS * L)
    _put(sc, "first", 1.0)
    _put(sc, "w_v", 3.0)
    _put(sc, "u_v", 1.0)
    actuate(sc, TriggerConfig().code, TriggerConfig().params(1e-3), NL)  # mask 0: no lane runs
    assert np.all(_get(sc, "u_v") == 1.0) and not _get(sc, "event_v").any()


def test_account_adds_the_sample_to_metrics_and_period_sums():
    rng = np.random.default_rng(2)
    sc = np.zeros(N_ROWS * L)
    z_d, z_phi = rng.uniform(-0.5, 0.5, NL), rng.uniform(-0.5, 0.5, NL)
    z_d[0] = 0.9999999  # a capped BLF term
    # the true errors: what the sensors report (z_d, z_phi) does not score
    _put(sc, "z_d_true", z_d)
    _put(sc, "z_phi_true", z_phi)
    _put(sc, "z_d", rng.uniform(-0.5, 0.5, NL))
    _put(sc, "z_phi", rng.uniform(-0.5, 0.5, NL))
    _put(sc, "kb_d", 1.0)
    _put(sc, "kb_phi", 1.0)
    u = rng.normal(0, 5, NL)
    _put(sc, "u_v", u)
    _put(sc, "u_omega", 2 * u)
    _put(sc, "event_v", (np.arange(NL) % 2).astype(float))
    _put(sc, "time", 0.25)
    mask = np.ones(NL)
    mask[4] = 0.0
    _put(sc, "mask", mask)
    _put(sc, "min_iet_v", math.inf)
    account(sc, NL)
    live = mask > 0
    np.testing.assert_allclose(_get(sc, "call_err")[live], (z_d ** 2 + z_phi ** 2)[live], rtol=1e-15)
    blf = [blf_capped_sum(a, 1.0, b, 1.0, BLF_CAP) for a, b in zip(z_d, z_phi, strict=True)]
    np.testing.assert_allclose(_get(sc, "call_blf")[live], np.array(blf)[live], rtol=1e-14)
    np.testing.assert_array_equal(_get(sc, "sum_tau_v2")[live], (u * u)[live])
    np.testing.assert_array_equal(_get(sc, "peak_tau_omega")[live], np.abs(2 * u)[live])
    np.testing.assert_array_equal(_get(sc, "n_ev_v"), (np.arange(NL) % 2) * live)
    np.testing.assert_array_equal(_get(sc, "call_samples"), live.astype(float))
    for name in ("call_err", "call_blf", "sum_zd2", "n_samples", "peak_tau_v"):
        assert sc[getattr(R, name) * L + 4] == 0.0  # the stopped lane adds nothing


def test_integrate_with_sinusoidal_disturbances_is_the_plant_step(block):
    sc, _ = block
    rng = np.random.default_rng(4)
    u = rng.normal(0, 20, (NL, 2))
    _put(sc, "u_v", u[:, 0])
    _put(sc, "u_omega", u[:, 1])
    for name, value in (("dist_bias1", 0.5), ("dist_bias2", -0.2), ("dist_amp1", 2.0), ("dist_amp2", 1.5),
                        ("dist_freq", 0.7), ("dist_phase1", 0.3), ("dist_phase2", 1.1)):
        _put(sc, name, value)
    _put(sc, "time", 1.234)
    psi = _get(sc, "psi")
    _put(sc, "cos_psi", np.cos(psi))
    _put(sc, "sin_psi", np.sin(psi))
    states = np.stack([_get(sc, n) for n in ("x", "y", "psi", "w1", "w2")], axis=1)
    ph = 2 * math.pi * 0.7 * 1.234
    dist = np.tile([0.5 + 2.0 * math.sin(ph + 0.3), -0.2 + 1.5 * math.sin(ph + 1.1)], (NL, 1))
    integrate(sc, NL, 1e-3, True)
    want = step(states, u, RobotParams(), dt=1e-3, tau_dist=dist)
    got = np.stack([_get(sc, n) for n in ("x", "y", "psi", "w1", "w2")], axis=1)
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13)  # libmvec's sin vs libm's


def test_the_dynamic_rule_with_scaled_thresholds_keeps_the_margin_of_the_command_it_sent():
    """Issue 19: with an agent's threshold scale s (``trigger_action``) the rule compares the point
    ``t = u + (cmd - u) / s``; after a send the held torque is ``cmd``, so ``eta`` must grow by the
    margin ``lam |cmd| + lam2`` (the gap is then 0), not ``lam |t| + lam2``."""
    rule = TriggerConfig("dynamic", lam=0.2, lam2=0.05, beta=5.0, theta=0.02, eta0=0.0)
    tp = rule.params(1e-3)
    decay, gain = math.exp(-rule.beta * 1e-3), (1.0 - math.exp(-rule.beta * 1e-3)) / rule.beta
    sc = np.zeros(N_ROWS * L)
    _put(sc, "mask", 1.0)
    _put(sc, "th_scale_v", 4.0)
    _put(sc, "th_scale_omega", 0.5)
    _put(sc, "u_v", 1.0)
    _put(sc, "u_omega", 1.0)
    _put(sc, "w_v", np.linspace(3.0, 9.0, NL))  # every lane far past its threshold: an event
    _put(sc, "w_omega", np.linspace(-6.0, -2.0, NL))
    actuate(sc, rule.code, tp, NL, True)  # the first sample always sends
    assert np.all(_get(sc, "event_v") > 0) and np.all(_get(sc, "event_omega") > 0)
    for row, eta in (("v", "eta_v"), ("omega", "eta_omega")):
        cmd = _get(sc, f"cmd_{row}")
        np.testing.assert_array_equal(_get(sc, f"u_{row}"), cmd)
        np.testing.assert_allclose(_get(sc, eta), decay * rule.eta0 + gain * (rule.lam * np.abs(cmd) + rule.lam2),
                                   rtol=1e-12)


def test_the_written_out_blf_limit_is_the_functions_value():
    assert blf_limit(BLF_CAP) == BLF_LIMIT  # equal floats, not zeros or NaNs: the same bits
