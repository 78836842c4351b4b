"""Evaluation harness: identical seeded scenarios for every policy, output schema, statistics."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from training import config as C  # noqa: E402
from training.evaluate import (  # noqa: E402
    REPORT_METRICS,
    SCENARIOS,
    evaluate_main,
    make_policy,
    mean_ci95,
    t_quantile_975,
)
from training.reports.report import target_check  # noqa: E402
from training.train import build_model, make_vec_env, save_run, wrap  # noqa: E402


@pytest.fixture(scope="module")
def zero_model(tmp_path_factory):
    """An untrained (zero-residual) model directory on the paper expert."""
    cfg = C.from_dict(C.TrainConfig, {"name": "zero", "n_envs": 1, "progress_bar": False,
                                      "env": {"base_controller": "paper", "residual_limit": [100.0, 10.0]}})
    venv = wrap(make_vec_env(cfg), cfg, None)
    model = build_model(cfg, venv)
    out = tmp_path_factory.mktemp("zero")
    save_run(model, cfg, out)
    return out


@pytest.fixture(scope="module")
def evaluation(zero_model, tmp_path_factory):
    out = tmp_path_factory.mktemp("eval")
    doc = evaluate_main(["expert", "expert_continuous", f"ppo_residual={zero_model}"], out,
                        n_seeds=2, scenarios=["paper", "random_init"], config=None, plots=True)
    return out, doc


def test_output_schema(evaluation):
    out, doc = evaluation
    assert set(doc) == {"meta", "metrics", "summary", "episodes"}
    assert doc["meta"]["seeds"] == [100_000, 100_001]
    assert doc["meta"]["policies"] == ["expert", "expert_continuous", "ppo_residual"]
    assert doc["metrics"] == list(REPORT_METRICS)
    row = doc["summary"][0]
    assert set(row) == {"policy", "scenario", "metric", "mean", "ci95", "n"}
    assert len(doc["summary"]) == 3 * 2 * len(REPORT_METRICS)
    ep = doc["episodes"][0]
    assert set(ep) == {"policy", "scenario", "seed", "team"}
    for key in ("n_v", "n_omega", "saving_paper", "saving_per_channel", "rms_zd", "rms_zphi",
                "violations", "energy", "return", "events"):
        assert key in ep["team"], key
    import gzip

    with gzip.open(out / "followers.csv.gz", "rt", newline="") as f:
        followers = list(csv.DictReader(f))
    assert len(followers) == 4 * len(doc["episodes"]) and "iae_zd" in followers[0]
    first = [r for r in followers if (r["policy"], r["scenario"], int(r["seed"])) ==
             (ep["policy"], ep["scenario"], ep["seed"])]
    assert [int(r["follower"]) for r in first] == [1, 2, 3, 4]
    assert sum(int(float(r["n_v"])) for r in first) == ep["team"]["n_v"]
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk["summary"] == json.loads(json.dumps(doc["summary"]))
    with open(out / "episodes.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3 * 2 * 2 and set(REPORT_METRICS) <= set(rows[0])
    with open(out / "summary.csv") as f:
        assert len(list(csv.DictReader(f))) == len(doc["summary"])
    report = (out / "report.md").read_text()
    assert "## Target check (issue 11)" in report and "### paper" in report and "### random_init" in report
    for name in ("fig_errors_paper.png", "fig_triggers_paper.png", "fig_trajectories_paper.png",
                 "fig_errors_random_init.png"):
        assert (out / name).exists(), name
        assert f"({name})" in report
    traces = np.load(out / "traces.npz")
    assert traces["expert/paper/z_d"].shape == (1000, 4)
    assert traces["expert/paper/xy"].shape == (1001, 5, 2)


def test_same_seeds_for_every_policy_and_zero_residual_is_expert(evaluation):
    _, doc = evaluation
    eps = {(e["policy"], e["scenario"], e["seed"]): e["team"] for e in doc["episodes"]}
    for scen in ("paper", "random_init"):
        for seed in (100_000, 100_001):
            # the untrained residual is the expert, on every scenario and seed
            assert eps[("ppo_residual", scen, seed)] == eps[("expert", scen, seed)]
    # randomised starts differ between seeds, the paper scenario does not
    assert eps[("expert", "random_init", 100_000)] != eps[("expert", "random_init", 100_001)]
    assert eps[("expert", "paper", 100_000)] == eps[("expert", "paper", 100_001)]
    # continuous updating: an event per channel and sample (-100% paper saving ratio)
    cont = eps[("expert_continuous", "paper", 100_000)]
    assert cont["saving_paper"] == pytest.approx(-1.0)
    assert cont["events"] > eps[("expert", "paper", 100_000)]["events"]


def test_target_check_rows(evaluation):
    _, doc = evaluation
    rows = target_check(doc, "ppo_residual")
    # issue 11: the targets apply on every scenario of the evaluation, not a chosen pair
    assert [r["scenario"] for r in rows] == ["paper", "random_init"]
    for r in rows:  # the zero-initialised residual is the expert: no reduction, equal events
        assert r["rms_zd_reduction"] == pytest.approx(0.0) and r["rms_zd_ss_reduction"] == pytest.approx(0.0)
        assert not r["rms_ok"] and r["events_ok"] and not r["return_ok"] and not r["all_ok"]
        # equal means are a tie, not dominance, either way: on the (fallback) front, not above it
        assert not r["dominates_expert"] and r["front"].verdict == "on" and r["classical_ok"]
        assert not r["held_out"]


def test_confidence_interval():
    assert t_quantile_975(19) == pytest.approx(2.0930, abs=1e-3)
    assert t_quantile_975(9) == pytest.approx(2.2622, abs=1e-3)
    assert t_quantile_975(4) == pytest.approx(2.7764, abs=2e-3)
    m, h = mean_ci95([1.0, 2.0, 3.0, 4.0, 5.0])
    assert m == 3.0 and h == pytest.approx(2.7764 * math.sqrt(2.5) / math.sqrt(5), rel=1e-3)
    assert math.isnan(mean_ci95([1.0])[1])


def test_policy_and_scenario_names(zero_model):
    with pytest.raises(ValueError, match="unknown policy 'expret'"):
        make_policy("expret")
    with pytest.raises(ValueError, match="needs a model directory"):
        make_policy("ppo_residual")
    with pytest.raises(FileNotFoundError, match="no model.zip"):
        make_policy(f"ppo_residual={zero_model / 'nowhere'}")
    assert {"paper", "circle", "figure_eight", "plant_pm20", "disturbance", "random_init"} <= set(SCENARIOS)
    with pytest.raises(ValueError, match="unknown scenario"):
        evaluate_main(["expert"], zero_model / "x", n_seeds=1, scenarios=["mars"])


def test_scoring_reward_drops_the_shaping_terms():
    # the shipped residual trains with a smoothness term; a from-scratch policy's action is the whole
    # torque, so the evaluation scores every policy without it (and keeps the task terms as given)
    from training.config import TrainConfig, from_dict
    from training.evaluate import SHAPING_TERMS, scoring_env

    cfg = from_dict(TrainConfig, {"env": {"reward": {"error": 5.0, "smoothness": 10.0, "comm": 0.5}}})
    reward = scoring_env(cfg)["reward"]
    assert SHAPING_TERMS == ("smoothness",)
    assert reward["smoothness"] == 0.0 and reward["error"] == 5.0 and reward["comm"] == 0.5
    assert reward["trigger"] == 0.01  # defaults filled in


def test_worker_processes_give_the_serial_results(zero_model, tmp_path):
    # two spawned workers rebuild each policy and sweep point; every episode must equal the serial run's
    kw = {"n_seeds": 2, "scenarios": ["random_init", "procedural"], "plots": False, "lambda_sweep_values": [0.05],
          "front_families": ["expert", "computed_torque"]}
    pols = ["expert", f"ppo_residual={zero_model}"]
    serial = evaluate_main(pols, tmp_path / "serial", **kw)
    parallel = evaluate_main(pols, tmp_path / "parallel", workers=2, **kw)
    assert parallel["episodes"] == serial["episodes"] and parallel["summary"] == serial["summary"]
    assert [e["policy"] for e in parallel["episodes"]][::4] == ["expert", "ppo_residual", "expert_lam0.05",
                                                                 "computed_torque_lam0.05"]
    with pytest.raises(ValueError, match=r"workers = 0 is invalid"):
        evaluate_main(pols, tmp_path / "x", workers=0, **kw)


def test_without_a_config_or_a_model_the_reward_is_the_shipped_configs():
    """An evaluation of experts only is scored with ``configs/ppo_residual.yaml`` (its reward
    weights and env), not with the dataclass defaults: the path is written once,
    :data:`training.config.DEFAULT_CONFIG`, and a missing file is an error, not a fallback."""
    from training.config import DEFAULT_CONFIG, load_config
    from training.evaluate import make_policy, reference_config

    assert DEFAULT_CONFIG.is_file()
    assert reference_config(None, [make_policy("expert")]) == load_config(DEFAULT_CONFIG)
    shipped = Path(__file__).resolve().parents[1] / "configs" / "ppo_residual.yaml"
    assert reference_config(None, []) == load_config(shipped)


def test_an_evaluation_stopped_half_way_writes_what_it_ran(tmp_path, monkeypatch):
    """Issue 21: a partial evaluation writes what it has. A policy whose actions fail stops the
    evaluation; the episodes run before it are in out/partial/results.json, whose meta says why
    (beside, never over, an earlier complete evaluation), and the error still reaches the caller."""
    import training.evaluation.suite as suite
    from training.evaluation.policies import Policy

    def broken(obs):
        raise RuntimeError("the policy broke")

    real = suite.make_policy
    monkeypatch.setattr(suite, "make_policy", lambda spec, model=None: (
        Policy("broken", {"base_controller": "paper"}, broken) if spec == "broken" else real(spec, model)))
    with pytest.raises(RuntimeError, match="the policy broke"):
        evaluate_main(["computed_torque", "broken"], tmp_path, n_seeds=1, scenarios=["paper"], plots=False,
                      workers=1)
    doc = json.loads((tmp_path / "partial" / "results.json").read_text())
    assert doc["meta"]["partial"] == "RuntimeError: the policy broke"
    assert {e["policy"] for e in doc["episodes"]} == {"computed_torque"}
    assert not (tmp_path / "report.md").exists() and not (tmp_path / "results.json").exists()
    # a complete evaluation there before is not overwritten by a failed one
    evaluate_main(["computed_torque"], tmp_path / "done", n_seeds=1, scenarios=["paper"], plots=False, workers=1)
    before = (tmp_path / "done" / "results.json").read_bytes()
    with pytest.raises(RuntimeError, match="the policy broke"):
        evaluate_main(["expert", "broken"], tmp_path / "done", n_seeds=1, scenarios=["paper"], plots=False,
                      workers=1)
    assert (tmp_path / "done" / "results.json").read_bytes() == before
    assert (tmp_path / "done" / "partial" / "results.json").is_file()


def test_the_report_is_drawn_again_from_the_results_files_alone(evaluation):
    # --report-only: the same report (its figures from traces.npz) without running an episode
    from training.evaluate import main

    out, _ = evaluation
    before = (out / "report.md").read_bytes()
    (out / "report.md").unlink()
    (out / "fig_errors_paper.png").unlink()
    main(["--out", str(out), "--report-only"])
    assert (out / "report.md").read_bytes() == before
    assert (out / "fig_errors_paper.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(FileNotFoundError, match=r"results.json does not exist: not an evaluation's directory"):
        main(["--out", str(out / "nothing"), "--report-only"])
