"""The SB3 env of a run: ``n_envs`` env copies as one ``VecEnv``, then monitor and normalisation.

``n_envs`` copies of the PettingZoo env (of a new procedural world at every reset with ``world``)
-> :class:`~training.sb3.vec_adapter.PettingZooVecEnv` (one slot per follower), or the copies of each
training scenario as the teams of one batched vector env (``batched``,
:class:`~training.sb3.batched_adapter.BatchedVecEnv`) -> ``VecMonitor`` (episode returns for the
training curves) -> ``VecNormalize``.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path

from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize

from nmr_env.formation_v0 import parallel_env
from nmr_env.vector_env import FormationVectorEnv

from ..config import TrainConfig, env_kwargs
from ..worlds import procedural_env
from .batched_adapter import BatchedVecEnv
from .vec_adapter import PettingZooVecEnv

__all__ = ["make_vec_env", "wrap"]

def make_vec_env(cfg: TrainConfig, n_envs: int | None = None) -> PettingZooVecEnv | BatchedVecEnv:
    """``n_envs`` env copies (copy c uses ``train_scenarios[c % len]``) as one SB3 VecEnv.

    With ``cfg.world`` every copy draws a procedural world at each reset
    (:class:`training.worlds.ProceduralFormationEnv`); with ``cfg.batched`` the copies of each
    scenario are the teams of one batched vector env.
    """
    n = cfg.n_envs if n_envs is None else n_envs
    if cfg.world is not None:
        return PettingZooVecEnv([partial(procedural_env, cfg.world, **env_kwargs(cfg, copy=c)) for c in range(n)])
    if not cfg.batched:
        return PettingZooVecEnv([partial(parallel_env, **env_kwargs(cfg, copy=c)) for c in range(n)])
    k = len(cfg.train_scenarios)
    teams = [len(range(s, n, k)) for s in range(min(k, n))]
    return BatchedVecEnv([FormationVectorEnv(B, **env_kwargs(cfg, copy=s)) for s, B in enumerate(teams)])


def wrap(venv: VecEnv, cfg: TrainConfig, monitor_file: Path | None) -> VecNormalize:
    """``venv`` (the env copies, or a variant's wrapper of them) under ``VecMonitor`` (writing
    ``monitor_file``) and ``VecNormalize`` with the config's settings."""
    venv = VecMonitor(venv, str(monitor_file) if monitor_file else None)
    nc = cfg.normalize
    return VecNormalize(venv, norm_obs=nc.obs, norm_reward=nc.reward, clip_obs=nc.clip_obs,
                        clip_reward=nc.clip_reward, gamma=cfg.ppo.gamma)
