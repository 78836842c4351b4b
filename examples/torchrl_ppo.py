"""TorchRL: a collector and PPO on the batched TorchRL env, one policy shared by every follower.

``python examples/torchrl_ppo.py [--frames N]``

The recipe of TorchRL's multi-agent PPO tutorial on :class:`nmr_env.torchrl_env.FormationTorchRLEnv`
(``B`` teams in one compiled engine, the followers under the ``"follower"`` group): a
:class:`~torchrl.modules.MultiAgentMLP` actor with shared parameters and a Gaussian head, a critic
on each follower's observation, a :class:`~torchrl.collectors.Collector` (``SyncDataCollector``
before torchrl 0.12), GAE and :class:`~torchrl.objectives.ClipPPOLoss`. The action is the
residual torque on the paper's expert. ``python -m training.marl`` is this project's full trainer
(normalisation, MAPPO's centralised critic, checkpoints); this is the library route in a page.
"""

from __future__ import annotations

import argparse

import torch
from tensordict.nn import AddStateIndependentNormalScale, TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs import RewardSum, TransformedEnv
from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from nmr_env.torchrl_env import GROUP, FormationTorchRLEnv


def main(frames: int = 1024, teams: int = 8, episode_seconds: float = 1.0) -> list[float]:
    torch.manual_seed(0)
    env = TransformedEnv(FormationTorchRLEnv(teams, base_controller="paper", episode_seconds=episode_seconds),
                         RewardSum(in_keys=[(GROUP, "reward")], out_keys=[(GROUP, "episode_reward")]))
    n = env.base_env.n_agents
    obs_dim = env.observation_spec[GROUP, "observation"].shape[-1]
    act_spec = env.action_spec[GROUP, "action"]
    mlp = MultiAgentMLP(obs_dim, act_spec.shape[-1], n, centralized=False, share_params=True, depth=2, num_cells=64,
                        activation_class=nn.Tanh)
    head = TensorDictModule(nn.Sequential(mlp, AddStateIndependentNormalScale(act_spec.shape[-1])),
                            in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "loc"), (GROUP, "scale")])
    actor = ProbabilisticActor(head, in_keys=[(GROUP, "loc"), (GROUP, "scale")], out_keys=[(GROUP, "action")],
                               distribution_class=TanhNormal, distribution_kwargs={"low": -1.0, "high": 1.0},
                               return_log_prob=True, spec=act_spec)
    critic = ValueOperator(MultiAgentMLP(obs_dim, 1, n, centralized=False, share_params=True, depth=2, num_cells=64,
                                         activation_class=nn.Tanh),
                           in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "state_value")])
    collector = Collector(env, actor, frames_per_batch=teams * 32, total_frames=frames // n)
    loss = ClipPPOLoss(actor, critic, clip_epsilon=0.2, entropy_bonus=False, normalize_advantage=False)
    keys = dict(reward=(GROUP, "reward"), done=(GROUP, "done"), terminated=(GROUP, "terminated"),
                value=(GROUP, "state_value"), advantage=(GROUP, "advantage"), value_target=(GROUP, "value_target"))
    loss.set_keys(action=(GROUP, "action"), **keys)
    gae = GAE(gamma=0.99, lmbda=0.95, value_network=critic, average_gae=False)
    gae.set_keys(**keys)
    optim = torch.optim.Adam(loss.parameters(), lr=3e-4)
    returns = []
    for data in collector:
        with torch.no_grad():
            gae(data)
        flat = data.reshape(-1)
        for _ in range(2):
            for idx in torch.randperm(flat.shape[0]).split(max(1, flat.shape[0] // 2)):
                out = loss(flat[idx])
                total = out["loss_objective"] + out["loss_critic"]
                optim.zero_grad()
                total.backward()
                optim.step()
        collector.update_policy_weights_()
        returns.append(float(data.get(("next", GROUP, "reward")).mean()))
    collector.shutdown()
    env.close()
    return returns


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--frames", type=int, default=50_000, help="agent steps (followers x env steps)")
    print(main(p.parse_args().frames))
