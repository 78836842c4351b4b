"""PPO residual training: one policy shared by every follower, on top of the expert.

``python -m training.train --config configs/ppo_residual.yaml [--total-timesteps N] [--seed S] [--out DIR]
[--resume CKPT] [--force] [--no-progress-bar]``

The command line of :func:`training.sb3.run.train` (the run, its files and its checks are
described there); the names of the SB3 stack that scripts import from here stay importable.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from .cli import run_arguments
from .config import load_config
from .sb3.callbacks import EpisodeMetricsCallback, FixedSeedEvalCallback
from .sb3.envs import make_vec_env, wrap
from .sb3.model import build_model, check_device, load_ppo, model_for, save_run
from .sb3.run import train

__all__ = ["EpisodeMetricsCallback", "FixedSeedEvalCallback", "build_model", "check_device", "load_ppo",
           "main", "make_vec_env", "model_for", "run_arguments", "save_run", "train", "wrap"]


def main(argv: Sequence[str] | None = None) -> Path:
    a = run_arguments(__doc__.split("\n")[0], "YAML run config (see python -m training.config)").parse_args(argv)
    cfg = load_config(a.config, total_timesteps=a.total_timesteps, seed=a.seed)
    if a.no_progress_bar:
        cfg = replace(cfg, progress_bar=False)
    return train(cfg, a.out or Path("runs") / cfg.name, a.resume, force=a.force)


if __name__ == "__main__":
    main()
