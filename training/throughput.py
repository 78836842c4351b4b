"""Training speed: is the env the bottleneck?

``python -m training.throughput [--config configs/ppo_residual.yaml] [--steps N]``

Prints agent-steps per second (one step of one follower) of:

1. the env alone through :class:`training.sb3.vec_adapter.PettingZooVecEnv` and through
   :class:`training.sb3.batched_adapter.BatchedVecEnv` (random actions);
2. PPO end to end on a zero-cost VecEnv with the same spaces and slot count (returns zeros):
   the cost of SB3 and torch alone, the ceiling for any env;
3. PPO end to end on the real env through each adapter (the config's settings, no evaluation
   or checkpoints).

``--n-envs`` overrides the config's number of env copies (teams).

If (3) is close to (2), the learner, not the env, limits training speed.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import torch
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize

from .cli import config_arg
from .config import load_config
from .sb3.envs import make_vec_env, wrap
from .sb3.model import build_model


class ZeroVecEnv(VecEnv):
    """A VecEnv that costs nothing: zero observations and rewards, episodes of fixed length."""

    def __init__(self, num_envs: int, observation_space, action_space, episode_length: int = 1000):
        self.render_mode = None
        super().__init__(num_envs, observation_space, action_space)
        self.episode_length = episode_length
        self._t = 0
        self._obs = np.zeros((num_envs, *observation_space.shape), dtype=observation_space.dtype)

    def reset(self):
        self._t = 0
        return self._obs.copy()

    def step_async(self, actions):
        pass

    def step_wait(self):
        self._t += 1
        done = self._t >= self.episode_length
        infos = [{"TimeLimit.truncated": done} for _ in range(self.num_envs)]
        if done:
            self._t = 0
            for info in infos:
                info["terminal_observation"] = self._obs[0].copy()
        return (self._obs.copy(), np.zeros(self.num_envs, np.float32),
                np.full(self.num_envs, done), infos)

    def close(self):
        pass

    def get_attr(self, attr_name, indices=None):
        return [getattr(self, attr_name)] * len(list(self._get_indices(indices)))

    def set_attr(self, attr_name, value, indices=None):
        setattr(self, attr_name, value)

    def env_method(self, method_name, *args, indices=None, **kwargs):
        return [None] * len(list(self._get_indices(indices)))

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * len(list(self._get_indices(indices)))


def env_rate(venv, steps: int) -> float:
    """Agent-steps/s of a VecEnv under uniform random actions."""
    rng = np.random.default_rng(0)
    venv.seed(0)
    venv.reset()
    n = venv.num_envs
    actions = rng.uniform(-1, 1, (steps, n, 2)).astype(np.float32)
    t0 = time.perf_counter()
    for k in range(steps):
        venv.step(actions[k])
    return steps * n / (time.perf_counter() - t0)


def ppo_rate(cfg, venv, total: int) -> float:
    model = build_model(cfg, venv)
    t0 = time.perf_counter()
    model.learn(total, progress_bar=False)
    return model.num_timesteps / (time.perf_counter() - t0)


def main(argv: Sequence[str] | None = None) -> dict[str, float]:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--config", default="ppo_residual", type=config_arg, help="a path or a shipped config's name")
    p.add_argument("--steps", type=int, default=200_000, help="agent steps per PPO measurement")
    p.add_argument("--repeats", type=int, default=2, help="interleaved repeats (best is reported)")
    p.add_argument("--n-envs", type=int, default=None, help="env copies (default: the config's)")
    a = p.parse_args(argv)
    cfg = load_config(a.config, n_envs=a.n_envs)
    cfg = replace(cfg, progress_bar=False)
    torch.set_num_threads(cfg.torch_threads)

    base = make_vec_env(cfg)
    batched = make_vec_env(replace(cfg, batched=True))
    slots = base.num_envs
    env_sps = env_rate(base, max(a.steps // slots, 10))
    bat_sps = env_rate(batched, max(a.steps // slots, 10))
    print(f"env through PettingZooVecEnv ({cfg.n_envs} copies, {slots} slots): "
          f"{env_sps:,.0f} agent-steps/s", flush=True)
    print(f"env through BatchedVecEnv (same worlds, {len(batched.vec_envs)} vector envs): "
          f"{bat_sps:,.0f} agent-steps/s", flush=True)

    zero = ZeroVecEnv(slots, base.observation_space, base.action_space)
    zero_venv = VecNormalize(VecMonitor(zero), norm_obs=cfg.normalize.obs, norm_reward=cfg.normalize.reward)
    real_venv = wrap(base, cfg, None)
    bat_venv = wrap(batched, cfg, None)
    # Interleaved repeats, best of each: the machine is shared, a single timing is noisy.
    runs: dict[str, list[float]] = {"zero": [], "real": [], "batched": []}
    for _ in range(a.repeats):
        runs["zero"].append(ppo_rate(cfg, zero_venv, a.steps))
        runs["real"].append(ppo_rate(cfg, real_venv, a.steps))
        runs["batched"].append(ppo_rate(cfg, bat_venv, a.steps))
    zero_sps, real_sps, bat_ppo = (max(runs[k]) for k in ("zero", "real", "batched"))
    print(f"PPO end to end on a zero-cost VecEnv (same spaces, {slots} slots): "
          f"{zero_sps:,.0f} agent-steps/s", flush=True)
    print(f"PPO end to end on the real env: {real_sps:,.0f} agent-steps/s "
          f"({100 * real_sps / zero_sps:.0f}% of the zero-cost ceiling; the env alone runs "
          f"{env_sps / real_sps:.1f}x faster than PPO consumes it)", flush=True)
    print(f"PPO end to end on the batched env: {bat_ppo:,.0f} agent-steps/s "
          f"({100 * bat_ppo / zero_sps:.0f}% of the zero-cost ceiling)", flush=True)
    return {"env": env_sps, "env_batched": bat_sps, "ppo_zero_env": zero_sps, "ppo_real_env": real_sps,
            "ppo_batched_env": bat_ppo}


if __name__ == "__main__":
    main()
