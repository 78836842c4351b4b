"""The formation env as a BenchMARL task, and one BenchMARL MAPPO run on it.

BenchMARL 1.5.2 pins ``torchrl < 0.12`` (0.11.1, tensordict 0.11.0), so it cannot share the project
venv (torchrl 0.14.1); it runs in its own venv with the project on ``PYTHONPATH`` (the egg-info
there carries the controller entry points), see README.md::

    python3 -m venv /tmp/benchmarl-venv
    /tmp/benchmarl-venv/bin/pip install torch==2.13.0 "torchvision==0.28.0" benchmarl
    PYTHONPATH=. /tmp/benchmarl-venv/bin/python docs/results/marl/benchmarl_task.py --frames 60000 \\
        --out runs/marl/benchmarl

The task wraps :class:`nmr_env.torchrl_env.FormationTorchRLEnv` (residual on the paper expert, the
env section of ``configs/marl/mappo.yaml``, paper scenario): the group ``follower`` observes
``("follower", "observation")``, MAPPO's critic gets the global ``"state"``, the episode metrics are
its info. Frames are BenchMARL's (team steps: one step of a team of 4 followers).
"""

from __future__ import annotations

import argparse
import copy
import math
from pathlib import Path

import yaml
from benchmarl.algorithms import MappoConfig
from benchmarl.environments.common import Task, TaskClass
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.models.mlp import MlpConfig
from torchrl.data import Composite

from nmr_env.torchrl_env import GROUP, FormationTorchRLEnv

ROOT = Path(__file__).resolve().parents[3]


class FormationClass(TaskClass):
    """BenchMARL's view of the TorchRL env (specs split into observation, state and info)."""

    def get_env_fun(self, num_envs, continuous_actions, seed, device):
        config = copy.deepcopy(self.config)

        def make():
            env = FormationTorchRLEnv(num_envs, **config)
            if seed is not None:
                env.set_seed(seed)
            return env

        return make

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_render(self, env) -> bool:
        return False

    def max_steps(self, env) -> int:
        vec = env.vector_env  # agent steps of an episode (its last control period may be partial)
        return math.ceil(vec.scenario.n_steps / vec.config.decimation)

    def group_map(self, env):
        return {GROUP: [f"follower_{i}" for i in range(1, env.n_agents + 1)]}

    def observation_spec(self, env) -> Composite:
        spec = env.full_observation_spec_unbatched.clone()
        return Composite({GROUP: Composite({"observation": spec[GROUP, "observation"]}, shape=spec[GROUP].shape)})

    def state_spec(self, env) -> Composite:
        return Composite({"state": env.full_observation_spec_unbatched["state"].clone()})

    def info_spec(self, env) -> Composite:
        spec = env.full_observation_spec_unbatched.clone()
        return Composite({GROUP: Composite({"episode_metrics": spec[GROUP, "episode_metrics"]},
                                           shape=spec[GROUP].shape)})

    def action_spec(self, env) -> Composite:
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env):
        return None

    @staticmethod
    def env_name() -> str:
        return "nmr_formation"


class FormationTask(Task):
    """The formation tasks (one: the paper scenario with the residual interface)."""

    PAPER_RESIDUAL = None

    @staticmethod
    def associated_class():
        return FormationClass


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=60_000, help="BenchMARL frames (team steps)")
    ap.add_argument("--out", default="runs/marl/benchmarl")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    # the env section only: training.marl itself needs torchrl 0.14
    section = yaml.safe_load((ROOT / "configs" / "marl" / "mappo.yaml").read_text())["env"]
    env = {k: tuple(v) if isinstance(v, list) else v for k, v in section.items()}
    task = FormationTask.PAPER_RESIDUAL.get_task(config=env)
    exp = ExperimentConfig.get_from_yaml()
    exp.max_n_frames = a.frames
    exp.on_policy_collected_frames_per_batch = 6000
    exp.on_policy_n_envs_per_worker = 6
    exp.evaluation = True
    exp.evaluation_interval = a.frames // 2 // 6000 * 6000 or 6000
    exp.evaluation_episodes = 2
    exp.render = False
    exp.loggers = ["csv"]
    exp.save_folder = str(Path(a.out).resolve())
    exp.checkpoint_at_end = True
    Path(a.out).mkdir(parents=True, exist_ok=True)
    algo = MappoConfig.get_from_yaml()
    model = MlpConfig.get_from_yaml()
    Experiment(task=task, algorithm_config=algo, model_config=model, critic_model_config=model, seed=a.seed,
               config=exp).run()


if __name__ == "__main__":
    main()
