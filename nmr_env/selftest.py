"""Check in a second that this machine computes the same trajectories as every other.

    python -m nmr_env selftest            the hashes of the reference episodes against the committed ones
    python -m nmr_env selftest --short    only the short episodes (fast enough for NUMBA_DISABLE_JIT=1)
    python -m nmr_env selftest --update   write the hashes computed here as the committed ones

Every transcendental function that feeds the dynamics comes from :mod:`nmr_env.detmath`, and the
compiled code carries no fast-math flags, so a logged episode is the same to the bit on every CPU
and compile target (``NUMBA_CPU_NAME=generic``), with numpy's SIMD dispatch disabled
(``NPY_DISABLE_CPU_FEATURES``) and with the JIT off. The reference episodes cover the paper
scenario, a world with a lossy delayed channel, noisy sensing and a mixed fleet, and a procedural
world (its harmonic leader and drawn plants, disturbances and poses); each is hashed whole (every
logged row, the leader track, the team metrics). The committed hashes are
``nmr_env/selftest.json``; a mismatch prints which episode differs and exits with status 1.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

__all__ = ["CASES", "COMMITTED", "episode_hash", "run_cases"]

COMMITTED = Path(__file__).with_name("selftest.json")
"""The committed hashes: ``{"full": {case: hash}, "short": {case: hash}}``."""

SHORT_SECONDS = 0.3
"""Episode length of the short cases [s] (plain Python runs about 1 ms of episode a ms)."""


def _paper(seconds: float | None):
    from .scenario import ScenarioConfig

    return ScenarioConfig() if seconds is None else ScenarioConfig(episode_seconds=seconds)


def _network(seconds: float | None):
    from .named_scenarios import overrides
    from .scenario import ScenarioConfig

    fields = {"channel": {"latency": 0.05, "jitter": 0.01, "loss": 0.2, "burst": 5.0},
              **overrides("noisy_sensing"), **overrides("mixed_fleet"), "param_spread": 0.1,
              "disturbance_amplitude": 2.0, "disturbance_random": True}
    if seconds is not None:
        fields["episode_seconds"] = seconds
    return ScenarioConfig(**fields)


def _procedural(seconds: float | None):
    from .worlds import HELD_OUT_SEEDS, ProceduralWorldConfig, sample_world

    world = sample_world(ProceduralWorldConfig(), HELD_OUT_SEEDS[0] + 3)
    return world if seconds is None else replace(world, episode_seconds=seconds)


CASES: dict[str, Callable] = {"paper": _paper, "network_noise_mixed": _network, "procedural": _procedural}
"""Reference episode name -> ``f(seconds or None)`` giving its scenario (``None``: its full length)."""


def episode_hash(rollout) -> str:
    """SHA-256 (first 16 hex digits) of a logged episode: every log row in field order, the leader
    track, the status and the team metrics."""
    h = hashlib.sha256()
    for name in sorted(rollout.log):
        h.update(name.encode())
        h.update(np.ascontiguousarray(rollout.log[name], dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(rollout.leader, dtype=np.float64).tobytes())
    h.update(json.dumps([rollout.status, rollout.n_samples, rollout.team], sort_keys=True).encode())
    return h.hexdigest()[:16]


def run_cases(short: bool) -> dict[str, str]:
    """``{case: hash}`` of the reference episodes with the paper expert (short ones if ``short``)."""
    from .registry import make_controller
    from .scenario import simulate
    from .trigger import TriggerConfig

    out = {}
    for name, make in CASES.items():
        controller = make_controller("paper")
        trigger = getattr(controller, "trigger", None)
        scenario = make(SHORT_SECONDS if short else None)
        out[name] = episode_hash(simulate(scenario, controller,
                                          trigger if isinstance(trigger, TriggerConfig) else TriggerConfig(), seed=0))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m nmr_env selftest", description=__doc__.split("\n\n")[0])
    parser.add_argument("--short", action="store_true", help="only the short episodes")
    parser.add_argument("--update", action="store_true", help="write the hashes computed here as the committed ones")
    args = parser.parse_args(argv)
    committed = json.loads(COMMITTED.read_text()) if COMMITTED.exists() else {}
    kinds = ("short",) if args.short else ("short", "full")
    bad = 0
    for kind in kinds:
        got = run_cases(kind == "short")
        want = committed.get(kind, {})
        for name, h in got.items():
            ok = want.get(name) == h
            bad += not ok
            print(f"{kind:5s}  {name:20s}  {h}  {'ok' if ok else 'DIFFERS from ' + str(want.get(name))}")
        committed[kind] = got
    if args.update:
        COMMITTED.write_text(json.dumps(committed, indent=2, sort_keys=True) + "\n")
        print(f"wrote {COMMITTED}")
        return 0
    if bad:
        print(f"{bad} episode(s) differ from the committed hashes: this machine computes other numbers. "
              "Please report it with the output of `python -m numba -s`.", file=sys.stderr)
    return 1 if bad else 0
