"""The robustness study's figures, drawn from ``results.json`` only."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

__all__ = ["FIGURES", "figure_plan", "plot_age", "plot_axis", "plot_noise_trigger"]

DPI = 100


_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # a command-line tool: never a screen
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    # no "Software" metadata: the PNG bytes depend only on the data and the layout
    fig.savefig(path, dpi=DPI, metadata={"Software": None})
    fig.clf()


def plot_axis(results: Mapping[str, Any], name: str, path: Path) -> None:
    """One numeric axis: RMS z_d (mean, worst), settled max abs(z)/kb, events, n_comm and completion
    against the value, one colour per leader; stress values shaded, failures marked x."""
    plt = _pyplot()
    axis = results["meta"]["axes"][name]
    fig, axes = plt.subplots(2, 3, figsize=(14, 7.5))
    panels = (("rms_zd", "RMS z_d [m]"), ("settled_zd_ratio", "settled max abs(z_d)/kb_d (worst)"),
              ("settled_zphi_ratio", "settled max abs(z_phi)/kb_phi (worst)"), ("events", "actuator events"),
              ("n_comm", "n_comm (messages sent)"), ("completed", "seeds complete (fraction)"))
    for j, leader in enumerate(results["meta"]["leaders"]):
        rows = results["points"][name][leader]
        x = [r["value"] for r in rows]
        color = _COLORS[j % len(_COLORS)]
        for ax, (key, _) in zip(axes.flat, panels, strict=True):
            if key == "completed":
                ax.plot(x, [r["completed"] / r["n"] for r in rows], "o-", color=color, label=leader)
                continue
            worst_only = key.startswith("settled")
            if not worst_only:
                ax.plot(x, [r["mean"][key] for r in rows], "o-", color=color, label=f"{leader} mean")
            ax.plot(x, [r["worst"][key] for r in rows], "s--" if not worst_only else "o-", color=color, ms=4,
                    label=f"{leader} worst")
            bad = [(r["value"], r["worst"][key]) for r in rows
                   if r["completed"] < r["n"] and r["worst"][key] is not None]
            if bad:
                ax.plot(*zip(*bad, strict=True), "x", color="k", ms=9, mew=2)
    stress = [r["value"] for r in results["points"][name][results["meta"]["leaders"][0]] if r["stress"]]
    for ax, (key, title) in zip(axes.flat, panels, strict=True):
        if axis["linthresh"] is not None:
            ax.set_xscale("symlog", linthresh=axis["linthresh"])
        if stress:
            ax.axvspan(min(stress), max(stress), color="0.9", zorder=0)
        if key.startswith("settled"):
            ax.axhline(1.0, color="k", lw=0.8, ls=":")
        ax.set_title(title, fontsize=10)
        ax.set_xlabel(f"{axis['title']} [{axis['unit']}]" if axis["unit"] else axis["title"])
        ax.grid(alpha=0.3)
    axes.flat[0].legend(fontsize=7)
    fig.suptitle(f"{name}: {axis['title']} (grey: stress values, x: a seed ended early)")
    _save(fig, path)
    plt.close(fig)


def plot_age(results: Mapping[str, Any], path: Path) -> None:
    """Follower 1's RMS z_d against the mean age of the parent state it holds, measured and as the
    feed-forward model predicts, for the channel axes (paper leader)."""
    plt = _pyplot()
    ff = results["checks"]["feedforward"]
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    for j, axis in enumerate(sorted({p["axis"] for p in ff["points"]})):
        pts = [p for p in ff["points"] if p["axis"] == axis]
        color = _COLORS[j % len(_COLORS)]
        ages = [max(p["mean_age_ms"], 1e-3) for p in pts]
        ax.plot(ages, [p["measured_rms_zd1"] for p in pts], "o", color=color, label=f"{axis}: measured")
        ax.plot(ages, [p["predicted_rms_zd1"] for p in pts], "+", color=color, ms=12, mew=1.5,
                label=f"{axis}: first-order model")
    ax.axhline(ff["ideal_rms_zd1"], color="k", lw=0.8, ls=":", label="ideal channel")
    ax.set_xscale("log")
    ax.set_xlabel("mean age of the held parent state [ms]")
    ax.set_ylabel("RMS z_d of follower 1 [m]")
    ax.set_title("the channel as a feed-forward error (paper leader, first seed)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    _save(fig, path)
    plt.close(fig)


def plot_noise_trigger(results: Mapping[str, Any], path: Path) -> None:
    """Left: the command's one-sample jitter per channel against the noise scale, with the median
    trigger thresholds. Right: events measured and as :func:`predicted_events` gives them."""
    plt = _pyplot()
    nt = results["checks"]["noise_trigger"]
    pts = [p for p in nt["points"] if p["value"] > 0 and p["jitter_v"] is not None]
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4.6))
    x = [p["value"] for p in pts]
    for j, ch in enumerate(("v", "omega")):
        color = _COLORS[j]
        left.plot(x, [p[f"jitter_{ch}"] for p in pts], "o-", color=color, label=f"std of one-sample change of w_{ch}")
        left.plot(x, [p[f"threshold_{ch}"] for p in pts], "--", color=color, label=f"median threshold, tau_{ch}")
        right.plot(x, [p[f"events_{ch}"] for p in pts], "o-", color=color, label=f"tau_{ch}: measured")
        right.plot(x, [p[f"predicted_events_{ch}"] for p in pts], "+", color=color, ms=12, mew=1.5,
                   label=f"tau_{ch}: jitter model")
    right.axhline(nt["samples"], color="k", lw=0.8, ls=":", label="one event per sample")
    left.set_yscale("log")
    for ax in (left, right):
        ax.set_xscale("log")
        ax.set_xlabel("sensing noise, x noisy_sensing")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    left.set_ylabel("N m")
    right.set_ylabel("events (team)")
    left.set_title("command jitter against the trigger threshold")
    right.set_title(f"actuator events ({nt['leader']} leader, first seed)")
    _save(fig, path)
    plt.close(fig)


FIGURES: dict[str, Callable[[Mapping[str, Any]], list[tuple[str, Callable[[Path], None]]]]] = {
    "axes": lambda res: [(f"fig_{name}.png", lambda p, n=name: plot_axis(res, n, p))
                         for name in res["points"] if res["meta"]["axes"][name]["numeric"]],
    "age": lambda res: [("fig_age.png", lambda p: plot_age(res, p))] if res["checks"].get("feedforward") else [],
    "noise_trigger": lambda res: ([("fig_noise_trigger.png", lambda p: plot_noise_trigger(res, p))]
                                  if res["checks"].get("noise_trigger") else []),
}
"""Figure groups -> the ``(file name, draw)`` pairs they give for a results document."""


def figure_plan(results: Mapping[str, Any]) -> list[tuple[str, Callable[[Path], None]]]:
    return [item for group in FIGURES.values() for item in group(results)]
