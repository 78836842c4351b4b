"""Multi-seed and hyperparameter sweeps of the PPO residual run on Ray Tune.

    python -m training.sweep --config configs/ppo_residual.yaml --seeds 0 1 2 \\
        --grid ppo.learning_rate=3e-4,1e-4 --total-timesteps 200000 --out runs/sweep \\
        [--address auto]      # a Ray cluster (default: local; also the RAY_ADDRESS variable)

One Tune trial per (seed, grid point), in ``OUT/trials/<trial>``: it trains with :func:`training.train.train` and then
evaluates the learned policy and the expert on fixed held-out seeds (the same for every trial)
with :func:`training.evaluate.evaluate_suite`. The trials are collected into ``sweep.json`` and
``sweep.md``: per grid point the mean and 95% CI over seeds of each metric. Ray pins gymnasium
1.2.2, so this runs in its own venv (see the Makefile).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from .cli import config_arg
from .config import ConfigError, TrainConfig, env_kwargs, from_dict
from .evaluation.policies import make_policy
from .evaluation.results import summarize
from .evaluation.suite import evaluate_suite
from .sb3.run import train
from .stats import mean_ci95

SCENARIOS = {"paper": {}, "perturbed_plant": {"param_spread": 0.2}}
METRICS = ("rms_zd", "events", "return", "violations")


def parse_grid(items: Sequence[str]) -> dict[str, list[Any]]:
    """``["ppo.learning_rate=3e-4,1e-4"]`` -> ``{"ppo.learning_rate": [3e-4, 1e-4]}``."""
    grid: dict[str, list[Any]] = {}
    for item in items:
        key, sep, values = item.partition("=")
        if not sep or not key or not values:
            raise ValueError(f"--grid takes KEY=V1,V2,..., got {item!r}")
        grid[key] = [_value(v) for v in values.split(",")]
    return grid


def _value(text: str) -> Any:
    """A grid value: a number where it reads as one (YAML 1.1 would keep ``3e-4`` a string)."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return yaml.safe_load(text)


def _apply(data: dict, dotted: str, value: Any) -> None:
    node = data
    *parents, leaf = dotted.split(".")
    for p in parents:
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            raise ValueError(f"grid key {dotted!r}: {p!r} is not a section of the config")
    node[leaf] = value


def run_trial(params: Mapping[str, Any]) -> dict[str, float]:
    """Train one (seed, grid point) and evaluate it; returns flat metrics ``policy/scenario/metric``."""
    data = yaml.safe_load(Path(params["config"]).read_text()) or {}
    data["seed"] = int(params["seed"])
    if params.get("total_timesteps"):
        data["total_timesteps"] = int(params["total_timesteps"])
    for key, value in params.get("overrides", {}).items():
        _apply(data, key, value)
    try:
        cfg = from_dict(TrainConfig, data)
    except ConfigError as e:
        raise ConfigError(f"sweep trial {dict(params.get('overrides', {}))}: {e}") from None
    model_dir = train(cfg, Path(params["trial_dir"]))
    policies = [make_policy("expert"), make_policy(f"ppo_residual={model_dir}")]
    seeds = range(params["eval_seed0"], params["eval_seed0"] + params["eval_seeds"])
    results = evaluate_suite(policies, SCENARIOS, list(seeds), env_kwargs(cfg), progress=False)
    return {f"{r['policy']}/{r['scenario']}/{r['metric']}": float(r["mean"]) for r in summarize(results)
            if r["metric"] in METRICS}


def _trainable(params: dict) -> None:
    from ray import tune  # ray: the ray extra (its own venv)

    trial_dir = Path(params["out"]) / "trials" / tune.get_context().get_trial_name()
    tune.report(run_trial({**params, "trial_dir": str(trial_dir)}))


