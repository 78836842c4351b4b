"""The error-events plane: dominance (means decide, ties do not dominate, intervals grade), the
expert's lambda sweep, and the report's Pareto section and figures."""

from __future__ import annotations

import math

import numpy as np
import pytest

from training.reports.report import Dominance, ParetoPoint, dominance, pareto_points

nan = math.nan


def _by_name(points):
    return {d.point.policy: d for d in dominance(points)}


def test_dominance_needs_both_metrics_strictly_lower():
    pts = [ParetoPoint("a", 100, 0, 0.02, 0), ParetoPoint("b", 200, 0, 0.03, 0),  # a dominates b
           ParetoPoint("c", 50, 0, 0.05, 0),  # fewer events, more error: neither
           ParetoPoint("d", 100, 0, 0.04, 0),  # ties a's events: a does not dominate it, c does not either
           ParetoPoint("e", 300, 0, 0.01, 0)]
    d = _by_name(pts)
    assert d["b"].dominated_by == ("a",) and not d["b"].on_front
    assert d["d"].dominated_by == () and d["d"].on_front
    assert d["a"].on_front and d["c"].on_front and d["e"].on_front
    assert all(isinstance(x, Dominance) for x in d.values())


def test_identical_points_do_not_dominate_each_other():
    # a zero residual and its expert give the same episodes: a tie, both on the front
    d = _by_name([ParetoPoint("expert", 13184, 0, 0.0734, 0), ParetoPoint("zero", 13184, 0, 0.0734, 0)])
    assert d["expert"].on_front and d["zero"].on_front


def test_intervals_grade_but_do_not_decide():
    base = ParetoPoint("b", 1000, 50, 0.030, 0.002)
    clear = ParetoPoint("clear", 800, 50, 0.020, 0.002)  # gaps 200 > 100, 0.010 > 0.004
    close = ParetoPoint("close", 950, 50, 0.020, 0.002)  # events gap 50 < 100: overlapping intervals
    unknown = ParetoPoint("unknown", 500, nan, 0.010, nan)  # one seed: no interval
    d = _by_name([base, clear, close, unknown])
    assert d["b"].dominated_by == ("unknown", "clear", "close")  # by increasing RMS z_d
    assert d["b"].clear == ("clear",)
    assert clear.clearly_dominates(base) and not close.clearly_dominates(base)
    assert not unknown.clearly_dominates(base) and unknown.dominates(base)


def _doc(rows, scenarios=("paper",), policies=("p", "q")):
    summary = [{"policy": p, "scenario": s, "metric": m, "mean": v, "ci95": c, "n": 2}
               for (p, s, m), (v, c) in rows.items()]
    return {"meta": {"policies": list(policies), "scenarios": {s: {} for s in scenarios}, "seeds": [1, 2]},
            "summary": summary}


def test_pareto_points_read_the_summary_in_policy_order():
    doc = _doc({("q", "paper", "events"): (10.0, 1.0), ("q", "paper", "rms_zd"): (0.1, 0.01),
                ("p", "paper", "events"): (20.0, 0.0), ("p", "paper", "rms_zd"): (nan, nan)})
    assert pareto_points(doc, "paper") == [ParetoPoint("q", 10.0, 1.0, 0.1, 0.01)]  # p has no finite error
    with pytest.raises(ValueError, match=r"scenario 'mars' is not in the evaluation; it has \['paper'\]"):
        pareto_points(doc, "mars")


def test_lambda_sweep_policies_and_bad_values():
    from training.evaluate import LAMBDA_SWEEP, lambda_sweep

    pols = lambda_sweep([0.05, 0.2])
    assert [p.name for p in pols] == ["expert_lam0.05", "expert_lam0.2"]
    assert pols[0].env == {"base_controller": "paper", "trigger": {"mode": "relative", "lam": 0.05}}
    assert pols[0].act is None
    assert 0.01 not in LAMBDA_SWEEP and list(LAMBDA_SWEEP) == sorted(LAMBDA_SWEEP)
    for bad in (1.0, -0.1, nan):
        with pytest.raises(ValueError, match=rf"lambda sweep value {bad!r} is invalid; allowed: 0 <= lambda < 1"):
            lambda_sweep([bad])
    for bad in ("0.1", True, None):
        with pytest.raises(ValueError, match=r"is not a number"):
            lambda_sweep([bad])
    with pytest.raises(ValueError, match=r"lambda sweep value 0.05 is given twice"):
        lambda_sweep([0.05, 0.05])


