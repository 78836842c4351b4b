"""MAPPO/IPPO checkpoints beside SB3 models and the experts, on training.evaluate's suite and seeds.

``python -m training.marl_eval --policies expert,mappo=runs/marl/mappo,ippo=runs/marl/ippo,``
``ppo_residual=runs/marl/ppo_residual --out docs/results/marl [--n-seeds 20] [--first-seed 100000]``
``[--config configs/ppo_residual.yaml] [--scenarios paper,circle] [--traces]``

``python -m training.marl_eval --table docs/results/marl/results.json`` rewrites only ``table.md``.

A policy is ``NAME=PATH`` with PATH a :mod:`training.marl` run directory (``model.pt``) or checkpoint
file, or anything :func:`training.evaluate.make_policy` accepts (an SB3 run directory, ``expert``, a
controller name), resolved by :func:`training.evaluation.policies.resolve_policy`. MARL policies
become :class:`training.evaluate.Policy` objects whose ``act`` is the
actor's deterministic mean on observations normalised with the checkpoint's statistics; then
:func:`training.evaluate.evaluate_suite` runs every policy on the same scenarios
(:data:`training.evaluate.SCENARIOS`), seeds and reward weights (``--config``'s) as the SB3
evaluation. ``write_results`` writes ``results.json``, ``summary.csv`` and ``episodes.csv``, and
``table.md`` is generated from ``results.json`` (mean +- 95% CI over the seeds). Traces of the first
seed are dropped unless ``--traces`` (the figures of the main report are made from those).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from pathlib import Path

import torch

from .cli import config_arg, int_in
from .config import DEFAULT_CONFIG, MAX_SEED, env_kwargs, load_config
from .evaluation.policies import marl_policy, resolve_policy
from .evaluation.results import reward_weights, write_results
from .evaluation.suite import SCENARIOS, evaluate_suite
from .reports.marl_table import TABLE_METRICS, table_markdown

__all__ = ["TABLE_METRICS", "evaluate_marl", "main", "marl_policy", "resolve_policy", "table_markdown"]


def evaluate_marl(specs: Sequence[str], out: str | Path, n_seeds: int = 20, first_seed: int = 100_000,
                  scenarios: Sequence[str] | None = None, config: str | Path | None = None,
                  traces: bool = False) -> dict:
    """Evaluate ``specs`` on the suite, write the results and ``table.md`` under ``out``."""
    if not specs:
        raise ValueError("no policies given; name at least one (e.g. expert)")
    if not 1 <= n_seeds <= MAX_SEED or not 0 <= first_seed <= MAX_SEED + 1 - n_seeds:
        raise ValueError(f"seeds {first_seed} .. {first_seed + n_seeds - 1} are invalid; allowed: 0 .. {MAX_SEED}")
    names = list(SCENARIOS) if not scenarios else list(scenarios)
    unknown = [s for s in names if s not in SCENARIOS]
    if unknown:
        raise ValueError(f"unknown scenario(s) {unknown}; known: {list(SCENARIOS)}")
    torch.set_num_threads(1)  # small MLPs: one thread is several times faster than two
    resolved = [resolve_policy(s) for s in specs]
    policies = [p for p, _ in resolved]
    dup = sorted({p.name for p in policies if [q.name for q in policies].count(p.name) > 1})
    if dup:
        raise ValueError(f"policy names must be unique, {dup} repeat")
    ref_path = Path(config) if config else DEFAULT_CONFIG
    reference = env_kwargs(load_config(ref_path))
    seeds = list(range(first_seed, first_seed + n_seeds))
    print(f"evaluating {[p.name for p in policies]} on {names}, seeds {seeds[0]}..{seeds[-1]}", flush=True)
    t0 = time.perf_counter()
    results = evaluate_suite(policies, {s: SCENARIOS[s] for s in names}, seeds, reference)
    if not traces:
        for r in results:
            r.trace = None
    meta = {"policies": [p.name for p in policies], "scenarios": {s: SCENARIOS[s] for s in names}, "seeds": seeds,
            "reward": reward_weights(reference), "reference_config": str(ref_path),
            "training": {p.name: facts for p, facts in resolved}, "wall_s": round(time.perf_counter() - t0, 1)}
    out = Path(out)
    doc = write_results(results, out, meta)
    if not traces:
        (out / "traces.npz").unlink(missing_ok=True)  # written empty: no episode was traced
    (out / "table.md").write_text(table_markdown(doc))
    print(f"wrote {out}/results.json and {out}/table.md ({meta['wall_s']:.0f} s)", flush=True)
    return doc


def main(argv: Sequence[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policies", default=None, help="comma-separated NAME or NAME=RUN_DIR (MARL or SB3)")
    p.add_argument("--out", default=None, help="output directory")
    p.add_argument("--n-seeds", type=int_in(1), default=20, help="episodes per scenario")
    p.add_argument("--first-seed", type=int_in(0, MAX_SEED), default=100_000, help="first evaluation seed (held out)")
    p.add_argument("--scenarios", default=None, help=f"comma-separated subset of {list(SCENARIOS)}")
    p.add_argument("--config", default=None, type=config_arg,
                   help="TrainConfig whose reward weights score every policy (default configs/ppo_residual.yaml)")
    p.add_argument("--traces", action="store_true", help="keep the first seed's traces (traces.npz)")
    p.add_argument("--table", default=None, metavar="RESULTS_JSON", help="only rewrite table.md beside this file")
    a = p.parse_args(argv)
    if a.table:
        path = Path(a.table)
        (path.parent / "table.md").write_text(table_markdown(json.loads(path.read_text())))
        print(f"wrote {path.parent / 'table.md'}")
        return
    if not a.policies or not a.out:
        p.error("--policies and --out are required (or --table RESULTS_JSON)")
    evaluate_marl([s for s in a.policies.split(",") if s], a.out, a.n_seeds, a.first_seed,
                  a.scenarios.split(",") if a.scenarios else None, a.config, a.traces)


if __name__ == "__main__":
    main()
