"""Evaluation report: markdown tables (mean +- 95% CI), the issue's target check, and plots.

Written by :func:`write_report` into the evaluation directory:

- ``report.md``: per-scenario tables of every policy, the target check of each learned
  policy against ``expert`` (RMS z_d at least 40% lower, no more trigger events, zero
  violations, better return), and the figures;
- ``fig_errors_<scenario>.png``: z_d and z_phi of every follower over time (first seed),
  expert vs the learned policies;
- ``fig_triggers_<scenario>.png``: cumulative trigger events over time;
- ``fig_trajectories_<scenario>.png``: leader and follower paths, expert vs learned;
- ``fig_training_<run>.png``: training curves (monitor returns, periodic evaluation).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["TABLE_METRICS", "target_check", "write_report"]

# (metric, column title, format)
TABLE_METRICS = (
    ("return", "return", "{:.2f}"),
    ("rms_zd", "RMS z_d [m]", "{:.4f}"),
    ("rms_zphi", "RMS z_phi [rad]", "{:.4f}"),
    ("events", "trigger events", "{:.0f}"),
    ("saving_paper", "saving_paper", "{:.3f}"),
    ("saving_per_channel", "saving_per_channel", "{:.3f}"),
    ("violations", "violations", "{:.2f}"),
    ("max_zd_ratio", "max \\|z_d\\|/kb_d", "{:.3f}"),
    ("energy", "energy [N²m²s]", "{:.3g}"),
)
RMS_TARGET = 0.40  # issue 4: RMS z_d at least 40% lower than the expert's
TARGET_SCENARIOS = ("paper", "plant_pm20")


def _fmt(mean: float, ci: float, fmt: str) -> str:
    if not math.isfinite(mean):
        return "-"
    if not math.isfinite(ci):
        return fmt.format(mean)
    return f"{fmt.format(mean)} ± {fmt.format(ci)}"


def _index(summary: Sequence[Mapping[str, Any]]) -> dict[tuple[str, str, str], Mapping[str, Any]]:
    return {(r["policy"], r["scenario"], r["metric"]): r for r in summary}


def target_check(doc: Mapping[str, Any], learned: str, expert: str = "expert") -> list[dict[str, Any]]:
    """Per target scenario: the four criteria of issue 4 for ``learned`` vs ``expert``."""
    idx = _index(doc["summary"])
    rows = []
    for scen in TARGET_SCENARIOS:
        if (learned, scen, "rms_zd") not in idx or (expert, scen, "rms_zd") not in idx:
            continue

        def m(pol, metric, scen=scen):
            return idx[(pol, scen, metric)]["mean"]

        reduction = 1.0 - m(learned, "rms_zd") / m(expert, "rms_zd")
        rows.append({
            "scenario": scen,
            "rms_zd_reduction": reduction,
            "rms_ok": reduction >= RMS_TARGET,
            "events_ok": m(learned, "events") <= m(expert, "events"),
            "violations_ok": m(learned, "violations") == 0,
            "return_ok": m(learned, "return") > m(expert, "return"),
        })
    return rows


def write_report(out: Path, doc: Mapping[str, Any], results: Sequence[Any] | None = None,
                 plots: bool = True, training_runs: Mapping[str, Path] | None = None,
                 extra: str = "") -> Path:
    """Write ``report.md`` (and the figures) for an evaluation ``doc`` of training.evaluate."""
    out = Path(out)
    meta = doc["meta"]
    idx = _index(doc["summary"])
    policies = meta["policies"]
    seeds = meta["seeds"]
    lines = [
        "# Evaluation: expert vs learned policies",
        "",
        f"Policies {', '.join(f'`{p}`' for p in policies)}; {len(seeds)} seeds per scenario "
        f"({seeds[0]}..{seeds[-1]}, identical for every policy); mean ± 95% t-interval over seeds. "
        "Team metrics (SPEC §6): RMS over followers and samples, events = n_v + n_omega summed "
        "over followers, return = per-follower episode return with one set of reward weights "
        f"for every policy: `{meta.get('reward', {})}`. Scenarios without randomisation "
        "(paper, circle, figure_eight) give the same episode for every seed.",
        "",
    ]
    if extra:
        lines += [extra, ""]
    learned = [p for p in policies if p.startswith("ppo")]
    if learned and "expert" in policies:
        lines += ["## Target check (issue 4)", "",
                  "| policy | scenario | RMS z_d reduction vs expert | ≥ 40% | events ≤ expert | "
                  "zero violations | return > expert |", "|---|---|---|---|---|---|---|"]
        for pol in learned:
            for r in target_check(doc, pol):
                yes = {True: "yes", False: "**no**"}
                lines.append(f"| `{pol}` | {r['scenario']} | {100 * r['rms_zd_reduction']:.1f}% | "
                             f"{yes[r['rms_ok']]} | {yes[r['events_ok']]} | {yes[r['violations_ok']]} | "
                             f"{yes[r['return_ok']]} |")
        lines.append("")
    lines += ["## Results by scenario", ""]
    for scen, over in meta["scenarios"].items():
        lines += [f"### {scen} `{over}`", "",
                  "| policy | " + " | ".join(t for _, t, _ in TABLE_METRICS) + " |",
                  "|---|" + "---|" * len(TABLE_METRICS)]
        for pol in policies:
            cells = []
            for metric, _, fmt in TABLE_METRICS:
                r = idx.get((pol, scen, metric))
                cells.append(_fmt(r["mean"], r["ci95"], fmt) if r else "-")
            lines.append(f"| `{pol}` | " + " | ".join(cells) + " |")
        lines.append("")
    if plots and results is not None:
        figs = plot_all(out, results, policies, list(meta["scenarios"]), training_runs or {})
        if figs:
            lines += ["## Figures", ""] + [f"![{f.stem}]({f.name})" for f in figs] + [""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


# ---------------------------------------------------------------------------
# plots
# ---------------------------------------------------------------------------


def plot_all(out: Path, results: Sequence[Any], policies: Sequence[str], scenarios: Sequence[str],
             training_runs: Mapping[str, Path]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    traces = {(r.policy, r.scenario): r.trace for r in results if r.trace is not None}
    # Overlays compare the expert with the learned policies; continuous updating would swamp
    # the trigger plot and draws the same paths as the expert.
    shown = [p for p in policies if p == "expert" or p.startswith("ppo")]
    policies = shown if len(shown) > 1 else [p for p in policies if p != "expert_continuous"]
    figs = []
    # Error curves and triggers for every scenario; trajectories for the first two and paper.
    for scen in scenarios:
        tr = {p: traces[(p, scen)] for p in policies if (p, scen) in traces}
        if not tr:
            continue
        figs.append(_plot_errors(out / f"fig_errors_{scen}.png", tr, scen))
        figs.append(_plot_triggers(out / f"fig_triggers_{scen}.png", tr, scen))
        figs.append(_plot_trajectories(out / f"fig_trajectories_{scen}.png", tr, scen))
    for name, run in training_runs.items():
        f = _plot_training(out / f"fig_training_{name}.png", Path(run), name)
        if f is not None:
            figs.append(f)
    return figs


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _plot_errors(path: Path, tr: Mapping[str, Mapping[str, np.ndarray]], scen: str) -> Path:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    for k, (pol, t) in enumerate(tr.items()):
        for i in range(t["z_d"].shape[1]):
            label = pol if i == 0 else None
            axes[0].plot(t["t"], t["z_d"][:, i], color=f"C{k}", lw=0.8, alpha=0.8, label=label)
            axes[1].plot(t["t"], t["z_phi"][:, i], color=f"C{k}", lw=0.8, alpha=0.8, label=label)
    axes[0].set_ylabel("z_d [m]")
    axes[1].set_ylabel("z_phi [rad]")
    axes[1].set_xlabel("t [s]")
    axes[0].set_title(f"{scen}: formation errors of every follower (first seed)")
    axes[0].legend(loc="upper right", fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    return _save(fig, path)


def _plot_triggers(path: Path, tr: Mapping[str, Mapping[str, np.ndarray]], scen: str) -> Path:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 3.8))
    for k, (pol, t) in enumerate(tr.items()):
        cum = np.cumsum(t["events"], axis=0)
        for i in range(cum.shape[1]):
            ax.plot(t["t"], cum[:, i], color=f"C{k}", lw=1.0, ls=("-", "--", "-.", ":")[i % 4],
                    label=f"{pol} f{i + 1}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("cumulative events (both channels)")
    ax.set_title(f"{scen}: trigger sequences per follower (first seed)")
    ax.legend(fontsize=7, ncol=len(tr))
    ax.grid(alpha=0.3)
    return _save(fig, path)


def _plot_trajectories(path: Path, tr: Mapping[str, Mapping[str, np.ndarray]], scen: str) -> Path:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 6))
    first = next(iter(tr.values()))
    ax.plot(first["xy"][:, 0, 0], first["xy"][:, 0, 1], "k-", lw=2, label="leader")
    for k, (pol, t) in enumerate(tr.items()):
        for i in range(1, t["xy"].shape[1]):
            ax.plot(t["xy"][:, i, 0], t["xy"][:, i, 1], color=f"C{k}", lw=0.9,
                    ls=("-", "--", "-.", ":")[k % 4], label=pol if i == 1 else None)
            ax.plot(*t["xy"][0, i], "o", color=f"C{k}", ms=3)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{scen}: paths (first seed)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as f:
        rows = [r for r in csv.reader(f) if r and not r[0].startswith("#")]
    if len(rows) < 2:
        return {}
    head, body = rows[0], rows[1:]
    cols = {}
    for j, h in enumerate(head):
        vals = []
        for r in body:
            try:
                vals.append(float(r[j]))
            except (ValueError, IndexError):
                vals.append(np.nan)
        cols[h] = np.array(vals)
    return cols


def _plot_training(path: Path, run: Path, name: str) -> Path | None:
    """Monitor returns (per follower episode) vs agent steps, and the periodic evaluations."""
    import matplotlib.pyplot as plt

    progress = sorted(run.glob("logs/segment_*/progress.csv"))
    evals = run / "evaluations.csv"
    if not progress and not evals.exists():
        return None
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for p in progress:
        c = _read_csv(p)
        if "time/total_timesteps" in c and "rollout/ep_rew_mean" in c:
            axes[0].plot(c["time/total_timesteps"], c["rollout/ep_rew_mean"], "C0-", lw=1)
    axes[0].set_title("training return (stochastic, per follower)")
    if evals.exists():
        e = _read_csv(evals)
        if e:
            for ax, key, label in ((axes[1], "return", "eval return"),
                                   (axes[2], "rms_zd", "eval RMS z_d [m]")):
                ax.plot(e["timesteps"], e[key], "C1o-", ms=3, label=name)
                ax.axhline(e[f"expert_{key}"][0], color="k", ls="--", lw=1, label="expert")
                ax.set_title(label + " (deterministic, fixed seeds)")
                ax.legend(fontsize=8)
    for ax in axes:
        ax.set_xlabel("agent steps")
        ax.grid(alpha=0.3)
    return _save(fig, path)
