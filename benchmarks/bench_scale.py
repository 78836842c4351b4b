"""Scale benchmark: the batched engine against VMAS and MPE2, measured in the same run.

    python -m benchmarks.bench_scale --out docs/benchmarks [--quick] [--threads 2]

Every configuration runs in its own subprocess (fresh interpreter, so peak RSS is per
configuration and torch's thread pool never meets numba's):

- ours: :class:`nmr_env.vector_env.FormationVectorEnv` with the paper expert in the loop,
  20 physics steps (RK4 + controller + trigger) per agent step, for B teams x n followers;
  plus the single PettingZoo env;
- VMAS ``navigation`` (4 agents, same B, CPU, ``torch.set_num_threads(threads)``);
- MPE2 ``simple_spread_v3`` parallel env (one env, 3 agents).

Reported: agent-steps/s (agents x env steps per second), physics robot-steps/s for ours
(x 20), and peak RSS. Writes ``scale.json``, ``scale.md`` and PNG plots to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

FULL = {"B": (1, 32, 1024), "n": (4, 16, 64)}
QUICK = {"B": (1, 8), "n": (4,)}


def _rss_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_ours(B: int, n: int, seconds: float, threads: int) -> dict:
    import numba
    import numpy as np

    from benchmarks.bench_env import rate
    from nmr_env.vector_env import FormationVectorEnv

    numba.set_num_threads(threads)
    env = FormationVectorEnv(B, n_followers=n, base_controller="paper", parallel="auto" if threads > 1 else False)
    env.reset(seed=0)
    act = np.zeros((B, n, 2), np.float32)
    env.step(act)
    steps = rate(lambda: env.step(act), seconds)
    return {"agent_steps_per_s": steps * B * n, "robot_physics_steps_per_s": steps * B * n * 20,
            "env_steps_per_s": steps * B}


def run_single(seconds: float) -> dict:
    from benchmarks.bench_env import env_steps_per_second

    env_steps_per_second("paper", 4, 0.2)  # warm-up: loads the numba cache
    steps = env_steps_per_second("paper", 4, seconds)
    return {"env_steps_per_s": steps, "agent_steps_per_s": steps * 4}


def run_vmas(B: int, seconds: float, threads: int) -> dict:
    import torch
    import vmas

    from benchmarks.bench_env import rate

    torch.set_num_threads(threads)
    env = vmas.make_env("navigation", num_envs=B, device="cpu", continuous_actions=True, n_agents=4, seed=0)
    env.reset()
    acts = [torch.zeros(B, 2) for _ in env.agents]
    env.step(acts)
    steps = rate(lambda: env.step(acts), seconds)
    return {"agent_steps_per_s": steps * B * 4, "env_steps_per_s": steps * B}


def run_mpe(seconds: float) -> dict:
    import numpy as np
    from mpe2 import simple_spread_v3

    from benchmarks.bench_env import rate

    env = simple_spread_v3.parallel_env(continuous_actions=True)
    env.reset(seed=0)

    def step():
        if not env.agents:
            env.reset()
        env.step({a: np.zeros(5, np.float32) for a in env.agents})

    steps = rate(step, seconds)
    return {"env_steps_per_s": steps, "agent_steps_per_s": steps * 3}


def _child(spec: dict) -> None:
    kind = spec["kind"]
    if kind == "ours":
        out = run_ours(spec["B"], spec["n"], spec["seconds"], spec["threads"])
    elif kind == "single":
        out = run_single(spec["seconds"])
    elif kind == "vmas":
        out = run_vmas(spec["B"], spec["seconds"], spec["threads"])
    else:
        out = run_mpe(spec["seconds"])
    out["peak_rss_mb"] = _rss_mb()
    print(json.dumps(out))


def _spawn(spec: dict) -> dict:
    proc = subprocess.run([sys.executable, "-m", "benchmarks.bench_scale", "--child", json.dumps(spec)],
                          capture_output=True, text=True, timeout=900)
    if proc.returncode != 0:
        return {"error": proc.stderr.strip().splitlines()[-1] if proc.stderr else "failed"}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _vmas_ratios(rows: list[dict]) -> dict[int, float]:
    """Our agent-steps/s (4 followers) over VMAS's at each batch size both ran."""
    ours = {r["B"]: r["agent_steps_per_s"] for r in rows
            if r["kind"] == "ours" and r.get("n") == 4 and "error" not in r}
    vmas = {r["B"]: r["agent_steps_per_s"] for r in rows if r["kind"] == "vmas" and "error" not in r}
    return {B: ours[B] / vmas[B] for B in sorted(ours) if B in vmas}


