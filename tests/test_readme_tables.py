"""Reports stay true: the README's result tables are generated from the committed results file
(training.readme_tables), and docs/results/report.md's tables agree with it."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from training.reports.readme_tables import TableSpec, check_file, main, render_table, rewrite

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
RESULTS = ROOT / "docs" / "results" / "results.json"


@pytest.fixture(scope="module")
def summary():
    doc = json.loads(RESULTS.read_text())
    return doc, {(r["policy"], r["scenario"], r["metric"]): r for r in doc["summary"]}


def test_the_readme_tables_agree_with_the_results_file():
    current, _ = check_file(README)
    assert current, "README.md's result tables are stale: run python -m training.readme_tables"
    _, specs = rewrite(README.read_text(), ROOT)
    assert specs and all(s.source == "docs/results/results.json" for s in specs)


def _block_rows(text):
    """The rows of every metrics results-table block (not the ``kind=front`` ones): ``(scenario, policy,
    cells)``."""
    rows = []
    for options, block in re.findall(r"<!--\s*results-table\b(.*?)-->(.*?)<!--\s*/results-table\s*-->", text,
                                     re.DOTALL):
        if "kind=front" in options:
            continue
        for line in block.strip().splitlines()[2:]:
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            rows.append((cells[0], cells[1], cells[2:]))
    return rows


def _first_number(cell):
    return float(re.search(r"[−-]?\d+(?:\.\d+)?", cell).group(0).replace("−", "-"))


def test_every_number_of_the_readme_tables_is_the_results_mean(summary):
    # independent of the renderer: read the committed README's cells back and compare
    _, index = summary
    rows = _block_rows(README.read_text())
    assert rows
    for scen, pol, cells in rows:
        rms, events, violations, ret = (_first_number(c) for c in cells)
        assert rms == round(index[(pol, scen, "rms_zd")]["mean"], 4), (scen, pol)
        assert events == round(index[(pol, scen, "events")]["mean"]), (scen, pol)
        assert violations == index[(pol, scen, "violations")]["mean"], (scen, pol)
        assert ret == round(index[(pol, scen, "return")]["mean"], 1), (scen, pol)


def test_a_changed_number_or_a_stale_results_file_is_caught(tmp_path, summary):
    # issue 11: the README said 9127 events for the shipped policy where its results said 9078
    doc, index = summary
    text = README.read_text()
    events = f"{index[('ppo_residual', 'paper', 'events')]['mean']:.0f}"
    row = next(line for line in text.splitlines() if line.startswith("| paper | ppo_residual |"))
    assert events in row
    tampered = text.replace(row, row.replace(events, str(int(events) + 49)))
    assert tampered != text and rewrite(tampered, ROOT)[0] == text
    # the same README against results that moved: the check fails and names the file
    (tmp_path / "docs" / "results").mkdir(parents=True)
    moved = json.loads(json.dumps(doc))
    for r in moved["summary"]:
        if (r["policy"], r["scenario"], r["metric"]) == ("ppo_residual", "paper", "events"):
            r["mean"] += 31.0
    (tmp_path / "docs" / "results" / "results.json").write_text(json.dumps(moved))
    (tmp_path / "README.md").write_text(text)
    assert not check_file(tmp_path / "README.md")[0]
    assert main([str(tmp_path / "README.md"), "--check"]) == 1
    assert (tmp_path / "README.md").read_text() == text  # --check writes nothing
    assert main([str(tmp_path / "README.md")]) == 0
    assert str(int(events) + 31) in (tmp_path / "README.md").read_text() and check_file(tmp_path / "README.md")[0]
    outside = text.split("<!-- results-table")[0]
    assert (tmp_path / "README.md").read_text().startswith(outside)  # text outside the blocks is kept


def _synthetic(rows):
    return {"summary": [{"policy": p, "scenario": sc, "metric": m, "mean": v, "ci95": c, "n": 20}
                        for (p, sc), cells in rows.items() for m, (v, c) in cells.items()]}


def test_render_marks_the_best_and_the_change_against_the_reference():
    doc = _synthetic({
        ("expert", "paper"): {"rms_zd": (0.0734, 0.0), "events": (13184, 0.0), "violations": (0.0, 0.0),
                              "return": (-152.37, 0.0)},
        ("ppo", "paper"): {"rms_zd": (0.02963, 0.0), "events": (9078, 0.0), "violations": (0.0, 0.0),
                           "return": (-51.61, 0.0)},
        ("expert", "plant_pm20"): {"rms_zd": (0.07495, 0.00228), "events": (16465.2, 470.8),
                                   "violations": (0.0, 0.0), "return": (-166.98, 7.86)},
        ("ppo", "plant_pm20"): {"rms_zd": (0.0366, 0.0029), "events": (17000, 500), "violations": (0.05, 0.1),
                                "return": (-166.98, 5.0)},
    })
    lines = render_table(doc, TableSpec("r.json", ("paper", "plant_pm20"), ("expert", "ppo"), "expert")).splitlines()
    assert lines[0] == "| scenario | policy | RMS z_d [m] | trigger events | violations | return |"
    assert lines[1] == "|---|---|---|---|---|---|"
    assert lines[2] == "| paper | expert | 0.0734 | 13184 | 0 | −152.4 |"
    assert lines[3] == "| paper | ppo | **0.0296 (−60%)** | **9078 (−31%)** | 0 | **−51.6** |"
    # intervals when not zero; the best of each column bold (both, when tied); violations never
    assert lines[4] == "| plant_pm20 | expert | 0.0750 ± 0.0023 | **16465 ± 471** | 0 | **−167.0 ± 7.9** |"
    assert lines[5] == ("| plant_pm20 | ppo | **0.0366 ± 0.0029 (−51%)** | 17000 ± 500 (+3%) | 0.05 ± 0.1 | "
                        "**−167.0 ± 5.0** |")


@pytest.mark.parametrize("options, message", [
    ("source=a.json scenarios=paper", r"needs the option\(s\) \['policies'\]"),
    ("source=a.json scenarios=paper policies=expert colour=red", r"unknown results-table option 'colour'"),
    ("source=a.json scenarios=paper policies=expert policies=x", r"option 'policies' is given twice"),
    ("source=a.json scenarios=paper policies=expert reference=ppo", r"reference='ppo' is not one of"),
    ("source=a.json scenarios=paper,paper policies=expert", r"scenarios names one twice"),
    ("source=a.json scenarios=paper policies", r"option 'policies' is not key=value"),
])
def test_bad_options_are_named(options, message):
    with pytest.raises(ValueError, match=message):
        TableSpec.parse(options)


def test_bad_blocks_are_named(tmp_path, summary):
    doc, _ = summary
    with pytest.raises(ValueError, match=r"policy\(s\) \['ppo_nothing'\] are not in r.json; it has \[.*'expert'"):
        render_table(doc, TableSpec("r.json", ("paper",), ("expert", "ppo_nothing")))
    with pytest.raises(ValueError, match=r"scenario\(s\) \['mars'\] are not in r.json"):
        render_table(doc, TableSpec("r.json", ("mars",), ("expert",)))
    opened = "intro\n<!-- results-table source=r.json scenarios=paper policies=expert -->\n| old |\n"
    with pytest.raises(ValueError, match=r"block opened on line 2 has no <!-- /results-table -->"):
        rewrite(opened, tmp_path)
    with pytest.raises(FileNotFoundError, match=r"line 2: results-table source r.json .* does not exist"):
        rewrite(opened + "<!-- /results-table -->\n", tmp_path)
    with pytest.raises(ValueError, match=r"line 1: unknown results-table option 'x'"):
        rewrite("<!-- results-table x=1 -->\n<!-- /results-table -->", tmp_path)


def test_the_committed_report_tables_agree_with_the_results_file(summary):
    # docs/results/report.md is written by training.reports.report from the same doc as results.json: its
    # per-scenario rows must be what that doc renders to (a hand edit, or files from two runs, fail)
    from training.reports.report import TABLE_METRICS, _fmt

    doc, index = summary
    report = (ROOT / "docs" / "results" / "report.md").read_text()
    checked = 0
    scenarios = [*doc["meta"]["scenarios"], *doc["meta"].get("held_out", {})]  # the held-out set's table too
    # the front's extension points ran only on the scenarios that needed them; every other pair must be there
    front = doc["meta"].get("front", {})
    extended = {f"{family}_lam{e['lam']:g}" + ("" if e["lam2"] is None else f"_floor{e['lam2']:g}"): e["scenarios"]
                for e in front.get("extended", []) for family in front["families"]
                if e.get("family", family) == family}  # an entry without a family: every family (older files)
    skipped = 0
    for scen in scenarios:
        section = report.split(f"### {scen} ", 1)[1].split("\n### ", 1)[0]
        for pol in doc["meta"]["policies"]:
            if pol in extended and scen not in extended[pol]:
                skipped += 1
                continue
            cells = [_fmt(index[(pol, scen, m)]["mean"], index[(pol, scen, m)]["ci95"], fmt) for m, _, fmt in
                     TABLE_METRICS]
            assert f"| `{pol}` | " + " | ".join(cells) + " |" in section, (scen, pol)
            checked += 1
    assert checked == len(scenarios) * len(doc["meta"]["policies"]) - skipped >= len(scenarios) * 30
