"""Closed-loop tests of the paper's controller on the paper scenario (issue 3, "Tests").

Bands are the values measured with ``python -m baselines.reproduce_paper`` (seed 0, SPEC section
5 scenario; see ``docs/reproduction/`` and ``docs/paper_deviations.md``), asserted with a margin
so that a harmless numerical change passes and a wrong equation does not:

- max |z_d| after 1 s, nominal: measured 0.1003 m, asserted < 0.13 m;
- max |z_phi| after 1 s, nominal: measured 0.0057 rad, asserted < 0.008 rad;
- saving_per_channel, team / worst follower: measured 91.8 % / 91.3 %, asserted >= 75 % (issue 3);
- team rms z_d, z_phi, event-triggered vs continuous: measured +0.03 % / -0.00 %, asserted within
  1 % (issue 3); per follower rms z_d within 1 % (measured <= 0.08 %) and rms z_phi within 2 %
  (measured <= 1.7 %, robot 4, whose rms z_phi is only 2.4 mrad);
- printed ``+sigma`` law (36)-(37): measured violation of (7)-(8) at ~12 s with torques ~1e5 N m,
  asserted status != ok before 20 s and peak torque > 1e4 N m;
- robustness runs: worst measured max |z_d| / |z_phi| after 1 s 0.134 m / 0.026 rad, asserted
  < 0.18 m / 0.035 rad, and no violation.

The printed-law test is the regression test of SPEC's [fix] of (36)-(37): the law as printed,
``G_dot = Gamma (z phi + sigma G)``, grows the weights like ``exp(Gamma sigma t)`` and must keep
failing; if it ever passes, the switch between the two laws is broken.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from baselines import make_baseline
from baselines.reproduce_paper import main as reproduce_main
from nmr_env.scenario import Rollout, ScenarioConfig, simulate

SETTLE_S = 1.0
N_SAMPLES = 20000
BAND_ZD = 0.13  # measured 0.1003 m
BAND_ZPHI = 0.008  # measured 0.0057 rad
ROBUST_BAND_ZD = 0.18  # worst measured 0.134 m (spread_20%, seed 0)
ROBUST_BAND_ZPHI = 0.035  # worst measured 0.026 rad (asymmetric damping)
MIN_SAVING_PER_CHANNEL = 0.75


def _run(name: str, scenario: ScenarioConfig | None = None, seed: int = 0) -> Rollout:
    controller, trigger = make_baseline(name)
    return simulate(scenario or ScenarioConfig(), controller, trigger, seed=seed)


def _band(rollout: Rollout) -> tuple[float, float]:
    keep = rollout.t >= SETTLE_S
    return float(np.abs(rollout.log["z_d"][keep]).max()), float(np.abs(rollout.log["z_phi"][keep]).max())


def _assert_kept(rollout: Rollout) -> None:
    assert rollout.status == 0, f"episode ended with status {rollout.status} at sample {rollout.n_samples}"
    assert rollout.n_samples == N_SAMPLES
    assert rollout.team["violations"] == 0
    assert rollout.team["max_zd_ratio"] < 1.0 and rollout.team["max_zphi_ratio"] < 1.0


@pytest.fixture(scope="module")
def paper_run() -> Rollout:
    return _run("paper")


@pytest.fixture(scope="module")
def continuous_run() -> Rollout:
    return _run("paper_continuous")


def test_paper_scenario_keeps_the_constraints(paper_run):
    _assert_kept(paper_run)
    d = paper_run.log["d"]
    assert np.all((d > 3.0) & (d < 5.0))
    assert np.all(np.abs(paper_run.log["phi"]) < 1.0)


def test_errors_settle_into_a_small_band(paper_run):
    zd, zphi = _band(paper_run)
    assert zd < BAND_ZD, f"max |z_d| after {SETTLE_S} s = {zd:.4f} m (measured 0.1003)"
    assert zphi < BAND_ZPHI, f"max |z_phi| after {SETTLE_S} s = {zphi:.5f} rad (measured 0.0057)"


def test_event_trigger_saves_updates_at_the_cost_of_under_one_percent_error(paper_run, continuous_run):
    assert paper_run.team["saving_per_channel"] >= MIN_SAVING_PER_CHANNEL
    for m in paper_run.metrics:
        assert m["saving_per_channel"] >= MIN_SAVING_PER_CHANNEL
    # Continuous updating sends every sample on both channels: the reference of both ratios.
    assert continuous_run.team["n_v"] == continuous_run.team["n_omega"] == 4 * N_SAMPLES
    assert continuous_run.team["saving_per_channel"] == 0.0
    assert continuous_run.team["saving_paper"] == -1.0
    for key in ("rms_zd", "rms_zphi"):
        et, ct = paper_run.team[key], continuous_run.team[key]
        assert et == pytest.approx(ct, rel=0.01), f"team {key}: ET {et:.5f} vs continuous {ct:.5f}"
    # Per follower: 1 % on z_d; 2 % on z_phi, because robot 4's rms z_phi is only 2.4 mrad and the
    # held tau_omega moves in lambda2-sized (0.05 N m) steps, which shifts it by -1.7 % (measured).
    for m_et, m_ct in zip(paper_run.metrics, continuous_run.metrics, strict=True):
        assert m_et["rms_zd"] == pytest.approx(m_ct["rms_zd"], rel=0.01)
        assert m_et["rms_zphi"] == pytest.approx(m_ct["rms_zphi"], rel=0.02)


def test_printed_sigma_law_diverges():
    """Regression test of SPEC's [fix] of (36)-(37): the printed ``+sigma`` law must fail."""
    r = _run("paper_printed")
    failed = r.status != 0 or not np.all(np.isfinite(r.log["z_d"]))
    assert failed and r.n_samples < N_SAMPLES, "the printed +sigma law survived 20 s"
    peak = max(max(m["peak_tau_v"], m["peak_tau_omega"]) for m in r.metrics)
    assert peak > 1e4, f"peak torque {peak:.3g} N m: no blow-up (corrected law peaks at ~400 N m)"


