"""The robustness study as one command: the grid, its breaks and checks, then the files.

``python -m baselines.robustness`` (:mod:`baselines.robustness`) runs :func:`main`.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from ..jsonable import jsonable
from .checks import CHECKS
from .figures import figure_plan
from .report import render_report
from .study import AXES, COMMAND, EXPERT, SETTLE_S, Runner, StudyConfig, break_point, constants, run_grid

__all__ = ["main", "parse_args", "run_study", "write_outputs"]

def run_study(config: StudyConfig, echo: Callable[[str], None] = print) -> dict[str, Any]:
    """The whole study as plain data (what ``results.json`` holds)."""
    runner = Runner(echo)
    points = run_grid(config, runner)
    breaks = {axis: {leader: break_point(rows, AXES[axis].numeric) for leader, rows in by_leader.items()}
              for axis, by_leader in points.items()}
    echo("mechanism checks ...")
    checks = {name: check(config, runner, points) for name, check in CHECKS.items()}
    axes = {name: {"title": AXES[name].title, "unit": AXES[name].unit, "numeric": AXES[name].numeric,
                   "linthresh": AXES[name].linthresh} for name in config.axes}
    meta = {"command": COMMAND, "controller": EXPERT, "trigger": asdict(runner.trigger), "seeds": list(config.seeds),
            "leaders": list(config.leaders), "episode_seconds": config.episode_seconds, "settle_s": SETTLE_S,
            "stress": config.stress, "axes": axes}
    return jsonable({"meta": meta, "constants": constants(runner.design, config.base(config.leaders[0])),
                   "points": points, "breaks": breaks, "checks": checks})


def write_outputs(results: Mapping[str, Any], out: Path, figures: bool = True) -> list[Path]:
    """Write ``results.json``, the figures and ``README.md`` (rendered from the file just written)."""
    out.mkdir(parents=True, exist_ok=True)
    doc = dict(results)
    plan = figure_plan(doc) if figures else []
    doc["figures"] = [name for name, _ in plan]
    path = out / "results.json"
    path.write_text(json.dumps(jsonable(doc), indent=1, allow_nan=False) + "\n", encoding="utf-8")
    loaded = json.loads(path.read_text(encoding="utf-8"))
    written = [path]
    for name, draw in figure_plan(loaded) if figures else []:
        draw(out / name)
        written.append(out / name)
    (out / "README.md").write_text(render_report(loaded), encoding="utf-8")
    return [*written, out / "README.md"]


def _names(text: str) -> tuple[str, ...]:
    return tuple(s.strip() for s in text.split(",") if s.strip())


def _grid(specs: Sequence[str]) -> dict[str, tuple[Any, ...]]:
    grid: dict[str, tuple[Any, ...]] = {}
    for spec in specs:
        name, sep, values = spec.partition("=")
        name = name.strip()
        if not sep or name not in AXES:
            raise ValueError(f"--grid {spec!r}: expected AXIS=v1,v2,... with AXIS one of {list(AXES)}")
        if name in grid:
            raise ValueError(f"--grid names axis {name!r} twice")
        grid[name] = tuple(AXES[name].parse(v) for v in _names(values)) or ()
        if not grid[name]:
            raise ValueError(f"--grid {spec!r}: no values")
    return grid


def parse_args(argv: Sequence[str] | None = None) -> tuple[StudyConfig, Path, bool]:
    p = argparse.ArgumentParser(prog="python -m baselines.robustness", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, type=Path, help="output folder (results.json, README.md, figures)")
    p.add_argument("--axes", default=",".join(AXES), help=f"comma-separated axes, of {', '.join(AXES)}")
    p.add_argument("--leaders", default="paper,circle,figure_eight", help="comma-separated leader names")
    p.add_argument("--seeds", type=int, default=5, help="seeds per point (1..100)")
    p.add_argument("--first-seed", type=int, default=100_000, help="first seed (the evaluation suite's start)")
    p.add_argument("--episode-seconds", type=float, default=20.0, help="episode horizon [s]")
    p.add_argument("--grid", action="append", default=[], metavar="AXIS=v1,v2",
                   help="replace an axis's values (and stress values); repeatable")
    p.add_argument("--no-stress", action="store_true", help="skip the stress values beyond the issue's ranges")
    p.add_argument("--no-figures", action="store_true", help="write results.json and README.md only")
    args = p.parse_args(argv)
    try:
        config = StudyConfig(axes=_names(args.axes), leaders=_names(args.leaders), n_seeds=args.seeds,
                             first_seed=args.first_seed, episode_seconds=args.episode_seconds,
                             stress=not args.no_stress, grid=_grid(args.grid))
    except ValueError as e:
        p.error(str(e))
    return config, args.out, not args.no_figures


def main(argv: Sequence[str] | None = None) -> int:
    config, out, figures = parse_args(argv)
    t0 = time.perf_counter()
    print(f"robustness study: axes {list(config.axes)}, leaders {list(config.leaders)}, seeds "
          f"{config.seeds[0]}..{config.seeds[-1]} (kernels compile on first use)", flush=True)
    results = run_study(config, echo=lambda s: print(s, flush=True))
    for path in write_outputs(results, out, figures):
        print(f"wrote {path}", flush=True)
    print(f"done in {time.perf_counter() - t0:.0f} s", flush=True)
    return 0