def test_the_classical_baselines_are_evaluation_policies():
    from training.evaluate import CLASSICAL, make_policy

    assert {"expert", "computed_torque", "computed_torque_ff", "paper_tuned"} <= set(CLASSICAL)
    assert make_policy("paper_tuned").env == {"base_controller": "paper_tuned", "trigger": {"mode": "relative"}}
    assert make_policy("computed_torque_ff").env["base_controller"] == "computed_torque_ff"


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    pytest.importorskip("torch")
    from training.evaluate import evaluate_main

    out = tmp_path_factory.mktemp("pareto")
    doc = evaluate_main(["expert", "computed_torque_ff"], out, n_seeds=2, scenarios=["paper", "random_init"],
                        lambda_sweep_values=[0.05], sweep_seeds=1, front_families=["expert"])
    return out, doc


def test_the_sweep_runs_on_its_seeds_and_is_named_in_the_results(swept):
    _, doc = swept
    meta = doc["meta"]
    assert meta["policies"] == ["expert", "computed_torque_ff", "expert_lam0.05"]
    sweep = meta["sweeps"]["expert"]
    assert sweep["parameter"] == "trigger.lam" and sweep["seeds"] == [100_000]
    assert sweep["points"] == {"expert": 0.01, "expert_lam0.05": 0.05}
    seeds = {(e["policy"], e["seed"]) for e in doc["episodes"]}
    assert ("expert_lam0.05", 100_000) in seeds and ("expert_lam0.05", 100_001) not in seeds
    assert ("expert", 100_001) in seeds
    eps = {(e["policy"], e["scenario"], e["seed"]): e["team"] for e in doc["episodes"]}
    # a larger relative threshold sends fewer commands at about the same error
    lam, ref = eps[("expert_lam0.05", "paper", 100_000)], eps[("expert", "paper", 100_000)]
    assert lam["events"] < 0.5 * ref["events"] and lam["rms_zd"] == pytest.approx(ref["rms_zd"], rel=0.02)


def test_the_report_draws_and_tabulates_the_plane(swept):
    out, _ = swept
    report = (out / "report.md").read_text()
    assert "## Error-events plane (Pareto)" in report
    assert "### paper: dominance" in report and "### random_init: dominance" in report
    assert "`expert`'s λ sweep (`expert_lam<λ>`, λ = 0.01, 0.05" in report and "ran on 1 of the 2 seeds" in report
    dominance = report.split("### paper: dominance")[1].split("###")[0]
    assert "| `expert` |" in dominance and "| `expert_lam0.05` |" not in dominance  # the sweep is a curve, no row
    for scen in ("paper", "random_init"):
        png = out / f"fig_pareto_{scen}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"({png.name})" in report


def test_bad_sweep_settings_are_refused_before_any_episode(tmp_path):
    pytest.importorskip("torch")
    from training.evaluate import evaluate_main

    with pytest.raises(ValueError, match=r"sweep_seeds = 3 is invalid; allowed: an integer in 1 .. 2"):
        evaluate_main(["expert"], tmp_path, n_seeds=2, lambda_sweep_values=[0.05], sweep_seeds=3)
    with pytest.raises(ValueError, match=r"lambda sweep value 2.0 is invalid"):
        evaluate_main(["expert"], tmp_path, n_seeds=2, lambda_sweep_values=[2.0])
    assert not any(tmp_path.iterdir())