# Fixed +-20 % patterns of the true plant (the controller keeps the nominal parameters).
_ALL = ("b", "a", "r", "m_c", "m_w", "I_c", "I_w", "I_m", "d11", "d22")
PARAM_PATTERNS = {
    "all_+20%": dict.fromkeys(_ALL, 1.2),
    "all_-20%": dict.fromkeys(_ALL, 0.8),
    "light_overdamped": {"m_c": 0.8, "I_c": 0.8, "d11": 1.2, "d22": 1.2},
    "asymmetric_damping": {"d11": 1.2, "d22": 0.8},
    "small_wheels_wide": {"r": 0.8, "b": 1.2},
}
ROBUST_SCENARIOS = [
    *[pytest.param({"param_scale": p}, 0, id=name) for name, p in PARAM_PATTERNS.items()],
    *[pytest.param({"param_spread": 0.2}, seed, id=f"spread_20%-seed{seed}") for seed in (0, 1, 2)],
    pytest.param({"disturbance_amplitude": 5.0, "disturbance_frequency": 0.5}, 0, id="wheel_disturbance_5Nm"),
    pytest.param({"disturbance_amplitude": 5.0, "disturbance_random": True, "param_spread": 0.2}, 1,
                 id="random_5Nm+spread_20%"),
]


@pytest.mark.parametrize(("overrides", "seed"), ROBUST_SCENARIOS)
def test_robustness_keeps_the_constraints(overrides, seed):
    r = _run("paper", ScenarioConfig(**overrides), seed=seed)
    _assert_kept(r)
    zd, zphi = _band(r)
    assert zd < ROBUST_BAND_ZD and zphi < ROBUST_BAND_ZPHI, f"band {zd:.4f} m / {zphi:.4f} rad"
    assert r.team["saving_per_channel"] >= MIN_SAVING_PER_CHANNEL


FOLLOWER_KEYS = {
    "n_v", "n_omega", "saving_paper", "saving_per_channel", "rms_zd", "rms_zphi", "final_zd", "final_zphi",
    "max_zd_ratio", "max_zphi_ratio", "min_inter_event_s", "peak_tau_v", "peak_tau_omega",
}
FIGURES = (
    "fig03_trajectories.png", "fig04_zd.png", "fig05_zphi.png", "fig06_torques.png", "fig07_trigger_tau_v.png",
    "fig08_trigger_tau_omega.png", "fig09_sweep.png", "fig10_case2_zd.png", "fig11_case2_zphi.png",
    "fig_zero_crossings.png",
)
TABLES = ("table3.md", "baselines.md", "robustness.md", "sweep.md", "case2.md", "trigger_analysis.md", "index.md")


def test_reproduce_command_writes_results_tables_and_figures(tmp_path, capsys):
    assert reproduce_main(["--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert str(tmp_path / "results.json") in printed  # the command reports its output paths
    for name in (*FIGURES, *TABLES, "results.json"):
        assert (tmp_path / name).is_file(), name
    for name in FIGURES:
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name

    results = json.loads((tmp_path / "results.json").read_text())
    for name in ("paper", "paper_continuous", "paper_no_barrier", "computed_torque", "paper_printed"):
        run = results["runs"][name]
        assert len(run["followers"]) == 4
        for follower in run["followers"]:
            assert set(follower) >= FOLLOWER_KEYS, FOLLOWER_KEYS - set(follower)
        assert {"n_v", "n_omega", "saving_paper", "saving_per_channel", "violations"} <= set(run["team"])
        assert isinstance(run["violations"], int) and run["status"] in {"ok", "constraint_violated",
                                                                          "diverged", "barrier_exit"}
    paper = results["runs"]["paper"]
    assert paper["status"] == "ok" and paper["violations"] == 0
    assert paper["team"]["n_v"] == sum(f["n_v"] for f in paper["followers"])
    assert math.isclose(paper["team"]["saving_per_channel"],
                        1 - (paper["team"]["n_v"] + paper["team"]["n_omega"]) / (2 * 4 * N_SAMPLES))
    assert results["runs"]["paper_printed"]["status"] != "ok"
    assert {r["baseline"] for r in results["robustness"]} == {"paper", "paper_continuous", "paper_no_barrier",
                                                              "computed_torque"}
    table3 = (tmp_path / "table3.md").read_text()
    for paper_number in ("662", "1608", "212", "1196", "3179", "6282", "88.65%", "92.96%", "88.17%"):
        assert paper_number in table3
    assert "saving_paper" in table3 and "saving_per_channel" in table3

    # the committed reproduction is this command's output, byte for byte, on any machine (the math is
    # deterministic: nmr_env.detmath); figures are not compared (matplotlib's bytes are its own)
    committed = Path(__file__).resolve().parents[1] / "docs" / "reproduction"
    for name in ("results.json", *TABLES):
        assert (tmp_path / name).read_bytes() == (committed / name).read_bytes(), (
            f"docs/reproduction/{name} differs from what reproduce_paper writes: regenerate it with "
            "`python -m baselines.reproduce_paper --out docs/reproduction` in the change that alters it")
