"""What a realistic network and noisy sensors cost in speed: the ideal world against a non-ideal one,
side by side in one process.

    python -m benchmarks.bench_channel [--rounds 9] [--out docs/benchmarks/channel.json]

Worlds (the paper scenario, the paper expert, zero residual actions):

- ``ideal``: the defaults (the engine's ``exact`` sense and ``ideal`` communicate variants);
- ``network``: latency 50 ms, jitter 10 ms, 20% loss in bursts of 5 messages, and sensor noise on
  range, bearing and own speeds (the ``channel`` and ``noisy`` variants);
- ``ideal_events``: the ideal channel written as the channel variant (a broadcast period of one
  sample is the ideal link): what the channel machinery costs by itself.

Measured per world, interleaved round by round (the order alternating) so that each sees the
same machine, medians over rounds: ``single_env`` (PettingZoo env steps/s, one env of 4 followers,
best of three 0.5 s windows), ``vector_256x4`` (agent steps/s of the vector env, B = 256 teams,
serial) and ``episode_ms`` (a full 20 s episode through ``simulate``). The JSON holds every
round; the markdown table beside it is generated from it.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import numpy as np

WORLDS = {
    "ideal": {},
    "network": {"channel": {"latency": 0.05, "jitter": 0.01, "loss": 0.2, "burst": 5.0},
                "sensing": {"noise_d": 0.01, "noise_phi": 0.005, "noise_v": 0.01, "noise_omega": 0.01}},
    "ideal_events": {"channel": {"period": 0.001}},
}
MEASURES = ("single_env", "vector_256x4", "episode_ms")


def _rate(step, seconds: float) -> float:
    calls, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        step()
        calls += 1
    return calls / (time.perf_counter() - start)


class _World:
    """The three measurements of one world, built (and compiled) once."""

    def __init__(self, overrides: dict):
        from nmr_env.formation_v0 import parallel_env
        from nmr_env.registry import make_controller
        from nmr_env.scenario import ScenarioConfig
        from nmr_env.vector_env import FormationVectorEnv

        self.env = parallel_env(**overrides)
        self.env.reset(seed=0)
        self.actions = {a: np.zeros(2, np.float32) for a in self.env.possible_agents}
        self.vec = FormationVectorEnv(256, parallel=False, **overrides)
        self.vec.reset(seed=0)
        self.vec_act = np.zeros((256, 4, 2), np.float32)
        self.scenario = ScenarioConfig(**overrides)
        self.expert = make_controller("paper")
        self.measure("episode_ms")  # compile everything before the first round

    def _step(self):
        if not self.env.agents:
            self.env.reset()
        self.env.step(self.actions)

    def measure(self, what: str) -> float:
        from nmr_env.scenario import simulate

        if what == "single_env":
            return max(_rate(self._step, 0.5) for _ in range(3))
        if what == "vector_256x4":
            return 256 * 4 * _rate(lambda: self.vec.step(self.vec_act), 1.0)
        t0 = time.perf_counter()
        simulate(self.scenario, self.expert, seed=0)
        return 1e3 * (time.perf_counter() - t0)


def run(rounds: int) -> dict:
    worlds = {}
    for name, overrides in WORLDS.items():
        print(f"compiling {name} ...", flush=True)
        worlds[name] = _World(overrides)
    samples = {w: {m: [] for m in MEASURES} for w in WORLDS}
    for k in range(rounds):
        order = list(WORLDS) if k % 2 == 0 else list(reversed(WORLDS))
        for m in MEASURES:
            for w in order:
                samples[w][m].append(worlds[w].measure(m))
        print(f"round {k + 1}/{rounds}: " + "  ".join(
            f"{w} {samples[w]['single_env'][-1]:,.0f}/s" for w in WORLDS), flush=True)
    medians = {w: {m: statistics.median(v) for m, v in ms.items()} for w, ms in samples.items()}
    return {"worlds": WORLDS, "rounds": rounds, "samples": samples, "medians": medians,
            "machine": {"cpu_count": __import__("os").cpu_count(), "python": platform.python_version()}}


def markdown(res: dict) -> str:
    """The table of ``res``: medians and each world's ratio to ``ideal`` (speed; for the episode,
    the inverse of the time)."""
    med = res["medians"]
    lines = [f"Medians of {res['rounds']} interleaved rounds (`python -m benchmarks.bench_channel`).", "",
             "| world | single env steps/s | vector 256x4 agent-steps/s | 20 s episode ms | speed vs ideal |",
             "|---|---|---|---|---|"]
    for w, m in med.items():
        ratios = [m["single_env"] / med["ideal"]["single_env"], m["vector_256x4"] / med["ideal"]["vector_256x4"],
                  med["ideal"]["episode_ms"] / m["episode_ms"]]
        lines.append(f"| {w} | {m['single_env']:,.0f} | {m['vector_256x4']:,.0f} | {m['episode_ms']:.1f} | "
                     + " / ".join(f"{r:.2f}" for r in ratios) + " |")
    lines += ["", "Speed ratios are single env / vector env / episode (1.00 = as fast as the ideal world)."]
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rounds", type=int, default=9)
    p.add_argument("--out", default=None, help="JSON file (a .md table is written beside it)")
    a = p.parse_args(argv)
    if a.rounds < 1:
        p.error(f"--rounds must be >= 1, got {a.rounds}")
    res = run(a.rounds)
    table = markdown(res)
    print(table)
    if a.out:
        out = Path(a.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(res, indent=1) + "\n")
        out.with_suffix(".md").write_text(table)


if __name__ == "__main__":
    main()
