"""Speed of two revisions side by side: interleaved runs, medians and their ratio.

    python -m benchmarks.compare --base REV [--base-patch FILE] [--rounds 7] [--out FILE.json]

The working tree is measured against revision ``REV`` (checked out with ``git worktree`` in a
temporary directory, with ``--base-patch`` applied to it when given: to measure one change on its
own against the old code). Each round runs every measurement once per tree, alternating which goes
first, each in a fresh interpreter with its own numba cache (warmed up before the first round),
so both trees see the same machine; on this shared VM single runs vary by 10-20%, which is why
the figures are medians over rounds. Measured, with the paper expert in the loop and zero
residual actions:

- ``single_env``: PettingZoo env steps/s of one env with 4 followers, pinned to core 0 (best of
  three 1 s windows per run);
- ``vector_1024x4``: agent-steps/s of ``FormationVectorEnv`` with B = 1024 teams of 4 followers on
  numba's threads (2 here);
- ``episode_ms``: wall time of a full 20 s paper episode through ``simulate``.

Only public API that both revisions share is used, so the same code runs against each.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_SNIPPET = r'''
import json, sys, time
import numpy as np
what = sys.argv[1]

def rate(step, seconds):
    calls, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        step()
        calls += 1
    return calls / (time.perf_counter() - start)

if what == "single_env":
    from nmr_env.formation_v0 import parallel_env
    env = parallel_env(base_controller="paper", n_followers=4)
    env.reset(seed=0)
    actions = {a: np.zeros(2, np.float32) for a in env.possible_agents}
    def step():
        if not env.agents:
            env.reset()
        env.step(actions)
    rate(step, 0.3)
    value = max(rate(step, 1.0) for _ in range(3))
elif what == "vector_1024x4":
    from nmr_env.vector_env import FormationVectorEnv
    env = FormationVectorEnv(1024, n_followers=4, base_controller="paper", parallel=True)
    env.reset(seed=0)
    act = np.zeros((1024, 4, 2), np.float32)
    env.step(act)
    value = rate(lambda: env.step(act), 3.0) * 1024 * 4
elif what == "episode_ms":
    from nmr_env import ScenarioConfig, simulate
    from nmr_env.env import resolve_controller
    controller, trigger = resolve_controller("paper")
    scenario = ScenarioConfig()
    simulate(scenario, controller, trigger)
    best = 1e9
    for _ in range(5):
        start = time.perf_counter()
        simulate(scenario, controller, trigger)
        best = min(best, time.perf_counter() - start)
    value = best * 1e3
print(json.dumps({"value": value}))
'''

MEASUREMENTS = {
    "single_env": {"unit": "env steps/s", "pin": "0", "higher_is_better": True},
    "vector_1024x4": {"unit": "agent-steps/s", "pin": None, "higher_is_better": True},
    "episode_ms": {"unit": "ms", "pin": "0", "higher_is_better": False},
}


def run_measurement(tree: Path, what: str, extra_env: dict | None = None) -> float:
    """One measurement ``what`` of :data:`MEASUREMENTS` in a fresh interpreter on the code of ``tree``."""
    env = {**os.environ, "PYTHONPATH": str(tree), **(extra_env or {})}
    cmd = [sys.executable, "-c", _SNIPPET, what]
    pin = MEASUREMENTS[what]["pin"]
    if pin is not None and shutil.which("taskset"):
        cmd = ["taskset", "-c", pin, *cmd]
    out = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"{what} in {tree} failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])["value"]


def _describe(rev: str) -> str:
    line = subprocess.run(["git", "log", "-1", "--format=%h %s", rev], cwd=ROOT, capture_output=True,
                          text=True, check=True).stdout.strip()
    return line if len(line) <= 80 else line[:77] + "..."


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", help="git revision to compare the working tree against")
    ap.add_argument("--render", default=None, help="only write the markdown of an earlier run's JSON")
    ap.add_argument("--base-patch", default=None, help="a patch applied to the base checkout (git apply)")
    ap.add_argument("--rounds", type=int, default=7, help="interleaved rounds (medians over them)")
    ap.add_argument("--only", default=",".join(MEASUREMENTS), help=f"subset of {list(MEASUREMENTS)}")
    ap.add_argument("--out", default=None, help="also write the figures to this JSON file")
    args = ap.parse_args(argv)
    if args.render:
        path = Path(args.render)
        path.with_suffix(".md").write_text(markdown(json.loads(path.read_text())))
        return json.loads(path.read_text())
    if not args.base:
        ap.error("--base is required")
    whats = checked_measurements(ap, args)
    tmp = Path(tempfile.mkdtemp(prefix="nmr_compare_"))
    base = tmp / "base"
    subprocess.run(["git", "worktree", "add", "--detach", str(base), args.base], cwd=ROOT, check=True,
                   capture_output=True)
    try:
        if args.base_patch:
            subprocess.run(["git", "apply", str(Path(args.base_patch).resolve())], cwd=base, check=True)
        trees = {"base": base, "head": ROOT}
        values = interleaved(lambda name, what: run_measurement(trees[name], what), whats, args.rounds)
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(base)], cwd=ROOT, check=False,
                       capture_output=True)
        shutil.rmtree(tmp, ignore_errors=True)
    base_name = _describe(args.base) + (f" + {Path(args.base_patch).name}" if args.base_patch else "")
    return report(base_name, "working tree at " + _describe("HEAD"), args.rounds, values, args.out)


def checked_measurements(ap: argparse.ArgumentParser, args: argparse.Namespace) -> list[str]:
    """The measurements of ``--only`` (and ``--rounds`` >= 1), or the parser's error naming the bad one."""
    if args.rounds < 1:
        ap.error(f"--rounds must be >= 1, got {args.rounds}")
    whats = [w for w in args.only.split(",") if w]
    unknown = [w for w in whats if w not in MEASUREMENTS]
    if unknown:
        ap.error(f"unknown measurement(s) {unknown}; known: {list(MEASUREMENTS)}")
    return whats


