"""Random worlds and hostile actions: no NaN, no observation outside its space, no crash.

    python -m benchmarks.robustness_sweep [--team-steps 1000000] [--seed 0] [--json FILE]

Draws random configurations (1-8 followers in random trees with feasible random geometry, every
named leader, perturbed plants, wheel disturbances, noisy starts, the paper expert, computed
torque or no expert, every trigger rule, random control periods and residual limits, lossy and
delayed links, noisy sensors, the agent's own trigger thresholds, episodes that continue past a
violation or end on contact) and drives
each as a batched vector env with random actions: uniform, bang-bang, all at the limit, tiny,
and actions far out of range (clipped by the env). Every observation must be finite and inside
the observation space, every reward finite; episodes that end by a violation are fine (that is
what the constraint set is for), a non-finite value anywhere is not. Prints the counts and the
configurations that failed; exits non-zero if any did. CI runs a short form
(``tests/test_env_reliability.py``).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Sequence

import numpy as np

from nmr_env.env import split_kwargs
from nmr_env.scenario import ScenarioConfig
from nmr_env.vector_env import FormationVectorEnv

LEADERS = ("paper", "circle", "figure_eight", "straight")
EXPERTS = ("paper", "computed_torque", None)
TRIGGERS = ({"mode": "relative"}, {"mode": "absolute", "lam2": 0.2}, {"mode": "every_sample"},
            {"mode": "dynamic", "beta": 5.0, "theta": 0.02, "eta0": 0.1})


def random_world(rng: np.random.Generator) -> dict:
    """Keyword arguments of one random, feasible configuration: drawn again while two desired
    positions of a random tree (siblings at one bearing) would touch."""
    while True:
        kw = _draw_world(rng)
        try:
            ScenarioConfig(**split_kwargs(kw)[0])
        except ValueError as e:
            if "desired positions" in str(e):
                continue
            raise
        return kw


def _draw_world(rng: np.random.Generator) -> dict:
    n = int(rng.integers(1, 9))
    parents = tuple(int(rng.integers(0, i)) if i > 1 and rng.random() < 0.5 else i - 1 for i in range(1, n + 1))
    d_des = float(rng.uniform(2.0, 5.0))
    kb = float(rng.uniform(0.3, 0.9))
    phi_des = tuple(float(x) for x in rng.uniform(-0.3, 0.3, n)) if rng.random() < 0.5 else 0.0
    expert = EXPERTS[int(rng.integers(len(EXPERTS)))]
    return {
        "n_followers": n, "parents": parents, "d_des": d_des, "d_col": d_des - kb, "d_con": d_des + kb,
        "phi_des": phi_des, "phi_con": 1.2, "leader": LEADERS[int(rng.integers(len(LEADERS)))],
        "spacing": (d_des,), "heading_offsets": (0.0,),
        "param_spread": float(rng.choice([0.0, 0.2, 0.4])),
        "disturbance_amplitude": float(rng.choice([0.0, 5.0, 20.0])), "disturbance_random": bool(rng.random() < 0.5),
        "position_noise": float(rng.choice([0.0, 0.05])), "heading_noise": float(rng.choice([0.0, 0.05])),
        "base_controller": expert, "trigger": TRIGGERS[int(rng.integers(len(TRIGGERS)))],
        "decimation": int(rng.choice([1, 5, 20, 40])),
        "residual_limit": (float(rng.choice([1.0, 20.0, 150.0])), float(rng.choice([1.0, 20.0, 50.0]))),
        "tau_max": float(rng.choice([math.inf, 30.0])), "episode_seconds": float(rng.choice([1.0, 4.0])),
        **_extras(rng, expert),
    }


def _extras(rng: np.random.Generator, expert: str | None) -> dict:
    """The network, sensing and task options, each in a share of the worlds."""
    out = {}
    if rng.random() < 0.3:
        out["channel"] = {"latency": float(rng.choice([0.0, 0.02, 0.2])), "jitter": float(rng.choice([0.0, 0.01])),
                          "loss": float(rng.choice([0.0, 0.3, 0.9])), "burst": float(rng.choice([1.0, 20.0])),
                          "trigger": float(rng.choice([0.0, 0.05]))}
    if rng.random() < 0.3:
        out["sensing"] = {"noise_d": float(rng.choice([0.0, 0.05, 1.0])), "noise_v": float(rng.choice([0.0, 0.1])),
                          "quant_phi": float(rng.choice([0.0, 0.01]))}
    if rng.random() < 0.2:
        out["trigger_action"] = True
    if expert is None and rng.random() < 0.3:
        out["terminate_on_violation"] = False
    if rng.random() < 0.2:
        out["terminate_on_collision"] = True
    return out


def actions(rng: np.random.Generator, kind: int, shape: tuple[int, ...]) -> np.ndarray:
    if kind == 0:
        return rng.uniform(-1, 1, shape)
    if kind == 1:
        return rng.choice([-1.0, 1.0], shape)
    if kind == 2:
        return np.ones(shape)
    if kind == 3:
        return rng.normal(0.0, 1e-9, shape)
    return rng.uniform(-1e6, 1e6, shape)  # far out of range: clipped


def sweep(team_steps: int, seed: int = 0, teams: int = 64) -> dict:
    """Run random worlds until ``team_steps`` team-steps; the counts."""
    rng = np.random.default_rng(seed)
    done_steps, worlds, failures, ended = 0, 0, [], 0
    bad_obs = bad_reward = 0
    while done_steps < team_steps:
        kw = random_world(rng)
        worlds += 1
        env = FormationVectorEnv(teams, parallel=False, **kw)
        space = env.observation_space
        try:
            obs, _ = env.reset(seed=int(rng.integers(2**31)))
            steps = int(math.ceil(kw["episode_seconds"] / (kw["decimation"] * 1e-3))) + 5
            for _ in range(min(steps, 300, max(1, (team_steps - done_steps) // teams))):  # many worlds
                act = actions(rng, int(rng.integers(5)), env.action_space.shape)
                obs, rew, term, trunc, info = env.step(act)
                for o in (obs, info.get("final_obs", obs)):
                    if not (np.isfinite(o).all() and space.contains(o.astype(np.float32))):
                        bad_obs += 1
                        failures.append({"world": kw, "what": "observation"})
                if not np.isfinite(rew).all():
                    bad_reward += 1
                    failures.append({"world": kw, "what": "reward"})
                ended += int((term | trunc).sum())
                done_steps += teams
        except Exception as e:  # a crash is a failure too, reported with its world
            failures.append({"world": kw, "what": f"{type(e).__name__}: {e}"})
            done_steps += teams
    return {"team_steps": done_steps, "worlds": worlds, "episodes_ended": ended, "bad_observations": bad_obs,
            "bad_rewards": bad_reward, "failures": failures[:20], "n_failures": len(failures)}


def main(argv: Sequence[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--team-steps", type=int, default=1_000_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None, help="also write the counts to this file")
    args = ap.parse_args(argv)
    if args.team_steps < 1 or args.seed < 0:
        ap.error("--team-steps must be >= 1 and --seed >= 0")
    t0 = time.perf_counter()
    result = sweep(args.team_steps, args.seed)
    result["wall_s"] = round(time.perf_counter() - t0, 1)
    print(f"{result['team_steps']:,} team-steps over {result['worlds']} random worlds in {result['wall_s']} s: "
          f"{result['bad_observations']} bad observations, {result['bad_rewards']} non-finite rewards, "
          f"{result['n_failures']} failures; {result['episodes_ended']} episodes ended")
    for f in result["failures"]:
        print("FAILED", f["what"], f["world"])
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=1, default=str)
    if result["n_failures"]:
        raise SystemExit(1)
    return result


if __name__ == "__main__":
    main()
