"""Evaluation videos: frames sampled at the env's render_fps, the MP4 of ``evaluate --video``,
the reused-figure renderer, and ``eval/video`` in TensorBoard during training."""

from __future__ import annotations

import io

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
imageio = pytest.importorskip("imageio.v2")
pytest.importorskip("imageio_ffmpeg")

from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from PIL import Image  # noqa: E402
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator  # noqa: E402

from nmr_env.env import FormationEnv  # noqa: E402
from nmr_env.formation import FormationSpec  # noqa: E402
from nmr_env.render import draw_frame, events_text  # noqa: E402
from training import config as C  # noqa: E402
from training.evaluate import (  # noqa: E402
    EpisodeRecording,
    evaluate_suite,
    frame_steps,
    gif_bytes,
    make_policy,
    run_episodes,
    video_frames,
    video_name,
    write_video,
)
from training.train import train  # noqa: E402

FPS = FormationEnv.metadata["render_fps"]
# 0.4 s at 20 ms agent steps: 21 captures (reset + 20 steps), frames at 0, 40, ..., 400 ms.
SHORT = {"base_controller": "computed_torque", "episode_seconds": 0.4, "position_noise": 0.2}
SHORT_FRAMES = 11


def record(kwargs, seeds) -> EpisodeRecording:
    rec = EpisodeRecording()
    run_episodes(kwargs, None, seeds, record=rec)
    return rec


def test_frames_sample_the_episode_at_render_fps():
    assert FPS == 25
    np.testing.assert_array_equal(frame_steps(21, 0.02, FPS), np.arange(0, 21, 2))  # every second step
    np.testing.assert_array_equal(frame_steps(5, 0.03, FPS), [0, 1, 2, 4])  # 30 ms steps: held, real time
    np.testing.assert_array_equal(frame_steps(9, 0.005, FPS), [0, 8])  # 5 ms steps: every eighth
    np.testing.assert_array_equal(frame_steps(1, 0.02, FPS), [0])  # ended at once: the initial pose
    with pytest.raises(ValueError, match="n_captures = 0"):
        frame_steps(0, 0.02, FPS)
    # The step period comes from the env (decimation * dt), not from a constant.
    rec = record({**SHORT, "decimation": 10}, [0])
    assert rec.agent_dt == pytest.approx(0.01) and len(rec.poses) == 41
    np.testing.assert_array_equal(frame_steps(len(rec.poses), rec.agent_dt, FPS), np.arange(0, 41, 4))


def test_recording_is_the_first_seeds_episode():
    both, alone, other = record(SHORT, [7, 8]), record(SHORT, [7]), record(SHORT, [8])
    assert len(both.poses) == 21 and both.times[0] == 0.0 and both.times[-1] == pytest.approx(0.4)
    np.testing.assert_array_equal(np.asarray(both.poses), np.asarray(alone.poses))
    np.testing.assert_array_equal(np.asarray(both.events), np.asarray(alone.events))
    assert not np.array_equal(np.asarray(both.poses), np.asarray(other.poses))
    events = np.asarray(both.events)
    assert events.shape == (21, 4, 2) and (events[0] == 0).all() and (np.diff(events, axis=0) >= 0).all()
    assert events[-1].sum() > 0


def test_video_decodes_to_the_expected_frames(tmp_path):
    rec = record(SHORT, [0, 1])
    path = tmp_path / "v" / "expert__paper.mp4"
    assert write_video(rec, path, FPS, title="expert on paper") == SHORT_FRAMES
    assert not list(path.parent.glob("*.part*"))
    reader = imageio.get_reader(path)
    assert reader.get_meta_data()["fps"] == FPS
    frames = [f for f in reader]
    reader.close()
    assert len(frames) == SHORT_FRAMES
    assert frames[0].shape == (480, 480, 3) and frames[0].dtype == np.uint8
    assert not np.array_equal(frames[0], frames[-1])  # the robots and the clock moved


def test_evaluate_suite_writes_one_video_per_policy_and_scenario(tmp_path):
    policies = [make_policy("computed_torque"), make_policy("expert")]
    scenarios = {"paper": {"episode_seconds": 0.2}, "random_init": {"episode_seconds": 0.2, "position_noise": 0.3}}
    evaluate_suite(policies, scenarios, [0, 1], {}, progress=False, video_dir=tmp_path)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(video_name(p.name, s) for p in policies for s in scenarios)
    assert "computed_torque__random_init.mp4" in names
    assert video_name("ppo/a b", "paper") == "ppo_a_b__paper.mp4"
    reader = imageio.get_reader(tmp_path / "expert__paper.mp4")
    assert sum(1 for _ in reader) == 6  # 0.2 s: frames at 0, 40, ..., 200 ms
    reader.close()


