"""The SB3 model of a run: built from the config, saved atomically, loaded without unpickling.

:func:`build_model` makes the PPO of a config, :func:`save_run` writes a model with its
statistics and config, :func:`load_ppo` reads a ``model.zip`` back rebuilding everything SB3
pickles from the config (nothing is unpickled), :func:`load_model` loads a whole run directory
for evaluation and :func:`sb3_act` turns a model into a deterministic action function.
"""

from __future__ import annotations

import io
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from nmr_env.formation_v0 import parallel_env

from ..config import ConfigError, TrainConfig, env_kwargs, load_config, save_config
from ..rollout.episodes import Act
from ..runs import (
    CONFIG_FILE,
    MODEL_FILE,
    MONITOR_FILE,
    STATS_FILE,
    NormStats,
    pickled_entries,
    read_model_data,
    read_stats_of,
    stats_path_of,
    write_atomic,
)
from .envs import wrap
from .policies import ACTIVATIONS, ResidualActorCriticPolicy

__all__ = ["MIN_BATCH", "build_model", "check_device", "load_model", "load_ppo", "model_for", "resume_stats",
           "save_model", "save_run", "sb3_act"]

def build_model(cfg: TrainConfig, venv: VecNormalize) -> PPO:
    pc = cfg.ppo
    slots = venv.num_envs
    return PPO(
        ResidualActorCriticPolicy,
        venv,
        learning_rate=_learning_rate(cfg),
        n_steps=pc.n_steps,
        batch_size=min(pc.batch_size, pc.n_steps * slots),
        n_epochs=pc.n_epochs,
        gamma=pc.gamma,
        gae_lambda=pc.gae_lambda,
        clip_range=pc.clip_range,
        ent_coef=pc.ent_coef,
        vf_coef=pc.vf_coef,
        max_grad_norm=pc.max_grad_norm,
        target_kl=pc.target_kl,
        policy_kwargs=_policy_kwargs(cfg),
        seed=cfg.seed,
        device=cfg.device,
        verbose=0,
    )


def _learning_rate(cfg: TrainConfig) -> float | Callable[[float], float]:
    if cfg.ppo.lr_schedule == "linear":
        return partial(_linear, cfg.ppo.learning_rate)
    return cfg.ppo.learning_rate


def _policy_kwargs(cfg: TrainConfig) -> dict[str, Any]:
    arch = list(cfg.ppo.net_arch)
    return {
        "net_arch": {"pi": arch, "vf": arch},
        "activation_fn": ACTIVATIONS[cfg.ppo.activation],
        "log_std_init": cfg.ppo.log_std_init,
        "zero_init_residual": cfg.ppo.zero_init_residual,
        "trigger_log_std_init": cfg.ppo.trigger_log_std_init,
    }


def _linear(initial: float, progress_remaining: float) -> float:
    """SB3 schedule: ``progress_remaining`` goes from 1 to 0 over the run."""
    return initial * progress_remaining


def save_model(model: PPO, path: Path) -> None:
    """``model.save`` into memory, then one atomic write."""
    buf = io.BytesIO()
    model.save(buf)
    write_atomic(path, buf.getvalue())


def save_run(model: PPO, cfg: TrainConfig, out: Path) -> None:
    """Model, normalisation statistics and config together in one directory.

    The statistics go first, so a directory whose ``model.zip`` exists has them too.
    """
    out.mkdir(parents=True, exist_ok=True)
    vecnorm = model.get_vec_normalize_env()
    if vecnorm is not None:
        NormStats.of(vecnorm).save(out / STATS_FILE)
    save_model(model, out / MODEL_FILE)
    save_config(cfg, out / CONFIG_FILE)


# What SB3 stores with cloudpickle in a PPO model.zip, rebuilt from the config instead.
def _rebuilt_entries(cfg: TrainConfig, observation_space: Any, action_space: Any) -> dict[str, Any]:
    return {
        "policy_class": ResidualActorCriticPolicy,
        "policy_kwargs": _policy_kwargs(cfg),
        "observation_space": observation_space,
        "action_space": action_space,
        "learning_rate": _learning_rate(cfg),
        "lr_schedule": None,  # _setup_model rebuilds it from learning_rate
        "clip_range": cfg.ppo.clip_range,
        # Rollout state and episode buffers: SB3 starts them afresh when they are None.
        "_last_obs": None,
        "_last_episode_starts": None,
        "_last_original_obs": None,
        "ep_info_buffer": None,
        "ep_success_buffer": None,
        "rollout_buffer_class": None,
    }


