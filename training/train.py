"""PPO residual training: one policy shared by every follower, on top of the expert.

``python -m training.train --config configs/ppo_residual.yaml [--total-timesteps N] [--out DIR] [--resume CKPT]
[--force]``

Pipeline: ``n_envs`` copies of the PettingZoo env (of a new procedural world at every reset with
``world``) -> :class:`training.vec_adapter.PettingZooVecEnv`
(one slot per follower) -> ``VecMonitor`` (episode returns for the training curves) ->
``VecNormalize`` -> SB3 ``PPO`` with :class:`training.policies.ResidualActorCriticPolicy`.

The output directory holds everything needed to reload and evaluate the policy:
``model.zip``, ``vecnormalize.npz`` (the observation statistics, data only), ``config.yaml``,
``train_info.json`` (budget, wall time, agent-steps/s, versions), ``monitor.csv``,
``logs/`` (``progress.csv`` and TensorBoard events), ``evaluations.csv`` (periodic
fixed-seed evaluation), ``best/`` (best model by evaluation return, its score in ``best.json``)
and ``checkpoints/`` (see :mod:`training.run_files`).

Everything is validated before anything is written, and a directory holding a finished run
(``model.zip`` or ``train_info.json``) is only overwritten with ``--force``. ``--resume CKPT``
continues a checkpoint, normally into the directory of the run that wrote it: the best score,
the evaluation schedule and ``evaluations.csv`` carry on where the checkpoint left them.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import platform
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

from nmr_env.env import FormationEnv
from nmr_env.formation_v0 import parallel_env
from nmr_env.vector_env import FormationVectorEnv

from .batched_adapter import BatchedVecEnv
from .config import ConfigError, TrainConfig, env_kwargs, load_config, save_config
from .policies import ACTIVATIONS, ResidualActorCriticPolicy
from .run_files import (
    BEST_FILE,
    FINISHED_FILES,
    MODEL_FILE,
    STATS_FILE,
    NormStats,
    pickled_entries,
    read_model_data,
    read_stats_of,
    stats_path_of,
    write_atomic,
)
from .vec_adapter import PettingZooVecEnv
from .worlds import procedural_env

if TYPE_CHECKING:
    from .evaluate import EpisodeRecording

__all__ = ["EpisodeMetricsCallback", "FixedSeedEvalCallback", "check_device", "load_ppo", "make_vec_env",
           "model_for", "run_arguments", "train"]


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


def wrap(venv: PettingZooVecEnv | BatchedVecEnv, cfg: TrainConfig, monitor_file: Path | None) -> VecNormalize:
    venv = VecMonitor(venv, str(monitor_file) if monitor_file else None)
    nc = cfg.normalize
    return VecNormalize(venv, norm_obs=nc.obs, norm_reward=nc.reward, clip_obs=nc.clip_obs,
                        clip_reward=nc.clip_reward, gamma=cfg.ppo.gamma)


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


# ---------------------------------------------------------------------------
# callbacks
# ---------------------------------------------------------------------------


class EpisodeMetricsCallback(BaseCallback):
    """Log SPEC section 6 metrics of finished training episodes and the episode sum of each named
    reward term (``reward/<term>``, as mujoco_playground does), means over the rollout."""

    KEYS = ("rms_zd", "rms_zphi", "violations")

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            m = info.get("episode_metrics")
            if m is not None:
                for k in self.KEYS:
                    self.logger.record_mean(f"train/{k}", float(m[k]))
                self.logger.record_mean("train/events", float(m["n_v"] + m["n_omega"]))
            for term, value in info.get("reward_terms", {}).items():
                self.logger.record_mean(f"reward/{term}", float(value))
        return True


class FixedSeedEvalCallback(BaseCallback):
    """``EvalCallback`` for the multi-agent env: deterministic episodes on fixed seeds.

    An evaluation runs the policy (observations normalised with the current training
    statistics) at the start of a new run and then at the first step at or past each multiple
    of ``freq`` agent steps; once at the start the callback also runs the zero action on the
    same seeds (``expert_*``: the expert alone, or zero torque when training from scratch). It
    logs ``eval/*`` to TensorBoard, appends a row to ``evaluations.csv`` and keeps the best
    model by mean return in ``best/`` (that evaluation in ``best/best.json``). Every
    ``eval.video_every``-th evaluation (counted over the rows of ``evaluations.csv``) also logs
    the first seed's episode as ``eval/video`` (:meth:`log_video`).

    ``resumed`` at step N, it continues the history in ``out``: rows past N (evaluations of a
    continuation that was abandoned) leave ``evaluations.csv``, the best score is that of
    ``best/`` (so a worse model never replaces it), and the next evaluation is the one due after
    the last row kept, at once if that one is already due.
    """

    FIELDS = ("timesteps", "return", "rms_zd", "rms_zphi", "events", "violations")

    def __init__(self, cfg: TrainConfig, out: Path, resumed: bool = False):
        super().__init__()
        self.cfg = cfg
        self.out = out
        self.resumed = resumed
        self.seeds = list(range(cfg.eval.first_seed, cfg.eval.first_seed + cfg.eval.n_seeds))
        self.kwargs = env_kwargs(cfg, cfg.eval.scenario)
        self.best = -np.inf
        self.next_eval = 0
        self.last_eval: int | None = None
        self.n_evals = 0
        self.expert: dict[str, float] = {}

    @property
    def header(self) -> list[str]:
        return [*self.FIELDS, *(f"expert_{k}" for k in self.FIELDS[1:])]

    def _summary(self, act, record: EpisodeRecording | None = None) -> dict[str, float]:
        from .evaluate import run_episodes

        teams = [t for t, _, _ in run_episodes(self.kwargs, act, self.seeds, record=record)]
        return {k: float(np.mean([t[k] for t in teams])) for k in self.FIELDS[1:]}

    def _due_after(self, timesteps: int) -> int:
        return (timesteps // self.cfg.eval.freq + 1) * self.cfg.eval.freq

    def _init_callback(self) -> None:
        self.expert = self._summary(None)
        start = self.model.num_timesteps
        path = self.out / "evaluations.csv"
        rows = _read_evaluations(path, self.header) if self.resumed else []
        kept = [r for r in rows if int(r[0]) <= start]
        write_atomic(path, _csv_lines([self.header, *kept]))
        if self.resumed:
            _recover_best(self.out)
            self.best = _best_score(self.out / "best", rows)
        self.last_eval = int(kept[-1][0]) if kept else None
        self.n_evals = len(kept)
        self.next_eval = start if self.last_eval is None else self._due_after(self.last_eval)
        if self.next_eval <= start:
            # The starting point of the curves (the expert itself for a zero-initialised residual),
            # or an evaluation the checkpoint was due but a killed run did not write.
            self.evaluate()

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next_eval:
            self.evaluate()
        return True

    def evaluate(self) -> dict[str, float]:
        from .evaluate import EpisodeRecording, sb3_act

        steps = int(self.model.num_timesteps)
        vecnorm = self.model.get_vec_normalize_env()
        self.n_evals += 1
        every = self.cfg.eval.video_every
        record = EpisodeRecording() if every and self.n_evals % every == 0 else None
        res = self._summary(sb3_act(self.model, vecnorm), record)
        if record is not None:
            self.log_video(record, steps)
        for k, v in res.items():
            self.logger.record(f"eval/{k}", v)
            self.logger.record(f"eval/expert_{k}", self.expert[k])
        with open(self.out / "evaluations.csv", "ab") as f:
            # One write of the whole row: a killed run leaves at most a partial last line.
            f.write(_csv_lines([[steps, *res.values(), *self.expert.values()]]))
        self.last_eval = steps
        self.next_eval = self._due_after(steps)
        if res["return"] > self.best:
            self.best = res["return"]
            _save_best(self.model, self.cfg, self.out, {"timesteps": steps, **res})
        tqdm_write(f"[eval @ {steps}] return {res['return']:.3f} "
                   f"(expert {self.expert['return']:.3f})  rms_zd {res['rms_zd']:.4f} "
                   f"(expert {self.expert['rms_zd']:.4f})  events {res['events']:.0f} "
                   f"(expert {self.expert['events']:.0f})  violations {res['violations']:.1f}")
        return res

    def log_video(self, record: EpisodeRecording, steps: int) -> None:
        """``eval/video`` at ``steps``: the recorded episode as an animated GIF image summary.

        SB3's ``logger.Video`` goes through torch's ``SummaryWriter.add_video``, which needs
        moviepy < 2 (it imports ``moviepy.editor``, gone in moviepy 2) and without it prints a
        warning and logs nothing. The summary here is the one ``add_video`` writes (a GIF in an
        image summary, under TensorBoard's Images tab), encoded by Pillow and handed to the
        run's TensorBoard writer directly, so it is written at once, not at the next dump.
        """
        from stable_baselines3.common.logger import TensorBoardOutputFormat
        from tensorboard.compat.proto.summary_pb2 import Summary

        from .evaluate import gif_bytes, video_frames

        writers = [f.writer for f in self.logger.output_formats if isinstance(f, TensorBoardOutputFormat)]
        if not writers:
            tqdm_write("eval.video_every is set but the logger writes no TensorBoard events; no video logged")
            return
        fps = FormationEnv.metadata["render_fps"]
        gif, (height, width) = gif_bytes(video_frames(record, fps, f"{self.cfg.name} @ {steps} steps"), fps)
        image = Summary.Image(height=height, width=width, colorspace=3, encoded_image_string=gif)
        summary = Summary(value=[Summary.Value(tag="eval/video", image=image)])
        for writer in writers:
            writer.file_writer.add_summary(summary, steps)
            writer.flush()


def _csv_lines(rows: Sequence[Sequence[Any]]) -> bytes:
    buf = io.StringIO()
    csv.writer(buf).writerows(rows)
    return buf.getvalue().encode()


def _read_evaluations(path: Path, header: list[str]) -> list[list[str]]:
    """The rows of an ``evaluations.csv`` as written (strings), without a killed run's partial last line."""
    if not path.exists():
        return []
    with open(path, newline="") as f:
        lines = list(csv.reader(f))
    if not lines:
        return []
    if lines[0] != header:
        raise ValueError(f"{path}: header {lines[0]} is not that of an evaluations file ({header})")
    rows = lines[1:]
    bad = [i for i, r in enumerate(rows) if not _complete_row(r, len(header))]
    if bad and bad != [len(rows) - 1]:
        raise ValueError(f"{path}: row {bad[0] + 2} is malformed: {rows[bad[0]]}")
    return [r for i, r in enumerate(rows) if i not in bad]


def _complete_row(row: list[str], n: int) -> bool:
    if len(row) != n or not row[0].isdigit():
        return False
    try:
        [float(x) for x in row[1:]]
    except ValueError:
        return False
    return True


def _best_score(best: Path, rows: list[list[str]]) -> float:
    """The return of the model in ``best/``: its ``best.json``, else (runs before best.json) the
    best row, since best/ was saved at each new maximum."""
    if (best / BEST_FILE).exists():
        return float(json.loads((best / BEST_FILE).read_text())["return"])
    if (best / MODEL_FILE).exists() and rows:
        return max(float(r[1]) for r in rows)
    return -np.inf


def _save_best(model: PPO, cfg: TrainConfig, out: Path, evaluation: dict[str, float]) -> None:
    """Replace ``best/`` as a whole: written beside it, then swapped in by two renames."""
    new, old, best = out / ".best.tmp", out / ".best.old", out / "best"
    shutil.rmtree(new, ignore_errors=True)
    save_run(model, cfg, new)
    write_atomic(new / BEST_FILE, json.dumps(evaluation, indent=1).encode())
    shutil.rmtree(old, ignore_errors=True)
    if best.exists():
        best.rename(old)
    new.rename(best)
    shutil.rmtree(old, ignore_errors=True)


def _recover_best(out: Path) -> None:
    """Finish a ``best/`` swap that a killed run left between its two renames."""
    new, old, best = out / ".best.tmp", out / ".best.old", out / "best"
    if not best.exists():
        if (new / BEST_FILE).exists():
            new.rename(best)
        elif old.exists():
            old.rename(best)
    shutil.rmtree(new, ignore_errors=True)
    shutil.rmtree(old, ignore_errors=True)


class RunCheckpointCallback(BaseCallback):
    """At the first step at or past each multiple of ``freq`` agent steps:
    ``rl_model_<N>_steps.zip`` and its statistics ``rl_model_vecnormalize_<N>_steps.npz``.

    Unlike SB3's ``CheckpointCallback`` the statistics are data only (no pickle), they are written
    before the model and each file atomically (a checkpoint whose model exists is complete), and
    the schedule counts agent steps, so a resumed run keeps it.
    """

    def __init__(self, freq: int, path: Path):
        super().__init__()
        self.freq = freq
        self.path = path
        self.next_save = freq

    def _init_callback(self) -> None:
        self.path.mkdir(parents=True, exist_ok=True)
        self.next_save = (self.model.num_timesteps // self.freq + 1) * self.freq

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next_save:
            model_path = self.path / f"rl_model_{self.num_timesteps}_steps.zip"
            vecnorm = self.model.get_vec_normalize_env()
            if vecnorm is not None:
                NormStats.of(vecnorm).save(stats_path_of(model_path))
            save_model(self.model, model_path)
            self.next_save = (self.num_timesteps // self.freq + 1) * self.freq
        return True


def tqdm_write(msg: str) -> None:
    """Print above an active progress bar instead of through it."""
    try:
        from tqdm import tqdm

        tqdm.write(msg)
    except ImportError:  # pragma: no cover - tqdm ships with the train extra
        print(msg, flush=True)


# ---------------------------------------------------------------------------
# save / load
# ---------------------------------------------------------------------------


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
    save_config(cfg, out / "config.yaml")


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
    truncated one names its cause (:func:`training.run_files.read_model_data`).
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


# ---------------------------------------------------------------------------
# training
# ---------------------------------------------------------------------------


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


# Everything a run writes into its directory; force clears exactly these, nothing else there.
_RUN_FILES = (MODEL_FILE, STATS_FILE, "vecnormalize.pkl", "train_info.json", "evaluations.csv", "monitor.csv",
              "best", "checkpoints", "logs", ".best.tmp", ".best.old")


def _check_out(out: Path, resume: Path | None, force: bool) -> None:
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"--out {out} is a file, not a directory")
    if force:
        return
    finished = [n for n in FINISHED_FILES if (out / n).exists()]
    if finished:
        raise FileExistsError(f"--out {out} holds a finished run ({', '.join(finished)}); choose another "
                              "--out, or pass --force (train(..., force=True)) to overwrite it")
    if resume is None:
        left = [n for n in ("best", "checkpoints", "evaluations.csv") if (out / n).exists()]
        if left:
            raise FileExistsError(f"--out {out} holds an unfinished run ({', '.join(left)}); continue it with "
                                  f"--resume {out / 'checkpoints'}/rl_model_<N>_steps.zip, or pass --force "
                                  "to start over")


def _clear_run(out: Path) -> None:
    for name in _RUN_FILES:
        p = out / name
        if p.is_dir():
            shutil.rmtree(p)
        else:
            p.unlink(missing_ok=True)
    for p in out.glob("monitor_resume_*.csv"):
        p.unlink()


def _resume_stats(cfg: TrainConfig, resume: Path) -> NormStats | None:
    nc = cfg.normalize
    stats = read_stats_of(resume, required=nc.obs or nc.reward,
                          why="the config normalises (normalize.obs/normalize.reward), so the checkpoint's "
                              "statistics are needed")
    if stats is not None:
        stats.check_settings({"norm_obs": nc.obs, "norm_reward": nc.reward, "clip_obs": nc.clip_obs,
                              "clip_reward": nc.clip_reward}, str(stats_path_of(resume)))
    return stats


def train(cfg: TrainConfig, out: str | Path, resume: str | Path | None = None, force: bool = False) -> Path:
    """Train (or resume from checkpoint ``resume``) and save the run under ``out``; returns ``out``.

    Nothing is written before everything is checked: the device, ``out`` (a finished run there
    is only overwritten with ``force``; a fresh run also refuses an unfinished run's files, which
    ``resume`` continues), the checkpoint and its statistics, and the env of every copy.
    """
    out = Path(out)
    check_device(cfg.device)
    resume = None if resume is None else Path(resume)
    _check_out(out, resume, force)
    if resume is not None and not resume.is_file():
        raise FileNotFoundError(f"--resume {resume}: the checkpoint does not exist")
    torch.set_num_threads(cfg.torch_threads)
    base = make_vec_env(cfg)  # builds every env copy, so the env's own checks run now
    stats = None
    try:
        if resume is not None:
            stats = _resume_stats(cfg, resume)
            load_ppo(resume, cfg, base.observation_space, base.action_space)  # fails here, not half-way
    except BaseException:
        base.close()
        raise

    if force and resume is None:
        _clear_run(out)
    out.mkdir(parents=True, exist_ok=True)
    save_config(cfg, out / "config.yaml")
    venv, model = model_for(base, cfg, out, resume, stats)
    start = model.num_timesteps
    model.set_logger(configure(str(out / "logs" / f"segment_{start}"), ["csv", "tensorboard"]))

    slots = venv.num_envs
    callbacks: list[BaseCallback] = [EpisodeMetricsCallback()]
    if cfg.checkpoint_freq:
        callbacks.append(RunCheckpointCallback(cfg.checkpoint_freq, out / "checkpoints"))
    evaluator = None
    if cfg.eval.freq:
        evaluator = FixedSeedEvalCallback(cfg, out, resumed=resume is not None)
        callbacks.append(evaluator)
    remaining = max(cfg.total_timesteps - start, 0)
    print(f"training {cfg.name}: {remaining} agent steps, {cfg.n_envs} env copies x "
          f"{base.n_agents} followers = {slots} slots, expert={cfg.env.get('base_controller', 'paper')!r}"
          f" -> {out}", flush=True)
    t0 = time.perf_counter()
    model.learn(remaining, callback=CallbackList(callbacks), progress_bar=cfg.progress_bar,
                reset_num_timesteps=resume is None)
    wall = time.perf_counter() - t0
    if evaluator is not None and evaluator.last_eval != model.num_timesteps:
        evaluator.evaluate()
    save_run(model, cfg, out)
    info: dict[str, Any] = {
        "name": cfg.name,
        "timesteps": int(model.num_timesteps),
        "trained_this_run": int(model.num_timesteps - start),
        "wall_s": wall,
        "agent_steps_per_s": (model.num_timesteps - start) / max(wall, 1e-9),
        "slots": slots,
        "resumed_from": str(resume) if resume else None,
        "versions": _versions(),
    }
    write_atomic(out / "train_info.json", json.dumps(info, indent=1).encode())
    print(f"done: {info['trained_this_run']} agent steps in {wall:.0f} s "
          f"({info['agent_steps_per_s']:.0f} agent-steps/s) -> {out}", flush=True)
    venv.close()
    return out


def _versions() -> dict[str, str]:
    import gymnasium
    import pettingzoo
    import stable_baselines3

    return {"python": platform.python_version(), "torch": torch.__version__,
            "stable_baselines3": stable_baselines3.__version__, "gymnasium": gymnasium.__version__,
            "pettingzoo": pettingzoo.__version__, "numpy": np.__version__}


def model_for(base, cfg: TrainConfig, out: Path, resume: Path | None, stats) -> tuple[Any, PPO]:
    """The wrapped env (monitor, normalisation) over ``base`` and the model: a new one, or the
    checkpoint ``resume`` with its statistics ``stats``, on fresh but reproducible episodes."""
    if resume is None:
        venv = wrap(base, cfg, out / "monitor.csv")
        return venv, build_model(cfg, venv)
    venv = wrap(base, cfg, out / f"monitor_resume_{int(time.time())}.csv")
    if stats is not None:
        stats.apply_to(venv)
    model = load_ppo(resume, cfg, venv.observation_space, venv.action_space, env=venv, device=cfg.device)
    venv.seed(cfg.seed + model.num_timesteps)
    return venv, model


def run_arguments(description: str, config_help: str) -> argparse.ArgumentParser:
    """The command line of a training run (``training.train``, ``training.lagrangian``)."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--config", required=True, help=config_help)
    p.add_argument("--total-timesteps", type=int, default=None, help="override total_timesteps")
    p.add_argument("--seed", type=int, default=None, help="override seed")
    p.add_argument("--out", default=None, help="output directory (default runs/<name>)")
    p.add_argument("--resume", default=None, help="checkpoint .zip to continue from (into its own run's --out)")
    p.add_argument("--force", action="store_true", help="overwrite a finished run in --out")
    p.add_argument("--no-progress-bar", action="store_true", help="disable the progress bar")
    return p


def main(argv: Sequence[str] | None = None) -> Path:
    a = run_arguments(__doc__.split("\n")[0], "YAML run config (see python -m training.config)").parse_args(argv)
    cfg = load_config(a.config, total_timesteps=a.total_timesteps, seed=a.seed)
    if a.no_progress_bar:
        cfg = replace(cfg, progress_bar=False)
    return train(cfg, a.out or Path("runs") / cfg.name, a.resume, force=a.force)


if __name__ == "__main__":
    main()
