"""Speed of the single env and of a full episode (issue 2's two targets).

    python -m benchmarks.bench_env [--expert paper] [--repeats 5] [--json FILE]

Prints (1) PettingZoo env steps/s for one env, 4 followers, 20 physics steps per env step, the
expert in the loop, zero residual actions; (2) wall time of a full 20 s paper episode
(20,000 physics steps) through :func:`nmr_env.simulate`, after warm-up. Best of ``--repeats``.
Pin to one core for the "one core" figure: ``taskset -c 0 python -m benchmarks.bench_env``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np

from nmr_env import ScenarioConfig, simulate
from nmr_env.env import resolve_controller
from nmr_env.formation_v0 import parallel_env


def rate(step, seconds: float) -> float:
    """Calls of ``step()`` per second over about ``seconds`` of wall time."""
    calls, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        step()
        calls += 1
    return calls / (time.perf_counter() - start)


def env_steps_per_second(expert: str, n_followers: int, seconds: float = 2.0) -> float:
    env = parallel_env(base_controller=expert, n_followers=n_followers)
    env.reset(seed=0)
    actions = {a: np.zeros(2, np.float32) for a in env.possible_agents}

    def step():
        if not env.agents:
            env.reset()
        env.step(actions)

    return rate(step, seconds)


def episode_seconds(expert: str) -> float:
    scenario = ScenarioConfig()
    controller, trigger = resolve_controller(expert)
    start = time.perf_counter()
    rollout = simulate(scenario, controller, trigger)
    elapsed = time.perf_counter() - start
    if rollout.n_samples != scenario.n_steps:
        raise RuntimeError(f"episode stopped early at sample {rollout.n_samples} (status {rollout.status})")
    return elapsed


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--expert", default="paper", help="expert controller name (default: paper)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    args = ap.parse_args(argv)
    # warm-up: loads (or compiles) the numba cache
    env_steps_per_second(args.expert, 4, seconds=0.2)
    episode_seconds(args.expert)
    sps = max(env_steps_per_second(args.expert, 4) for _ in range(args.repeats))
    ep = min(episode_seconds(args.expert) for _ in range(args.repeats))
    result = {
        "expert": args.expert,
        "env_steps_per_s": round(sps, 1),
        "episode_20s_seconds": round(ep, 5),
        "targets": {"env_steps_per_s": ">= 10000", "episode_20s_seconds": "<= 0.1"},
        "machine": {"cpu_count": os.cpu_count(), "affinity": len(os.sched_getaffinity(0)),
                    "python": platform.python_version(), "processor": platform.processor()},
    }
    print(f"single env, 4 followers, 20 physics steps/env step, expert={args.expert}: "
          f"{sps:,.0f} env steps/s (target >= 10,000)")
    print(f"full 20 s paper episode (20,000 physics steps): {ep * 1e3:.1f} ms (target <= 100 ms)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)
    return result


if __name__ == "__main__":
    main()