def collect(rows: Sequence[Mapping[str, Any]], grid_keys: Sequence[str]) -> list[dict[str, Any]]:
    """Mean and 95% CI over seeds of every metric, per grid point."""
    groups: dict[tuple, list[Mapping[str, Any]]] = {}
    for row in rows:
        groups.setdefault(tuple(row["overrides"].get(k) for k in grid_keys), []).append(row)
    out = []
    for point, members in groups.items():
        entry: dict[str, Any] = {"point": dict(zip(grid_keys, point, strict=True)),
                                 "seeds": sorted(m["seed"] for m in members)}
        for metric in sorted({k for m in members for k in m["metrics"]}):
            mean, ci = mean_ci95([m["metrics"][metric] for m in members])
            entry[metric] = {"mean": mean, "ci95": ci}
        out.append(entry)
    return out


def write_tables(out: Path, summary: Sequence[Mapping[str, Any]]) -> None:
    (out / "sweep.json").write_text(json.dumps(summary, indent=2))
    cols = [f"{p}/{s}/{m}" for s in SCENARIOS for p in ("ppo_residual", "expert") for m in ("rms_zd", "events")]
    lines = ["| grid point | seeds | " + " | ".join(cols) + " |", "|---|---|" + "---|" * len(cols)]
    for e in summary:
        cells = [f"{e[c]['mean']:.4g} ± {e[c]['ci95']:.2g}" if c in e else "-" for c in cols]
        lines.append(f"| {e['point'] or 'config'} | {len(e['seeds'])} | " + " | ".join(cells) + " |")
    (out / "sweep.md").write_text("\n".join(lines) + "\n")


def main(argv: Sequence[str] | None = None) -> list[dict[str, Any]]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="ppo_residual", type=config_arg, help="a path or a shipped config's name")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--grid", action="append", default=[], help="KEY=V1,V2 (dotted keys into the config)")
    ap.add_argument("--total-timesteps", type=int, default=None)
    ap.add_argument("--eval-seeds", type=int, default=20)
    ap.add_argument("--out", default="runs/sweep")
    ap.add_argument("--address", default=os.environ.get("RAY_ADDRESS"),
                    help="Ray cluster address (default: a local Ray; env RAY_ADDRESS)")
    ap.add_argument("--cpus-per-trial", type=float, default=1.0)
    args = ap.parse_args(argv)
    # ray: the ray extra (its own venv)
    import ray
    from ray import tune

    grid = parse_grid(args.grid)
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    points = [dict(zip(grid, values, strict=True)) for values in itertools.product(*grid.values())] or [{}]
    base = {"config": str(Path(args.config).resolve()), "total_timesteps": args.total_timesteps,
            "eval_seeds": args.eval_seeds, "eval_seed0": 200_000, "out": str(out)}
    space = {**base, "seed": tune.grid_search(args.seeds), "overrides": tune.grid_search(points)}
    ray.init(address=args.address, include_dashboard=False, ignore_reinit_error=True)
    print(f"{len(args.seeds) * len(points)} trials ({len(args.seeds)} seeds x {len(points)} grid points) "
          f"on {ray.cluster_resources().get('CPU', 0):g} CPUs")
    tuner = tune.Tuner(
        tune.with_resources(_trainable, {"cpu": args.cpus_per_trial}),
        param_space=space,
        run_config=tune.RunConfig(name="sweep", storage_path=str(out), verbose=1),
    )
    grid_results = tuner.fit()
    rows = []
    for res in grid_results:
        if res.error:
            raise RuntimeError(f"trial {res.config.get('seed')}/{res.config.get('overrides')} failed: {res.error}")
        metrics = {k: v for k, v in res.metrics.items() if k.count("/") == 2}
        rows.append({"seed": res.config["seed"], "overrides": res.config["overrides"], "metrics": metrics})
    summary = collect(rows, list(grid))
    write_tables(out, summary)
    print(f"wrote {out / 'sweep.json'} and {out / 'sweep.md'}")
    return summary


if __name__ == "__main__":
    main()
