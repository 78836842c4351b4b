"""Event-triggered actuator channel (nmr_env.trigger): the rule, its edge cases, the engine."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nmr_env.controller import ComputedTorqueController
from nmr_env.scenario import ScenarioConfig, simulate
from nmr_env.trigger import TriggerConfig, apply_trigger, inter_event_times

# Binary-exact thresholds so that "|w - u| == lam |u| + lam2" holds exactly in floating point.
EXACT = TriggerConfig(lam=0.5, lam2=0.25)


def test_first_sample_always_sends():
    for cfg in (TriggerConfig(), EXACT, TriggerConfig(mode="absolute", lam2=10.0)):
        held, events = apply_trigger([0.0, 0.0, 0.0], cfg)
        assert events.tolist() == [True, False, False]  # w = 0 = initial hold, still sent
        held, events = apply_trigger([3.0, 3.0], cfg)
        assert events[0] and held[0] == 3.0


def test_exact_threshold_sends_and_just_below_does_not():
    # u = 2 after the first send: threshold = 0.5 * 2 + 0.25 = 1.25
    for w1 in (3.25, 0.75):
        held, events = apply_trigger([2.0, w1], EXACT)
        assert events.tolist() == [True, True], w1
        assert held.tolist() == [2.0, w1]
    for w1 in (np.nextafter(3.25, 0.0), 0.75 + 1e-12):
        held, events = apply_trigger([2.0, w1], EXACT)
        assert events.tolist() == [True, False], w1
        assert held.tolist() == [2.0, 2.0]


def test_zero_held_torque_uses_threshold_lam2():
    assert apply_trigger([0.0, 0.25], EXACT)[1].tolist() == [True, True]
    assert apply_trigger([0.0, -0.25], EXACT)[1].tolist() == [True, True]
    assert apply_trigger([0.0, np.nextafter(0.25, 0.0)], EXACT)[1].tolist() == [True, False]


def test_threshold_grows_with_the_held_torque():
    # |w - u| = 0.3: sent when u = 0 (threshold 0.25), not when u = 100 (threshold 50.25)
    assert apply_trigger([0.0, 0.3], EXACT)[1][1]
    assert not apply_trigger([100.0, 100.3], EXACT)[1][1]


def test_zero_order_hold_between_events():
    w = [1.0, 1.1, 1.2, 1.3, 2.0, 2.1, -5.0]
    held, events = apply_trigger(w, EXACT)
    # thresholds: after u=1 -> 0.75; after u=2 -> 1.25; after u=-5 -> 2.75
    assert events.tolist() == [True, False, False, False, True, False, True]
    assert held.tolist() == [1.0, 1.0, 1.0, 1.0, 2.0, 2.0, -5.0]


def test_every_sample_sends_every_sample():
    w = np.random.default_rng(0).normal(size=100) * 1e-6  # far below any threshold
    held, events = apply_trigger(w, TriggerConfig(mode="every_sample"))
    assert events.all()
    np.testing.assert_array_equal(held, w)


def test_absolute_mode_ignores_the_held_magnitude():
    cfg = TriggerConfig(mode="absolute", lam=0.5, lam2=0.25)
    assert apply_trigger([100.0, 100.3], cfg)[1].tolist() == [True, True]
    assert apply_trigger([100.0, 100.25], cfg)[1].tolist() == [True, True]  # >= lam2
    assert apply_trigger([100.0, np.nextafter(100.25, 0.0)], cfg)[1].tolist() == [True, False]


def test_channels_are_independent():
    rng = np.random.default_rng(1)
    w = np.cumsum(rng.normal(size=(300, 2)), axis=0)
    held, events = apply_trigger(w, TriggerConfig())
    for c in range(2):
        h1, e1 = apply_trigger(w[:, c], TriggerConfig())
        np.testing.assert_array_equal(held[:, c], h1)
        np.testing.assert_array_equal(events[:, c], e1)
    assert 1 < events[:, 0].sum() < 300  # it neither never nor always triggers


def test_inter_event_times():
    events = np.array([True, False, False, True, True, False, True])
    np.testing.assert_allclose(inter_event_times(events, 0.1), [0.3, 0.1, 0.2])
    assert inter_event_times(np.array([True, False]), 1e-3).size == 0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"mode": "periodic"}, r"unknown trigger mode 'periodic'; known: \('relative'"),
        ({"lam": 1.0}, r"lam must lie in \[0, 1\), got 1\.0"),
        ({"lam": -0.1}, r"lam must lie in \[0, 1\), got -0\.1"),
        ({"lam": math.nan}, r"lam must lie in \[0, 1\), got nan"),
        ({"lam2": 0.0}, r"lam2 must be > 0, got 0\.0"),
        ({"lam2": -1.0}, r"lam2 must be > 0, got -1\.0"),
        ({"lam2": math.inf}, r"lam2 must be > 0, got inf"),
        ({"beta": 0.0}, r"beta must be > 0, got 0\.0"),
        ({"theta": -1.0}, r"theta must be > 0, got -1\.0"),
        ({"eta0": -0.1}, r"eta0 must be >= 0, got -0\.1"),
        ({"eta0": math.nan}, r"eta0 must be >= 0, got nan"),
        ({"beta": "fast"}, r"beta must be a number, got 'fast'"),
    ],
)
def test_trigger_config_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TriggerConfig(**kwargs)


def test_spec_defaults():
    cfg = TriggerConfig()
    assert (cfg.mode, cfg.lam, cfg.lam2) == ("relative", 0.01, 0.049)


@pytest.mark.parametrize("mode", ["relative", "absolute", "every_sample", "dynamic"])
def test_engine_applies_the_same_rule(mode):
    """The compiled engine's actuator equals the offline rule on the logged command w."""
    trigger = TriggerConfig(mode=mode, lam=0.01, lam2=0.5)
    run = simulate(ScenarioConfig(episode_seconds=2.0), ComputedTorqueController(), trigger)
    assert run.status == 0 and run.n_samples == 2000
    n_events = 0
    for w_key, u_key, ev_key, n_key in (("w_v", "tau_v", "event_v", "n_v"),
                                         ("w_omega", "tau_omega", "event_omega", "n_omega")):
        held, events = apply_trigger(run.log[w_key], trigger, dt=1e-3)  # (K, n): one column per robot
        np.testing.assert_array_equal(held, run.log[u_key])
        np.testing.assert_array_equal(events, run.log[ev_key] == 1.0)
        assert [m[n_key] for m in run.metrics] == events.sum(axis=0).tolist()
        n_events += events.sum()
    if mode == "every_sample":
        assert n_events == 2 * 4 * 2000
    else:
        assert n_events < 2 * 4 * 2000 / 2  # the trigger really saves transmissions


