"""Videos of recorded episodes: frames drawn headless, encoded as MP4 (imageio) or GIF (Pillow)."""

from __future__ import annotations

import io
import math
import re
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from PIL import Image

from nmr_env.render import draw_frame

from .episodes import EpisodeRecording

__all__ = ["frame_steps", "gif_bytes", "video_frames", "video_name", "write_video"]

def frame_steps(n_captures: int, agent_dt: float, fps: float) -> np.ndarray:
    """The capture each video frame shows: frame ``k`` is the episode at ``k / fps`` s, the
    last agent step at or before then, so the video plays in real time at any decimation (at
    25 fps and 20 ms agent steps: every second step). ``n_captures`` spans ``(n_captures - 1)
    * agent_dt`` s, hence ``floor(duration * fps) + 1`` frames."""
    if n_captures < 1:
        raise ValueError(f"n_captures = {n_captures} is invalid; allowed: >= 1 (reset is captured)")
    if not (agent_dt > 0 and fps > 0):
        raise ValueError(f"agent_dt = {agent_dt!r} and fps = {fps!r} must both be > 0")
    # The tolerance keeps float round-off (0.02 s * 25 fps) from dropping a frame that is due.
    n_frames = math.floor((n_captures - 1) * agent_dt * fps + 1e-6) + 1
    steps = np.floor(np.arange(n_frames) / (fps * agent_dt) + 1e-6).astype(int)
    return np.minimum(steps, n_captures - 1)


def video_frames(rec: EpisodeRecording, fps: float, title: str = "", dpi: int = 80) -> Iterator[np.ndarray]:
    """The ``(H, W, 3)`` uint8 frames of ``rec`` at ``fps`` (:func:`frame_steps`), drawn headless on
    a matplotlib Agg canvas (6 x 6 in at ``dpi``) by :func:`nmr_env.render.draw_frame`: each
    robot's trail so far, the constraint annulus ``d_col < d < d_con`` around each parent, the
    bearing cones ``|phi| < phi_con``, the time and each follower's trigger events so far."""
    if not rec.poses:
        raise ValueError("the recording is empty; fill it with run_episodes(..., record=recording)")
    # A bare Figure on an Agg canvas: no pyplot window or backend, whatever MPLBACKEND says.
    fig = Figure(figsize=(6, 6), dpi=dpi)
    FigureCanvasAgg(fig)
    poses = np.asarray(rec.poses)
    for k in frame_steps(len(rec.poses), rec.agent_dt, fps):
        yield draw_frame(fig, poses[:k + 1], rec.spec, rec.times[k], "rgb_array", events=rec.events[k],
                         title=title)[1]


def video_name(policy: str, scenario: str) -> str:
    """``<policy>__<scenario>.mp4``, characters other than letters, digits, ``.``, ``_``, ``-`` as ``_``."""
    return f"{_file_safe(policy)}__{_file_safe(scenario)}.mp4"


def _file_safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]", "_", name)


def write_video(rec: EpisodeRecording, path: str | Path, fps: float, title: str = "") -> int:
    """Write ``rec`` as an H.264 MP4 at ``fps`` (imageio with imageio-ffmpeg); returns its frame count.

    Frames are rendered and encoded one at a time; the file appears complete or not at all.
    """
    try:
        import imageio.v2 as imageio  # imageio: the train extra, needed only for videos
    except ImportError:
        raise ImportError("videos need imageio and imageio-ffmpeg: pip install -e '.[train]'") from None
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    part = path.with_name(path.stem + ".part" + path.suffix)  # ffmpeg picks the container by suffix
    n = 0
    try:
        with imageio.get_writer(part, format="FFMPEG", mode="I", fps=fps, codec="libx264", pixelformat="yuv420p",
                                macro_block_size=16, ffmpeg_log_level="error") as writer:
            for frame in video_frames(rec, fps, title):
                writer.append_data(frame)
                n += 1
    except BaseException:
        part.unlink(missing_ok=True)
        raise
    part.replace(path)
    return n


def gif_bytes(frames: Iterable[np.ndarray], fps: float) -> tuple[bytes, tuple[int, int]]:
    """``(animated GIF, (height, width))`` of ``frames`` at ``fps``, looping (Pillow, a matplotlib
    dependency): the encoding TensorBoard shows as a video (see ``FixedSeedEvalCallback``)."""
    images: list[Image.Image] = []
    palette = None
    for frame in frames:
        image = Image.fromarray(frame)
        # One palette for the whole video, from the first frame (a plot draws every colour it will
        # ever use at once), undithered: 2x smaller and ~8x faster than a palette per frame.
        if palette is None:
            palette = image.quantize(128, dither=Image.Dither.NONE)
        images.append(image.quantize(palette=palette, dither=Image.Dither.NONE))
    if not images:
        raise ValueError("no frames to encode")
    buf = io.BytesIO()
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:], duration=1000.0 / fps, loop=0)
    return buf.getvalue(), (images[0].height, images[0].width)
