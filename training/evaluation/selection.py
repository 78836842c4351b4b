"""Choosing the shipped policy among training seeds, on validation worlds only.

Each run's candidates (its final model and its ``best/``, the model its in-training evaluation kept)
run one deterministic episode on each of ``n`` validation worlds of the runs' world distribution
(:func:`nmr_env.worlds.validation_worlds`, from ``first``: by default past the worlds a run's
``eval.validation`` chose its ``best/`` on, so the choice between seeds is made on worlds none of
them was selected on), scored by the runs' own reward. The candidate with the highest mean return
is the shipped one; the held-out procedural set of the evaluation is never looked at. The
validation worlds are drawn from the runs' top-level ``world`` only (for ``ppo_trigger_ctff``:
chains of four), not from a ``train_scenarios`` entry's own world (its trees) nor its fixed worlds.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nmr_env.worlds import VALIDATION_SEEDS, make_world_config, validation_worlds

from ..config import TrainConfig, env_kwargs, load_config
from ..rollout.episodes import run_episodes
from ..runs import BEST_DIR, BEST_FILE, CONFIG_FILE, INFO_FILE, MODEL_FILE
from ..sb3.lagrangian import CONFIG_FILE as LAGRANGIAN_FILE
from ..stats import mean_ci95
from .policies import make_policy

__all__ = ["FIRST_VALIDATION_WORLD", "METRICS", "Candidate", "candidates_of", "score_candidates"]

FIRST_VALIDATION_WORLD = 1000
"""The first validation world of a choice between runs (a run's own ``eval.validation`` uses the
first ``eval.n_seeds``, far fewer)."""

METRICS = ("return", "rms_zd", "rms_zphi", "events", "violations")
"""What a candidate is scored on (its ``return`` decides)."""

EPISODE_SEED = 2_000_000
"""Episode seed of validation world ``k``: ``EPISODE_SEED + k`` (apart from every other seed set)."""


@dataclass(frozen=True)
class Candidate:
    """A model of a run: ``label`` (``<run>`` or ``<run>/best``), its directory, its agent steps."""

    label: str
    run: Path
    path: Path
    timesteps: int | None


def _read_json(path: Path) -> dict[str, Any]:
    return json.loads(path.read_text())


def candidates_of(run: Path) -> list[Candidate]:
    """A finished run's final model and, when it has one, its ``best/``."""
    if not (run / MODEL_FILE).is_file() or not (run / INFO_FILE).is_file():
        raise FileNotFoundError(f"{run} is not a finished training run (no {MODEL_FILE} and {INFO_FILE})")
    out = [Candidate(run.name, run, run, int(_read_json(run / INFO_FILE)["timesteps"]))]
    best = run / BEST_DIR
    if (best / MODEL_FILE).is_file():
        steps = _read_json(best / BEST_FILE).get("timesteps") if (best / BEST_FILE).is_file() else None
        out.append(Candidate(f"{run.name}/{BEST_DIR}", run, best, None if steps is None else int(steps)))
    return out


def _common(configs: Sequence[TrainConfig], runs: Sequence[Path]) -> TrainConfig:
    """The runs' shared config: the same world and reward, or a ``ValueError`` naming the field."""
    first = configs[0]
    if first.world is None:
        raise ValueError(f"{runs[0]}: config has no top-level world; validation worlds are drawn from it")
    for cfg, run in zip(configs[1:], runs[1:], strict=True):
        for key, a, b in (("world", first.world, cfg.world),
                          ("env.reward", first.env.get("reward"), cfg.env.get("reward"))):
            if a != b:
                raise ValueError(f"{run}: {key} = {b!r} differs from {runs[0]}'s {a!r}; "
                                 "candidates are compared on one validation set and one reward")
    return first


def score_candidates(runs: Sequence[Path], n_worlds: int, first: int = FIRST_VALIDATION_WORLD,
                     progress: bool = True) -> dict[str, Any]:
    """Every candidate of ``runs`` on validation worlds ``first .. first + n_worlds - 1``: a document
    with the worlds, one row per candidate (mean and 95% interval of each metric of
    :data:`METRICS`) and the chosen candidate's label."""
    runs = [Path(r) for r in runs]
    if not runs:
        raise ValueError("no runs to choose from")
    for run in runs:
        if (run / LAGRANGIAN_FILE).is_file():
            raise ValueError(f"{run} is a PPO-Lagrangian run ({LAGRANGIAN_FILE}): a choice by return would ignore "
                             "its cost limit; choose among those by hand")
    configs = [load_config(r / CONFIG_FILE) for r in runs]
    cfg = _common(configs, runs)
    used = max((c.eval.n_seeds for c in configs if c.eval.validation), default=0)
    if first < used:
        raise ValueError(f"--first-world {first} is invalid: the runs chose their best/ on validation worlds "
                         f"0 .. {used - 1}; allowed: {used} or more (worlds none was selected on)")
    if first + n_worlds > len(VALIDATION_SEEDS):
        raise ValueError(f"--first-world {first} with --n-worlds {n_worlds} is invalid; allowed: first + n <= "
                         f"{len(VALIDATION_SEEDS)}")
    worlds = validation_worlds(make_world_config(dict(cfg.world)), n_worlds, first)
    seeds = [EPISODE_SEED + first + k for k in range(n_worlds)]
    reward = {"reward": env_kwargs(cfg).get("reward")} if "reward" in cfg.env else {}
    rows = []
    for run in runs:
        for cand in candidates_of(run):
            policy = make_policy(f"{cand.label}={cand.path}")
            teams = [t for t, _, _ in run_episodes({**reward, **policy.env}, policy.act, seeds, worlds=worlds)]
            row: dict[str, Any] = {"candidate": cand.label, "run": str(run), "path": str(cand.path),
                                   "timesteps": cand.timesteps}
            for m in METRICS:
                mean, ci = mean_ci95([float(t[m]) for t in teams])
                row[m], row[f"{m}_ci95"] = mean, ci
            rows.append(row)
            if progress:
                print(f"  {cand.label:>28s}: return {row['return']:9.2f}  rms_zd {row['rms_zd']:.4f}  "
                      f"events {row['events']:8.0f}  violations {row['violations']:.2f}", flush=True)
    chosen = max(rows, key=lambda r: (r["return"], -r["events"]))
    return {"validation_worlds": {"first": first, "n": n_worlds, "world": dict(cfg.world),
                                  "episode_seeds": [seeds[0], seeds[-1]]},
            "metrics": list(METRICS), "candidates": rows, "chosen": chosen["candidate"],
            "chosen_path": chosen["path"], "spread": _spread(rows)}


def _spread(rows: Sequence[dict[str, Any]]) -> dict[str, float]:
    """Across the runs' final models: the range of each metric's mean (how much the seed matters)."""
    finals = [r for r in rows if not r["candidate"].endswith(f"/{BEST_DIR}")]
    return {m: float(np.ptp([r[m] for r in finals])) for m in METRICS}
