"""The callbacks of an SB3 run: training-episode metrics, fixed-seed evaluations, checkpoints.

:class:`EpisodeMetricsCallback` logs the finished training episodes' metrics,
:class:`FixedSeedEvalCallback` evaluates the policy on fixed seeds (``evaluations.csv``, ``best/``,
TensorBoard videos), :class:`RunCheckpointCallback` writes checkpoints whose statistics are data
and whose side files (a variant's) come first.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import TensorBoardOutputFormat
from tensorboard.compat.proto.summary_pb2 import Summary
from tqdm import tqdm

from nmr_env.env import FormationEnv
from nmr_env.worlds import make_world_config, validation_worlds

from ..config import TrainConfig, env_kwargs
from ..rollout.episodes import Act, EpisodeRecording, run_episodes
from ..rollout.video import gif_bytes, video_frames
from ..runs import (
    BEST_DIR,
    BEST_FILE,
    EVALUATIONS_FILE,
    MODEL_FILE,
    CsvLog,
    NormStats,
    checkpoint_name,
    stats_path_of,
    swap_in,
    write_json,
)
from .model import save_model, save_run, sb3_act

__all__ = ["EpisodeMetricsCallback", "FixedSeedEvalCallback", "RunCheckpointCallback", "tqdm_write"]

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
    """``EvalCallback`` for the multi-agent env: deterministic episodes on fixed seeds (on the run's
    validation worlds with ``eval.validation``, one each).

    An evaluation runs the policy (observations normalised with the current training
    statistics) at the start of a new run and then at the first step at or past each multiple
    of ``freq`` agent steps; once at the start the callback also runs the zero action on the
    same seeds (``expert_*``: the expert alone, or zero torque when training from scratch). It
    logs ``eval/*`` to TensorBoard, appends a row to ``evaluations.csv`` and keeps the best
    model by mean return in ``best/`` (that evaluation in ``best/best.json``), among the models
    ``admissible`` accepts (a PPO-Lagrangian run's: those within its cost limit; ``extra_metrics``
    are averaged for it and recorded in ``best.json``). Every
    ``eval.video_every``-th evaluation (counted over the rows of ``evaluations.csv``) also logs
    the first seed's episode as ``eval/video`` (:meth:`log_video`).

    ``resumed`` at step N, it continues the history in ``out``: rows past N (evaluations of a
    continuation that was abandoned) leave ``evaluations.csv``, the best score is that of
    ``best/`` (so a worse model never replaces it), and the next evaluation is the one due after
    the last row kept, at once if that one is already due.
    """

    FIELDS = ("timesteps", "return", "rms_zd", "rms_zphi", "events", "violations")

    def __init__(self, cfg: TrainConfig, out: Path, resumed: bool = False, resume: Path | None = None,
                 extra_metrics: tuple[str, ...] = (), admissible: Callable[[dict[str, float]], bool] | None = None):
        super().__init__()
        self.cfg = cfg
        self.out = out
        self.resumed = resumed or resume is not None
        self.resume = resume
        self.extra_metrics = tuple(m for m in extra_metrics if m not in self.FIELDS)
        self.admissible = admissible
        self.seeds = list(range(cfg.eval.first_seed, cfg.eval.first_seed + cfg.eval.n_seeds))
        # on validation worlds: env and eval.scenario only (copy 0's entry may be another world's)
        self.kwargs = env_kwargs(cfg, cfg.eval.scenario, copy=None if cfg.eval.validation else 0)
        self.worlds = (validation_worlds(make_world_config(cfg.world), len(self.seeds))
                       if cfg.eval.validation else None)
        self.best = -np.inf
        self.next_eval = 0
        self.last_eval: int | None = None
        self.n_evals = 0
        self.expert: dict[str, float] = {}
        self.log = CsvLog(out / EVALUATIONS_FILE, self.header)

    @property
    def header(self) -> list[str]:
        return [*self.FIELDS, *(f"expert_{k}" for k in self.FIELDS[1:])]

    def _summary(self, act: Act | None, record: EpisodeRecording | None = None) -> dict[str, float]:
        teams = [t for t, _, _ in run_episodes(self.kwargs, act, self.seeds, record=record, worlds=self.worlds)]
        return {k: float(np.mean([t[k] for t in teams])) for k in (*self.FIELDS[1:], *self.extra_metrics)}

    def _row(self, res: dict[str, float]) -> list[float]:
        return [res[k] for k in self.FIELDS[1:]]  # the CSV keeps its columns; extra metrics go to best.json

    def _due_after(self, timesteps: int) -> int:
        return (timesteps // self.cfg.eval.freq + 1) * self.cfg.eval.freq

    def _init_callback(self) -> None:
        self.expert = self._summary(None)
        start = self.model.num_timesteps
        rows = self.log.rows() if self.resumed else []
        kept = [r for r in rows if int(r[0]) <= start]
        self.log.restart(kept)
        if self.resumed:
            _recover_best(self.out)
            _rewind_best(self.out, start, None if self.resume is None else best_copy_of(self.resume))
            self.best = _best_score(self.out / BEST_DIR, kept)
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
        self.log.append([steps, *self._row(res), *self._row(self.expert)])
        self.last_eval = steps
        self.next_eval = self._due_after(steps)
        if res["return"] > self.best and (self.admissible is None or self.admissible(res)):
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


def _best_score(best: Path, rows: list[list[str]]) -> float:
    """The return of the model in ``best/``: its ``best.json``, else (runs before best.json) the
    best row, since best/ was saved at each new maximum."""
    if (best / BEST_FILE).exists():
        return float(json.loads((best / BEST_FILE).read_text())["return"])
    if (best / MODEL_FILE).exists() and rows:
        return max(float(r[1]) for r in rows)
    return -np.inf


def best_copy_of(model_path: Path) -> Path:
    """Where a checkpoint keeps the ``best/`` of its moment: ``rl_model_<N>_steps.best/``."""
    return model_path.with_name(model_path.stem + ".best")


def _rewind_best(out: Path, start: int, copy: Path | None) -> None:
    """Make ``best/`` a model of the evaluations up to ``start`` (those a resumed run keeps): a
    ``best/`` saved after the checkpoint (by the continuation a resume abandons: with checkpoints
    rarer than evaluations, a killed run's) is replaced by the checkpoint's copy, or removed when
    the checkpoint has none (the next evaluation saves one)."""
    best = out / BEST_DIR
    if not (best / BEST_FILE).exists() or int(json.loads((best / BEST_FILE).read_text())["timesteps"]) <= start:
        return
    shutil.rmtree(best)
    if copy is not None and (copy / BEST_FILE).exists():
        shutil.copytree(copy, best)
        tqdm_write(f"best/ was saved after the checkpoint at {start} steps: restored the checkpoint's ({copy})")
    else:
        tqdm_write(f"best/ was saved after the checkpoint at {start} steps and the checkpoint has no copy of "
                   "its own: removed; the next evaluation saves it")


def _save_best(model: PPO, cfg: TrainConfig, out: Path, evaluation: dict[str, float]) -> None:
    """Replace ``best/`` as a whole: written beside it, then swapped in by two renames."""
    new, old, best = out / ".best.tmp", out / ".best.old", out / BEST_DIR
    shutil.rmtree(new, ignore_errors=True)
    save_run(model, cfg, new)
    write_json(new / BEST_FILE, evaluation)
    swap_in(new, best, old)


def _recover_best(out: Path) -> None:
    """Finish a ``best/`` swap that a killed run left between its two renames."""
    new, old, best = out / ".best.tmp", out / ".best.old", out / BEST_DIR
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
    the schedule counts agent steps, so a resumed run keeps it. ``side_files(model_path)`` writes a
    variant's own files of the checkpoint, before the statistics and the model, and with
    ``best_dir`` a copy of ``best/`` as it is then goes beside it (:func:`best_copy_of`), so that
    a run resumed here keeps a ``best/`` that its ``evaluations.csv`` describes.
    """

    def __init__(self, freq: int, path: Path, side_files: Callable[[Path], None] | None = None,
                 best_dir: Path | None = None):
        super().__init__()
        self.freq = freq
        self.path = path
        self.side_files = side_files
        self.best_dir = best_dir
        self.next_save = freq

    def _init_callback(self) -> None:
        self.path.mkdir(parents=True, exist_ok=True)
        self.next_save = (self.model.num_timesteps // self.freq + 1) * self.freq

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next_save:
            model_path = self.path / checkpoint_name(self.num_timesteps)
            if self.side_files is not None:
                self.side_files(model_path)
            if self.best_dir is not None and (self.best_dir / BEST_FILE).exists():
                # the best model of this moment: a resume from here restores it (_rewind_best)
                copy, part = best_copy_of(model_path), model_path.with_name(model_path.stem + ".best.part")
                shutil.rmtree(part, ignore_errors=True)
                shutil.copytree(self.best_dir, part)
                shutil.rmtree(copy, ignore_errors=True)
                part.rename(copy)
            vecnorm = self.model.get_vec_normalize_env()
            if vecnorm is not None:
                NormStats.of(vecnorm).save(stats_path_of(model_path))
            save_model(self.model, model_path)
            self.next_save = (self.num_timesteps // self.freq + 1) * self.freq
        return True


def tqdm_write(msg: str) -> None:
    """Print above an active progress bar instead of through it."""
    tqdm.write(msg)