def test_a_reused_figure_draws_what_a_fresh_one_draws():
    spec = FormationSpec()
    rng = np.random.default_rng(0)
    trail = np.cumsum(rng.normal(scale=0.1, size=(30, 5, 3)), axis=0) + np.arange(5)[None, :, None] * [-4, 0, 0]
    events = np.array([[3, 1], [4, 0], [2, 2], [9, 5]])

    def fig():
        f = Figure(figsize=(6, 6), dpi=80)
        FigureCanvasAgg(f)
        return f

    reused = fig()
    draw_frame(reused, trail[:5], spec, 0.1, "rgb_array")  # a first frame with other content
    _, again = draw_frame(reused, trail, spec, 0.6, "rgb_array", events=events, title="x")
    _, fresh = draw_frame(fig(), trail, spec, 0.6, "rgb_array", events=events, title="x")
    np.testing.assert_array_equal(again, fresh)
    assert events_text(events).splitlines()[-1].split() == ["team", "18", "8"]


def test_video_every_is_validated():
    assert C.EvalConfig().video_every == 0
    with pytest.raises(C.ConfigError, match=r"eval.video_every = -1 is invalid; allowed: >= 0"):
        C.from_dict(C.TrainConfig, {"eval": {"video_every": -1}})
    with pytest.raises(C.ConfigError, match="eval.video_every must be an integer"):
        C.from_dict(C.TrainConfig, {"eval": {"video_every": 1.5}})


def test_training_logs_every_nth_evaluation_video_to_tensorboard(tmp_path):
    # 1 copy x 4 followers, 0.5 s episodes: evaluations at 0, 64 and 128 agent steps.
    cfg = C.from_dict(C.TrainConfig, {
        "name": "tiny_video", "seed": 1, "total_timesteps": 128, "n_envs": 1,
        "env": {"base_controller": "computed_torque", "episode_seconds": 0.5, "residual_limit": [20.0, 5.0]},
        "ppo": {"n_steps": 16, "batch_size": 32, "n_epochs": 1, "net_arch": [8]},
        "eval": {"freq": 64, "n_seeds": 2, "video_every": 2}, "checkpoint_freq": 0, "progress_bar": False,
    })
    out = train(cfg, tmp_path / "run")
    rows = (out / "evaluations.csv").read_text().splitlines()[1:]
    assert len(rows) == 3
    (events_file,) = (out / "logs" / "segment_0").glob("events.out.tfevents.*")
    acc = EventAccumulator(str(events_file), size_guidance={"images": 0})
    acc.Reload()
    videos = acc.Images("eval/video")
    assert [v.step for v in videos] == [int(rows[1].split(",")[0])]  # the 2nd of 3 evaluations only
    gif = Image.open(io.BytesIO(videos[0].encoded_image_string))
    assert gif.format == "GIF" and gif.size == (videos[0].width, videos[0].height) == (480, 480)
    assert gif.n_frames == 13  # 0.5 s at 25 fps: 0, 40, ..., 480 ms
    assert gif.info["duration"] == 1000 / FPS


def test_nothing_to_render_is_an_error():
    with pytest.raises(ValueError, match="the recording is empty"):
        next(video_frames(EpisodeRecording(), FPS))
    with pytest.raises(ValueError, match="no frames to encode"):
        gif_bytes([], FPS)


def test_a_video_folder_that_cannot_be_made_loses_no_results(tmp_path):
    """Issue 21: videos were written inside the evaluation, before the results, so a video folder
    that could not be created lost the whole evaluation. The results are written first; each
    video that fails is a warning naming it."""
    from training.evaluate import evaluate_main

    out = tmp_path / "eval"
    out.mkdir()
    (out / "videos").write_text("a file where the video folder would go")
    with pytest.warns(RuntimeWarning, match=r"video .*videos/computed_torque__paper\.mp4 not written"):
        doc = evaluate_main(["computed_torque"], out, n_seeds=1, scenarios=["paper"], plots=False, video=True)
    assert (out / "results.json").is_file() and (out / "report.md").is_file()
    assert {r["policy"] for r in doc["summary"]} == {"computed_torque"}
