"""The markdown tables of a MARL comparison (``table.md`` of ``python -m training.marl_eval``)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["TABLE_METRICS", "table_markdown"]

# (metric, column header, format); every entry is "mean +- ci95" over the seeds
TABLE_METRICS = (("return", "return", "{:.2f}"), ("rms_zd", "RMS z_d [m]", "{:.4f}"),
                 ("rms_zphi", "RMS z_phi [rad]", "{:.4f}"), ("events", "events", "{:.0f}"),
                 ("violations", "violations", "{:.2f}"), ("max_zd_ratio", "max abs(z_d)/kb_d", "{:.3f}"))


def _cell(rows: Mapping[tuple[str, str, str], Mapping[str, Any]], key: tuple[str, str, str], fmt: str) -> str:
    row = rows.get(key)
    if row is None:
        return "-"
    mean, ci = row["mean"], row["ci95"]
    text = fmt.format(mean)
    return text if ci != ci or ci == 0 else f"{text} ± {fmt.format(ci)}"  # ci != ci: NaN (one seed)


def table_markdown(doc: Mapping[str, Any]) -> str:
    """The markdown tables of a ``results.json`` (written by :func:`training.evaluation.results.write_results`)."""
    meta = doc["meta"]
    rows = {(r["policy"], r["scenario"], r["metric"]): r for r in doc["summary"]}
    policies, scenarios = meta["policies"], list(meta["scenarios"])
    seeds = meta["seeds"]
    lines = [f"Every policy on the same {len(seeds)} seeds ({seeds[0]}..{seeds[-1]}) per scenario, scored with the "
             f"reward weights {meta['reward']}; mean ± 95% CI over the seeds (none shown when every seed gave the "
             f"same value).", ""]
    training = meta.get("training", {})
    if any("agent_steps" in training.get(p, {}) for p in policies):
        lines += ["| policy | kind | agent steps | training wall time [s] |", "|---|---|---:|---:|"]
        for p in policies:
            t = training.get(p, {})
            kind = t.get("algo", t.get("kind", "-"))
            steps = f"{t['agent_steps']:,}" if "agent_steps" in t else "-"
            lines.append(f"| {p} | {kind} | {steps} | {t.get('wall_s', '-')} |")
        lines.append("")
    lines += ["### Return per scenario", "", "| policy | " + " | ".join(scenarios) + " |",
              "|---|" + "---:|" * len(scenarios)]
    for p in policies:
        lines.append(f"| {p} | " + " | ".join(_cell(rows, (p, s, "return"), "{:.2f}") for s in scenarios) + " |")
    for s in scenarios:
        lines += ["", f"### {s}", "", "| policy | " + " | ".join(h for _, h, _ in TABLE_METRICS) + " |",
                  "|---|" + "---:|" * len(TABLE_METRICS)]
        for p in policies:
            lines.append(f"| {p} | " + " | ".join(_cell(rows, (p, s, m), f) for m, _, f in TABLE_METRICS) + " |")
    return "\n".join(lines) + "\n"
