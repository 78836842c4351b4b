"""Evaluation: every policy on identical seeded scenarios, SPEC section 6 metrics, mean +- 95% CI.

``python -m training.evaluate --policies expert,expert_continuous,ppo_residual --model DIR --out DIR [--video]``

Policies by name (``NAME=DIR`` is the model trained into DIR, under any name):

====================== =====================================================================
``expert``              the paper controller, relative event trigger, zero residual
``expert_continuous``   the paper controller updated at every sample (trigger ``every_sample``)
``paper_tuned``         the paper controller with the adaptation study's gains (``Gamma =
                        1000``, ``sigma = 0.001``), relative trigger
``computed_torque_ff``  computed torque with the virtual-control derivative ``h_dot`` as
                        feed-forward, relative trigger
any controller name     registered in :mod:`nmr_env.registry` (``computed_torque``,
                        ``paper_no_barrier``, ...; never a ``module:factory`` path): that expert
                        with its own trigger rule and zero residual
``ppo_residual``        a trained model directory (``--model``), deterministic actions
``NAME=DIR``            the model in DIR (e.g. ``ppo_scratch=models/ppo_scratch``), an SB3 run or a
                        :mod:`training.marl` run directory or checkpoint
====================== =====================================================================

:data:`CLASSICAL` are the classical baselines every evaluation of a learned policy includes (the
command line's default), and ``--lambda-sweep`` adds every classical family of ``--front``
(default :data:`FRONT_FAMILIES`: ``expert``, ``paper_tuned``, ``computed_torque``,
``computed_torque_ff``; any registered controller can be named) at other relative thresholds
``lambda`` of its trigger (:func:`family_sweep`, policies ``<family>_lam<lambda>``), so that each
classical controller is a curve on the error-events plane of the report, not one point, and every
learned policy is judged against the classical front they make (:mod:`training.reports.front`: its
error against the front's at its own event count, paired over seeds); the sweep reaches further
(:data:`LAMBDA_EXTENSION`) while a policy sends fewer events than every classical point. A learned
policy that chooses its trigger (``trigger_action``) is also evaluated with its trigger entries
held at the constants of ``--trigger-sweep`` (:func:`fixed_trigger_sweep`, policies
``<name>_fixed<s>``): its own residual under fixed thresholds, the curve its learned trigger
has to beat at the same error.

Every policy sees the same scenarios with the same seeds, and the same reward weights (those
of ``--config``, default the residual model's, without the shaping terms :data:`SHAPING_TERMS`), so
returns are comparable; only the agent
interface (expert, trigger, residual limit, decimation, trigger action) comes from each policy.

The suite (:data:`SUITE`): the named worlds (:data:`SCENARIOS`, from
:mod:`nmr_env.named_scenarios`): the paper scenario, two other leaders, +-20% plant parameters,
wheel disturbances and randomised initial poses, then 100 ms latency, 30% loss, bursty loss, noisy
sensing, a mixed fleet and a seven-robot tree; then the held-out procedural set :data:`HELD_OUT`
(:class:`HeldOutWorlds`: one world of :func:`nmr_env.worlds.held_out_worlds` per seed, worlds no
training run draws), which results and report keep apart from the named worlds. Episodes of one
(policy, scenario) pair run in lockstep, so a learned policy is queried once per agent step for all
seeds.

With ``--video`` the first seed's episode of each (policy, scenario) is also rendered headless
(matplotlib Agg) at the env's ``render_fps`` into ``OUT/videos/<policy>__<scenario>.mp4``
(:func:`write_video`, H.264 through imageio-ffmpeg of the ``train`` extra).

This module is the command line; the work is done by :mod:`training.evaluation` (policies,
sweeps, statistics, results, the suite) and :mod:`training.rollout` (episodes, videos), whose
names scripts import from here stay importable.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from .cli import config_arg, float_list, int_in
from .config import MAX_SEED
from .evaluation.policies import AGENT_INTERFACE_KEYS, ALIASES, CLASSICAL, Policy, make_policy
from .evaluation.results import REPORT_METRICS, EpisodeResult, read_results, summarize, write_results
from .evaluation.suite import (
    HELD_OUT,
    SCENARIOS,
    SHAPING_TERMS,
    SUITE,
    HeldOutWorlds,
    default_workers,
    evaluate_main,
    evaluate_suite,
    reference_config,
    scoring_env,
)
from .evaluation.sweeps import (
    FRONT_FAMILIES,
    LAMBDA_EXTENSION,
    LAMBDA_SWEEP,
    TRIGGER_SWEEP,
    family_sweep,
    fixed_trigger_sweep,
    lambda_sweep,
)
from .reports.report import write_report
from .rollout.episodes import Act, EpisodeRecording, run_episodes
from .rollout.video import frame_steps, gif_bytes, video_frames, video_name, write_video
from .sb3.model import MIN_BATCH, load_model, sb3_act
from .stats import mean_ci95, t_quantile_975

__all__ = [
    "AGENT_INTERFACE_KEYS",
    "ALIASES",
    "CLASSICAL",
    "HELD_OUT",
    "LAMBDA_SWEEP",
    "MIN_BATCH",
    "REPORT_METRICS",
    "SCENARIOS",
    "SHAPING_TERMS",
    "SUITE",
    "TRIGGER_SWEEP",
    "Act",
    "EpisodeRecording",
    "EpisodeResult",
    "FRONT_FAMILIES",
    "HeldOutWorlds",
    "LAMBDA_EXTENSION",
    "Policy",
    "default_workers",
    "evaluate_main",
    "evaluate_suite",
    "family_sweep",
    "fixed_trigger_sweep",
    "float_list",
    "frame_steps",
    "gif_bytes",
    "int_in",
    "lambda_sweep",
    "load_model",
    "main",
    "make_policy",
    "mean_ci95",
    "reference_config",
    "run_episodes",
    "sb3_act",
    "scoring_env",
    "summarize",
    "t_quantile_975",
    "video_frames",
    "video_name",
    "write_results",
    "write_video",
]

def main(argv: Sequence[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policies", default=",".join((*CLASSICAL, "ppo_residual")),
                   help="comma-separated NAME or NAME=MODEL_DIR")
    p.add_argument("--model", default=None, help="model directory of ppo_residual")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--n-seeds", type=int_in(1), default=20, help="episodes per scenario (>= 20 for the report)")
    p.add_argument("--first-seed", type=int_in(0, MAX_SEED), default=100_000, help="first evaluation seed (held out)")
    p.add_argument("--scenarios", default=None,
                   help=f"comma-separated subset of {list(SUITE)} (default all; {HELD_OUT!r} is the held-out "
                        "procedural set, one world per seed)")
    p.add_argument("--config", default=None, type=config_arg,
                   help="config whose reward weights score every policy (a path or a shipped config's name)")
    p.add_argument("--no-plots", action="store_true", help="skip the matplotlib figures")
    p.add_argument("--video", action="store_true",
                   help="also write OUT/videos/<policy>__<scenario>.mp4 of each first seed's episode")
    p.add_argument("--lambda-sweep", type=float_list, default=LAMBDA_SWEEP,
                   help="comma-separated trigger thresholds lambda at which each --front family is swept ('' for "
                        f"none; default {','.join(f'{v:g}' for v in LAMBDA_SWEEP)})")
    p.add_argument("--front", default=",".join(FRONT_FAMILIES),
                   help="comma-separated classical families of the front, each swept over --lambda-sweep: aliases "
                        f"or registered controllers under the relative rule (default {','.join(FRONT_FAMILIES)})")
    p.add_argument("--trigger-sweep", type=float_list, default=TRIGGER_SWEEP,
                   help="comma-separated fixed trigger exponents at which each learned trigger policy is also "
                        f"evaluated ('' for none; default {','.join(f'{v:g}' for v in TRIGGER_SWEEP)})")
    p.add_argument("--sweep-seeds", type=int_in(1), default=None,
                   help="seeds of the sweeps, the first of the evaluation's (default: all)")
    p.add_argument("--workers", type=int_in(1), default=default_workers(),
                   help=f"processes that evaluate policies side by side (default {default_workers()}: the cores "
                        "this process may use; results do not depend on it)")
    p.add_argument("--report-only", action="store_true",
                   help="evaluate nothing: draw OUT/report.md and its figures again from OUT's results files")
    a = p.parse_args(argv)
    if a.report_only:
        doc, results = read_results(Path(a.out))
        runs = {name: Path(d) for name, d in doc["meta"].get("models", {}).items() if Path(d).is_dir()}
        print(f"wrote {write_report(Path(a.out), doc, results, plots=not a.no_plots, training_runs=runs)}")
        return
    evaluate_main([s for s in a.policies.split(",") if s], a.out, a.model, a.n_seeds, a.first_seed,
                  a.scenarios.split(",") if a.scenarios else None, a.config, not a.no_plots, video=a.video,
                  lambda_sweep_values=a.lambda_sweep, sweep_seeds=a.sweep_seeds,
                  trigger_sweep_values=a.trigger_sweep, workers=a.workers,
                  front_families=[s for s in a.front.split(",") if s])


if __name__ == "__main__":
    main()
