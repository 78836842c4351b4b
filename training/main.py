"""The main job: train a residual policy at a small budget, evaluate it against the expert, report.

``python -m training.main --out runs/report`` (what ``make report`` runs; under 10 minutes on
2 cores: training, then the evaluation suite).

1. train ``configs/ppo_residual.yaml`` for ``--total-timesteps`` agent steps into ``OUT/train``
   (an earlier job's ``OUT`` is first moved aside to ``OUT-<its time>``, so a second ``make
   report`` loses nothing; ``--force`` replaces it instead);
2. evaluate the classical baselines (:data:`training.evaluate.CLASSICAL`: ``expert``,
   ``expert_continuous``, ``computed_torque``, ``computed_torque_ff``, ``paper_tuned``), the
   policy just trained (``ppo_residual``) and, when they exist, the shipped policies of
   ``models/`` (:data:`SHIPPED`: the larger-budget residual ``ppo_residual_shipped``, the learned
   trigger ``ppo_trigger``, the learned trigger on the strongest base ``ppo_trigger_ctff``, the safe
   from-scratch ``ppo_lagrangian``, the residual trained on procedural worlds
   ``ppo_residual_procedural``; ``--shipped-dir DIR`` for
   another directory) on the whole suite (the named worlds and the held-out procedural set) with
   ``--n-seeds`` seeds, every classical family of the front (:data:`training.evaluate.FRONT_FAMILIES`)
   at every threshold of the lambda sweep (:data:`training.evaluate.LAMBDA_SWEEP`, extended while a
   policy sends fewer events than the front's coarsest point) and the learned trigger at fixed
   exponents (:data:`training.evaluate.TRIGGER_SWEEP`), both on the first ``--sweep-seeds`` of them;
3. write ``OUT/report.md`` (every learned policy against the classical front, tables, the target
   check, the error-events plane with its dominance table, figures) beside CSV/JSON.

The committed evaluation (``docs/results``) runs the same check with every sweep on all 20 seeds; the
main job runs it on the first :data:`DEFAULT_SWEEP_SEEDS` (the fronts of the deterministic named worlds
are the same, those of the randomised ones and the held-out set are over fewer episodes) to keep
within its 10 minutes.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from pathlib import Path

from .cli import config_arg, int_in
from .config import DEFAULT_CONFIG, load_config
from .evaluation.policies import CLASSICAL
from .evaluation.suite import SUITE, default_workers, evaluate_main
from .evaluation.sweeps import LAMBDA_SWEEP, TRIGGER_SWEEP
from .runs import INFO_FILE, MODEL_FILE
from .sb3.run import train
from .shipped import MODELS_DIR

DEFAULT_SHIPPED = MODELS_DIR
SHIPPED = {"ppo_residual_shipped": "ppo_residual", "ppo_residual_procedural": "ppo_residual_procedural",
           "ppo_trigger": "ppo_trigger", "ppo_trigger_ctff": "ppo_trigger_ctff", "ppo_lagrangian": "ppo_lagrangian"}
"""Evaluation name -> directory under ``--shipped-dir`` of the shipped policies the main job evaluates."""
# Fits the 10-minute budget of the main job on 2 cores together with the evaluation: 1.5M steps took
# 168 s of its 605 s on an idle 2-core VM once ppo_trigger_ctff and the per-family front extension
# joined the evaluation (433 s); with 1.2M, 147 s of 585 s (make report: 589 s).
DEFAULT_BUDGET = 1_200_000
DEFAULT_SWEEP_SEEDS = 2
"""The sweeps' seeds in the main job: on the deterministic named worlds one seed is every seed; on the
randomised ones and the held-out set two give a paired interval and keep the four families' 28 sweep
points within the 10 minutes (``python -m training.evaluate`` sweeps all 20, as docs/results has)."""


def main(argv: Sequence[str] | None = None) -> Path:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default="runs/report", help="output directory")
    p.add_argument("--config", default=str(DEFAULT_CONFIG), type=config_arg,
                   help="training config (a path, or a shipped config's name: ppo_residual)")
    p.add_argument("--total-timesteps", type=int_in(1), default=DEFAULT_BUDGET,
                   help="training budget in agent steps")
    p.add_argument("--n-seeds", type=int_in(1), default=20, help="evaluation seeds per scenario")
    p.add_argument("--sweep-seeds", type=int_in(1), default=None,
                   help="seeds of the lambda and trigger sweeps, the first of the evaluation's (default "
                        f"{DEFAULT_SWEEP_SEEDS}, at most --n-seeds)")
    p.add_argument("--shipped-dir", default=str(DEFAULT_SHIPPED),
                   help=f"directory of the shipped policies {list(SHIPPED.values())}, each evaluated when it exists")
    p.add_argument("--scenarios", default=None,
                   help=f"comma-separated subset of the evaluation suite {list(SUITE)} (default: all)")
    p.add_argument("--workers", type=int_in(1), default=default_workers(),
                   help=f"evaluation processes (default {default_workers()}: the cores this process may use)")
    p.add_argument("--force", action="store_true", help="overwrite the training run of an earlier job in OUT/train")
    p.add_argument("--no-progress-bar", action="store_true", help="disable the progress bar")
    a = p.parse_args(argv)
    if a.sweep_seeds is not None and a.sweep_seeds > a.n_seeds:
        p.error(f"--sweep-seeds {a.sweep_seeds} is invalid; allowed: 1 .. --n-seeds ({a.n_seeds})")
    sweep_seeds = min(DEFAULT_SWEEP_SEEDS, a.n_seeds) if a.sweep_seeds is None else a.sweep_seeds
    scenarios = [s for s in a.scenarios.split(",") if s] if a.scenarios else None
    unknown = [s for s in scenarios or [] if s not in SUITE]
    if unknown:  # before training, not after it
        p.error(f"--scenarios: unknown {unknown}; known: {list(SUITE)}")
    out = Path(a.out)
    t0 = time.perf_counter()

    cfg = load_config(a.config, total_timesteps=a.total_timesteps,
                      progress_bar=False if a.no_progress_bar else None)
    if not a.force:
        keep_earlier_job(out)
    run = train(cfg, out / "train", force=a.force)
    info = json.loads((run / INFO_FILE).read_text())

    policies = [*CLASSICAL, f"ppo_residual={run}"]
    runs = {"ppo_residual": run}
    for name, sub in SHIPPED.items():
        shipped = Path(a.shipped_dir) / sub
        if (shipped / MODEL_FILE).exists():
            policies.append(f"{name}={shipped}")
            runs[name] = shipped
    extra = (f"Main job: `{cfg.name}` trained for {info['timesteps']} agent steps in "
             f"{info['wall_s']:.0f} s ({info['agent_steps_per_s']:.0f} agent-steps/s end to end, "
             f"{info['slots']} slots, seed {cfg.seed}); job started {time.strftime('%Y-%m-%d %H:%M')}. "
             f"Reproduce: `python -m training.main --out {out} --total-timesteps {a.total_timesteps} "
             f"--n-seeds {a.n_seeds} --sweep-seeds {sweep_seeds}"
             + (f" --scenarios {','.join(scenarios)}" if scenarios else "") + "`.")
    evaluate_main(policies, out, n_seeds=a.n_seeds, config=a.config, training_runs=runs, extra=extra,
                  lambda_sweep_values=LAMBDA_SWEEP, sweep_seeds=sweep_seeds, trigger_sweep_values=TRIGGER_SWEEP,
                  workers=a.workers, scenarios=scenarios)
    print(f"main job done in {time.perf_counter() - t0:.0f} s: {out / 'report.md'}", flush=True)
    return out


def keep_earlier_job(out: Path) -> Path | None:
    """Move an earlier job's non-empty ``out`` aside to ``out-<YYYYmmdd-HHMMSS of its report>``."""
    if not out.is_dir() or not any(out.iterdir()):
        return None
    marker = out / "report.md" if (out / "report.md").exists() else out
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(marker.stat().st_mtime))
    target = out.with_name(f"{out.name}-{stamp}")
    k = 1
    while target.exists():
        target = out.with_name(f"{out.name}-{stamp}-{k}")
        k += 1
    out.rename(target)
    print(f"an earlier job's {out} is kept as {target}", flush=True)
    return target


if __name__ == "__main__":
    main()
