"""skrl: IPPO (or MAPPO) on the PettingZoo parallel env, one policy per follower.

``python examples/skrl_ippo.py [--steps N] [--mappo]``

skrl wraps the parallel env (``wrap_env(env, wrapper="pettingzoo")``: observations, rewards and
the global ``state()`` as tensors per agent) and trains independent PPO learners (IPPO) or PPO
learners with a centralised critic on the env's ``state()`` (MAPPO). The action is the residual
torque on the paper's expert (zero = the expert); the policy's mean starts at zero.
"""

from __future__ import annotations

import argparse
import dataclasses

import torch
from skrl.envs.wrappers.torch import wrap_env
from skrl.memories.torch import RandomMemory
from skrl.models.torch import DeterministicMixin, GaussianMixin, Model
from skrl.multi_agents.torch.ippo import IPPO, IPPO_CFG
from skrl.multi_agents.torch.mappo import MAPPO, MAPPO_CFG
from skrl.trainers.torch import SequentialTrainer
from torch import nn

from nmr_env.formation_v0 import parallel_env


class Policy(GaussianMixin, Model):
    """Gaussian residual: an MLP mean (its last layer zero, so the expert at first), a free log-std."""

    def __init__(self, observation_space, action_space, device):
        Model.__init__(self, observation_space=observation_space, action_space=action_space, device=device)
        GaussianMixin.__init__(self, clip_actions=True)
        self.net = nn.Sequential(nn.Linear(self.num_observations, 64), nn.Tanh(), nn.Linear(64, self.num_actions))
        nn.init.zeros_(self.net[-1].weight)
        nn.init.zeros_(self.net[-1].bias)
        self.log_std = nn.Parameter(torch.full((self.num_actions,), -1.0))

    def compute(self, inputs, role=""):
        return self.net(inputs["observations"]), {"log_std": self.log_std}


class Value(DeterministicMixin, Model):
    """State value of a follower's observation (IPPO) or of the team's state (MAPPO)."""

    def __init__(self, observation_space, state_space, action_space, device, key):
        Model.__init__(self, observation_space=observation_space, state_space=state_space,
                       action_space=action_space, device=device)
        DeterministicMixin.__init__(self)
        self.key = key
        size = self.num_states if key == "states" else self.num_observations
        self.net = nn.Sequential(nn.Linear(size, 64), nn.Tanh(), nn.Linear(64, 1))

    def compute(self, inputs, role=""):
        return self.net(inputs[self.key]), {}


def main(steps: int = 512, mappo: bool = False, episode_seconds: float = 1.0):
    torch.manual_seed(0)
    env = wrap_env(parallel_env(base_controller="paper", episode_seconds=episode_seconds), wrapper="pettingzoo")
    device = env.device
    key = "states" if mappo else "observations"
    models = {uid: {"policy": Policy(env.observation_spaces[uid], env.action_spaces[uid], device),
                    "value": Value(env.observation_spaces[uid], env.state_spaces[uid], env.action_spaces[uid],
                                   device, key)}
              for uid in env.possible_agents}
    rollouts = 64
    memories = {uid: RandomMemory(memory_size=rollouts, num_envs=env.num_envs, device=device)
                for uid in env.possible_agents}
    algo, cfg_class = (MAPPO, MAPPO_CFG) if mappo else (IPPO, IPPO_CFG)
    cfg = cfg_class(rollouts=rollouts, learning_epochs=2, mini_batches=2)
    # skrl 2.1 expands per-agent settings and refuses an empty mapping (its own default for the
    # *_kwargs fields) as "keys that do not match the agents": give those one empty mapping each
    for f in dataclasses.fields(cfg):
        if getattr(cfg, f.name) == {}:
            setattr(cfg, f.name, {uid: {} for uid in env.possible_agents})
    cfg.experiment.write_interval = 0
    cfg.experiment.checkpoint_interval = 0
    agent = algo(possible_agents=env.possible_agents, models=models, memories=memories,
                 observation_spaces=env.observation_spaces, action_spaces=env.action_spaces,
                 state_spaces=env.state_spaces, device=device, cfg=cfg)
    SequentialTrainer(env=env, agents=agent, cfg={"timesteps": steps, "headless": True,
                                                  "disable_progressbar": True}).train()
    env.close()
    return agent


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=5_000)
    p.add_argument("--mappo", action="store_true", help="a centralised critic on the env's state()")
    a = p.parse_args()
    main(a.steps, a.mappo)