def _plots(rows: list[dict], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    ours = [r for r in rows if r["kind"] == "ours" and "error" not in r]
    for n in sorted({r["n"] for r in ours}):
        pts = sorted((r["B"], r["agent_steps_per_s"]) for r in ours if r["n"] == n)
        ax[0].loglog(*zip(*pts, strict=True), "o-", label=f"nmr_env, n={n} (20 RK4 + expert / step)")
    vm = sorted((r["B"], r["agent_steps_per_s"]) for r in rows if r["kind"] == "vmas" and "error" not in r)
    if vm:
        ax[0].loglog(*zip(*vm, strict=True), "s--", label="VMAS navigation, 4 agents")
    ax[0].set_xlabel("teams / parallel envs B")
    ax[0].set_ylabel("agent-steps per second")
    ax[0].grid(True, which="both", alpha=0.3)
    ax[0].legend(fontsize=7)
    bmax = max(r["B"] for r in ours)
    pts = sorted((r["n"], 1e9 / r["robot_physics_steps_per_s"]) for r in ours if r["B"] == bmax)
    ax[1].plot(*zip(*pts, strict=True), "o-")
    ax[1].set_xlabel("followers per team n")
    ax[1].set_ylabel(f"ns per robot physics step (B={bmax})")
    ax[1].set_ylim(bottom=0)
    ax[1].grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "scale.png", dpi=100)
    plt.close(fig)


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="docs/benchmarks")
    ap.add_argument("--quick", action="store_true", help="tiny sizes, short runs (CI smoke)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=None)
    ap.add_argument("--no-peers", action="store_true", help="skip VMAS and MPE2")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        _child(json.loads(args.child))
        return []
    grid = QUICK if args.quick else FULL
    seconds = args.seconds or (0.3 if args.quick else 3.0)
    specs = [{"kind": "single", "seconds": seconds}]
    # each VMAS batch size right after ours with 4 followers, so that the pair sees the same machine
    for B in grid["B"]:
        specs.append({"kind": "ours", "B": B, "n": 4, "seconds": seconds, "threads": args.threads})
        if not args.no_peers:
            specs.append({"kind": "vmas", "B": B, "seconds": seconds, "threads": args.threads})
    specs += [{"kind": "ours", "B": B, "n": n, "seconds": seconds, "threads": args.threads}
              for n in grid["n"] if n != 4 for B in grid["B"]]
    if not args.no_peers:
        specs += [{"kind": "mpe", "seconds": seconds}]
    rows = []
    for k, spec in enumerate(specs, 1):
        label = " ".join(f"{key}={v}" for key, v in spec.items() if key != "seconds")
        print(f"[{k}/{len(specs)}] {label} ...", end=" ", flush=True)
        res = {**spec, **_spawn(spec)}
        rows.append(res)
        print(res.get("error") or f"{res['agent_steps_per_s']:,.0f} agent-steps/s, {res['peak_rss_mb']:.0f} MB")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from nmr_env import vecmath

    machine = {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
               "threads": args.threads, "python": platform.python_version(), "vecmath": vecmath.BACKEND}
    (out / "scale.json").write_text(json.dumps({"machine": machine, "rows": rows}, indent=2))
    lines = [f"Machine: {machine['cores']} cores ({machine['cpu']}), {args.threads} threads, "
             f"Python {machine['python']}, vector math {machine['vecmath']}; {seconds:g} s per configuration.", ""]
    ratios = _vmas_ratios(rows)
    if ratios:
        lines += ["Against VMAS `navigation` (4 agents), measured back to back: "
                  + ", ".join(f"B = {B}: {x:.2f}x" for B, x in ratios.items()) + ".", ""]
    lines += ["| system | B | agents/team | agent-steps/s | robot physics steps/s | peak RSS (MB) |",
              "|---|---|---|---|---|---|"]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['kind']} | {r.get('B', 1)} | {r.get('n', '')} | error: {r['error']} | | |")
            continue
        name = {"ours": "nmr_env vector env (paper expert, 20 RK4/step)", "single": "nmr_env PettingZoo env",
                "vmas": "VMAS navigation", "mpe": "MPE2 simple_spread_v3"}[r["kind"]]
        agents = r.get("n", {"single": 4, "vmas": 4, "mpe": 3}.get(r["kind"]))
        phys = f"{r['robot_physics_steps_per_s']:,.0f}" if "robot_physics_steps_per_s" in r else "-"
        lines.append(f"| {name} | {r.get('B', 1)} | {agents} | {r['agent_steps_per_s']:,.0f} | {phys} | "
                     f"{r['peak_rss_mb']:.0f} |")
    (out / "scale.md").write_text("\n".join(lines) + "\n")
    if any(r["kind"] == "ours" and "error" not in r for r in rows):
        _plots(rows, out)
    print(f"wrote {out / 'scale.json'}, {out / 'scale.md'}, {out / 'scale.png'}")
    return rows


if __name__ == "__main__":
    main()
