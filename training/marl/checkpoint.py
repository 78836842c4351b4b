"""MARL checkpoints: tensors and plain values only, written atomically, read with ``weights_only``."""

from __future__ import annotations

import io
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from nmr_env.formation_v0 import parallel_env

from ..config import check_resume_config, env_kwargs, from_dict, to_dict
from ..runs import write_atomic
from .agent import MARLAgent, ReturnScaler
from .config import MARLConfig

__all__ = ["CHECKPOINT_FORMAT", "MODEL_FILE", "check_compatible", "checkpoint_name", "load_agent",
           "read_checkpoint", "save_checkpoint"]

CHECKPOINT_FORMAT = "nmr_formation.marl/1"
MODEL_FILE = "model.pt"
"""The final checkpoint of a MARL run, in its directory (the others are ``checkpoints/ckpt_<N>.pt``)."""


def checkpoint_name(frames: int) -> str:
    """The file of the checkpoint at ``frames`` agent steps, in the run's ``checkpoints/``."""
    return f"ckpt_{frames}.pt"


def save_checkpoint(path: Path, cfg: MARLConfig, agent: MARLAgent, optim: torch.optim.Optimizer,
                    scaler: ReturnScaler, frames: int, iteration: int, wall_s: float) -> None:
    """Everything a resume needs, as tensors and plain values (written atomically)."""
    buf = io.BytesIO()
    torch.save({"format": CHECKPOINT_FORMAT, "config": to_dict(cfg), "frames": int(frames),
                "iteration": int(iteration), "wall_s": float(wall_s), "model": agent.state_dict(),
                "optimizer": optim.state_dict(), "return_scaler": scaler.state_dict(),
                "torch_rng": torch.get_rng_state()}, buf)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, buf.getvalue())


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """A checkpoint's contents (``weights_only``: no code runs), its format checked."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such checkpoint (a model.pt or checkpoints/ckpt_<N>.pt of a run)")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several types for a truncated or foreign file
        raise ValueError(f"{path}: not a readable checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        found = ckpt.get("format") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise ValueError(f"{path}: format {found!r}, expected {CHECKPOINT_FORMAT!r} (written by training.marl)")
    return ckpt


def _dims(cfg: MARLConfig) -> tuple[int, int, int]:
    """``(n, obs_dim, state_dim, act_dim)`` of the config's env, from its spaces (no engine is
    compiled)."""
    env = parallel_env(**env_kwargs(cfg))
    agent = env.possible_agents[0]
    dims = (len(env.possible_agents), env.observation_space(agent).shape[0], env.state_space.shape[0],
            env.action_space(agent).shape[0])
    env.close()
    return dims


def load_agent(path: str | Path) -> tuple[MARLConfig, MARLAgent, dict[str, Any]]:
    """``(config, agent in eval mode, checkpoint)`` of a checkpoint file or a run directory."""
    path = Path(path)
    ckpt = read_checkpoint(path / MODEL_FILE if path.is_dir() else path)
    cfg = from_dict(MARLConfig, ckpt["config"])
    n, obs_dim, state_dim, act_dim = _dims(cfg)
    agent = MARLAgent(cfg.algo, n, obs_dim, state_dim, cfg.ppo, cfg.normalize, act_dim)
    agent.load_state_dict(ckpt["model"])
    return cfg, agent.eval(), ckpt


def check_compatible(cfg: MARLConfig, saved: Mapping[str, Any], path: Path) -> None:
    """Refuse to resume the checkpoint at ``path`` (config ``saved``) with a config that differs in
    more than :data:`training.config.RESUMABLE_KEYS` (:func:`training.config.check_resume_config`)."""
    # through the dataclass, so a checkpoint saved before a field was added reads as its default
    check_resume_config(to_dict(cfg), to_dict(from_dict(MARLConfig, dict(saved))), str(path))
