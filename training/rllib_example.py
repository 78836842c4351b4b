"""Multi-agent PPO on RLlib through ``ParallelPettingZooEnv``: one policy shared by all followers.

    python -m training.rllib_example [--iterations 5] [--address auto]

Ray pins gymnasium 1.2.2, so this runs in its own venv (``make .venv-ray/.installed``; the
test suite runs it there). The env is the unchanged PettingZoo env; RLlib sees a multi-agent
env whose agents all map to the policy ``"shared"``.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from typing import Any

from nmr_env.formation_v0 import parallel_env

ENV_NAME = "nmr_formation_v0"
POLICY = "shared"


def _make_env(env_config: Mapping[str, Any]):
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv  # ray: the ray extra (its own venv)

    return ParallelPettingZooEnv(parallel_env(**dict(env_config)))


def _shared(agent_id, episode=None, **kwargs) -> str:
    return POLICY


def build_config(env_kwargs: Mapping[str, Any] | None = None, *, seed: int = 0,
                 train_batch_size: int = 4000, minibatch_size: int = 500, num_epochs: int = 5,
                 num_env_runners: int = 0):
    """The ``PPOConfig``: our env, every follower on one shared policy, CPU only."""
    # ray: the ray extra (its own venv)
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.tune.registry import register_env

    register_env(ENV_NAME, _make_env)
    return (
        PPOConfig()
        .environment(ENV_NAME, env_config=dict(env_kwargs or {}))
        .multi_agent(policies={POLICY}, policy_mapping_fn=_shared)
        .env_runners(num_env_runners=num_env_runners, num_cpus_per_env_runner=1)
        .learners(num_learners=0)
        .training(train_batch_size_per_learner=train_batch_size, minibatch_size=minibatch_size,
                  num_epochs=num_epochs, lr=3e-4, gamma=0.99)
        .debugging(seed=seed)
    )


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--iterations", type=int, default=5)
    ap.add_argument("--address", default=None, help="Ray cluster address (default: local; env RAY_ADDRESS)")
    ap.add_argument("--train-batch-size", type=int, default=4000)
    args = ap.parse_args(argv)
    import ray  # ray: the ray extra (its own venv)

    ray.init(address=args.address, include_dashboard=False, ignore_reinit_error=True)
    algo = build_config(train_batch_size=args.train_batch_size).build_algo()
    result: dict = {}
    for it in range(1, args.iterations + 1):
        result = algo.train()
        ret = result.get("env_runners", {}).get("episode_return_mean")
        print(f"iteration {it}: env steps {result.get('num_env_steps_sampled_lifetime')}, "
              f"mean episode return {ret}")
    algo.stop()
    return result


if __name__ == "__main__":
    main()
