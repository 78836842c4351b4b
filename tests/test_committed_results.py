"""Committed outputs are this code's output: what no neural network produced byte for byte, on
any machine (the math is deterministic, :mod:`nmr_env.detmath`), and the learned policies'
evaluation within a stated tolerance.

- The robustness study is re-run whole and its JSON and report compared with ``docs/robustness``
  (figures are not compared: their bytes are matplotlib's). The reproduction is compared in
  ``test_baselines_closed_loop``, which already runs ``reproduce_paper``.
- ``docs/results`` (the learned policies) is re-run on a committed subset -- two shipped policies,
  one of them choosing its own trigger, on the paper scenario and two held-out procedural worlds,
  two seeds -- and compared episode by episode with ``docs/results/episodes.csv``: continuous
  metrics to a relative 1e-6, event counts to within 0.1 %. Not byte for byte, because the
  policies' forward pass is torch's: its CPU matrix kernels choose their blocking and their
  fused multiply-adds by the CPU, so a float32 action can differ in its last bit from one machine
  to another, and the engine then follows that difference. Here (where the file was written)
  the subset reproduces it exactly, which the test reports when it does not.
"""

from __future__ import annotations

import csv
import math
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
COUNTS = ("events", "events_ss", "violations", "length")
RTOL = 1e-6
COUNT_RTOL = 1e-3


def test_robustness_study_reruns_byte_for_byte(tmp_path):
    run = subprocess.run([sys.executable, "-m", "baselines.robustness", "--out", str(tmp_path)],
                         capture_output=True, text=True, cwd=ROOT, timeout=1800)
    assert run.returncode == 0, run.stderr
    for name in ("results.json", "README.md"):
        assert (tmp_path / name).read_bytes() == (ROOT / "docs" / "robustness" / name).read_bytes(), (
            f"docs/robustness/{name} differs from what `python -m baselines.robustness --out docs/robustness` "
            "writes: regenerate it in the change that alters it")


def _episodes(path: Path) -> dict[tuple[str, str, str], dict[str, str]]:
    with open(path, newline="") as f:
        return {(r["policy"], r["scenario"], r["seed"]): r for r in csv.DictReader(f)}


def _close(metric: str, got: float, want: float) -> bool:
    if math.isnan(want):
        return math.isnan(got)
    tol = COUNT_RTOL if metric in COUNTS else RTOL
    return abs(got - want) <= tol * abs(want) + (0.5 if metric in COUNTS else 1e-12)


@pytest.mark.slow
def test_the_learned_policies_evaluation_reruns_within_its_tolerance(tmp_path):
    pytest.importorskip("stable_baselines3")
    run = subprocess.run(
        [sys.executable, "-m", "training.evaluate", "--policies", "ppo_residual,ppo_trigger=models/ppo_trigger",
         "--model", "models/ppo_residual", "--config", "configs/ppo_residual.yaml", "--scenarios", "paper,procedural",
         "--n-seeds", "2", "--lambda-sweep", "", "--trigger-sweep", "", "--no-plots", "--workers", "1",
         "--out", str(tmp_path)], capture_output=True, text=True, cwd=ROOT, timeout=1800)
    assert run.returncode == 0, run.stderr
    got = _episodes(tmp_path / "episodes.csv")
    want = _episodes(ROOT / "docs" / "results" / "episodes.csv")
    assert len(got) == 8 and set(got) <= set(want), sorted(set(got) - set(want))
    far, exact = [], True
    for key, row in got.items():
        for metric, value in row.items():
            if metric in ("policy", "scenario", "seed"):
                continue
            exact &= value == want[key][metric]
            if not _close(metric, float(value), float(want[key][metric])):
                far.append(f"{key} {metric}: {value} vs committed {want[key][metric]}")
    assert not far, ("docs/results differs from what the committed command writes (docs/results/README.md) by "
                     "more than the forward pass explains; regenerate it in the change that alters it:\n"
                     + "\n".join(far))
    if not exact:
        print("docs/results subset: within tolerance, not bit for bit (another CPU's torch kernels)")
