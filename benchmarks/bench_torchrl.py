"""Agent-steps/s of the TorchRL env against the Gymnasium vector env it wraps.

    python -m benchmarks.bench_torchrl [--num-envs 1024] [--threads 2] [--repeats 5] [--seconds 3] [--json FILE]

Both run ``num_envs`` teams of 4 followers with the paper expert and zero residual actions,
autoresetting (the TorchRL env through ``step_and_maybe_reset``, as its collectors do). numba and
torch get ``--threads`` threads. The two are measured in turn, ``--repeats`` times interleaved (so a
neighbour's load hits both alike), and the medians are printed. Needs the torchrl extra.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import numba
import numpy as np
import torch

from nmr_env.torchrl_env import GROUP, FormationTorchRLEnv
from nmr_env.vector_env import FormationVectorEnv


def _timed(step, seconds: float) -> tuple[int, float]:
    calls, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        step()
        calls += 1
    return calls, time.perf_counter() - start


def vector_rate(env: FormationVectorEnv, seconds: float) -> float:
    """Agent steps/s of ``FormationVectorEnv.step`` (its own SAME_STEP autoreset)."""
    actions = np.zeros(env.action_space.shape, np.float32)
    calls, elapsed = _timed(lambda: env.step(actions), seconds)
    return calls * env.num_envs * env.n_followers / elapsed


def torchrl_rate(env: FormationTorchRLEnv, seconds: float) -> float:
    """Agent steps/s of ``step_and_maybe_reset`` (the loop of TorchRL's collectors)."""
    action = torch.zeros(env.full_action_spec[GROUP, "action"].shape)
    td = env.reset()

    def step():
        nonlocal td
        td.set((GROUP, "action"), action)
        _, td = env.step_and_maybe_reset(td)

    calls, elapsed = _timed(step, seconds)
    return calls * env.batch_size[0] * env.n_agents / elapsed


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--num-envs", type=int, default=1024, help="teams B (default 1024)")
    ap.add_argument("--threads", type=int, default=2, help="numba and torch threads (default 2)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=3.0, help="wall time of one measurement")
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    a = ap.parse_args(argv)
    for name in ("num_envs", "threads", "repeats"):
        if getattr(a, name) < 1:
            raise SystemExit(f"--{name.replace('_', '-')} must be >= 1, got {getattr(a, name)}")
    numba.set_num_threads(min(a.threads, numba.config.NUMBA_NUM_THREADS))
    torch.set_num_threads(a.threads)
    vec = FormationVectorEnv(a.num_envs, base_controller="paper", parallel=True)
    vec.reset(seed=0)
    trl = FormationTorchRLEnv(a.num_envs, base_controller="paper", parallel=True)
    trl.set_seed(0)
    load_before = os.getloadavg()
    vector_rate(vec, 0.5)  # warm-up: numba cache, thread pool, tensordict's first calls
    torchrl_rate(trl, 0.5)
    rates: dict[str, list[float]] = {"vector_env": [], "torchrl_env": []}
    for _ in range(a.repeats):
        rates["vector_env"].append(vector_rate(vec, a.seconds))
        rates["torchrl_env"].append(torchrl_rate(trl, a.seconds))
    med = {k: statistics.median(v) for k, v in rates.items()}
    result = {
        "num_envs": a.num_envs, "n_followers": vec.n_followers, "threads": a.threads, "repeats": a.repeats,
        "agent_steps_per_s_median": {k: round(v) for k, v in med.items()},
        "agent_steps_per_s_all": {k: [round(x) for x in v] for k, v in rates.items()},
        "torchrl_over_vector": round(med["torchrl_env"] / med["vector_env"], 3),
        "machine": {"cpu_count": os.cpu_count(), "affinity": len(os.sched_getaffinity(0)),
                    "python": platform.python_version(), "torch": torch.__version__},
        # other jobs on shared cores slow both envs alike (interleaved), but the absolute figures with them
        "load_average_1_5_15": {"before": [round(x, 2) for x in load_before],
                                "after": [round(x, 2) for x in os.getloadavg()]},
    }
    print(f"B={a.num_envs} teams x {vec.n_followers} followers, zero actions, {a.threads} threads, "
          f"median of {a.repeats} interleaved repeats of {a.seconds:g} s:")
    for k, v in med.items():
        print(f"  {k:<12s} {v:12,.0f} agent-steps/s   (all: {', '.join(f'{x:,.0f}' for x in rates[k])})")
    print(f"  torchrl / vector = {result['torchrl_over_vector']:.3f}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(result, f, indent=1)
    return result


if __name__ == "__main__":
    main()
