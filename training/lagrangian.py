"""PPO-Lagrangian: SB3 PPO on the penalised reward ``r - lambda c``, ``lambda`` learnt by dual ascent
on the measured episode cost.

``python -m training.lagrangian --config configs/lagrangian/ppo_lagrangian.yaml [--total-timesteps N]
[--seed S] [--out DIR] [--resume CKPT] [--force] [--no-progress-bar]``

The command line of :func:`training.sb3.lagrangian.train` (the constrained problem, the dual
ascent and the run's files are described there); its names stay importable from here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from .cli import run_arguments
from .sb3.lagrangian import (
    CONFIG_FILE,
    CSV_FIELDS,
    CSV_FILE,
    DUAL_UPDATES,
    STATE_FILE,
    CostPenaltyVecEnv,
    Dual,
    DualAscentCallback,
    DualState,
    LagrangianConfig,
    LagrangianHooks,
    LagrangianRunConfig,
    dual_ascent,
    initial_dual,
    keep_history,
    load_lagrangian_config,
    multiplier_path_of,
    normalised_error,
    pid_update,
    read_dual_of,
    read_history,
    save_lagrangian_config,
    train,
)

__all__ = ["CONFIG_FILE", "CSV_FIELDS", "CSV_FILE", "DUAL_UPDATES", "STATE_FILE", "CostPenaltyVecEnv", "Dual",
           "DualAscentCallback", "DualState", "LagrangianConfig", "LagrangianHooks", "LagrangianRunConfig",
           "dual_ascent", "initial_dual", "keep_history", "load_lagrangian_config", "main", "multiplier_path_of",
           "normalised_error", "pid_update", "read_dual_of", "read_history", "save_lagrangian_config", "train"]


def main(argv: Sequence[str] | None = None) -> Path:
    a = run_arguments(__doc__.split("\n")[0],
                      "YAML run config: TrainConfig keys and a 'lagrangian' section").parse_args(argv)
    cfg = load_lagrangian_config(a.config, total_timesteps=a.total_timesteps, seed=a.seed)
    if a.no_progress_bar:
        cfg = replace(cfg, train=replace(cfg.train, progress_bar=False))
    return train(cfg, a.out or Path("runs") / cfg.train.name, a.resume, force=a.force)


if __name__ == "__main__":
    main()