def interleaved(run, whats: list[str], rounds: int) -> dict[str, dict[str, list[float]]]:
    """``run(name, what)`` for ``name`` in base and head: once each to warm up (compile or load each
    side's cache), then ``rounds`` rounds, the order alternating, so both sides see the same machine."""
    for name in ("base", "head"):
        for what in whats:
            run(name, what)
        print(f"warmed up {name}", flush=True)
    values: dict[str, dict[str, list[float]]] = {w: {"base": [], "head": []} for w in whats}
    for k in range(rounds):
        order = ("base", "head") if k % 2 == 0 else ("head", "base")
        for what in whats:
            for name in order:
                values[what][name].append(run(name, what))
        print(f"round {k + 1}/{rounds}: " + ", ".join(
            f"{w} {values[w]['base'][-1]:,.1f} -> {values[w]['head'][-1]:,.1f}" for w in whats), flush=True)
    return values


def report(base: str, head: str, rounds: int, values: dict[str, dict[str, list[float]]], out: str | None) -> dict:
    """The result document of interleaved runs ``values`` (measurement -> ``{"base": [...], "head":
    [...]}``): medians and their ratio; printed as markdown, and written to ``out`` (JSON, with the
    markdown beside it) when given."""
    result = {"base": base, "head": head, "rounds": rounds,
              "machine": {"cpu_count": os.cpu_count(), "python": platform.python_version(),
                          "processor": platform.processor() or platform.machine()},
              "measurements": {}}
    for what, runs in values.items():
        b, h = statistics.median(runs["base"]), statistics.median(runs["head"])
        result["measurements"][what] = {"unit": MEASUREMENTS[what]["unit"], "base": runs["base"],
                                        "head": runs["head"], "base_median": b, "head_median": h, "ratio": h / b}
    print("\n" + markdown(result))
    if out:
        Path(out).write_text(json.dumps(result, indent=1))
        Path(out).with_suffix(".md").write_text(markdown(result))
    return result


def markdown(result: dict) -> str:
    """A comparison (the JSON :func:`main` writes) as markdown; ``--render FILE.json`` writes it again."""
    lines = [f"base: {result['base']}  ", f"head: {result['head']}  ",
             f"{result['rounds']} interleaved rounds, medians ({result['machine']['cpu_count']} cores)", "",
             "| measurement | unit | base (median) | head (median) | head / base | base range | head range |",
             "|---|---|---|---|---|---|---|"]
    for what, m in result["measurements"].items():
        lines.append(f"| {what} | {m['unit']} | {m['base_median']:,.1f} | {m['head_median']:,.1f} | "
                     f"{m['ratio']:.3f} | {min(m['base']):,.1f}-{max(m['base']):,.1f} | "
                     f"{min(m['head']):,.1f}-{max(m['head']):,.1f} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
