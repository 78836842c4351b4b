"""``python -m training.marl``: the command line of a MAPPO or IPPO run (:mod:`training.marl`)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from ..cli import config_arg
from ..config import describe
from .checkpoint import MODEL_FILE
from .config import ALGOS, MARLConfig, load_marl_config
from .train import train


def main(argv: Sequence[str] | None = None) -> dict | None:
    p = argparse.ArgumentParser(description="MAPPO and IPPO on TorchRL: residual policies shared by every "
                                            "follower, on top of the expert.")
    p.add_argument("--algo", choices=ALGOS, default=None, help="override the config's algo")
    p.add_argument("--config", default=None, type=config_arg,
                   help="YAML MARLConfig: a path, or a shipped config's name (marl/mappo, marl/ippo)")
    p.add_argument("--total-timesteps", type=int, default=None, help="override the budget (agent steps)")
    p.add_argument("--name", default=None, help="override the run name")
    p.add_argument("--out", default=None, help="run directory (default runs/<name>)")
    p.add_argument("--resume", default=None, help="continue this checkpoint file")
    p.add_argument("--force", action="store_true", help="replace a finished run in --out")
    p.add_argument("--no-progress-bar", action="store_true", help="no tqdm bar (logs and CI)")
    p.add_argument("--describe", action="store_true", help="print every config field and exit")
    a = p.parse_args(argv)
    if a.describe:
        print("\n".join(describe(MARLConfig)))
        return None
    if a.config is None:
        p.error("--config is required (e.g. configs/marl/mappo.yaml)")
    cfg = load_marl_config(a.config, algo=a.algo, total_timesteps=a.total_timesteps, name=a.name,
                           progress_bar=False if a.no_progress_bar else None)
    if a.algo is not None and a.name is None and cfg.name is not None and cfg.name in ALGOS and cfg.name != a.algo:
        cfg = replace(cfg, name=a.algo)  # --algo ippo on the MAPPO config names the run ippo, not mappo
    out = Path(a.out) if a.out else Path("runs") / cfg.run_name
    info = train(cfg, out, resume=a.resume, force=a.force)
    print(f"{cfg.run_name}: {info['agent_steps']:,} agent steps in {info['wall_s']:.0f} s "
          f"({info['agent_steps_per_s']:,.0f}/s) -> {out / MODEL_FILE}")
    return info


if __name__ == "__main__":
    main()
