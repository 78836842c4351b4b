"""Seeded episodes of any action function, stepped in lockstep; traces and recordings.

:func:`run_episodes` runs one episode per seed of ``parallel_env(**kwargs)`` side by side and asks
the action function once per agent step for every live episode's followers at once (a learned
policy is queried with one batch). The first seed's episode can be traced (per agent step: time,
errors, events, torques, actions and poses) and recorded for a video (:class:`EpisodeRecording`,
drawn by :mod:`training.rollout.video`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nmr_env.env import FormationEnv
from nmr_env.formation import FormationSpec
from nmr_env.formation_v0 import parallel_env

__all__ = ["Act", "EpisodeRecording", "run_episodes"]

Act = Callable[[np.ndarray], np.ndarray]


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
        # |tau_1|, |tau_2| = |tau_v +- tau_omega| / 2 <= (peak |tau_v| + peak |tau_omega|) / 2: a bound of
        # either wheel's commanded torque (the plant clips at tau_max) from the peaks the engine keeps
        wheel = max(0.5 * (p["peak_tau_v"] + p["peak_tau_omega"]) for p in per)
        team = {**team, "events": team["n_v"] + team["n_omega"], "return": float(returns[k].mean()),
                "length": int(lengths[k]), "cost_per_follower": team["cost"] / len(per), "peak_wheel_tau": wheel}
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
