"""The classical front: its hull, a policy placed on it and paired over seeds, the verdicts, the
families' sweeps, the front's extension in an evaluation, and its README table."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from training.reports.front import (
    FrontPoint,
    build_front,
    compare,
    compare_all,
    episode_table,
    front_members,
    lower_front,
    unspanned,
    unspanned_families,
)
from training.stats import mean_ci95

ROOT = Path(__file__).resolve().parents[1]


def _episodes(points, seeds=(1, 2, 3), scenario="s"):
    """Episodes of ``name -> (events, rms_zd per seed, rms_zphi, peak)`` (one value or one per seed)."""
    def pick(v, k):
        return v[k] if isinstance(v, (list, tuple)) else v

    out = []
    for name, (events, zd, zphi, peak) in points.items():
        for k, seed in enumerate(seeds):
            out.append({"policy": name, "scenario": scenario, "seed": seed,
                        "team": {"events": pick(events, k), "rms_zd": pick(zd, k), "rms_zphi": pick(zphi, k),
                                 "peak_wheel_tau": pick(peak, k), "violations": 0}})
    return out


def _doc(points, classical, seeds=(1, 2, 3), tau_max=None):
    policies = list(points)
    return {"meta": {"policies": policies, "scenarios": {"s": {}}, "seeds": list(seeds),
                     "front": {"families": ["f"], "points": list(classical), "seeds": list(seeds), "extended": [],
                               "unspanned": {}, "tau_max": tau_max or {}}},
            "summary": [], "episodes": _episodes(points, seeds)}


def test_the_front_is_the_lower_convex_hull_down_to_the_lowest_error():
    pts = [FrontPoint("a", 1000, 0.07), FrontPoint("b", 2000, 0.03), FrontPoint("c", 3000, 0.029),
           FrontPoint("above_chord", 1500, 0.06),  # above the chord a-b: a mixture of a and b beats it
           FrontPoint("d", 4000, 0.02), FrontPoint("worse_later", 9000, 0.025),  # more events, more error
           FrontPoint("tie_events", 1000, 0.08)]  # a's events, more error
    hull = lower_front(pts)
    assert [p.policy for p in hull] == ["a", "b", "d"]  # c lies above the chord b-d
    # a point on a segment adds nothing: the mixture of its neighbours reaches it already
    line = [FrontPoint("p", 0, 0.3), FrontPoint("mid", 1, 0.2), FrontPoint("q", 2, 0.1)]
    assert [p.policy for p in lower_front(line)] == ["p", "q"]
    with pytest.raises(ValueError, match=r"at least one classical point"):
        lower_front([])
    with pytest.raises(ValueError, match=r"\['n'\] have no finite"):
        lower_front([FrontPoint("n", math.nan, 0.1)])


def test_the_front_between_vertices_is_a_mixture_and_flat_beyond_the_last():
    doc = _doc({"a": (1000, 0.07, 0.02, 1.0), "b": (2000, 0.03, 0.02, 1.0)}, ["a", "b"])
    front = build_front(episode_table(doc["episodes"]), ["a", "b"], "s", [1, 2, 3])
    mix = front.at(1250)
    assert (mix.low.policy, mix.high.policy, mix.weight) == ("a", "b", 0.25)
    assert front.rms_zd_at(1250) == pytest.approx(0.75 * 0.07 + 0.25 * 0.03)
    assert front.rms_zd_at(50_000) == 0.03 and front.at(50_000).names() == "b"
    assert front.at(999) is None and math.isnan(front.rms_zd_at(999))


def test_a_policy_dominated_by_a_swept_point_and_by_no_named_one_is_dominated():
    # the case: no named classical point beats the learned policy (each sends more events),
    # a point of a family's lambda sweep does
    points = {"expert": (13184, 0.0734, 0.024, 300.0), "ct_ff": (14013, 0.0237, 0.021, 300.0),
              "ct_ff_lam0.2": (2213, 0.0240, 0.021, 300.0), "learned": (2625, 0.0579, 0.024, 300.0)}
    doc = _doc(points, ["expert", "ct_ff", "ct_ff_lam0.2"])
    (front, rows), = compare_all(doc, ["learned"], ["s"]).values()
    c = rows[0]
    assert c.verdict == "above" and not c.not_dominated and c.label == "above (clear)"
    # the front there mixes the swept point with a little of ct_ff (lower error, many more events)
    w = (2625 - 2213) / (14013 - 2213)
    assert c.mixture.low.policy == "ct_ff_lam0.2" and c.mixture.weight == pytest.approx(w)
    assert c.front_rms_zd == pytest.approx((1 - w) * 0.0240 + w * 0.0237)


def test_the_gap_is_paired_over_seeds():
    # a and b differ per seed; the policy sits at events 1500 (weight 0.5): each seed's front is the
    # mean of a's and b's error on that seed, and the interval is the paired differences'
    a_zd, b_zd, p_zd = [0.07, 0.08, 0.06], [0.03, 0.05, 0.01], [0.040, 0.053, 0.027]
    doc = _doc({"a": (1000, a_zd, 0.02, 1.0), "b": (2000, b_zd, 0.02, 1.0), "p": (1500, p_zd, 0.01, 1.0)},
               ["a", "b"])
    (_, rows), = compare_all(doc, ["p"], ["s"]).values()
    c = rows[0]
    diff = [p - 0.5 * (a + b) for a, b, p in zip(a_zd, b_zd, p_zd, strict=True)]
    assert c.mixture.weight == 0.5 and c.n_seeds == 3
    assert (c.gap, c.gap_ci) == pytest.approx(mean_ci95(diff))
    # the unpaired spread (the front's own seed-to-seed variation) would be far wider
    assert c.gap_ci < mean_ci95(p_zd)[1]
    assert c.verdict == "below" and c.clear and c.not_dominated and c.label == "below (clear)"


def test_beyond_the_span_is_not_judged_and_a_win_that_pays_is_no_win():
    points = {"a": (1000, 0.03, 0.02, 10.0), "b": (4000, 0.02, 0.02, 10.0),
              "few": (500, 0.05, 0.01, 10.0),  # fewer events than the coarsest classical point
              "zphi": (2000, 0.01, 0.05, 10.0),  # lower error, bought with z_phi
              "torque": (2000, 0.01, 0.01, 80.0)}  # lower error, bought with torque beyond tau_max
    doc = _doc(points, ["a", "b"], tau_max={"torque": 50.0})
    rows = {c.policy: c for c in compare_all(doc, ["few", "zphi", "torque"], ["s"])["s"][1]}
    assert rows["few"].verdict == "beyond" and not rows["few"].not_dominated
    assert rows["few"].label == "beyond its span" and math.isnan(rows["few"].gap)
    assert rows["zphi"].verdict == "below" and not rows["zphi"].not_dominated
    assert rows["zphi"].label == "below (clear), but pays (z_phi)"
    assert rows["torque"].label == "below (clear), but pays (torque)" and rows["torque"].tau_max == 50.0
    assert unspanned(episode_table(doc["episodes"]), ["a", "b"], ["few", "zphi"], ["s"], [1, 2, 3]) == {"s": ["few"]}


def test_a_mixture_of_two_classical_points_that_is_no_worse_in_all_three_metrics_dominates():
    # a is cheap and bearing-tight, b precise and bearing-loose; their even mixture (2000, 0.02, 0.02) is
    # no worse than "p" in events, z_d and z_phi, though neither point alone is; "q" has less z_d than any
    # mixture at 2,000 events or fewer, and "r" pays z_phi against the z_d-best mixture but nothing
    # classical is as good in all three
    points = {"a": (1000, 0.03, 0.01, 1.0), "b": (3000, 0.01, 0.03, 1.0), "p": (2000, 0.021, 0.021, 1.0),
              "q": (2000, 0.019, 0.021, 1.0), "r": (2000, 0.019, 0.0205, 1.0)}
    rows = {c.policy: c for c in compare_all(_doc(points, ["a", "b"]), ["p", "q", "r"], ["s"])["s"][1]}
    assert rows["p"].dominator == ("a", "b", pytest.approx(0.5)) and rows["p"].pareto_dominated
    assert rows["q"].dominator is None and rows["q"].verdict == "below"
    assert rows["r"].label == "below (clear), but pays (z_phi)" and not rows["r"].pareto_dominated
    single = {"a": (1000, 0.03, 0.01, 1.0), "p": (1500, 0.031, 0.01, 1.0)}
    (row,) = compare_all(_doc(single, ["a"]), ["p"], ["s"])["s"][1]
    assert row.dominator == ("a", "a", 0.0)  # one point alone


def test_a_family_whose_own_curve_stops_above_a_policys_events_is_short_there():
    # the front (a, b) spans the policy at 2,000 events, but family g's coarsest point (b, 4,000
    # events) does not: a front segment from a to b would pass where g was never run
    points = {"a": (1000, 0.03, 0.02, 10.0), "b": (4000, 0.02, 0.02, 10.0), "p": (2000, 0.025, 0.02, 10.0)}
    table = episode_table(_doc(points, ["a", "b"])["episodes"])
    assert unspanned(table, ["a", "b"], ["p"], ["s"], [1, 2, 3]) == {}
    assert unspanned_families(table, {"f": ["a"], "g": ["b"]}, ["p"], ["s"], [1, 2, 3]) == {"g": ["s"]}
    assert unspanned_families(table, {"f": ["a"], "g": ["b", "a"]}, ["p"], ["s"], [1, 2, 3]) == {}
    assert unspanned_families(table, {"g": ["b"]}, ["p"], ["elsewhere"], [1, 2, 3]) == {}


def test_a_results_file_without_the_torque_metric_is_not_held_against_a_policy():
    eps = _episodes({"a": (1000, 0.03, 0.02, 1.0), "b": (4000, 0.02, 0.02, 1.0), "p": (2000, 0.01, 0.01, 1.0)})
    for e in eps:
        del e["team"]["peak_wheel_tau"]
    doc = _doc({}, ["a", "b"])
    doc["episodes"] = eps
    c = compare_all(doc, ["p"], ["s"])["s"][1][0]
    assert math.isnan(c.peak_wheel_tau) and c.torque_ok and c.not_dominated


def test_front_points_must_share_the_fronts_seeds():
    eps = _episodes({"a": (1000, 0.03, 0.02, 1.0)}, seeds=(1, 2)) + _episodes({"b": (2000, 0.02, 0.02, 1.0)}, (1,))
    with pytest.raises(ValueError, match=r"classical point 'b' has no episode of seed\(s\) \[2\] on 's'"):
        build_front(episode_table(eps), ["a", "b"], "s", [1, 2])
    table = episode_table(eps)
    front = build_front(table, ["a"], "s", [1, 2])
    with pytest.raises(ValueError, match=r"policy 'b' has no episode of seed\(s\) \[2\] on 's'"):
        compare(table, front, "b")


def test_a_results_file_without_a_front_falls_back_to_the_named_baselines_and_the_experts_sweep():
    meta = {"policies": ["expert", "ppo", "expert_lam0.1", "paper_tuned"],
            "sweeps": {"expert": {"points": {"expert_lam0.1": 0.1, "expert": 0.01}, "seeds": [1]}}, "seeds": [1]}
    assert front_members(meta) == ["expert", "expert_lam0.1", "paper_tuned"]


def test_family_sweeps_name_their_points_and_refuse_what_has_no_lambda():
    from training.evaluate import FRONT_FAMILIES, family_sweep

    assert FRONT_FAMILIES == ("expert", "paper_tuned", "computed_torque", "computed_torque_ff")
    ct = family_sweep("computed_torque", [0.2])[0]  # a registered controller, not an alias
    assert ct.name == "computed_torque_lam0.2" and ct.act is None
    assert ct.env == {"base_controller": "computed_torque", "trigger": {"mode": "relative", "lam": 0.2}}
    assert family_sweep("paper_tuned", [0.05])[0].env["base_controller"] == "paper_tuned"
    with pytest.raises(ValueError, match=r"front family 'expert_continuous' uses the 'every_sample' trigger"):
        family_sweep("expert_continuous", [0.1])
    with pytest.raises(ValueError, match=r"front family 'nope' is neither an alias"):
        family_sweep("nope", [0.1])
    with pytest.raises(ValueError, match=r"lambda sweep value 1.5 is invalid"):
        family_sweep("computed_torque", [1.5])
    floor = family_sweep("paper_tuned", [0.9], lam2=2.5)[0]  # the extension's larger absolute floor
    assert floor.name == "paper_tuned_lam0.9_floor2.5"
    assert floor.env["trigger"] == {"mode": "relative", "lam": 0.9, "lam2": 2.5}
    with pytest.raises(ValueError, match=r"lambda2 sweep value 0.0 is invalid"):
        family_sweep("paper_tuned", [0.9], lam2=0.0)


@pytest.mark.skipif(not (ROOT / "models" / "ppo_trigger" / "model.zip").is_file(), reason="no shipped ppo_trigger")
def test_an_evaluation_extends_the_sweep_until_the_front_spans_the_policies(tmp_path):
    # ppo_trigger sends ~2,600 events on the paper scenario; the expert at lambda 0.02 sends 8,685, so the
    # front does not reach it until the sweep is extended (0.6: about 1,200 events), and 0.9 is never run
    pytest.importorskip("stable_baselines3")
    from training.evaluate import evaluate_main

    doc = evaluate_main([f"ppo_trigger={ROOT / 'models' / 'ppo_trigger'}"], tmp_path, n_seeds=1, scenarios=["paper"],
                        plots=False, lambda_sweep_values=[0.02], front_families=["expert"],
                        lambda_extension=[(0.6, None), (0.9, 0.5)], trigger_sweep_values=())
    front = doc["meta"]["front"]
    assert front["extended"] == [{"family": "expert", "lam": 0.6, "lam2": None, "scenarios": ["paper"]}]
    assert front["unspanned"] == {} and front["unspanned_families"] == {}
    assert front["points"] == ["expert_lam0.02", "expert_lam0.6"]
    assert "expert_lam0.9_floor0.5" not in doc["meta"]["policies"] and "expert_lam0.6" in doc["meta"]["policies"]
    assert doc["meta"]["sweeps"]["expert"]["points"] == {"expert_lam0.02": 0.02, "expert_lam0.6": 0.6}
    (_, rows), = compare_all(doc, ["ppo_trigger"], ["paper"]).values()
    assert rows[0].verdict != "beyond"
    report = (tmp_path / "report.md").read_text()
    assert "## Against the classical front" in report and "events, `expert` at λ = 0.6 (on paper))" in report
    assert np.isfinite(rows[0].peak_wheel_tau)


@pytest.mark.slow
@pytest.mark.skipif(not (ROOT / "models" / "ppo_trigger" / "model.zip").is_file(), reason="no shipped ppo_trigger")
def test_only_a_family_short_of_the_policy_is_extended_and_workers_run_the_same_episodes(tmp_path):
    # on the paper scenario ppo_trigger sends ~2,600 events; computed_torque at lambda 0.4 ~1,550 (its curve
    # reaches the policy), paper_tuned ~9,200 (short): only paper_tuned runs at the extension's 0.6
    pytest.importorskip("stable_baselines3")
    from training.evaluate import evaluate_main

    kw = {"n_seeds": 1, "scenarios": ["paper"], "plots": False, "lambda_sweep_values": [0.4],
          "front_families": ["computed_torque", "paper_tuned"], "lambda_extension": [(0.6, None)],
          "trigger_sweep_values": ()}
    docs = [evaluate_main([f"ppo_trigger={ROOT / 'models' / 'ppo_trigger'}"], tmp_path / f"w{w}", workers=w, **kw)
            for w in (1, 2)]
    for doc in docs:
        front = doc["meta"]["front"]
        assert front["extended"] == [{"family": "paper_tuned", "lam": 0.6, "lam2": None, "scenarios": ["paper"]}]
        assert "computed_torque_lam0.6" not in doc["meta"]["policies"] and "paper_tuned_lam0.6" in front["points"]
    key = [(e["policy"], e["seed"], e["team"]["rms_zd"], e["team"]["events"]) for e in docs[0]["episodes"]]
    assert sorted(key) == sorted((e["policy"], e["seed"], e["team"]["rms_zd"], e["team"]["events"])
                                 for e in docs[1]["episodes"])


def test_the_readme_front_table_says_who_the_front_does_not_dominate():
    from training.reports.readme_tables import TableSpec, render_table

    doc = _doc({"a": (1000, 0.03, 0.02, 1.0), "b": (4000, 0.02, 0.02, 1.0), "good": (2000, 0.01, 0.01, 1.0),
                "bad": (2000, 0.05, 0.01, 1.0)}, ["a", "b"])
    spec = TableSpec.parse("source=x.json scenarios=s policies=good,bad kind=front")
    table = render_table(doc, spec).splitlines()
    assert table[2] == ("| s | `good` | `good` | 2000 | 0.0100 | 0.0267 | \u221262% | \u22120.0100 | below (clear) "
                        "| none |")
    spec = TableSpec.parse("source=x.json scenarios=s policies=bad kind=front")
    row = render_table(doc, spec).splitlines()[2]
    assert row.startswith("| s | none | `bad` | 2000 | 0.0500 | 0.0267 | +88% | ") and row.endswith("| none |")
    # worse in all three than point a: dominated in the three-metric sense too
    worse = _doc({"a": (1000, 0.03, 0.02, 1.0), "b": (4000, 0.02, 0.02, 1.0), "w": (2000, 0.05, 0.03, 1.0)}, ["a", "b"])
    row = render_table(worse, TableSpec.parse("source=x.json scenarios=s policies=w kind=front")).splitlines()[2]
    assert row.endswith("| above (clear) | yes |")
    with pytest.raises(ValueError, match=r"kind='pareto' is unknown"):
        TableSpec.parse("source=x.json scenarios=s policies=bad kind=pareto")