def test_the_main_job_refuses_more_sweep_seeds_than_seeds_before_training(capsys):
    pytest.importorskip("stable_baselines3")
    from training.main import main

    with pytest.raises(SystemExit):
        main(["--n-seeds", "4", "--sweep-seeds", "5", "--out", "/nonexistent/never"])
    assert "--sweep-seeds 5 is invalid; allowed: 1 .. --n-seeds (4)" in capsys.readouterr().err


def test_cost_check_reads_the_limit_and_grades_by_the_interval():
    from training.reports.report import _cost_section, cost_check

    doc = _doc({("lag", "paper", "cost_per_follower"): (4.0, 0.5), ("lag", "paper", "rms_zd"): (0.05, 0.0),
                ("expert", "paper", "rms_zd"): (0.1, 0.0),
                ("lag", "held", "cost_per_follower"): (4.8, 0.5), ("lag", "held", "rms_zd"): (0.2, 0.0),
                ("expert", "held", "rms_zd"): (0.1, 0.0),
                ("lag", "tree", "cost_per_follower"): (6.0, nan), ("lag", "tree", "rms_zd"): (0.2, 0.0)},
               scenarios=("paper", "tree"), policies=("expert", "lag"))
    doc["meta"]["held_out"] = {"held": {}}
    with pytest.raises(ValueError, match="'lag' has no cost limit"):
        cost_check(doc, "lag")
    doc["meta"]["cost_limits"] = {"lag": 5.0}
    rows = {r["scenario"]: r for r in cost_check(doc, "lag")}
    assert list(rows) == ["paper", "tree", "held"]  # named worlds, then the held-out sets
    assert rows["paper"]["cost_ok"] and rows["paper"]["cost_ci_ok"]
    assert rows["paper"]["rms_zd_vs_expert"] == pytest.approx(-0.5)
    assert rows["held"]["cost_ok"] and not rows["held"]["cost_ci_ok"]  # 4.8 + 0.5 > 5
    assert not rows["tree"]["cost_ok"] and math.isnan(rows["tree"]["rms_zd_vs_expert"])  # no expert row
    text = "\n".join(_cost_section(doc))
    assert "within its cost limit on 2 of 3 scenarios (not on tree)" in text


def test_trigger_usage_counts_steps_at_the_bound():
    from types import SimpleNamespace

    from training.reports.report import _trigger_section, trigger_usage

    act = np.zeros((10, 4, 4))
    act[:, :, 2] = 1.5  # clipped to 1: at the bound
    act[:5, :, 3] = 0.95
    act[5:7, :, 3] = -0.95
    traced = SimpleNamespace(policy="trig", scenario="paper", seed=1, trace={"action": act})
    residual = SimpleNamespace(policy="res", scenario="paper", seed=1, trace={"action": np.zeros((10, 4, 2))})
    fixed = SimpleNamespace(policy="trig_fixed1", scenario="paper", seed=1, trace={"action": act})
    rows = trigger_usage([traced, residual, fixed, SimpleNamespace(policy="x", scenario="paper", seed=1, trace=None)],
                         skip=["trig_fixed1"])
    assert [(r["policy"], r["at_bound"], r["at_lower"]) for r in rows] == [("trig", (1.0, 0.5), (0.0, 0.2))]
    assert rows[0]["mean"] == pytest.approx((1.0, 0.285))
    meta = {"sweeps": {"trig": {"points": {"trig_fixed1": 1.0}}}}
    row = "| `trig` | paper | 100.0% | 50.0% | 0.0% | 20.0% | +1.000 | +0.285 |"
    assert row in "\n".join(_trigger_section([traced, fixed], meta))


def test_a_results_file_without_a_front_reads_the_evaluations_classical_baselines():
    # front.py repeats evaluate.CLASSICAL for results files written before meta["front"] (it reads
    # results files without importing the evaluation)
    from training.evaluate import CLASSICAL
    from training.reports.front import FALLBACK_CLASSICAL

    assert tuple(FALLBACK_CLASSICAL) == tuple(CLASSICAL)
