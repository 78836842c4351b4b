"""Figures of the Section 4 reproduction (the paper's Figures 3-11 and our trigger diagnostics).

Every function takes logged :class:`nmr_env.scenario.Rollout` objects (or arrays derived from
them), writes one PNG and returns its path. The backend is forced to Agg: the figures are made
by a command-line tool and in CI, never shown on screen. Units follow the paper's axes
(m, rad, N m, s); robot 0 is the leader, followers are numbered 1..n as in the paper.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402 - the backend must be chosen before pyplot loads
import numpy as np  # noqa: E402

from nmr_env.scenario import Rollout  # noqa: E402

__all__ = [
    "DPI",
    "plot_disturbance",
    "plot_errors",
    "plot_sweep",
    "plot_torques",
    "plot_trajectories",
    "plot_trigger_sequence",
    "plot_zero_crossings",
]

DPI = 100
"""Modest resolution: the PNGs are committed, so they are kept small (~50-150 kB each)."""

_LEADER_COLOR = "black"
_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")


def _color(i: int) -> str:
    return _COLORS[i % len(_COLORS)]


def _save(fig: plt.Figure, path: Path | str) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    # No "Software" metadata: the PNG bytes then depend only on the data and the layout.
    fig.savefig(path, dpi=DPI, metadata={"Software": None})
    plt.close(fig)
    return path


def plot_trajectories(rollout: Rollout, path: Path | str) -> Path:
    """Figure 3: paths of the leader and the followers in the plane, and along the leader's line.

    The paper leader moves back and forth along the diagonal ``x = y = sin t``, so the planar
    paths overlap each other; the right panel shows each robot's position along the leader's
    initial heading against time, which makes the chain spacing and the reversals visible.
    """
    log, lead = rollout.log, rollout.leader
    n = log["x"].shape[1]
    heading = float(lead[0, 2])
    c, s = np.cos(heading), np.sin(heading)
    fig, (plane, along) = plt.subplots(1, 2, figsize=(12, 5.0), gridspec_kw={"width_ratios": [1, 1.3]})
    plane.plot(lead[:, 0], lead[:, 1], color=_LEADER_COLOR, lw=2.5, label="leader (robot 0)")
    along.plot(rollout.t, lead[:, 0] * c + lead[:, 1] * s, color=_LEADER_COLOR, lw=2.0, label="leader (robot 0)")
    for i in range(n):
        x, y = log["x"][:, i], log["y"][:, i]
        plane.plot(x, y, color=_color(i), lw=1.5, label=f"robot {i + 1}")
        plane.plot(x[0], y[0], "o", color=_color(i), ms=6, mfc="none")
        along.plot(rollout.t, x * c + y * s, color=_color(i), lw=1.2, label=f"robot {i + 1}")
    plane.set_aspect("equal", adjustable="datalim")
    plane.set_xlabel("x [m]")
    plane.set_ylabel("y [m]")
    plane.set_title("paths in the plane (o: start)")
    plane.legend(loc="upper left", fontsize=8)
    along.set_xlabel("t [s]")
    along.set_ylabel(f"position along psi0 = {heading:.3f} rad [m]")
    along.set_title("position along the leader's line against time")
    for ax in (plane, along):
        ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_errors(rollout: Rollout, field: str, bound: float, path: Path | str, settle_s: float = 1.0
                ) -> Path:
    """Figures 4-5: ``z_d`` [m] or ``z_phi`` [rad] of every follower against time.

    Left: the whole run with the barrier bound ``+-kb`` (the constraints (7)-(8) here); right:
    a zoom on ``t >= settle_s`` that shows the residual band.
    """
    unit = "m" if field == "z_d" else "rad"
    label = {"z_d": "z_d", "z_phi": "z_phi"}[field]
    z = rollout.log[field]
    t = rollout.t
    fig, (ax, zoom) = plt.subplots(1, 2, figsize=(11, 4.2))
    for i in range(z.shape[1]):
        ax.plot(t, z[:, i], color=_color(i), lw=1.0, label=f"robot {i + 1}")
        zoom.plot(t, z[:, i], color=_color(i), lw=1.0)
    for sign in (1, -1):
        ax.axhline(sign * bound, color="k", ls="--", lw=0.8)
    ax.text(t[-1], bound, f"constraint +-{bound:g} {unit}", ha="right", va="bottom", fontsize=8)
    ax.set_ylim(-1.15 * bound, 1.15 * bound)
    ax.set_title(f"{label} of robots 1-4")
    after = t >= settle_s
    band = float(np.abs(z[after]).max()) if after.any() else float("nan")
    zoom.set_xlim(settle_s, t[-1])
    zoom.set_ylim(-1.2 * band, 1.2 * band)
    zoom.axhline(band, color="gray", ls=":", lw=0.8)
    zoom.axhline(-band, color="gray", ls=":", lw=0.8)
    zoom.set_title(f"zoom, t >= {settle_s:g} s: max |{label}| = {band:.4f} {unit}")
    for a in (ax, zoom):
        a.set_xlabel("t [s]")
        a.set_ylabel(f"{label} [{unit}]")
        a.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8, ncol=2)
    return _save(fig, path)


def plot_torques(rollout: Rollout, path: Path | str, settle_s: float = 1.0) -> Path:
    """Figure 6: the applied (held) torques ``tau_v`` and ``tau_omega`` [N m] of every follower.

    Left: the whole run (the t = 0 commands dominate the scale); right: ``t >= settle_s``,
    where the ``tau_omega`` of the straight-line leader is a fraction of a N m.
    """
    log, t = rollout.log, rollout.t
    n = log["tau_v"].shape[1]
    late = t >= settle_s
    fig, axes = plt.subplots(2, 2, figsize=(12, 6.5), sharex="col")
    for row, field in enumerate(("tau_v", "tau_omega")):
        for i in range(n):
            axes[row, 0].plot(t, log[field][:, i], color=_color(i), lw=0.9, label=f"robot {i + 1}")
            axes[row, 1].plot(t[late], log[field][late, i], color=_color(i), lw=0.9)
        for ax in axes[row]:
            ax.set_ylabel(f"{field} [N m]")
            ax.grid(alpha=0.3)
    axes[0, 0].set_title("applied (event-triggered, held) torques")
    axes[0, 1].set_title(f"zoom, t >= {settle_s:g} s")
    axes[0, 0].legend(loc="upper right", fontsize=8, ncol=2)
    for ax in axes[1]:
        ax.set_xlabel("t [s]")
    return _save(fig, path)


def plot_trigger_sequence(rollout: Rollout, channel: str, path: Path | str) -> Path:
    """Figures 7-8: inter-event interval against event time for one channel (``v`` or ``omega``).

    One panel per follower, log-scaled interval axis: dense triggering shows as points at the
    1 ms sample period, quiet stretches as long intervals.
    """
    events = rollout.log[f"event_{channel}"]
    dt = float(rollout.t[1] - rollout.t[0])
    n = events.shape[1]
    rows = int(np.ceil(n / 2))
    fig, axes = plt.subplots(rows, 2, figsize=(11, 3.0 * rows), sharex=True, squeeze=False)
    for i in range(n):
        ax = axes.flat[i]
        idx = np.flatnonzero(events[:, i] > 0)
        gaps = np.diff(idx) * dt
        ax.plot(idx[1:] * dt, gaps, ".", color=_color(i), ms=2.0)
        ax.set_yscale("log")
        ax.set_ylim(dt / 2, max(1.0, gaps.max() * 2 if gaps.size else 1.0))
        ax.set_title(f"tau_{channel} of robot {i + 1}: {idx.size} events", fontsize=10)
        ax.set_ylabel("time since previous event [s]")
        ax.grid(alpha=0.3, which="both")
    for ax in axes[-1]:
        ax.set_xlabel("event time [s]")
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    fig.suptitle(f"Triggering sequences of tau_{channel}: each event at its time, "
                 "height = interval to the previous one")
    return _save(fig, path)


def plot_sweep(panels: Sequence[tuple[str, Sequence[tuple[str, Rollout, float]]]], path: Path | str
               ) -> Path:
    """Figure 9: ``sum_i |z_d,i|`` [m] against time for several design-parameter sets.

    ``panels`` is a sequence of ``(title, curves)``; each curve is ``(label, rollout, energy)``
    with ``energy`` the team's control energy [N^2 m^2 s], shown in the legend because the
    paper's point is the trade-off between error and control effort.
    """
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4.2), squeeze=False)
    for ax, (title, curves) in zip(axes[0], panels, strict=True):
        for j, (label, rollout, energy) in enumerate(curves):
            zsum = np.abs(rollout.log["z_d"]).sum(axis=1)
            ax.plot(rollout.t, zsum, color=_color(j), lw=1.0,
                    label=f"{label}  (energy {energy / 1e3:.0f}e3 N^2 m^2 s)")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("sum_i |z_d,i| [m]")
        ax.set_title(title)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    return _save(fig, path)


def plot_disturbance(nominal: Rollout, disturbed: Rollout, field: str, path: Path | str,
                     disturbance_label: str) -> Path:
    """Figures 10-11 (Case 2): ``z_d`` [m] or ``z_phi`` [rad] without and with the wheel
    disturbance, one panel per follower, after the initial transient (``t >= 1 s``)."""
    unit = "m" if field == "z_d" else "rad"
    n = nominal.log[field].shape[1]
    rows = int(np.ceil(n / 2))
    fig, axes = plt.subplots(rows, 2, figsize=(11, 3.0 * rows), sharex=True, squeeze=False)
    for i in range(n):
        ax = axes.flat[i]
        for r, style, lab in ((nominal, "-", "no disturbance"), (disturbed, "--", disturbance_label)):
            keep = r.t >= 1.0
            ax.plot(r.t[keep], r.log[field][keep, i], style, color=_color(i) if style == "-" else "k",
                    lw=0.9, label=lab)
        ax.set_title(f"robot {i + 1}", fontsize=10)
        ax.set_ylabel(f"{field} [{unit}]")
        ax.grid(alpha=0.3)
    axes.flat[0].legend(fontsize=8, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(f"Case 2: {field} with and without an external wheel disturbance (t >= 1 s)")
    return _save(fig, path)


def plot_zero_crossings(rollout: Rollout, follower: int, path: Path | str, bin_s: float = 0.1) -> Path:
    """Where the tau_v events of one follower fall: command, held torque and event rate.

    Top: the command ``w_v`` and the held torque ``tau_v`` [N m], with the sign changes of
    ``w_v`` marked; bottom: events per ``bin_s`` against time. The relative threshold
    ``lambda |u| + lambda2`` shrinks to ``lambda2`` as the torque passes through zero, so the
    events pile up there.
    """
    log, t = rollout.log, rollout.t
    w = log["w_v"][:, follower]
    u = log["tau_v"][:, follower]
    ev = log["event_v"][:, follower] > 0
    flips = np.flatnonzero(np.sign(w[1:]) != np.sign(w[:-1])) + 1
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    top.plot(t, w, color="0.6", lw=2.0, label="command w_v")
    top.plot(t, u, color=_color(follower), lw=0.8, label="held torque tau_v")
    for k in flips:
        top.axvline(t[k], color="k", ls=":", lw=0.8)
        bottom.axvline(t[k], color="k", ls=":", lw=0.8)
    top.set_ylabel("torque [N m]")
    top.set_title(f"robot {follower + 1}: tau_v events cluster where w_v crosses zero (dotted lines)")
    top.legend(fontsize=8, loc="upper right")
    top.grid(alpha=0.3)
    dt = float(t[1] - t[0])
    per_bin = max(int(round(bin_s / dt)), 1)
    nb = ev.size // per_bin
    counts = ev[: nb * per_bin].reshape(nb, per_bin).sum(axis=1)
    bottom.bar(np.arange(nb) * per_bin * dt, counts, width=per_bin * dt, align="edge",
               color=_color(follower))
    bottom.set_ylabel(f"events per {bin_s * 1e3:.0f} ms")
    bottom.set_xlabel("t [s]")
    bottom.grid(alpha=0.3)
    return _save(fig, path)