def load_ppo(path: str | Path, cfg: TrainConfig, observation_space: Any, action_space: Any,
             env: VecNormalize | None = None, device: str = "cpu") -> PPO:
    """A PPO ``model.zip`` of ``cfg``'s policy, loaded without unpickling anything.

    SB3 stores the policy class, the spaces, the schedules and the rollout buffers with
    cloudpickle, which runs code on loading; each is rebuilt here from ``cfg`` and the given
    spaces instead (SB3's ``custom_objects``), and SB3 reads the weights with
    ``torch.load(weights_only=True)``. An archive with any other pickled entry is refused, a
    truncated one names its cause (:func:`training.runs.read_model_data`).
    """
    path = Path(path)
    data = read_model_data(path)
    rebuilt = _rebuilt_entries(cfg, observation_space, action_space)
    unknown = sorted(pickled_entries(data) - set(rebuilt))
    if unknown:
        raise ValueError(f"{path}: holds pickled entries {unknown} that this loader does not rebuild; "
                         "refusing to unpickle them (a model file can run code)")
    _check_recorded(path, data, cfg, observation_space, action_space)
    try:
        return PPO.load(path, env=env, device=device, custom_objects=rebuilt)
    except RuntimeError as e:  # set_parameters: weights of other shapes than the config's policy
        raise ValueError(f"{path}: its weights do not fit the config's policy "
                         f"(ppo.net_arch = {list(cfg.ppo.net_arch)}): {e}") from None


def _check_recorded(path: Path, data: dict[str, Any], cfg: TrainConfig, observation_space: Any,
                    action_space: Any) -> None:
    """Compare the plain-text description SB3 keeps beside each pickled entry with what the
    config rebuilds, so a model and a config that do not belong together fail by name."""
    problems = []
    for key, space in (("observation_space", observation_space), ("action_space", action_space)):
        shape = data.get(key, {}).get("_shape") if isinstance(data.get(key), dict) else None
        if shape is not None and tuple(shape) != tuple(space.shape):
            problems.append(f"{key} of shape {tuple(shape)}, the config's env has {tuple(space.shape)}")
    saved = data.get("policy_kwargs") if isinstance(data.get("policy_kwargs"), dict) else {}
    want = _policy_kwargs(cfg)
    if "net_arch" in saved and saved["net_arch"] != want["net_arch"]:
        problems.append(f"net_arch {saved['net_arch']}, the config has ppo.net_arch = {list(cfg.ppo.net_arch)}")
    if "activation_fn" in saved and saved["activation_fn"] != str(want["activation_fn"]):
        problems.append(f"activation_fn {saved['activation_fn']}, the config has "
                        f"ppo.activation = {cfg.ppo.activation!r}")
    if problems:
        raise ValueError(f"{path} does not match its config: " + "; ".join(problems))


def check_device(device: str) -> None:
    """Raise ConfigError unless torch can use ``device`` here (SB3 would silently fall back
    from a missing GPU to the CPU)."""
    kind, _, index = device.partition(":")
    if kind == "cuda":
        n = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if n == 0 or (index and int(index) >= n):
            have = f"cuda:0 .. cuda:{n - 1}" if n else "none"
            raise ConfigError(f"device = {device!r} is not available; CUDA devices here: {have} (use cpu)")
    elif kind == "mps" and not torch.backends.mps.is_available():
        raise ConfigError(f"device = {device!r} is not available here (use cpu)")


