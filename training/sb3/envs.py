"""The SB3 env of a run: ``n_envs`` env copies as one ``VecEnv``, then monitor and normalisation.

``n_envs`` copies of the PettingZoo env (of a new procedural world at every reset for a copy with a
world: ``world``, or its ``train_scenarios`` entry's)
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

from ..config import TrainConfig, env_kwargs, world_of
from ..worlds import procedural_env
from .batched_adapter import BatchedVecEnv
from .vec_adapter import PettingZooVecEnv

__all__ = ["make_vec_env", "wrap"]

def make_vec_env(cfg: TrainConfig, n_envs: int | None = None) -> PettingZooVecEnv | BatchedVecEnv:
    """``n_envs`` env copies (copy c uses ``train_scenarios[c % len]``) as one SB3 VecEnv.

    A copy with a world (:func:`training.config.world_of`: its entry's, else the top-level
    ``world``) draws a procedural world at each reset (:class:`training.worlds.ProceduralFormationEnv`),
    the others run their fixed world; with ``cfg.batched`` the copies of each scenario are the
    teams of one batched vector env.
    """
    n = cfg.n_envs if n_envs is None else n_envs
    if not cfg.batched:
        return PettingZooVecEnv([_copy(cfg, c) for c in range(n)])
    k = len(cfg.train_scenarios)
    teams = [len(range(s, n, k)) for s in range(min(k, n))]
    return BatchedVecEnv([FormationVectorEnv(B, **env_kwargs(cfg, copy=s)) for s, B in enumerate(teams)])


def _copy(cfg: TrainConfig, c: int) -> partial:
    """The thunk of env copy ``c``: a procedural env of its world, or the fixed env."""
    world = world_of(cfg, c)
    kwargs = env_kwargs(cfg, copy=c)
    return partial(parallel_env, **kwargs) if world is None else partial(procedural_env, world, **kwargs)


def wrap(venv: VecEnv, cfg: TrainConfig, monitor_file: Path | None) -> VecNormalize:
    """``venv`` (the env copies, or a variant's wrapper of them) under ``VecMonitor`` (writing
    ``monitor_file``) and ``VecNormalize`` with the config's settings."""
    venv = VecMonitor(venv, str(monitor_file) if monitor_file else None)
    nc = cfg.normalize
    return VecNormalize(venv, norm_obs=nc.obs, norm_reward=nc.reward, clip_obs=nc.clip_obs,
                        clip_reward=nc.clip_reward, gamma=cfg.ppo.gamma)
