"""An evaluation's results: episodes, their summary (mean +- 95% CI) and the files they are written to."""

from __future__ import annotations

import csv
import gzip
import io
import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nmr_env.env import EnvConfig

from ..runs import write_atomic
from ..stats import mean_ci95

__all__ = ["REPORT_METRICS", "EpisodeResult", "read_results", "reward_weights", "summarize", "write_results"]

# Team metrics reported (SPEC section 6 names, plus the derived event total).
REPORT_METRICS = ("return", "rms_zd", "rms_zphi", "events", "saving_paper", "saving_per_channel",
                  "violations", "max_zd_ratio", "max_zphi_ratio", "min_inter_event_s", "energy",
                  "length", "rms_zd_ss", "rms_zphi_ss", "events_ss", "settling_s", "cost", "cost_per_follower",
                  "peak_wheel_tau")
"""The ``_ss`` metrics are those of the steady state (from ``ScenarioConfig.steady_after``, 2 s) and
``settling_s`` the time the transient takes (:mod:`nmr_env.metrics`): every episode starts at
``|z_d| = 0.4 m``, which dominates the whole-episode RMS. ``cost`` is the team's episode safety cost
(summed over followers), ``cost_per_follower`` its mean per follower, the unit of a PPO-Lagrangian
run's ``cost_limit`` (:mod:`training.sb3.lagrangian`). ``peak_wheel_tau`` [N m] bounds either wheel's
commanded torque, ``max over followers of (peak |tau_v| + peak |tau_omega|) / 2``, to hold against a
``tau_max``."""


@dataclass
class EpisodeResult:
    """One episode: team metrics (SPEC section 6 + return), per-follower metrics, optional trace."""

    policy: str
    scenario: str
    seed: int
    team: dict[str, float]
    followers: list[dict[str, float]]
    trace: dict[str, np.ndarray] | None = field(default=None, repr=False)


def summarize(results: Sequence[EpisodeResult]) -> list[dict[str, Any]]:
    """One row per (policy, scenario, metric): mean, ci95, n."""
    rows = []
    keys = dict.fromkeys((r.policy, r.scenario) for r in results)
    for policy, scen in keys:
        mine = [r.team for r in results if r.policy == policy and r.scenario == scen]
        for metric in REPORT_METRICS:
            m, h = mean_ci95([t[metric] for t in mine])
            rows.append({"policy": policy, "scenario": scen, "metric": metric, "mean": m,
                         "ci95": h, "n": len(mine)})
    return rows


def write_results(results: Sequence[EpisodeResult], out: Path, meta: Mapping[str, Any]) -> dict:
    """``episodes.csv``, ``summary.csv``, ``results.json``, ``followers.csv.gz`` and ``traces.npz``
    under ``out``.

    ``results.json`` holds the meta, the summary and every episode's team metrics on one line; the
    per-follower metrics of every episode are ``followers.csv.gz`` (one row per episode and follower):
    a full evaluation has thousands of episodes, and their followers' 27 metrics each in JSON were
    most of a 26 MB file.
    """
    out.mkdir(parents=True, exist_ok=True)
    summary = summarize(results)
    with open(out / "episodes.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["policy", "scenario", "seed", *REPORT_METRICS])
        for r in results:
            w.writerow([r.policy, r.scenario, r.seed, *(r.team[m] for m in REPORT_METRICS)])
    with open(out / "summary.csv", "w", newline="") as f:
        w = csv.DictWriter(f, ["policy", "scenario", "metric", "mean", "ci95", "n"])
        w.writeheader()
        w.writerows(summary)
    doc = {
        "meta": dict(meta),
        "metrics": list(REPORT_METRICS),
        "summary": summary,
        "episodes": [{"policy": r.policy, "scenario": r.scenario, "seed": r.seed, "team": _jsonable(r.team)}
                     for r in results],
    }
    write_atomic(out / "results.json", json.dumps(doc, separators=(",", ":"), allow_nan=True).encode())
    keys = sorted({k for r in results for p in r.followers for k in p})
    text = io.StringIO()
    w = csv.writer(text)
    w.writerow(["policy", "scenario", "seed", "follower", *keys])
    for r in results:
        for i, p in enumerate(_jsonable(p) for p in r.followers):
            w.writerow([r.policy, r.scenario, r.seed, i + 1, *(p.get(k, "") for k in keys)])
    # mtime 0: the same evaluation gives the same bytes
    (out / "followers.csv.gz").write_bytes(gzip.compress(text.getvalue().encode(), mtime=0))
    traces = {f"{r.policy}/{r.scenario}/{k}": v for r in results if r.trace is not None
              for k, v in r.trace.items()}
    np.savez_compressed(out / "traces.npz", **traces)
    return doc


def read_results(out: Path) -> tuple[dict, list[EpisodeResult]]:
    """An evaluation's ``results.json`` and its episodes as :class:`EpisodeResult` (team metrics; the
    first seed's trace of each pair from ``traces.npz`` when it is there; no follower metrics), what
    :func:`training.reports.report.write_report` draws a report from again."""
    path = Path(out) / "results.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist: not an evaluation's directory")
    doc = json.loads(path.read_text())
    traces: dict[tuple[str, str], dict[str, np.ndarray]] = {}
    if (Path(out) / "traces.npz").is_file():
        with np.load(Path(out) / "traces.npz") as z:
            for key in z.files:
                policy, scenario, name = key.rsplit("/", 2)
                traces.setdefault((policy, scenario), {})[name] = z[key]
    results = []
    for e in doc["episodes"]:  # the first episode of a pair is the traced one (its first seed)
        trace = traces.pop((e["policy"], e["scenario"]), None)
        results.append(EpisodeResult(e["policy"], e["scenario"], int(e["seed"]), dict(e["team"]), [], trace))
    return doc, results


def reward_weights(kwargs: Mapping[str, Any]) -> dict[str, float]:
    """The effective reward weights (defaults filled in) of env keyword arguments."""
    return asdict(EnvConfig(reward=kwargs.get("reward", {})).reward)


def _jsonable(d: Mapping[str, Any]) -> dict[str, Any]:
    return {k: (int(v) if isinstance(v, (int, np.integer)) else float(v)) for k, v in d.items()}
