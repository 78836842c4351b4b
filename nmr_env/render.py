"""Matplotlib rendering: robots as oriented triangles, trails, the constraint annulus
``d_col < d < d_con`` (7) around each parent, each follower's bearing cone ``|phi| < phi_con`` (8),
the time and, when given, the trigger events so far.

A figure keeps its axes and artists between calls and :func:`draw_frame` only moves them, so a
video of hundreds of frames pays for one axes set-up instead of one per frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .formation import F_DCOL, F_DCON, F_PHICON, FormationSpec

_COLORS = ("black", "tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
           "tab:pink", "tab:gray", "tab:olive", "tab:cyan")


def _color(j: int) -> str:
    return _COLORS[j % len(_COLORS)]


def _triangle(x, y, psi, size):
    pts = np.array([[1.0, 0.0], [-0.6, 0.5], [-0.6, -0.5]]) * size
    c, s = np.cos(psi), np.sin(psi)
    return pts @ np.array([[c, s], [-s, c]]) + [x, y]


@dataclass
class _Scene:
    """The artists of one figure's formation plot, built once and moved by each call."""

    spec: FormationSpec
    ax: Any
    trails: list
    bodies: list
    annuli: list
    cones: list
    events: Any


# The figure attribute holding its scene. On the figure, not in a WeakKeyDictionary: the scene's
# axes refer to their figure, which would keep every dictionary key alive.
_SCENE_ATTR = "_nmr_env_scene"


def _build_scene(fig, spec: FormationSpec, n_robots: int) -> _Scene:
    from matplotlib.colors import to_rgba
    from matplotlib.patches import Polygon, Wedge

    fig.clf()
    ax = fig.add_subplot(1, 1, 1)
    rows = spec.rows
    annuli, cones = [], []
    for i in range(spec.n_followers):
        color = _color(i + 1)
        # The ring where follower i may be (7), centred on its parent: a faint fill, so that
        # overlapping rings of a chain stay readable, with dotted bounds.
        annuli.append(ax.add_patch(Wedge((0.0, 0.0), rows[i, F_DCON], 0.0, 360.0,
                                         width=rows[i, F_DCON] - rows[i, F_DCOL], facecolor=to_rgba(color, 0.05),
                                         edgecolor=to_rgba(color, 0.6), ls=":", lw=0.8)))
        # The two edges of the cone in which follower i must see its parent (8).
        cones.append(ax.plot([], [], ls="--", lw=0.6, color=color, alpha=0.5)[0])
    trails, bodies = [], []
    for j in range(n_robots):
        color = _color(j)
        trails.append(ax.plot([], [], lw=0.8, color=color, alpha=0.7)[0])
        bodies.append(ax.add_patch(Polygon(_triangle(0.0, 0.0, 0.0, 0.6), closed=True, color=color,
                                           label="leader" if j == 0 else f"follower {j}")))
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="upper left", fontsize=7)
    events = ax.text(0.99, 0.99, "", transform=ax.transAxes, ha="right", va="top", family="monospace",
                     fontsize=7, bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "0.8"})
    return _Scene(spec, ax, trails, bodies, annuli, cones, events)


def _scene_of(fig, spec: FormationSpec, n_robots: int) -> _Scene:
    scene = getattr(fig, _SCENE_ATTR, None)
    # Rebuilt when the spec changes or someone else cleared the figure.
    if scene is None or scene.spec is not spec or len(scene.bodies) != n_robots or scene.ax not in fig.axes:
        scene = _build_scene(fig, spec, n_robots)
        setattr(fig, _SCENE_ATTR, scene)
    return scene


def events_text(events: np.ndarray) -> str:
    """The events panel: per follower the ``v`` and ``omega`` updates so far, and the team's."""
    events = np.asarray(events)
    lines = [f"{'events':<7s}{'v':>6s}{'omega':>7s}"]
    lines += [f"{f'F{i + 1}':<7s}{int(v):>6d}{int(w):>7d}" for i, (v, w) in enumerate(events)]
    total = events.sum(axis=0)
    lines.append(f"{'team':<7s}{int(total[0]):>6d}{int(total[1]):>7d}")
    return "\n".join(lines)


def draw_frame(fig, trail: np.ndarray, spec: FormationSpec, t: float, mode: str, *,
               events: np.ndarray | None = None, title: str | None = None):
    """Draw ``trail`` (``(T, n + 1, 3)`` poses, leader first) and return ``(fig, frame)``.

    ``events`` (``(n, 2)``: each follower's ``v`` and ``omega`` trigger events so far) adds the
    events panel; ``title`` precedes the time in the title. ``fig`` is ``None`` (a new pyplot
    figure) or a figure from an earlier call or of the caller's (e.g. an Agg ``Figure`` for
    headless video). ``frame`` is an ``(H, W, 3)`` uint8 array for ``mode="rgb_array"``, else
    ``None``.
    """
    import matplotlib

    if mode == "rgb_array" and fig is None:
        matplotlib.use("Agg", force=False) if matplotlib.get_backend() == "" else None
    import matplotlib.pyplot as plt

    if fig is None:
        fig = plt.figure(figsize=(6, 6), dpi=80)
        if mode == "human":
            plt.ion()
            fig.show()
    now = trail[-1]
    scene = _scene_of(fig, spec, now.shape[0])
    rows = spec.rows
    for i, parent in enumerate(spec.parents):
        scene.annuli[i].set_center((now[parent, 0], now[parent, 1]))
        x, y, psi = now[i + 1]
        edge = psi + np.array([-rows[i, F_PHICON], np.nan, rows[i, F_PHICON]])
        reach = rows[i, F_DCON]
        # edge 1 -> follower -> edge 2 (the nan angle is the follower itself)
        scene.cones[i].set_data(np.where(np.isnan(edge), x, x + reach * np.cos(edge)),
                                np.where(np.isnan(edge), y, y + reach * np.sin(edge)))
    for j in range(now.shape[0]):
        scene.trails[j].set_data(trail[:, j, 0], trail[:, j, 1])
        scene.bodies[j].set_xy(_triangle(*now[j], 0.6))
    span = np.ptp(now[:, :2], axis=0).max() / 2 + rows[:, F_DCON].max() + 1.0
    cx, cy = now[:, 0].mean(), now[:, 1].mean()
    scene.ax.set_xlim(cx - span, cx + span)
    scene.ax.set_ylim(cy - span, cy + span)
    scene.ax.set_title(f"{title}   t = {t:.2f} s" if title else f"t = {t:.2f} s")
    scene.events.set_text("" if events is None else events_text(events))
    scene.events.set_visible(events is not None)
    fig.canvas.draw()
    if mode == "human":
        plt.pause(1e-3)
        return fig, None
    frame = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    return fig, frame