# ---------------------------------------------------------------------------
# Girard's dynamic rule (IEEE TAC 2015)
# ---------------------------------------------------------------------------

DYNAMIC = TriggerConfig("dynamic", lam=0.01, lam2=0.049, beta=10.0, theta=0.05, eta0=0.2)


def _walk(k=4000, seed=0):
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.normal(0.0, 0.05, (k, 3)), axis=0)


def test_dynamic_rule_follows_its_internal_variable():
    w = _walk()
    dt = 1e-3
    held, events, eta = apply_trigger(w, DYNAMIC, dt=dt, return_eta=True)
    a = math.exp(-DYNAMIC.beta * dt)
    b = (1.0 - a) / DYNAMIC.beta
    u = np.zeros(3)
    e = np.full(3, DYNAMIC.eta0)
    for k in range(w.shape[0]):  # the rule of the module docstring, written out
        m = DYNAMIC.lam * np.abs(u) + DYNAMIC.lam2 - np.abs(w[k] - u)
        fire = (k == 0) | (e + DYNAMIC.theta * m < 0.0)
        u = np.where(fire, w[k], u)
        m = np.where(fire, DYNAMIC.lam * np.abs(w[k]) + DYNAMIC.lam2, m)
        e = a * e + b * m
        np.testing.assert_array_equal(events[k], fire)
        np.testing.assert_allclose(eta[k], e, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(held[events], w[events])


def test_dynamic_eta_stays_nonnegative_and_it_sends_only_where_the_static_rule_would():
    w = _walk(seed=3)
    for theta in (0.002, 0.05, 1.0):
        cfg = TriggerConfig("dynamic", beta=10.0, theta=theta, eta0=0.0)
        held, events, eta = apply_trigger(w, cfg, return_eta=True)
        assert eta.min() >= 0.0
        u = np.vstack([np.zeros(3), held[:-1]])  # the value held before each sample
        static = np.abs(w - u) >= cfg.lam * np.abs(u) + cfg.lam2
        assert not (events[1:] & ~static[1:]).any()


def test_dynamic_rule_sends_less_as_theta_shrinks_and_approaches_the_relative_rule():
    w = _walk(seed=5)
    counts = [apply_trigger(w, TriggerConfig("dynamic", theta=th))[1].sum() for th in (0.002, 0.02, 0.2, 1e6)]
    assert counts == sorted(counts) and counts[0] < counts[-1]
    assert counts[-1] == apply_trigger(w, TriggerConfig())[1].sum()  # theta -> inf: the relative rule


def test_dynamic_theta_below_the_discrete_bound_is_rejected():
    cfg = TriggerConfig("dynamic", beta=100.0, theta=1e-3)
    with pytest.raises(ValueError, match=r"theta=0\.001 is too small for dt=0\.001.* = 0\.00105171 s"):
        cfg.params(1e-3)
    cfg.params(1e-4)  # fine at a finer sample period


def test_dynamic_rule_in_the_paper_scenario_fires_no_more_than_the_static_one_and_is_deterministic():
    from baselines import make_baseline

    controller, relative = make_baseline("paper")
    runs = {}
    for name, trigger in (("relative", relative), ("dynamic", DYNAMIC), ("dynamic_again", DYNAMIC)):
        runs[name] = simulate(ScenarioConfig(), controller, trigger)
    stat, dyn = runs["relative"], runs["dynamic"]
    assert dyn.status == 0 and dyn.n_samples == 20_000 and dyn.team["violations"] == 0
    assert dyn.team["n_v"] + dyn.team["n_omega"] <= stat.team["n_v"] + stat.team["n_omega"]
    assert min(dyn.log["eta_v"].min(), dyn.log["eta_omega"].min()) >= 0.0
    for key in dyn.log:
        np.testing.assert_array_equal(dyn.log[key], runs["dynamic_again"].log[key])


@pytest.mark.parametrize(("trigger", "match"), [
    ({"mode": "relative", "command": "x"}, r"trigger\.mode = 'relative' with \{'command': 'x'\}: .*command"),
    ({"mode": "dynamic", "beta": -1.0},
     r"trigger\.mode = 'dynamic' with \{'beta': -1\.0\}: trigger beta must be > 0, got -1\.0"),
])
def test_a_bad_parameter_of_a_named_rule_names_the_field(trigger, match):
    from nmr_env.formation_v0 import parallel_env

    with pytest.raises((TypeError, ValueError), match=match):
        parallel_env(trigger=trigger)
