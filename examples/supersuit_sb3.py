"""SuperSuit + stable-baselines3: one PPO policy shared by every follower, PettingZoo's recipe.

``python examples/supersuit_sb3.py [--steps N]``

SuperSuit turns the parallel env into a vector env with one slot per follower
(``pettingzoo_env_to_vec_env_v1``) and stacks copies of it for SB3 (``concat_vec_envs_v1``), the
way PettingZoo's own SB3 tutorials train a shared policy. The action is the residual torque on the
paper's expert (zero = the expert). This project's trainer (``python -m training.train``) does the
same with its own adapter, statistics files and evaluations; this is the plain library route.
"""

from __future__ import annotations

import argparse

import numpy as np
import supersuit as ss
from stable_baselines3 import PPO
from stable_baselines3.common.utils import set_random_seed

from nmr_env.formation_v0 import parallel_env


def make(copies: int = 2, episode_seconds: float = 2.0):
    env = parallel_env(base_controller="paper", episode_seconds=episode_seconds)
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    return ss.concat_vec_envs_v1(vec, copies, num_cpus=0, base_class="stable_baselines3")


def main(steps: int = 2048, seed: int = 0) -> PPO:
    set_random_seed(seed)  # not PPO(seed=...): that seeds the env too, which SuperSuit's vec env cannot
    venv = make()
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=128, n_epochs=2, verbose=0)
    model.learn(total_timesteps=steps)
    obs = venv.reset()
    actions, _ = model.predict(obs, deterministic=True)
    assert actions.shape == (venv.num_envs, 2) and np.all(np.abs(actions) <= 1.0 + 1e-6)
    venv.close()
    return model


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=20_000)
    main(p.parse_args().steps)
