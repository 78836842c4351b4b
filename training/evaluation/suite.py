"""The evaluation suite: every policy on the same seeded worlds, then results and report.

The suite (:data:`SUITE`): the named worlds (:data:`SCENARIOS`, from
:mod:`nmr_env.named_scenarios`), then the held-out procedural set :data:`HELD_OUT`
(:class:`HeldOutWorlds`: one world of :func:`nmr_env.worlds.held_out_worlds` per seed, worlds no
training run draws). :func:`evaluate_suite` runs policies on scenarios; :func:`evaluate_main` is a
whole evaluation (policies, sweeps, worker processes, results files, report).
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import torch

from nmr_env.env import EnvConfig, FormationEnv
from nmr_env.named_scenarios import SCENARIOS as NAMED_SCENARIOS
from nmr_env.worlds import HELD_OUT_SEEDS, ProceduralWorldConfig, held_out_worlds

from ..config import DEFAULT_CONFIG, MAX_SEED, TrainConfig, env_kwargs, load_config
from ..reports.front import episode_table, unspanned, unspanned_families
from ..reports.report import write_report
from ..rollout.episodes import EpisodeRecording, run_episodes
from ..rollout.video import video_name, write_video
from ..runs import CONFIG_FILE
from .policies import AGENT_INTERFACE_KEYS, Policy, make_policy
from .results import EpisodeResult, reward_weights, write_results
from .sweeps import (
    FRONT_FAMILIES,
    LAMBDA_EXTENSION,
    family_env,
    family_lambda,
    family_point,
    family_sweep,
    fixed_point,
    fixed_trigger_sweep,
)

__all__ = ["HELD_OUT", "SCENARIOS", "SHAPING_TERMS", "SUITE", "HeldOutWorlds", "default_workers", "evaluate_main",
           "evaluate_suite", "reference_config", "scoring_env", "write_videos"]

# The evaluation suite: name -> scenario overrides (ScenarioConfig fields), the named worlds of
# nmr_env.named_scenarios: the six the shipped policies were first evaluated on, then the network,
# sensing, mixed-fleet and tree worlds (none of them seen in training).
SCENARIOS: dict[str, dict[str, Any]] = {name: NAMED_SCENARIOS[name] for name in (
    "paper", "circle", "figure_eight", "plant_pm20", "disturbance", "random_init",
    "latency_100ms", "loss_30", "bursty_loss", "noisy_sensing", "mixed_fleet", "tree_7")}


HELD_OUT = "procedural"
"""The held-out procedural set's name among an evaluation's scenarios (:class:`HeldOutWorlds`)."""


SUITE = (*SCENARIOS, HELD_OUT)
"""Every scenario of a full evaluation: the named worlds, then the held-out procedural set."""


@dataclass(frozen=True)
class HeldOutWorlds:
    """The held-out procedural set as one evaluation scenario: the episode of the evaluation's k-th
    seed runs held-out world ``first + k`` (:func:`nmr_env.worlds.held_out_worlds`: world seed
    ``HELD_OUT_SEEDS.start + first + k``, never a training world). So an evaluation with 20 seeds
    meets 20 worlds, one episode each, every policy the same ones, and its means and intervals are
    over worlds."""

    config: ProceduralWorldConfig = field(default_factory=ProceduralWorldConfig)
    """The distribution the worlds are drawn from (the generator's defaults, which training's
    ``world: {kind: procedural}`` also uses)."""
    first: int = 0
    """Index of the first held-out world."""

    def worlds(self, n: int) -> list[dict[str, Any]]:
        """The ``ScenarioConfig`` fields of the first ``n`` worlds, one per evaluation seed."""
        return list(held_out_worlds(self.config, n, self.first).values())

    def describe(self, n: int) -> dict[str, Any]:
        """What a results file records of the set: the generator, its ranges and the world seeds."""
        start = HELD_OUT_SEEDS.start + self.first
        return {"kind": "procedural", "world_seeds": [start, start + n - 1],
                "config": json.loads(json.dumps(asdict(self.config)))}


def evaluate_suite(
    policies: Sequence[Policy],
    scenarios: Mapping[str, Mapping[str, Any] | HeldOutWorlds],
    seeds: Sequence[int],
    reference_env: Mapping[str, Any],
    progress: bool = True,
    video_dir: Path | None = None,
    recordings: dict[tuple[str, str], EpisodeRecording] | None = None,
    into: list[EpisodeResult] | None = None,
) -> list[EpisodeResult]:
    """Every policy on every scenario with the same seeds; the first seed's episode is traced
    and, with ``recordings``, recorded there under ``(policy, scenario)`` (:func:`write_videos`
    writes them), or with ``video_dir`` written at once to ``video_dir/<policy>__<scenario>.mp4``
    (:func:`video_name`; a video that cannot be written is a warning naming it).

    A scenario is ``ScenarioConfig`` overrides, or a :class:`HeldOutWorlds` set (one world per seed).
    With ``into``, each pair's episodes are appended to that list as soon as they are run (what a
    caller keeps of an evaluation that stops half-way), and it is the list returned."""
    reward_keys = {k: v for k, v in reference_env.items()
                   if k in EnvConfig.__dataclass_fields__ and k not in AGENT_INTERFACE_KEYS}
    worlds = {name: scen.worlds(len(seeds)) for name, scen in scenarios.items() if isinstance(scen, HeldOutWorlds)}
    results = [] if into is None else into
    for policy in policies:
        for sname, scen in scenarios.items():
            t0 = time.perf_counter()
            kwargs = {**reward_keys, **({} if sname in worlds else dict(scen)), **policy.env}
            rec = EpisodeRecording() if video_dir is not None or recordings is not None else None
            episodes = run_episodes(kwargs, policy.act, seeds, trace_first=True, record=rec, worlds=worlds.get(sname))
            for seed, (team, per, trace) in zip(seeds, episodes, strict=True):
                results.append(EpisodeResult(policy.name, sname, int(seed), team, per, trace))
            if progress:
                mine = [r.team for r in results if r.policy == policy.name and r.scenario == sname]
                print(f"  {policy.name:>18s} on {sname:<13s} rms_zd {np.mean([m['rms_zd'] for m in mine]):.4f}  "
                      f"events {np.mean([m['events'] for m in mine]):8.0f}  "
                      f"return {np.mean([m['return'] for m in mine]):8.2f}  "
                      f"({time.perf_counter() - t0:.1f} s)", flush=True)
            if rec is not None and recordings is not None:
                recordings[(policy.name, sname)] = rec
            elif rec is not None:
                write_videos({(policy.name, sname): rec}, video_dir, seeds[0], progress)
    return results


def write_videos(recordings: Mapping[tuple[str, str], EpisodeRecording], video_dir: Path, seed: int,
                 progress: bool = True) -> list[Path]:
    """``video_dir/<policy>__<scenario>.mp4`` of each recorded episode (of ``seed``); the paths
    written. A video that cannot be written (a folder that cannot be made, no encoder) is a
    warning naming the file, and the others are still written."""
    written = []
    for (policy, scenario), rec in recordings.items():
        t1 = time.perf_counter()
        path = video_dir / video_name(policy, scenario)
        try:
            n_frames = write_video(rec, path, FormationEnv.metadata["render_fps"],
                                   title=f"{policy} on {scenario}, seed {seed}")
        except (OSError, ImportError, ValueError, RuntimeError) as e:
            warnings.warn(f"video {path} not written: {type(e).__name__}: {e}", RuntimeWarning, stacklevel=2)
            continue
        written.append(path)
        if progress:
            print(f"  {'':>18s} video {path} ({n_frames} frames, {time.perf_counter() - t1:.1f} s)", flush=True)
    return written


SHAPING_TERMS = ("smoothness",)
"""Reward terms that shape training but are not the task: the evaluation scores every policy with
them at 0 (:func:`scoring_env`). The smoothness term penalises the change of the *normalised action*:
a residual's is a small correction, a from-scratch policy's is the whole torque, so scoring with
it would charge the from-scratch policies for controlling at all."""


def scoring_env(reference: TrainConfig) -> dict[str, Any]:
    """The env keyword arguments every policy is scored with: the reference config's, its reward
    without the :data:`SHAPING_TERMS`."""
    kwargs = env_kwargs(reference)
    reward = {**reward_weights(kwargs), **dict.fromkeys(SHAPING_TERMS, 0.0)}
    return {**kwargs, "reward": reward}


def reference_config(path: str | Path | None, policies: Sequence[Policy]) -> TrainConfig:
    """The config whose reward weights (without :data:`SHAPING_TERMS`) every policy is scored with."""
    if path:
        return load_config(path)
    for p in policies:
        if p.model_dir is not None:
            return load_config(p.model_dir / CONFIG_FILE)
    return load_config(DEFAULT_CONFIG)


def evaluate_main(policies: Sequence[str], out: str | Path, model: str | None = None,
                  n_seeds: int = 20, first_seed: int = 100_000,
                  scenarios: Sequence[str] | None = None, config: str | None = None,
                  plots: bool = True, training_runs: Mapping[str, Path] | None = None,
                  extra: str = "", video: bool = False, lambda_sweep_values: Sequence[float] = (),
                  sweep_seeds: int | None = None, trigger_sweep_values: Sequence[float] = (),
                  workers: int = 1, front_families: Sequence[str] = FRONT_FAMILIES,
                  lambda_extension: Sequence[tuple[float, float | None]] = LAMBDA_EXTENSION) -> dict:
    """Evaluate, write results under ``out`` and the markdown report (used by training.main);
    with ``video``, also ``out/videos/<policy>__<scenario>.mp4`` of each first seed's episode.

    ``scenarios`` are names of :data:`SUITE` (default all: the named worlds and the held-out
    procedural set :data:`HELD_OUT`, which the results' ``meta`` describes under ``held_out``).
    ``lambda_sweep_values`` adds each classical family of ``front_families`` (:func:`family_sweep`:
    an alias or a registered controller under the relative rule) at those trigger thresholds and
    ``trigger_sweep_values`` every learned trigger policy at those fixed exponents
    (:func:`fixed_trigger_sweep`), both on the first ``sweep_seeds`` of the seeds (default: all
    ``n_seeds``); the results' ``meta`` names them under ``sweeps``. The classical front
    (:mod:`training.reports.front`: the families' points and every policy without a learned action,
    on the sweeps' seeds, ``meta["front"]``) must span the events of every
    other policy, and so must each family's own curve: while a policy sends fewer events than a
    family's coarsest point on some scenario, that family is also run at the next threshold
    ``(lambda, lambda2)`` of ``lambda_extension`` there (the ones with a ``lambda`` above the
    sweep's), and ``meta["front"]`` says which were added (``extended``), where the front still does
    not reach (``unspanned``) and which families still do not (``unspanned_families``).
    ``workers`` > 1 runs the policies and sweep points in that many processes (:func:`_run_jobs`),
    with the same results.
    """
    sweep_seeds = n_seeds if sweep_seeds is None else sweep_seeds
    names = _check_plan(policies, n_seeds, first_seed, scenarios, lambda_sweep_values, sweep_seeds, workers)
    for f in front_families:
        family_env(f)  # a bad family is refused even when there is no sweep to run it in
    families = list(dict.fromkeys(front_families)) if lambda_sweep_values else []
    family_points = {f: family_sweep(f, lambda_sweep_values) for f in families}
    extension = [(float(lam), lam2) for lam, lam2 in lambda_extension if lam > max(lambda_sweep_values, default=1.0)]
    for f in families:
        for lam, lam2 in extension:
            family_sweep(f, [lam], lam2)  # refused now, not after the evaluation
    sweep = [q for points in family_points.values() for q in points]
    torch.set_num_threads(1)  # small MLPs: one thread is several times faster than two
    pols = [make_policy(p, model) for p in policies]
    triggered = [p for p in pols if p.env.get("trigger_action")] if trigger_sweep_values else []
    fixed = {p.name: fixed_trigger_sweep(p, trigger_sweep_values) for p in triggered}
    swept = sweep + [q for points in fixed.values() for q in points]
    clash = sorted({p.name for p in pols} & {p.name for p in swept})
    if clash:
        raise ValueError(f"policy name(s) {clash} are also sweep points; drop them from the policies")
    ref = reference_config(config, pols)
    seeds = list(range(first_seed, first_seed + n_seeds))
    print(f"evaluating {[p.name for p in pols + swept]} on {names}, seeds {first_seed}..{seeds[-1]}"
          + (f" ({sweep_seeds} for the sweeps)" if swept else ""), flush=True)
    t0 = time.perf_counter()
    out = Path(out)
    if out.exists() and not out.is_dir():  # before the evaluation, not after it
        raise NotADirectoryError(f"out = {out} is a file, not a directory")
    scens: dict[str, Mapping[str, Any] | HeldOutWorlds] = {
        s: HeldOutWorlds() if s == HELD_OUT else SCENARIOS[s] for s in names}
    scoring = scoring_env(ref)
    recordings: dict[tuple[str, str], EpisodeRecording] | None = {} if video else None
    meta = {"policies": [p.name for p in pols + swept],
            "scenarios": {s: v for s, v in scens.items() if not isinstance(v, HeldOutWorlds)},
            "held_out": {s: v.describe(n_seeds) for s, v in scens.items() if isinstance(v, HeldOutWorlds)},
            "seeds": seeds, "reward": reward_weights(scoring),
            "models": {p.name: str(p.model_dir) for p in pols if p.model_dir is not None},
            "cost_limits": {p.name: p.cost_limit for p in pols if p.cost_limit is not None}}
    results: list[EpisodeResult] = []
    t_sweep = None
    try:
        if workers == 1:
            evaluate_suite(pols, scens, seeds, scoring, recordings=recordings, into=results)
            t_sweep = time.perf_counter()
            evaluate_suite(swept, scens, seeds[:sweep_seeds], scoring, into=results)
        else:
            jobs = [_Job(partial(make_policy, spec, model), seeds, video) for spec in policies]
            jobs += [_Job(partial(family_point, f, lam), seeds[:sweep_seeds])
                     for f in families for lam in lambda_sweep_values]
            jobs += [_Job(partial(fixed_point, spec, model, float(s)), seeds[:sweep_seeds])
                     for spec, p in zip(policies, pols, strict=True) if p.name in fixed for s in trigger_sweep_values]
            _run_jobs(jobs, scens, scoring, workers, recordings, into=results)
        # classical: every policy without a learned action (a controller with zero residual), and the sweeps
        classical = [p.name for p in pols if p.act is None] + [q.name for q in sweep]
        # the policies judged against the front (not the fixed-trigger curves, which are drawn beside it)
        others = [p.name for p in pols if p.name not in classical]
        added, short, families_short = _extend_front(family_points, extension, classical, others, names, scens,
                                                     seeds[:sweep_seeds], scoring, workers, results)
    except BaseException as e:  # stopped half-way (an error, Ctrl-C): what ran is kept, then it goes on up
        if results:
            # beside, not over, the results of an earlier complete evaluation into the same out
            partial_meta = {**meta, "wall_s": time.perf_counter() - t0, "partial": f"{type(e).__name__}: {e}"}
            try:
                write_results(results, out / "partial", partial_meta)
                print(f"evaluation stopped ({type(e).__name__}); the {len(results)} episodes it ran are in "
                      f"{out / 'partial'}/results.json (meta.partial says why)", flush=True)
            except OSError as w:  # never hide the error that stopped the evaluation
                warnings.warn(f"the partial results could not be written to {out / 'partial'}: {w}", RuntimeWarning,
                              stacklevel=2)
        raise
    meta["wall_s"] = time.perf_counter() - t0
    meta["policies"] += [q.name for f in families for q in family_points[f] if q.name not in meta["policies"]]
    if families:
        meta["front"] = {"families": families, "points": classical, "seeds": seeds[:sweep_seeds],
                         "extended": added, "unspanned": short, "unspanned_families": families_short,
                         # an agent's own limit (AGENT_INTERFACE_KEYS: the scoring env's never reaches its episodes)
                         "tau_max": {p.name: _limit(p.env.get("tau_max", math.inf)) for p in pols + swept}}
    sweeps = _sweeps_meta(family_points, fixed, trigger_sweep_values, seeds[:sweep_seeds], meta["policies"])
    if sweeps:
        if t_sweep is not None:  # with workers the sweeps run beside the policies: no time of their own
            for entry in sweeps.values():
                entry["wall_s"] = time.perf_counter() - t_sweep
        meta["sweeps"] = sweeps
    doc = write_results(results, out, meta)  # first: a video or a figure that fails loses nothing
    if recordings:
        write_videos(recordings, out / "videos", seeds[0])
    runs = dict(training_runs or {})
    runs.update({p.name: p.model_dir for p in pols if p.model_dir is not None and p.name not in runs})
    write_report(out, doc, results, plots=plots, training_runs=runs, extra=extra)
    print(f"wrote {out}/report.md ({time.perf_counter() - t0:.0f} s)", flush=True)
    return doc


def _check_plan(policies: Sequence[str], n_seeds: int, first_seed: int, scenarios: Sequence[str] | None,
                lambda_sweep_values: Sequence[float], sweep_seeds: int, workers: int) -> list[str]:
    """Refuse a plan :func:`evaluate_main` cannot run, naming the bad value; the scenario names."""
    _check_count("n_seeds", n_seeds, 1, MAX_SEED)
    _check_count("first_seed", first_seed, 0, MAX_SEED + 1 - n_seeds)  # every seed <= MAX_SEED
    _check_count("sweep_seeds", sweep_seeds, 1, n_seeds)
    _check_count("workers", workers, 1, 256)
    if not policies and not lambda_sweep_values:
        raise ValueError("policies is empty; name at least one (e.g. expert)")
    names = list(SUITE) if not scenarios else list(scenarios)
    unknown = [s for s in names if s not in SUITE]
    if unknown:
        raise ValueError(f"unknown scenario(s) {unknown}; known: {list(SUITE)}")
    return names


def _extend_front(family_points: dict[str, list[Policy]], extension: Sequence[tuple[float, float | None]],
                  classical: list[str],
                  others: Sequence[str], names: Sequence[str], scens: Mapping[str, Any], seeds: Sequence[int],
                  scoring: Mapping[str, Any], workers: int, results: list[EpisodeResult]
                  ) -> tuple[list[dict[str, Any]], dict[str, list[str]], dict[str, list[str]]]:
    """Run each family at the next coarser threshold of ``extension`` on the scenarios where some
    policy of ``others`` sends fewer events than that family's coarsest point
    (:func:`unspanned_families`), while there are such families: every family's own curve, not only
    the front as a whole, is carried to the policies' events, so the front there is never a long
    segment to a weaker family's point across events a stronger family was not run at. Returns the
    thresholds added (family, threshold, scenarios; ``family_points`` and ``classical`` grow by their
    points), where the front still falls short (:func:`unspanned`) and which families still do."""
    added: list[dict[str, Any]] = []

    def table() -> dict:
        return episode_table({"policy": r.policy, "scenario": r.scenario, "seed": r.seed, "team": r.team}
                             for r in results)

    def families_short(now: dict) -> dict[str, list[str]]:
        names_of = {f: [q.name for q in pts] for f, pts in family_points.items()}
        return unspanned_families(now, names_of, others, names, seeds)

    now = table()
    missing = families_short(now) if family_points and others else {}
    for lam, lam2 in extension:
        if not missing:
            break
        at = f"lambda = {lam:g}" + ("" if lam2 is None else f", lambda2 = {lam2:g} N m")
        print(f"families short of the policies' events: {missing}; adding {at} there", flush=True)
        points = {f: family_point(f, lam, lam2) for f in missing}
        if workers == 1:
            for f, q in points.items():
                evaluate_suite([q], {s: scens[s] for s in missing[f]}, seeds, scoring, into=results)
        else:
            _run_jobs([_Job(partial(family_point, f, lam, lam2), seeds, only=tuple(missing[f])) for f in points],
                      scens, scoring, workers, into=results)
        for f, q in points.items():
            family_points[f].append(q)
            classical.append(q.name)
            added.append({"family": f, "lam": lam, "lam2": lam2, "scenarios": list(missing[f])})
        now = table()  # once a round: both checks read it
        missing = families_short(now)
    return added, unspanned(now, classical, others, names, seeds), missing


def _limit(tau_max: Any) -> float | None:
    """A policy's wheel torque limit for the results file: the smallest of its followers', ``None``
    for none (``inf``)."""
    low = float(np.min(np.asarray(tau_max, dtype=np.float64)))
    return None if math.isinf(low) else low


def _sweeps_meta(family_points: Mapping[str, Sequence[Policy]], fixed: Mapping[str, Sequence[Policy]],
                 exponents: Sequence[float], seeds: Sequence[int], evaluated: Sequence[str]) -> dict[str, Any]:
    """What the results' ``meta["sweeps"]`` says of each curve: its parameter, seeds and points."""
    sweeps = {}
    for family, points in family_points.items():
        # the family's own point (its trigger's lambda, the paper's 0.01) joins its curve when it was evaluated
        values = {p.name: p.env["trigger"]["lam"] for p in points}
        floors = {p.name: p.env["trigger"]["lam2"] for p in points if "lam2" in p.env["trigger"]}
        if family in evaluated:
            values[family] = family_lambda(family)
        order = sorted(values, key=lambda name: (values[name], floors.get(name, 0.0)))
        sweeps[family] = {"parameter": "trigger.lam", "classical": True, "seeds": list(seeds),
                          "points": {name: values[name] for name in order}, "lam2": floors}
    for name, fixed_points in fixed.items():
        # the exponents of the fixed points; the learned trigger itself is drawn apart from its curve
        values = {q.name: float(s) for q, s in zip(fixed_points, exponents, strict=True)}
        sweeps[name] = {"parameter": "fixed trigger exponent", "seeds": list(seeds),
                        "points": dict(sorted(values.items(), key=lambda kv: kv[1]))}
    return sweeps


@dataclass(frozen=True)
class _Job:
    """One policy (or sweep point) of an evaluation for a worker process: a picklable call that
    rebuilds it (a loaded SB3 model does not cross processes) and its seeds."""

    build: Callable[[], Policy]
    seeds: Sequence[int]
    record: bool = False
    """Record each scenario's first episode (for a video, written by the parent after the results)."""
    only: tuple[str, ...] = ()
    """Run only these of the evaluation's scenarios (none: all)."""


def _run_job(job: _Job, scenarios: Mapping[str, Any], scoring: Mapping[str, Any]
             ) -> tuple[list[EpisodeResult], dict[tuple[str, str], EpisodeRecording]]:
    torch.set_num_threads(1)
    recordings: dict[tuple[str, str], EpisodeRecording] | None = {} if job.record else None
    results = evaluate_suite([job.build()], scenarios, job.seeds, scoring, recordings=recordings)
    return results, recordings or {}


def _run_jobs(jobs: Sequence[_Job], scenarios: Mapping[str, Any], scoring: Mapping[str, Any],
              workers: int, recordings: dict[tuple[str, str], EpisodeRecording] | None = None,
              into: list[EpisodeResult] | None = None) -> list[EpisodeResult]:
    """The jobs' episodes in job order, ``workers`` processes at a time.

    Each worker rebuilds its policy from the job and runs it as :func:`evaluate_suite` would; an
    episode depends only on the policy, the scenario and the seed (:func:`sb3_act` pads small
    batches, so not on which episodes share a batch), so the results equal a serial evaluation's.
    Processes are spawned, not forked: a fork of a process whose torch or numba thread pools have
    started can hang.
    """
    results = [] if into is None else into
    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = [pool.submit(_run_job, job, {s: scenarios[s] for s in job.only} if job.only else scenarios, scoring)
                   for job in jobs]
        try:
            for future in futures:  # in job order; a failed job stops here with the earlier ones kept
                chunk, recorded = future.result()
                results.extend(chunk)
                if recordings is not None:
                    recordings.update(recorded)
        except BaseException:
            # the jobs not started are dropped; the running ones finish in their processes, unawaited
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    return results


def default_workers() -> int:
    """The cores this process may run on (its affinity), the default number of evaluation workers."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _check_count(name: str, value: int, low: int, high: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ValueError(f"{name} = {value!r} is invalid; allowed: an integer in {low} .. {high}")
