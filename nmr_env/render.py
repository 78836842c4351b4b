"""Matplotlib rendering: robots as oriented triangles, trails, constraint annuli around parents."""

from __future__ import annotations

import numpy as np

from .formation import F_DCOL, F_DCON, FormationSpec

_COLORS = ("black", "tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
           "tab:pink", "tab:gray", "tab:olive", "tab:cyan")


def _triangle(x, y, psi, size):
    pts = np.array([[1.0, 0.0], [-0.6, 0.5], [-0.6, -0.5]]) * size
    c, s = np.cos(psi), np.sin(psi)
    return pts @ np.array([[c, s], [-s, c]]) + [x, y]


def draw_frame(fig, trail: np.ndarray, spec: FormationSpec, t: float, mode: str):
    """Draw ``trail`` (``(T, n + 1, 3)`` poses, leader first) and return ``(fig, frame)``.

    ``frame`` is an ``(H, W, 3)`` uint8 array for ``mode="rgb_array"``, else ``None``.
    """
    import matplotlib

    if mode == "rgb_array" and fig is None:
        matplotlib.use("Agg", force=False) if matplotlib.get_backend() == "" else None
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Polygon

    if fig is None:
        fig = plt.figure(figsize=(6, 6), dpi=80)
        if mode == "human":
            plt.ion()
            fig.show()
    fig.clf()
    ax = fig.add_subplot(1, 1, 1)
    now = trail[-1]
    rows = spec.rows
    for i, parent in enumerate(spec.parents):
        px, py = now[parent, 0], now[parent, 1]
        for radius in (rows[i, F_DCOL], rows[i, F_DCON]):
            ax.add_patch(Circle((px, py), radius, fill=False, ls=":", lw=0.8,
                                color=_COLORS[(i + 1) % len(_COLORS)], alpha=0.6))
    for j in range(now.shape[0]):
        color = _COLORS[j % len(_COLORS)]
        ax.plot(trail[:, j, 0], trail[:, j, 1], lw=0.8, color=color, alpha=0.7)
        ax.add_patch(Polygon(_triangle(*now[j], 0.6), closed=True, color=color,
                             label="leader" if j == 0 else f"follower {j}"))
    span = np.ptp(now[:, :2], axis=0).max() / 2 + spec.rows[:, F_DCON].max() + 1.0
    cx, cy = now[:, 0].mean(), now[:, 1].mean()
    ax.set_xlim(cx - span, cx + span)
    ax.set_ylim(cy - span, cy + span)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"t = {t:.2f} s")
    ax.legend(loc="upper left", fontsize=7)
    fig.canvas.draw()
    if mode == "human":
        plt.pause(1e-3)
        return fig, None
    frame = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    return fig, frame
