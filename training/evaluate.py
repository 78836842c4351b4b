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
``NAME=DIR``            the model in DIR (e.g. ``ppo_scratch=models/ppo_scratch``)
====================== =====================================================================

:data:`CLASSICAL` are the classical baselines every evaluation of a learned policy includes (the
command line's default), and ``--lambda-sweep`` adds the expert at other relative thresholds
``lambda`` of its trigger (:func:`lambda_sweep`, policies ``expert_lam<lambda>``), so that the
fixed relative rule is a curve on the error-events plane of the report, not one point. A learned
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
"""

from __future__ import annotations

import argparse
import io
import json
import math
import re
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from nmr_env.env import EnvConfig, FormationEnv
from nmr_env.formation import FormationSpec
from nmr_env.formation_v0 import parallel_env
from nmr_env.named_scenarios import SCENARIOS as NAMED_SCENARIOS
from nmr_env.worlds import HELD_OUT_SEEDS, ProceduralWorldConfig, held_out_worlds

from .config import MAX_SEED, TrainConfig, env_kwargs, from_dict, load_config

__all__ = [
    "AGENT_INTERFACE_KEYS",
    "CLASSICAL",
    "HELD_OUT",
    "LAMBDA_SWEEP",
    "SCENARIOS",
    "SHAPING_TERMS",
    "SUITE",
    "TRIGGER_SWEEP",
    "EpisodeRecording",
    "EpisodeResult",
    "HeldOutWorlds",
    "Policy",
    "evaluate_suite",
    "fixed_trigger_sweep",
    "frame_steps",
    "gif_bytes",
    "lambda_sweep",
    "load_model",
    "make_policy",
    "mean_ci95",
    "run_episodes",
    "scoring_env",
    "summarize",
    "video_frames",
    "video_name",
    "write_video",
]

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


# EnvConfig fields that define how an agent acts and sees; they come from the policy's own
# training config. The reward weights come from the evaluation's reference config instead.
AGENT_INTERFACE_KEYS = ("base_controller", "residual_limit", "decimation", "trigger", "tau_max",
                        "obs_k_d", "obs_k_phi", "v_scale", "omega_scale", "tau_scale", "trigger_action",
                        "observe_channel", "terminate_on_violation")
"""``terminate_on_violation`` is the policy's too: a from-scratch policy trained to continue past a
violation and pay its cost is scored that way, not with an episode cut at the first violation."""

# Team metrics reported (SPEC section 6 names, plus the derived event total).
REPORT_METRICS = ("return", "rms_zd", "rms_zphi", "events", "saving_paper", "saving_per_channel",
                  "violations", "max_zd_ratio", "max_zphi_ratio", "min_inter_event_s", "energy",
                  "length", "rms_zd_ss", "rms_zphi_ss", "events_ss", "settling_s", "cost", "cost_per_follower")
"""The ``_ss`` metrics are those of the steady state (from ``ScenarioConfig.steady_after``, 2 s) and
``settling_s`` the time the transient takes (:mod:`nmr_env.metrics`): every episode starts at
``|z_d| = 0.4 m``, which dominates the whole-episode RMS. ``cost`` is the team's episode safety cost
(summed over followers), ``cost_per_follower`` its mean per follower, the unit of a PPO-Lagrangian
run's ``cost_limit`` (:mod:`training.lagrangian`)."""

Act = Callable[[np.ndarray], np.ndarray]


@dataclass
class Policy:
    """A named policy: env overrides that define its agent interface and an action function.

    ``act`` maps stacked observations ``(m, obs_dim)`` to actions ``(m, 2)``; ``None`` is the
    zero residual (the expert alone).
    """

    name: str
    env: dict[str, Any]
    act: Act | None = None
    model_dir: Path | None = None
    cost_limit: float | None = None
    """A PPO-Lagrangian model's limit on the mean episode cost per follower (its ``lagrangian.yaml``);
    the report checks it on every scenario."""


@dataclass
class EpisodeResult:
    """One episode: team metrics (SPEC section 6 + return), per-follower metrics, optional trace."""

    policy: str
    scenario: str
    seed: int
    team: dict[str, float]
    followers: list[dict[str, float]]
    trace: dict[str, np.ndarray] | None = field(default=None, repr=False)


# ---------------------------------------------------------------------------
# policies
# ---------------------------------------------------------------------------


def load_model(model_dir: str | Path):
    """``(config, PPO model, VecNormalize or None)`` of a directory written by training.train.

    Nothing is unpickled (see :func:`training.train.load_ppo` and :mod:`training.run_files`); the
    statistics must be there when the config normalises observations.
    """
    from .run_files import MODEL_FILE, read_stats_of
    from .train import load_ppo

    model_dir = Path(model_dir)
    if not (model_dir / MODEL_FILE).exists():
        raise FileNotFoundError(f"{model_dir}: no {MODEL_FILE} (train one with python -m training.train)")
    if not (model_dir / "config.yaml").exists():
        raise FileNotFoundError(f"{model_dir}: no config.yaml beside {MODEL_FILE}")
    cfg = load_config(model_dir / "config.yaml")
    env = parallel_env(**env_kwargs(cfg))
    agent = env.possible_agents[0]
    spaces = env.observation_space(agent), env.action_space(agent)
    env.close()
    model = load_ppo(model_dir / MODEL_FILE, cfg, *spaces, device="cpu")
    stats = read_stats_of(model_dir / MODEL_FILE, required=cfg.normalize.obs,
                          why="its config.yaml has normalize.obs: true, so the policy expects normalised "
                              "observations")
    if stats is None:
        return cfg, model, None
    stats.check_settings({"norm_obs": cfg.normalize.obs, "clip_obs": cfg.normalize.clip_obs},
                         str(model_dir / "config.yaml"))
    if stats.obs_mean.shape != spaces[0].shape:
        raise ValueError(f"{model_dir}: statistics of {stats.obs_mean.shape[0]} observation entries, the "
                         f"config's env observes {spaces[0].shape[0]}")
    return cfg, model, stats.vecnormalize()


MIN_BATCH = 64
"""Rows of the smallest batch an SB3 policy is queried with (:func:`sb3_act` pads to it)."""


def sb3_act(model, vecnorm=None) -> Act:
    """Deterministic actions of an SB3 model, observations normalised with its saved statistics.

    A batch of fewer than :data:`MIN_BATCH` rows is padded to it: torch's CPU matrix product rounds
    a row differently in batches of under 16 rows than in larger ones (measured with torch 2.13),
    and a trigger threshold turns a last-bit change of a command into a different event sequence,
    so without the padding an evaluation's numbers would depend on how many seeds run in lockstep
    (one deterministic episode of the earlier shipped residual gave 9127, 9078 and 9109 events).
    """

    def act(obs: np.ndarray) -> np.ndarray:
        if vecnorm is not None:
            obs = vecnorm.normalize_obs(obs)
        m = obs.shape[0]
        if m < MIN_BATCH:
            obs = np.concatenate([obs, np.zeros((MIN_BATCH - m, *obs.shape[1:]), dtype=obs.dtype)])
        return model.predict(obs, deterministic=True)[0][:m]

    return act


# Evaluation names with a fixed trigger rule: the paper's expert, and the classical baselines
# under the same relative rule (lambda 0.01, lambda2 0.049), so only the controllers differ.
ALIASES: dict[str, dict[str, Any]] = {
    "expert": {"base_controller": "paper", "trigger": {"mode": "relative"}},
    "expert_continuous": {"base_controller": "paper", "trigger": {"mode": "every_sample"}},
    "paper_tuned": {"base_controller": "paper_tuned", "trigger": {"mode": "relative"}},
    "computed_torque_ff": {"base_controller": "computed_torque_ff", "trigger": {"mode": "relative"}},
}

CLASSICAL = ("expert", "expert_continuous", "computed_torque", "computed_torque_ff", "paper_tuned")
"""The classical baselines every evaluation of a learned policy includes: the paper's design with
and without its event trigger, computed torque without and with the ``h_dot`` feed-forward, and the
paper's design with the adaptation study's gains."""

LAMBDA_SWEEP = (0.0025, 0.005, 0.02, 0.05, 0.1, 0.2, 0.4)
"""Relative trigger thresholds ``lambda`` at which the expert is evaluated beside its own 0.01
(``--lambda-sweep``): from a quarter of it to 40 times it. On the paper scenario the events fall
from 26,628 to 1,463 over that range (13,184 at 0.01) while RMS z_d stays within 0.0732-0.0743 m."""

SWEEP_NAME = "expert_lam"
"""Prefix of the sweep's policy names: ``expert_lam0.05`` is the expert with ``lambda = 0.05``."""


def lambda_sweep(lams: Iterable[float]) -> list[Policy]:
    """The expert (``ALIASES["expert"]``: the paper controller, zero residual) under the relative rule
    at each ``lambda``, named ``expert_lam<lambda>``.

    Only the trigger's ``lambda`` changes (``lambda2`` stays 0.049 N m); the controller keeps its
    own design constant ``lambda = 0.01`` of (32)-(33). That isolates the trigger rule, the part a
    learned trigger would replace, at the price of the paper's condition
    ``lambar >= lambda2 / (1 - lambda)``, which the design's ``lambda`` keeps but a sweep ``lambda``
    above 0.02 would not.
    """
    policies, seen = [], set()
    for lam in lams:
        if isinstance(lam, bool) or not isinstance(lam, (int, float)):
            raise ValueError(f"lambda sweep value {lam!r} is not a number; allowed: 0 <= lambda < 1")
        if not (math.isfinite(lam) and 0.0 <= lam < 1.0):
            raise ValueError(f"lambda sweep value {lam!r} is invalid; allowed: 0 <= lambda < 1")
        name = f"{SWEEP_NAME}{lam:g}"
        if name in seen:
            raise ValueError(f"lambda sweep value {lam!r} is given twice")
        seen.add(name)
        expert = ALIASES["expert"]
        policies.append(Policy(name, {**expert, "trigger": {**expert["trigger"], "lam": float(lam)}}))
    return policies


TRIGGER_SWEEP = (-1.0, -0.5, 0.5, 1.0)
"""Constant trigger exponents at which a learned trigger policy is also evaluated
(``--trigger-sweep``, :func:`fixed_trigger_sweep`): the same residual under a fixed threshold factor
``10**s`` (0.1 to 10), i.e. the relative rule with ``lambda`` and ``lambda2`` both scaled."""

FIXED_NAME = "_fixed"
"""Infix of a fixed-trigger point's name: ``ppo_trigger_fixed0.5`` is ``ppo_trigger`` with both
trigger exponents held at 0.5."""


def fixed_trigger_sweep(policy: Policy, exponents: Iterable[float]) -> list[Policy]:
    """``policy`` (a learned policy with ``trigger_action``) with its trigger entries replaced by each
    constant exponent: its own residual under the relative rule at a fixed threshold factor.

    The learned trigger answers "at the same error, fewer updates than the relative rule?" only
    against a rule that runs beside the *same* controller: the expert's lambda sweep has the
    expert's error, these points have the learned residual's.
    """
    if not policy.env.get("trigger_action"):
        raise ValueError(f"policy {policy.name!r} does not choose its trigger (trigger_action is off); "
                         "a fixed-trigger sweep needs a policy trained with trigger_action")
    if policy.act is None:
        raise ValueError(f"policy {policy.name!r} has no action function to sweep")
    points, seen = [], set()
    for s in exponents:
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not (math.isfinite(s) and -1.0 <= s <= 1.0):
            raise ValueError(f"trigger sweep exponent {s!r} is invalid; allowed: a number in [-1, 1]")
        name = f"{policy.name}{FIXED_NAME}{s:g}"
        if name in seen:
            raise ValueError(f"trigger sweep exponent {s!r} is given twice")
        seen.add(name)
        points.append(Policy(name, dict(policy.env), _with_trigger(policy.act, float(s)), policy.model_dir))
    return points


def _with_trigger(act: Act, exponent: float) -> Act:
    def fixed(obs: np.ndarray) -> np.ndarray:
        out = np.array(act(obs), dtype=np.float32)
        out[:, 2:] = exponent
        return out

    return fixed


def _learned(name: str, path: str | Path) -> Policy:
    cfg, model, vecnorm = load_model(path)
    iface = {k: v for k, v in env_kwargs(cfg).items() if k in AGENT_INTERFACE_KEYS}
    return Policy(name, iface, sb3_act(model, vecnorm), Path(path), _cost_limit(Path(path)))


def _cost_limit(model_dir: Path) -> float | None:
    """The cost limit of a PPO-Lagrangian run directory (None for a plain training run)."""
    from .lagrangian import CONFIG_FILE, load_lagrangian_config

    if not (model_dir / CONFIG_FILE).exists():
        return None
    return load_lagrangian_config(model_dir / CONFIG_FILE).lagrangian.cost_limit


def make_policy(spec: str, model_dir: str | Path | None = None) -> Policy:
    """A policy from ``NAME`` or ``NAME=DIR`` (see the module table).

    ``NAME=DIR`` is a model trained by :mod:`training.train`; a ``ppo*`` name without ``=DIR``
    uses ``model_dir``. Otherwise ``NAME`` is an alias of :data:`ALIASES` or any controller name
    of :mod:`nmr_env.registry` (not a ``"module:factory"`` path), run with zero residual and its
    own trigger rule.
    """
    from nmr_env.registry import CONTROLLERS

    name, _, path = spec.partition("=")
    if path:
        return _learned(name, path)
    if name.startswith("ppo"):
        if not model_dir:
            raise ValueError(f"policy {name!r} needs a model directory: --model DIR or {name}=DIR")
        return _learned(name, model_dir)
    if name in ALIASES:
        return Policy(name, dict(ALIASES[name]))
    try:
        CONTROLLERS.factory(name)
    except (ValueError, TypeError) as e:
        raise ValueError(f"unknown policy {name!r}: not an alias {sorted(ALIASES)}, nor 'NAME=MODEL_DIR', nor a "
                         f"controller ({e})") from None
    return Policy(name, {"base_controller": name, "trigger": None})


# ---------------------------------------------------------------------------
# rollouts
# ---------------------------------------------------------------------------


def run_episodes(kwargs: Mapping[str, Any], act: Act | None, seeds: Sequence[int],
                 trace_first: bool = False,
                 record: EpisodeRecording | None = None,
                 worlds: Sequence[Mapping[str, Any]] | None = None) -> list[tuple[dict, list[dict], dict | None]]:
    """One episode per seed of ``parallel_env(**kwargs)``, all stepped in lockstep; ``worlds``
    (one per seed) adds each episode's own scenario fields (a procedural world each).

    Returns, per seed, ``(team metrics + return/length, follower metrics, trace or None)``;
    the trace (first seed only) holds per-agent-step time, errors, events, torques and poses.
    ``record`` captures the first seed's episode for a video (:func:`write_video`).
    """
    if worlds is not None and len(worlds) != len(seeds):
        raise ValueError(f"worlds has {len(worlds)} entries for {len(seeds)} seeds; give one world per seed")
    envs = [parallel_env(**{**kwargs, **(worlds[k] if worlds is not None else {})}) for k in range(len(seeds))]
    agents = envs[0].possible_agents
    n = len(agents)
    obs = [env.reset(seed=int(s))[0] for env, s in zip(envs, seeds, strict=True)]
    if record is not None:
        record.capture(envs[0])
    returns = np.zeros((len(seeds), n))
    lengths = np.zeros(len(seeds), dtype=int)
    live = list(range(len(seeds)))
    trace = _new_trace(envs[0]) if trace_first else None
    dim = envs[0].action_space(agents[0]).shape[0]  # 2, or 4 with trigger_action
    zero = np.zeros((n, dim), dtype=np.float32)
    while live:
        if act is None:
            actions = [zero] * len(live)
        else:
            stacked = np.concatenate([np.stack([obs[k][a] for a in agents]) for k in live])
            out = np.asarray(act(stacked), dtype=np.float32).reshape(len(live), n, dim)
            actions = list(out)
        still = []
        for k, a_k in zip(live, actions, strict=True):
            env = envs[k]
            o, r, term, trunc, infos = env.step({a: a_k[i] for i, a in enumerate(agents)})
            returns[k] += [r[a] for a in agents]
            lengths[k] += 1
            if trace is not None and k == 0:
                _append_trace(trace, env, infos, agents, a_k)
            if record is not None and k == 0:
                record.capture(env)
            if any(term.values()) or any(trunc.values()):
                continue
            obs[k] = o
            still.append(k)
        live = still
    results = []
    for k, env in enumerate(envs):
        per, team = env.episode_metrics()
        team = {**team, "events": team["n_v"] + team["n_omega"], "return": float(returns[k].mean()),
                "length": int(lengths[k]), "cost_per_follower": team["cost"] / len(per)}
        results.append((team, per, _finish_trace(trace) if k == 0 and trace is not None else None))
        env.close()
    return results


def _new_trace(env) -> dict[str, list]:
    trace = {k: [] for k in ("t", "z_d", "z_phi", "events", "tau_v", "tau_omega", "action", "xy")}
    trace["_start"] = _poses(env)
    return trace


def _poses(env) -> np.ndarray:
    lead = env.scenario.leader_trajectory.sample(env.time)[0, :2]
    return np.vstack([lead, env.engine.states[0, :, :2]])


def _append_trace(trace, env, infos, agents, action) -> None:
    trace["t"].append(env.time)
    for key in ("z_d", "z_phi", "events", "tau_v", "tau_omega"):
        trace[key].append([infos[a][key] for a in agents])
    trace["action"].append(np.asarray(action, dtype=np.float64))
    trace["xy"].append(_poses(env))


def _finish_trace(trace) -> dict[str, np.ndarray]:
    out = {k: np.asarray(v, dtype=np.float64) for k, v in trace.items() if k != "_start"}
    out["xy"] = np.concatenate([trace["_start"][None], out["xy"]])
    return out


def evaluate_suite(
    policies: Sequence[Policy],
    scenarios: Mapping[str, Mapping[str, Any] | HeldOutWorlds],
    seeds: Sequence[int],
    reference_env: Mapping[str, Any],
    progress: bool = True,
    video_dir: Path | None = None,
) -> list[EpisodeResult]:
    """Every policy on every scenario with the same seeds; the first seed's episode is traced
    and, with ``video_dir``, written to ``video_dir/<policy>__<scenario>.mp4`` (:func:`video_name`).

    A scenario is ``ScenarioConfig`` overrides, or a :class:`HeldOutWorlds` set (one world per seed)."""
    reward_keys = {k: v for k, v in reference_env.items()
                   if k in EnvConfig.__dataclass_fields__ and k not in AGENT_INTERFACE_KEYS}
    worlds = {name: scen.worlds(len(seeds)) for name, scen in scenarios.items() if isinstance(scen, HeldOutWorlds)}
    results = []
    for policy in policies:
        for sname, scen in scenarios.items():
            t0 = time.perf_counter()
            kwargs = {**reward_keys, **({} if sname in worlds else dict(scen)), **policy.env}
            rec = EpisodeRecording() if video_dir is not None else None
            episodes = run_episodes(kwargs, policy.act, seeds, trace_first=True, record=rec, worlds=worlds.get(sname))
            for seed, (team, per, trace) in zip(seeds, episodes, strict=True):
                results.append(EpisodeResult(policy.name, sname, int(seed), team, per, trace))
            if progress:
                mine = [r.team for r in results if r.policy == policy.name and r.scenario == sname]
                print(f"  {policy.name:>18s} on {sname:<13s} rms_zd {np.mean([m['rms_zd'] for m in mine]):.4f}  "
                      f"events {np.mean([m['events'] for m in mine]):8.0f}  "
                      f"return {np.mean([m['return'] for m in mine]):8.2f}  "
                      f"({time.perf_counter() - t0:.1f} s)", flush=True)
            if rec is not None:
                t1 = time.perf_counter()
                path = video_dir / video_name(policy.name, sname)
                n_frames = write_video(rec, path, FormationEnv.metadata["render_fps"],
                                       title=f"{policy.name} on {sname}, seed {seeds[0]}")
                if progress:
                    print(f"  {'':>18s} video {path} ({n_frames} frames, {time.perf_counter() - t1:.1f} s)",
                          flush=True)
    return results


# ---------------------------------------------------------------------------
# videos
# ---------------------------------------------------------------------------


@dataclass
class EpisodeRecording:
    """One episode as its video shows it, one capture after ``reset`` and after every agent
    step: poses, time and trigger events so far (filled by ``run_episodes(record=...)``)."""

    spec: FormationSpec | None = None
    """Topology and constraints of the formation, taken from the env at the first capture."""
    agent_dt: float = math.nan
    """Seconds per agent step, ``decimation * dt`` of the env."""
    poses: list[np.ndarray] = field(default_factory=list)
    """Per capture, the ``(n + 1, 3)`` poses ``(x, y, psi)``, leader first."""
    times: list[float] = field(default_factory=list)
    """Per capture, the env time [s]."""
    events: list[np.ndarray] = field(default_factory=list)
    """Per capture, each follower's ``(n_v, n_omega)`` trigger events so far, ``(n, 2)``."""

    def capture(self, env: FormationEnv) -> None:
        """Append the env's current state (only its public API: the env is not changed)."""
        if self.spec is None:
            self.spec = env.scenario.spec
            self.agent_dt = env.config.decimation * env.scenario.dt
        eng = env.engine
        lead = env.scenario.leader_trajectory.sample(env.time)[0, :3]
        self.poses.append(np.vstack([lead, eng.states[0, :, :3]]))
        self.times.append(env.time)
        self.events.append(np.stack([eng.view("n_ev_v")[0], eng.view("n_ev_omega")[0]], axis=1))


def frame_steps(n_captures: int, agent_dt: float, fps: float) -> np.ndarray:
    """The capture each video frame shows: frame ``k`` is the episode at ``k / fps`` s, the
    last agent step at or before then, so the video plays in real time at any decimation (at
    25 fps and 20 ms agent steps: every second step). ``n_captures`` spans ``(n_captures - 1)
    * agent_dt`` s, hence ``floor(duration * fps) + 1`` frames."""
    if n_captures < 1:
        raise ValueError(f"n_captures = {n_captures} is invalid; allowed: >= 1 (reset is captured)")
    if not (agent_dt > 0 and fps > 0):
        raise ValueError(f"agent_dt = {agent_dt!r} and fps = {fps!r} must both be > 0")
    # The tolerance keeps float round-off (0.02 s * 25 fps) from dropping a frame that is due.
    n_frames = math.floor((n_captures - 1) * agent_dt * fps + 1e-6) + 1
    steps = np.floor(np.arange(n_frames) / (fps * agent_dt) + 1e-6).astype(int)
    return np.minimum(steps, n_captures - 1)


def video_frames(rec: EpisodeRecording, fps: float, title: str = "", dpi: int = 80) -> Iterator[np.ndarray]:
    """The ``(H, W, 3)`` uint8 frames of ``rec`` at ``fps`` (:func:`frame_steps`), drawn headless on
    a matplotlib Agg canvas (6 x 6 in at ``dpi``) by :func:`nmr_env.render.draw_frame`: each
    robot's trail so far, the constraint annulus ``d_col < d < d_con`` around each parent, the
    bearing cones ``|phi| < phi_con``, the time and each follower's trigger events so far."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from nmr_env.render import draw_frame

    if not rec.poses:
        raise ValueError("the recording is empty; fill it with run_episodes(..., record=recording)")
    # A bare Figure on an Agg canvas: no pyplot window or backend, whatever MPLBACKEND says.
    fig = Figure(figsize=(6, 6), dpi=dpi)
    FigureCanvasAgg(fig)
    poses = np.asarray(rec.poses)
    for k in frame_steps(len(rec.poses), rec.agent_dt, fps):
        yield draw_frame(fig, poses[:k + 1], rec.spec, rec.times[k], "rgb_array", events=rec.events[k],
                         title=title)[1]


def video_name(policy: str, scenario: str) -> str:
    """``<policy>__<scenario>.mp4``, characters other than letters, digits, ``.``, ``_``, ``-`` as ``_``."""
    return f"{_file_safe(policy)}__{_file_safe(scenario)}.mp4"


def _file_safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]", "_", name)


def write_video(rec: EpisodeRecording, path: str | Path, fps: float, title: str = "") -> int:
    """Write ``rec`` as an H.264 MP4 at ``fps`` (imageio with imageio-ffmpeg); returns its frame count.

    Frames are rendered and encoded one at a time; the file appears complete or not at all.
    """
    try:
        import imageio.v2 as imageio
    except ImportError:
        raise ImportError("videos need imageio and imageio-ffmpeg: pip install -e '.[train]'") from None
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    part = path.with_name(path.stem + ".part" + path.suffix)  # ffmpeg picks the container by suffix
    n = 0
    try:
        with imageio.get_writer(part, format="FFMPEG", mode="I", fps=fps, codec="libx264", pixelformat="yuv420p",
                                macro_block_size=16, ffmpeg_log_level="error") as writer:
            for frame in video_frames(rec, fps, title):
                writer.append_data(frame)
                n += 1
    except BaseException:
        part.unlink(missing_ok=True)
        raise
    part.replace(path)
    return n


def gif_bytes(frames: Iterable[np.ndarray], fps: float) -> tuple[bytes, tuple[int, int]]:
    """``(animated GIF, (height, width))`` of ``frames`` at ``fps``, looping (Pillow, a matplotlib
    dependency): the encoding TensorBoard shows as a video (see ``FixedSeedEvalCallback``)."""
    from PIL import Image

    images: list[Image.Image] = []
    palette = None
    for frame in frames:
        image = Image.fromarray(frame)
        # One palette for the whole video, from the first frame (a plot draws every colour it will
        # ever use at once), undithered: 2x smaller and ~8x faster than a palette per frame.
        if palette is None:
            palette = image.quantize(128, dither=Image.Dither.NONE)
        images.append(image.quantize(palette=palette, dither=Image.Dither.NONE))
    if not images:
        raise ValueError("no frames to encode")
    buf = io.BytesIO()
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:], duration=1000.0 / fps, loop=0)
    return buf.getvalue(), (images[0].height, images[0].width)


# ---------------------------------------------------------------------------
# statistics
# ---------------------------------------------------------------------------


def t_quantile_975(dof: int) -> float:
    """Student-t 0.975 quantile (Hill's 1970 series; error < 1e-3 for dof >= 3)."""
    if dof < 1:
        return math.nan
    exact = {1: 12.7062, 2: 4.3027}
    if dof in exact:
        return exact[dof]
    z = 1.959963984540054
    v = float(dof)
    return (z + (z**3 + z) / (4 * v) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * v**2)
            + (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / (384 * v**3)
            + (79 * z**9 + 776 * z**7 + 1482 * z**5 - 1920 * z**3 - 945 * z) / (92160 * v**4))


def mean_ci95(values: Sequence[float]) -> tuple[float, float]:
    """Mean and the half-width of its 95% t confidence interval (NaN half-width for n < 2)."""
    x = np.asarray(values, dtype=np.float64)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return math.nan, math.nan
    if x.size < 2:
        return float(x.mean()), math.nan
    mean = float(x.mean())
    half = float(t_quantile_975(x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))
    # identical episodes (deterministic scenarios) leave float round-off, not spread
    return mean, 0.0 if half <= 1e-12 * max(1.0, abs(mean)) else half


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
    import csv
    import gzip
    import io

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
    (out / "results.json").write_text(json.dumps(doc, separators=(",", ":"), allow_nan=True))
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


def _reward_weights(kwargs: Mapping[str, Any]) -> dict[str, float]:
    """The effective reward weights (defaults filled in) of env keyword arguments."""
    from dataclasses import asdict

    return asdict(EnvConfig(reward=kwargs.get("reward", {})).reward)


def _jsonable(d: Mapping[str, Any]) -> dict[str, Any]:
    return {k: (int(v) if isinstance(v, (int, np.integer)) else float(v)) for k, v in d.items()}


# ---------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------


SHAPING_TERMS = ("smoothness",)
"""Reward terms that shape training but are not the task: the evaluation scores every policy with
them at 0 (:func:`scoring_env`). The smoothness term penalises the change of the *normalised action*:
a residual's is a small correction, a from-scratch policy's is the whole torque, so scoring with
it would charge the from-scratch policies for controlling at all."""


def scoring_env(reference: TrainConfig) -> dict[str, Any]:
    """The env keyword arguments every policy is scored with: the reference config's, its reward
    without the :data:`SHAPING_TERMS`."""
    kwargs = env_kwargs(reference)
    reward = {**_reward_weights(kwargs), **dict.fromkeys(SHAPING_TERMS, 0.0)}
    return {**kwargs, "reward": reward}


def reference_config(path: str | Path | None, policies: Sequence[Policy]) -> TrainConfig:
    """The config whose reward weights (without :data:`SHAPING_TERMS`) every policy is scored with."""
    if path:
        return load_config(path)
    for p in policies:
        if p.model_dir is not None:
            return load_config(p.model_dir / "config.yaml")
    default = Path(__file__).resolve().parents[1] / "configs" / "ppo_residual.yaml"
    return load_config(default) if default.exists() else from_dict(TrainConfig, {})


def evaluate_main(policies: Sequence[str], out: str | Path, model: str | None = None,
                  n_seeds: int = 20, first_seed: int = 100_000,
                  scenarios: Sequence[str] | None = None, config: str | None = None,
                  plots: bool = True, training_runs: Mapping[str, Path] | None = None,
                  extra: str = "", video: bool = False, lambda_sweep_values: Sequence[float] = (),
                  sweep_seeds: int | None = None, trigger_sweep_values: Sequence[float] = (),
                  workers: int = 1) -> dict:
    """Evaluate, write results under ``out`` and the markdown report (used by training.main);
    with ``video``, also ``out/videos/<policy>__<scenario>.mp4`` of each first seed's episode.

    ``scenarios`` are names of :data:`SUITE` (default all: the named worlds and the held-out
    procedural set :data:`HELD_OUT`, which the results' ``meta`` describes under ``held_out``).
    ``lambda_sweep_values`` adds the expert at those trigger thresholds (:func:`lambda_sweep`) and
    ``trigger_sweep_values`` every learned trigger policy at those fixed exponents
    (:func:`fixed_trigger_sweep`), both on the first ``sweep_seeds`` of the seeds (default: all
    ``n_seeds``); the results' ``meta`` names them under ``sweeps``. ``workers`` > 1 runs the
    policies and sweep points in that many processes (:func:`_run_jobs`), with the same results.
    """
    import torch

    from .report import write_report

    _check_count("n_seeds", n_seeds, 1, MAX_SEED)
    _check_count("first_seed", first_seed, 0, MAX_SEED + 1 - n_seeds)  # every seed <= MAX_SEED
    sweep_seeds = n_seeds if sweep_seeds is None else sweep_seeds
    _check_count("sweep_seeds", sweep_seeds, 1, n_seeds)
    _check_count("workers", workers, 1, 256)
    if not policies and not lambda_sweep_values:
        raise ValueError("policies is empty; name at least one (e.g. expert)")
    names = list(SUITE) if not scenarios else list(scenarios)
    unknown = [s for s in names if s not in SUITE]
    if unknown:
        raise ValueError(f"unknown scenario(s) {unknown}; known: {list(SUITE)}")
    sweep = lambda_sweep(lambda_sweep_values)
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
    scens: dict[str, Mapping[str, Any] | HeldOutWorlds] = {
        s: HeldOutWorlds() if s == HELD_OUT else SCENARIOS[s] for s in names}
    scoring = scoring_env(ref)
    video_dir = out / "videos" if video else None
    if workers == 1:
        results = evaluate_suite(pols, scens, seeds, scoring, video_dir=video_dir)
        t_sweep = time.perf_counter()
        results += evaluate_suite(swept, scens, seeds[:sweep_seeds], scoring)
    else:
        jobs = [_Job(partial(make_policy, spec, model), seeds, video_dir) for spec in policies]
        jobs += [_Job(partial(_lambda_point, lam), seeds[:sweep_seeds]) for lam in lambda_sweep_values]
        jobs += [_Job(partial(_fixed_point, spec, model, float(s)), seeds[:sweep_seeds])
                 for spec, p in zip(policies, pols, strict=True) if p.name in fixed for s in trigger_sweep_values]
        results = _run_jobs(jobs, scens, scoring, workers)
        t_sweep = None
    meta = {"policies": [p.name for p in pols + swept],
            "scenarios": {s: v for s, v in scens.items() if not isinstance(v, HeldOutWorlds)},
            "held_out": {s: v.describe(n_seeds) for s, v in scens.items() if isinstance(v, HeldOutWorlds)},
            "seeds": seeds, "reward": _reward_weights(scoring),
            "models": {p.name: str(p.model_dir) for p in pols if p.model_dir is not None},
            "cost_limits": {p.name: p.cost_limit for p in pols if p.cost_limit is not None},
            "wall_s": time.perf_counter() - t0}
    sweeps = {}
    if sweep:
        # the expert's own point (lambda 0.01) joins its curve when it was evaluated
        points = {p.name: p.env["trigger"]["lam"] for p in sweep}
        if "expert" in meta["policies"]:
            points["expert"] = _expert_lambda()
        sweeps["expert"] = {"parameter": "trigger.lam", "seeds": seeds[:sweep_seeds],
                            "points": dict(sorted(points.items(), key=lambda kv: kv[1]))}
    for name, points in fixed.items():
        # the exponents of the fixed points; the learned trigger itself is drawn apart from its curve
        values = {q.name: float(s) for q, s in zip(points, trigger_sweep_values, strict=True)}
        sweeps[name] = {"parameter": "fixed trigger exponent", "seeds": seeds[:sweep_seeds],
                        "points": dict(sorted(values.items(), key=lambda kv: kv[1]))}
    if sweeps:
        if t_sweep is not None:  # with workers the sweeps run beside the policies: no time of their own
            for entry in sweeps.values():
                entry["wall_s"] = time.perf_counter() - t_sweep
        meta["sweeps"] = sweeps
    doc = write_results(results, out, meta)
    runs = dict(training_runs or {})
    runs.update({p.name: p.model_dir for p in pols if p.model_dir is not None and p.name not in runs})
    write_report(out, doc, results, plots=plots, training_runs=runs, extra=extra)
    print(f"wrote {out}/report.md ({time.perf_counter() - t0:.0f} s)", flush=True)
    return doc


@dataclass(frozen=True)
class _Job:
    """One policy (or sweep point) of an evaluation for a worker process: a picklable call that
    rebuilds it (a loaded SB3 model does not cross processes) and its seeds."""

    build: Callable[[], Policy]
    seeds: Sequence[int]
    video_dir: Path | None = None


def _lambda_point(lam: float) -> Policy:
    return lambda_sweep([lam])[0]


def _fixed_point(spec: str, model_dir: str | Path | None, exponent: float) -> Policy:
    return fixed_trigger_sweep(make_policy(spec, model_dir), [exponent])[0]


def _run_job(job: _Job, scenarios: Mapping[str, Any], scoring: Mapping[str, Any]) -> list[EpisodeResult]:
    import torch

    torch.set_num_threads(1)
    return evaluate_suite([job.build()], scenarios, job.seeds, scoring, video_dir=job.video_dir)


def _run_jobs(jobs: Sequence[_Job], scenarios: Mapping[str, Any], scoring: Mapping[str, Any],
              workers: int) -> list[EpisodeResult]:
    """The jobs' episodes in job order, ``workers`` processes at a time.

    Each worker rebuilds its policy from the job and runs it as :func:`evaluate_suite` would; an
    episode depends only on the policy, the scenario and the seed (:func:`sb3_act` pads small
    batches, so not on which episodes share a batch), so the results equal a serial evaluation's.
    Processes are spawned, not forked: a fork of a process whose torch or numba thread pools have
    started can hang.
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        done = pool.map(_run_job, jobs, [scenarios] * len(jobs), [scoring] * len(jobs))
        return [r for chunk in done for r in chunk]


def _expert_lambda() -> float:
    """The relative threshold of ``expert``'s trigger (the rule's default: the paper's 0.01)."""
    from nmr_env.trigger import TriggerConfig

    return TriggerConfig(**ALIASES["expert"]["trigger"]).lam


def default_workers() -> int:
    """The cores this process may run on (its affinity), the default number of evaluation workers."""
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _check_count(name: str, value: int, low: int, high: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ValueError(f"{name} = {value!r} is invalid; allowed: an integer in {low} .. {high}")


def int_in(low: int, high: int | None = None) -> Callable[[str], int]:
    """argparse type: an integer in ``low .. high`` (no upper bound when ``high`` is None)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < low or (high is not None and value > high):
            allowed = f">= {low}" if high is None else f"{low} .. {high}"
            raise argparse.ArgumentTypeError(f"{value} is invalid; allowed: {allowed}")
        return value

    return parse


def float_list(text: str) -> tuple[float, ...]:
    """argparse type: comma-separated numbers (``''``: none)."""
    values = []
    for item in (t.strip() for t in text.split(",")):
        if not item:
            continue
        try:
            values.append(float(item))
        except ValueError:
            raise argparse.ArgumentTypeError(f"{item!r} is not a number") from None
    return tuple(values)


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
    p.add_argument("--config", default=None, help="config whose reward weights score every policy")
    p.add_argument("--no-plots", action="store_true", help="skip the matplotlib figures")
    p.add_argument("--video", action="store_true",
                   help="also write OUT/videos/<policy>__<scenario>.mp4 of each first seed's episode")
    p.add_argument("--lambda-sweep", type=float_list, default=LAMBDA_SWEEP,
                   help="comma-separated trigger thresholds lambda of the expert's sweep ('' for none; "
                        f"default {','.join(f'{v:g}' for v in LAMBDA_SWEEP)})")
    p.add_argument("--trigger-sweep", type=float_list, default=TRIGGER_SWEEP,
                   help="comma-separated fixed trigger exponents at which each learned trigger policy is also "
                        f"evaluated ('' for none; default {','.join(f'{v:g}' for v in TRIGGER_SWEEP)})")
    p.add_argument("--sweep-seeds", type=int_in(1), default=None,
                   help="seeds of the sweeps, the first of the evaluation's (default: all)")
    p.add_argument("--workers", type=int_in(1), default=default_workers(),
                   help=f"processes that evaluate policies side by side (default {default_workers()}: the cores "
                        "this process may use; results do not depend on it)")
    a = p.parse_args(argv)
    evaluate_main([s for s in a.policies.split(",") if s], a.out, a.model, a.n_seeds, a.first_seed,
                  a.scenarios.split(",") if a.scenarios else None, a.config, not a.no_plots, video=a.video,
                  lambda_sweep_values=a.lambda_sweep, sweep_seeds=a.sweep_seeds,
                  trigger_sweep_values=a.trigger_sweep, workers=a.workers)


if __name__ == "__main__":
    main()
