"""Result tables of markdown files, generated from an evaluation's results file so they cannot drift.

``python -m training.readme_tables [FILE ...] [--check]`` (default ``README.md``; :mod:`training.readme_tables`)

A table is a block between two HTML comments that say where its numbers come from::

    <!-- results-table source=docs/results/results.json scenarios=paper,plant_pm20
         policies=expert,computed_torque,ppo_residual reference=expert -->
    | scenario | policy | RMS z_d [m] | trigger events | violations | return |
    ...
    <!-- /results-table -->

The command rewrites each block from its ``source`` (a ``results.json`` of
:mod:`training.evaluate`, relative to the markdown file's folder); ``--check`` rewrites nothing and
exits with status 1 naming every block that disagrees with its source (a test runs it on the
committed README). Text outside the blocks is never touched.

Options of the opening comment:

============== ==================================================================================
``source``     the results file
``scenarios``  comma-separated scenario names of the results, in table order
``policies``   comma-separated policy names of the results, in row order within a scenario
``reference``  optional: a policy of ``policies``; the others' RMS z_d and events also show their
               change against it, in percent
``kind``       optional: ``metrics`` (the default: the table above) or ``front``: per scenario,
               which of ``policies`` the classical front does not dominate, and the closest one's
               gap to it (:mod:`training.reports.front`)
============== ==================================================================================

A cell is the mean over the evaluation's seeds, ``± the 95% half-width`` when that is not zero
(deterministic scenarios give the same episode for every seed). In each scenario the best RMS z_d,
events and return (all that tie for best) are bold.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .front import compare_all, standing

__all__ = ["BEGIN", "END", "TableSpec", "check_file", "render_table", "rewrite"]

BEGIN = "results-table"
END = "/results-table"
_BEGIN_RE = re.compile(r"<!--\s*results-table\b(?P<options>.*?)-->", re.DOTALL)
_END_RE = re.compile(r"<!--\s*/results-table\s*-->")

# (metric of the results file, column title, number format, the better direction: -1 lower, +1 higher, 0 none)
COLUMNS = (
    ("rms_zd", "RMS z_d [m]", "{:.4f}", -1),
    ("events", "trigger events", "{:.0f}", -1),
    ("violations", "violations", "{:g}", 0),
    ("return", "return", "{:.1f}", +1),
)
_CHANGED = ("rms_zd", "events")  # the columns that show their change against the reference
_OPTIONS = ("source", "scenarios", "policies", "reference", "kind")
KINDS = ("metrics", "front")
MINUS = "\u2212"  # typographic minus, as in the rest of the README


@dataclass(frozen=True)
class TableSpec:
    """What one block shows: the options of its opening comment (module docstring)."""

    source: str
    scenarios: tuple[str, ...]
    policies: tuple[str, ...]
    reference: str | None = None
    kind: str = "metrics"

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"results-table kind={self.kind!r} is unknown; known: {list(KINDS)}")
        if not isinstance(self.source, str) or not self.source:
            raise ValueError(f"results-table source must be a path, got {self.source!r}")
        for key in ("scenarios", "policies"):
            names = getattr(self, key)
            if not names or not all(isinstance(n, str) and n for n in names):
                raise ValueError(f"results-table {key} must name at least one, got {names!r}")
            if len(set(names)) != len(names):
                raise ValueError(f"results-table {key} names one twice: {list(names)}")
        if self.reference is not None and self.reference not in self.policies:
            raise ValueError(f"results-table reference={self.reference!r} is not one of policies={list(self.policies)}")

    @classmethod
    def parse(cls, options: str) -> TableSpec:
        """From the ``key=value`` words of an opening comment; unknown or repeated keys are errors."""
        found: dict[str, str] = {}
        for word in options.split():
            key, sep, value = word.partition("=")
            if not sep or not value:
                raise ValueError(f"results-table option {word!r} is not key=value (keys: {list(_OPTIONS)})")
            if key not in _OPTIONS:
                raise ValueError(f"unknown results-table option {key!r}; known: {list(_OPTIONS)}")
            if key in found:
                raise ValueError(f"results-table option {key!r} is given twice")
            found[key] = value
        missing = [k for k in ("source", "scenarios", "policies") if k not in found]
        if missing:
            raise ValueError(f"results-table needs the option(s) {missing}")
        return cls(found["source"], tuple(found["scenarios"].split(",")), tuple(found["policies"].split(",")),
                   found.get("reference"), found.get("kind", "metrics"))


def _number(value: float, fmt: str) -> str:
    text = fmt.format(value)
    return MINUS + text[1:] if text.startswith("-") else text


def _cell(row: Mapping[str, Any], fmt: str) -> str:
    mean, ci = row["mean"], row["ci95"]
    if not math.isfinite(mean):
        return "-"
    if math.isfinite(ci) and ci > 0:
        return f"{_number(mean, fmt)} ± {_number(ci, fmt)}"
    return _number(mean, fmt)


def _change(value: float, reference: float) -> str:
    """``(−60%)``: the relative change against the reference, rounded to a whole percent."""
    if not (math.isfinite(value) and math.isfinite(reference)) or reference == 0:
        return ""
    pct = 100.0 * (value / reference - 1.0)
    return f" ({_number(pct, '{:+.0f}')}%)"


def render_table(doc: Mapping[str, Any], spec: TableSpec) -> str:
    """The markdown table of ``spec`` from an evaluation ``doc`` (the contents of a results.json)."""
    if spec.kind == "front":
        return render_front_table(doc, spec)
    index = {(r["policy"], r["scenario"], r["metric"]): r for r in doc["summary"]}
    known_scenarios = list(dict.fromkeys(r["scenario"] for r in doc["summary"]))
    known_policies = list(dict.fromkeys(r["policy"] for r in doc["summary"]))
    for key, names, known in (("scenario", spec.scenarios, known_scenarios), ("policy", spec.policies, known_policies)):
        unknown = [n for n in names if n not in known]
        if unknown:
            raise ValueError(f"results-table {key}(s) {unknown} are not in {spec.source}; it has {known}")
    lines = ["| scenario | policy | " + " | ".join(title for _, title, _, _ in COLUMNS) + " |",
             "|---|---|" + "---|" * len(COLUMNS)]
    for scen in spec.scenarios:
        rows = {pol: {m: index.get((pol, scen, m)) for m, _, _, _ in COLUMNS} for pol in spec.policies}
        missing = [f"{pol}/{m}" for pol, cells in rows.items() for m, cell in cells.items() if cell is None]
        if missing:
            raise ValueError(f"results-table: {spec.source} has no {missing} on scenario {scen!r}")
        best = {}
        for metric, _, _, sense in COLUMNS:
            means = [rows[pol][metric]["mean"] for pol in spec.policies if math.isfinite(rows[pol][metric]["mean"])]
            if sense and means:
                best[metric] = max(means) if sense > 0 else min(means)
        for pol in spec.policies:
            cells = []
            for metric, _, fmt, _ in COLUMNS:
                row = rows[pol][metric]
                text = _cell(row, fmt)
                if spec.reference is not None and pol != spec.reference and metric in _CHANGED:
                    text += _change(row["mean"], rows[spec.reference][metric]["mean"])
                cells.append(f"**{text}**" if best.get(metric) == row["mean"] else text)
            lines.append(f"| {scen} | {pol} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def render_front_table(doc: Mapping[str, Any], spec: TableSpec) -> str:
    """Per scenario of ``spec``: the policies of ``spec`` the classical front does not dominate, and
    the one nearest to it or furthest below it (the smallest relative gap at its own events,
    :func:`training.reports.front.standing`) with its z_phi gap, its verdict and whether a classical
    point or mixture of two is no worse in events, RMS z_d and RMS z_phi at once
    (:func:`training.reports.front.dominating_mixture`)."""
    if "front" not in doc["meta"]:
        raise ValueError(f"results-table kind=front: {spec.source} has no classical front (meta.front); evaluate "
                         "with a lambda sweep")
    fronts = compare_all(doc, spec.policies, spec.scenarios)
    lines = ["| scenario | not dominated by the classical front | nearest to the front | its events | its RMS z_d [m] "
             "| the front's at its events [m] | gap | its RMS z_phi − the front's [rad] | verdict "
             "| a classical point or pair no worse in events, z_d and z_phi |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for scen in spec.scenarios:
        front, rows = fronts[scen]
        if front is None or not rows:
            raise ValueError(f"results-table: {spec.source} has no front or none of {list(spec.policies)} on "
                             f"scenario {scen!r}")
        names, best = standing(rows)
        winners = ", ".join(f"`{w}`" for w in names) or "none"
        if best is None:
            lines.append(f"| {scen} | {winners} | - | - | - | - | - | - | all beyond the front's span | - |")
            continue
        gap = _number(100.0 * best.gap / best.front_rms_zd, "{:+.0f}") + "%"
        lines.append(f"| {scen} | {winners} | `{best.policy}` | {best.events:.0f} | {_number(best.rms_zd, '{:.4f}')} | "
                     f"{_number(best.front_rms_zd, '{:.4f}')} | {gap} | {_number(best.zphi_gap, '{:+.4f}')} | "
                     f"{best.label} | {'yes' if best.pareto_dominated else 'none'} |")
    return "\n".join(lines)


def rewrite(text: str, base: Path) -> tuple[str, list[TableSpec]]:
    """``text`` with every results-table block regenerated (sources relative to ``base``), and the
    blocks' specs in order. A block without its closing comment is an error naming its line."""
    out, specs, pos = [], [], 0
    sources: dict[Path, Mapping[str, Any]] = {}
    while True:
        begin = _BEGIN_RE.search(text, pos)
        if begin is None:
            out.append(text[pos:])
            break
        line = text.count("\n", 0, begin.start()) + 1
        end = _END_RE.search(text, begin.end())
        nested = _BEGIN_RE.search(text, begin.end())
        if end is None or (nested is not None and nested.start() < end.start()):
            raise ValueError(f"the results-table block opened on line {line} has no <!-- {END} --> before the "
                             "next block or the end of the file")
        try:
            spec = TableSpec.parse(begin.group("options"))
        except ValueError as e:
            raise ValueError(f"line {line}: {e}") from None
        path = (base / spec.source).resolve()
        if path not in sources:
            if not path.is_file():
                raise FileNotFoundError(f"line {line}: results-table source {spec.source} ({path}) does not exist")
            sources[path] = json.loads(path.read_text())
        out += [text[pos:begin.end()], "\n", render_table(sources[path], spec), "\n", end.group(0)]
        specs.append(spec)
        pos = end.end()
    return "".join(out), specs


def check_file(path: str | Path) -> tuple[bool, str]:
    """``(up to date, the regenerated text)`` of a markdown file's results-table blocks."""
    path = Path(path)
    text = path.read_text()
    new, _ = rewrite(text, path.parent)
    return new == text, new


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("files", nargs="*", default=["README.md"], help="markdown files with results-table blocks")
    p.add_argument("--check", action="store_true", help="only compare; exit 1 when a block is stale")
    a = p.parse_args(argv)
    stale = []
    for name in a.files:
        current, new = check_file(name)
        if current:
            continue
        stale.append(name)
        if not a.check:
            Path(name).write_text(new)
    verb = "are stale" if a.check else "were rewritten"
    print(f"results tables {verb} in: {', '.join(stale)}" if stale else "results tables are up to date")
    return 1 if stale and a.check else 0


if __name__ == "__main__":
    sys.exit(main())
