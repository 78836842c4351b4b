"""PPO-Lagrangian runs side by side: how each dual update moved the multiplier, what the agent's cost
did and where its fixed-seed evaluations ended.

    python -m training.reports.dual_table RUN_DIR [RUN_DIR ...] [--last 10] [--out FILE.md]

Per run directory of :mod:`training.lagrangian` (its ``lagrangian.yaml``, ``lagrangian.csv`` and
``evaluations.csv``): the dual update and its gains, the seed, the dual updates made and how many of
them left the multiplier within 10% of its cap, the multiplier's peak and final value, the mean training
episode cost per follower over the last ``--last`` updates against the limit, and the last
evaluation's return, RMS z_d and violations (its fixed seeds, :class:`training.config.EvalConfig`).
Everything is read from the run's files; nothing is trained.
"""

from __future__ import annotations

import argparse
import csv
import math
from collections.abc import Sequence
from pathlib import Path

from ..runs import EVALUATIONS_FILE
from ..sb3.lagrangian import CONFIG_FILE, CSV_FILE, load_lagrangian_config, read_history

__all__ = ["dual_row", "dual_table", "main"]

HEADER = ("run", "update", "seed", "updates", "updates >= 0.9 cap", "lambda peak", "lambda final",
          "episode cost (last updates) / limit", "eval return", "eval RMS z_d [m]", "eval violations per episode")


def dual_row(run: Path, last: int = 10) -> tuple[str, ...]:
    """The table's row of run directory ``run``."""
    cfg = load_lagrangian_config(run / CONFIG_FILE)
    lag = cfg.lagrangian
    history = [r for r in read_history(run / CSV_FILE) if r["episodes"] > 0]
    if not history:
        raise ValueError(f"{run / CSV_FILE}: no dual update yet (no episode ended)")
    lams = [r["lambda"] for r in history]
    tail = [r["episode_cost"] for r in history[-last:]]
    with open(run / EVALUATIONS_FILE, newline="") as f:
        evaluations = list(csv.DictReader(f))
    final = evaluations[-1] if evaluations else {}
    # a rule's own settings only: the config refuses pid gains with ascent, and pid never reads lr_lambda
    gains = f"lr {lag.lr_lambda:g}" if lag.update == "ascent" else f"kp {lag.kp:g}, ki {lag.ki:g}, kd {lag.kd:g}"
    rule = f"{lag.update} ({gains})"
    return (run.name, rule, str(cfg.train.seed), str(len(history)),
            str(sum(1 for lam in lams if lam >= 0.9 * lag.lambda_max)), f"{max(lams):.1f}", f"{lams[-1]:.1f}",
            f"{sum(tail) / len(tail):.2f} / {lag.cost_limit:g}", _cell(final, "return", "{:.0f}"),
            _cell(final, "rms_zd", "{:.3f}"), _cell(final, "violations", "{:.0f}"))


def _cell(row: dict, key: str, fmt: str) -> str:
    value = float(row.get(key, "nan"))
    return "-" if math.isnan(value) else fmt.format(value)


def dual_table(runs: Sequence[Path], last: int = 10) -> str:
    """The markdown table of ``runs``."""
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    lines += ["| " + " | ".join(dual_row(Path(run), last)) + " |" for run in runs]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run directories of training.lagrangian")
    ap.add_argument("--last", type=int, default=10, help="updates whose mean episode cost is shown (default 10)")
    ap.add_argument("--out", type=Path, default=None, help="also write the table to this markdown file")
    a = ap.parse_args(argv)
    if a.last < 1:
        ap.error(f"--last must be >= 1, got {a.last}")
    try:
        table = dual_table(a.runs, a.last)
    except (OSError, ValueError) as e:
        raise SystemExit(f"python -m training.reports.dual_table: {e}") from None
    print(table, end="")
    if a.out:
        a.out.write_text(table)
    return table


if __name__ == "__main__":
    main()