def resume_stats(cfg: TrainConfig, resume: Path) -> NormStats | None:
    """The statistics of checkpoint ``resume`` (needed when the config normalises), checked
    against the config's normalisation settings."""
    nc = cfg.normalize
    stats = read_stats_of(resume, required=nc.obs or nc.reward,
                          why="the config normalises (normalize.obs/normalize.reward), so the checkpoint's "
                              "statistics are needed")
    if stats is not None:
        stats.check_settings({"norm_obs": nc.obs, "norm_reward": nc.reward, "clip_obs": nc.clip_obs,
                              "clip_reward": nc.clip_reward}, str(stats_path_of(resume)))
    return stats


def model_for(base: VecEnv, cfg: TrainConfig, out: Path, resume: Path | None,
              stats: NormStats | None) -> tuple[VecNormalize, PPO]:
    """The wrapped env (monitor, normalisation) over ``base`` and the model: a new one, or the
    checkpoint ``resume`` with its statistics ``stats``, on fresh but reproducible episodes."""
    if resume is None:
        venv = wrap(base, cfg, out / MONITOR_FILE)
        return venv, build_model(cfg, venv)
    venv = wrap(base, cfg, out / f"monitor_resume_{int(time.time())}.csv")
    if stats is not None:
        stats.apply_to(venv)
    model = load_ppo(resume, cfg, venv.observation_space, venv.action_space, env=venv, device=cfg.device)
    venv.seed(cfg.seed + model.num_timesteps)
    return venv, model


def load_model(model_dir: str | Path) -> tuple[TrainConfig, PPO, VecNormalize | None]:
    """``(config, PPO model, VecNormalize or None)`` of a directory written by training.train.

    Nothing is unpickled (see :func:`load_ppo` and :mod:`training.runs`); the
    statistics must be there when the config normalises observations.
    """
    model_dir = Path(model_dir)
    if not (model_dir / MODEL_FILE).exists():
        raise FileNotFoundError(f"{model_dir}: no {MODEL_FILE} (train one with python -m training.train)")
    if not (model_dir / CONFIG_FILE).exists():
        raise FileNotFoundError(f"{model_dir}: no {CONFIG_FILE} beside {MODEL_FILE}")
    cfg = load_config(model_dir / CONFIG_FILE)
    env = parallel_env(**env_kwargs(cfg))
    agent = env.possible_agents[0]
    spaces = env.observation_space(agent), env.action_space(agent)
    env.close()
    model = load_ppo(model_dir / MODEL_FILE, cfg, *spaces, device="cpu")
    stats = read_stats_of(model_dir / MODEL_FILE, required=cfg.normalize.obs,
                          why="its config.yaml has normalize.obs: true, so the policy expects normalised "
                              "observations")
    if stats is None:
        return cfg, model, None
    stats.check_settings({"norm_obs": cfg.normalize.obs, "clip_obs": cfg.normalize.clip_obs},
                         str(model_dir / CONFIG_FILE))
    if stats.obs_mean.shape != spaces[0].shape:
        raise ValueError(f"{model_dir}: statistics of {stats.obs_mean.shape[0]} observation entries, the "
                         f"config's env observes {spaces[0].shape[0]}")
    return cfg, model, stats.vecnormalize()


MIN_BATCH = 64
"""Rows of the smallest batch an SB3 policy is queried with (:func:`sb3_act` pads to it)."""


def sb3_act(model: PPO, vecnorm: VecNormalize | None = None) -> Act:
    """Deterministic actions of an SB3 model, observations normalised with its saved statistics.

    A batch of fewer than :data:`MIN_BATCH` rows is padded to it: torch's CPU matrix product rounds
    a row differently in batches of under 16 rows than in larger ones (measured with torch 2.13),
    and a trigger threshold turns a last-bit change of a command into a different event sequence,
    so without the padding an evaluation's numbers would depend on how many seeds run in lockstep
    (one deterministic episode of the earlier shipped residual gave 9127, 9078 and 9109 events).
    """

    def act(obs: np.ndarray) -> np.ndarray:
        if vecnorm is not None:
            obs = vecnorm.normalize_obs(obs)
        m = obs.shape[0]
        if m < MIN_BATCH:
            obs = np.concatenate([obs, np.zeros((MIN_BATCH - m, *obs.shape[1:]), dtype=obs.dtype)])
        return model.predict(obs, deterministic=True)[0][:m]

    return act
