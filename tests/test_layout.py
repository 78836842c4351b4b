"""The declared layout of the engine (nmr_env.layout) and the tables generated from declarations."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nmr_env import layout
from nmr_env.controller import MEAS, MEAS_SIZE
from nmr_env.env import FormationEnv
from nmr_env.observation import OBSERVATION, OBSERVATION_FIELDS, bounds, observation_table
from nmr_env.reward import REWARD_TERMS, RewardWeights

ROOT = Path(__file__).resolve().parents[1]


def test_rows_have_no_overlaps_and_no_gaps():
    owner = {}
    for q in layout.ORDERED:
        for k in range(q.width):
            row = layout.ROWS[q.name] + k
            assert row not in owner, f"row {row} is both {owner[row]} and {q.name}"
            owner[row] = q.name
    assert sorted(owner) == list(range(layout.N_ROWS))
    assert sum(q.width for q in layout.QUANTITIES) == layout.N_ROWS


def test_persistent_rows_come_first_in_kind_order():
    kinds = [layout.KINDS.index(q.kind) for q in layout.ORDERED]
    assert kinds == sorted(kinds)
    persistent = [q for q in layout.ORDERED if q.kind != "scratch"]
    assert sum(q.width for q in persistent) == layout.N_PERSISTENT
    assert all(q.kind == "input" for q in layout.ORDERED[:1])
    # what is copied into a block (inputs, state) and out of it (state, call sums)
    first_state = min(layout.ROWS[q.name] for q in layout.ORDERED if q.kind == "state")
    assert first_state == layout.OUT_FIRST
    assert all(q.kind in ("input", "state") for q in layout.ORDERED if layout.ROWS[q.name] < layout.IN_ROWS)


def test_groups_are_contiguous_views_and_name_their_fields():
    for group, (start, width) in layout.GROUPS.items():
        names = layout.group_fields(group)
        assert len(names) == width
        assert [layout.ROWS[n] for n in names] == list(range(start, start + width))
    assert layout.group_fields("plant") == ("r", "b", "m11", "m12", "c", "d11", "d22")  # RobotParams.as_array
    assert layout.group_fields("plant_state") == ("x", "y", "psi", "w1", "w2")


def test_the_controllers_measurement_is_a_consecutive_span_of_engine_rows():
    first = layout.R.kb_d
    assert len(layout.MEASUREMENT) == MEAS_SIZE
    for name in MEAS._fields:
        assert layout.ROWS[name] == first + getattr(MEAS, name)


def test_parked_rows_are_the_measured_ones_and_fit():
    assert layout.quantity("parked").width == len(layout.PARKED)
    by_row = {layout.ROWS[q.name]: q for q in layout.ORDERED}
    assert {by_row[row].stage for row in layout.PARKED} == {"sense", "communicate"}
    assert all(by_row[row].kind == "state" for row in layout.PARKED)


def test_declarations_are_validated():
    with pytest.raises(ValueError, match="unknown stage 'decide'"):
        layout.Quantity("x2", "decide", "state", "m", "")
    with pytest.raises(ValueError, match="unknown kind"):
        layout.Quantity("x2", "sense", "kept", "m", "")
    with pytest.raises(ValueError, match="width must be an integer >= 1"):
        layout.Quantity("x2", "sense", "state", "m", "", width=0)
    with pytest.raises(ValueError, match="not an identifier"):
        layout.Quantity("x 2", "sense", "state", "m", "")
    with pytest.raises(ValueError, match="declared twice"):
        layout._build((*layout.QUANTITIES, layout.Quantity("psi", "sense", "state", "rad", "")))


def test_architecture_doc_has_the_generated_layout_table():
    doc = (ROOT / "docs" / "architecture.md").read_text()
    assert layout.layout_table() in doc, "regenerate the table: python -m nmr_env layout docs/architecture.md"


def test_the_layout_command_writes_between_its_markers_and_refuses_them_reversed(tmp_path):
    doc = tmp_path / "doc.md"
    doc.write_text("intro\n<!-- layout-table -->\nold\n<!-- /layout-table -->\nend\n")
    subprocess.run([sys.executable, "-m", "nmr_env", "layout", str(doc)], check=True, cwd=ROOT)
    assert doc.read_text() == f"intro\n<!-- layout-table -->\n{layout.layout_table()}\n<!-- /layout-table -->\nend\n"
    reversed_ = "intro\n<!-- /layout-table -->\nmiddle\n<!-- layout-table -->\nend\n"
    doc.write_text(reversed_)
    out = subprocess.run([sys.executable, "-m", "nmr_env", "layout", str(doc)], capture_output=True, text=True,
                         cwd=ROOT)
    assert out.returncode != 0 and "Traceback" not in out.stderr, out.stderr  # issue 21: was an IndexError
    assert out.stderr.strip() == (f"python -m nmr_env layout: {doc}: <!-- /layout-table --> (line 2) must come "
                                  "after <!-- layout-table --> (line 4)")
    assert doc.read_text() == reversed_  # nothing written


def test_observation_table_generates_fields_bounds_and_the_env_docstring():
    core = [e for e in OBSERVATION if not e.channel]
    assert tuple(e.label for e in core) == OBSERVATION_FIELDS
    assert [e for e in OBSERVATION if e.channel] == list(OBSERVATION[len(core):])  # appended last
    low, high = bounds()
    np.testing.assert_array_equal(low, [e.low for e in core])
    np.testing.assert_array_equal(high, [e.high for e in core])
    np.testing.assert_array_equal(bounds(channel=True)[1], [e.high for e in OBSERVATION])
    doc = "\n".join(line.strip() for line in FormationEnv.__doc__.splitlines())
    assert observation_table() in doc, "paste nmr_env.observation.observation_table() into the env docstring"
    assert f"Box(low, high, ({len(core)},), float32)" in doc and f"``({len(OBSERVATION)},)``" in doc


def test_reward_terms_are_the_weights_fields():
    assert tuple(RewardWeights().__dataclass_fields__) == REWARD_TERMS
    assert RewardWeights(trigger=0.5).as_array()[REWARD_TERMS.index("trigger")] == 0.5


def test_no_function_in_nmr_env_takes_more_than_12_parameters():
    too_many = []
    for path in sorted((ROOT / "nmr_env").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                a = node.args
                names = [x.arg for x in (*a.posonlyargs, *a.args, *a.kwonlyargs)]
                count = len(names) - (names[:1] == ["self"]) + (a.vararg is not None) + (a.kwarg is not None)
                if count > 12:
                    too_many.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({count})")
    assert not too_many


def test_a_call_copies_what_it_reads_and_what_it_changes():
    from nmr_env.stages import communicate as C

    R = layout.R
    every_in, every_out = layout.copy_rows()  # a variant that declares nothing: every link row copied
    ideal_in, ideal_out = layout.copy_rows(C.FRESH[C.IDEAL], C.UNTOUCHED[C.IDEAL])
    for rows_in, rows_out in ((every_in, every_out), (ideal_in, ideal_out)):
        assert all(r < layout.IN_ROWS for r in rows_in) and all(layout.OUT_FIRST <= r < layout.N_PERSISTENT
                                                               for r in rows_out)
        for name in ("x", "psi", "u_v", "eta_v", "w_v", "cmd_v", "violating", "z0_norm", "sum_zd2", "min_near"):
            assert getattr(R, name) in rows_in and getattr(R, name) in rows_out, name  # read, then changed
        for name in ("r", "tau_max", "res_v", "kb_d", "d_des"):
            assert getattr(R, name) in rows_in and getattr(R, name) not in rows_out, name  # only read
        for name in ("d", "z_d_true", "gamma", "near", "time", "sample", "dt"):
            assert getattr(R, name) not in rows_in and getattr(R, name) in rows_out, name  # written first
    for name in ("v_j", "msg_sent", "tx_v", "loss_bad"):
        assert getattr(R, name) in every_in and getattr(R, name) in every_out, name
    for name in ("v_j", "psi_j", "msg_sent"):
        assert getattr(R, name) not in ideal_in and getattr(R, name) in ideal_out, name
    for name in ("tx_sample", "tx_v", "loss_bad"):
        assert getattr(R, name) not in ideal_in and getattr(R, name) not in ideal_out, name
    with pytest.raises(KeyError, match="mask"):
        layout.copy_rows(fresh=("mask",))


def test_stage_code_writes_no_hand_made_offsets():
    # stage code names rows (R.<quantity>); a sum of layout constants would be a hand-made offset
    offending = []
    for path in sorted((ROOT / "nmr_env" / "stages").glob("*.py")):
        for k, line in enumerate(path.read_text().splitlines(), 1):
            if re.search(r"\(R\.\w+ \+ (?!k\))", line) or re.search(r"\bQ_[A-Z]", line):
                offending.append(f"{path.name}:{k}: {line.strip()}")
    assert not offending


# What each worked example of docs/architecture.md claims, checked on a copy of nmr_env with the
# patch applied, with the JIT off (so it compiles nothing): every check fails on the unpatched code.
_WORKED_EXAMPLE_CHECKS = {
"add_a_quantity": r'''
import numpy as np
from nmr_env.formation_v0 import parallel_env
env = parallel_env(base_controller="computed_torque", episode_seconds=0.06, decimation=1)
env.reset(seed=0)
speeds = []
while env.agents:
    speeds.append(np.abs(env.engine.view("v")[0]).copy())  # |v| at the sample the step starts from
    env.step({a: np.zeros(2, np.float32) for a in env.agents})
got = env.engine.view("max_speed")[0]
assert np.array_equal(got, np.max(speeds, axis=0)), (got, np.max(speeds, axis=0))
assert (got > 0).all()
''',
"add_a_reward_term": r'''
import numpy as np
from nmr_env.formation_v0 import parallel_env
from nmr_env.reward import REWARD_TERMS
assert REWARD_TERMS[-1] == "heading"
env = parallel_env(base_controller="computed_torque", episode_seconds=0.1, reward={"heading": 2.0})
env.reset(seed=0)
want = 0.0
while env.agents:
    obs, rew, term, trunc, info = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    want -= 2.0 * (1.0 - env.engine.view("cos_gamma")[0, 0])
got = info["follower_1"]["reward_terms"]["heading"]
assert got < 0 and abs(got - want) <= 1e-9 * abs(want), (got, want)  # summed in another order
''',
"add_a_stage_variant": r'''
import numpy as np
from nmr_env.dynamics import RobotParams
from nmr_env.engine import Engine
from nmr_env.formation import FormationSpec
from nmr_env.layout import R
from nmr_env.trigger import TriggerConfig
spec = FormationSpec(4)
eng = Engine(spec, None, TriggerConfig(), communicate="deaf")
states = np.array([[-1.0 * (i + 1), 0.5 * i, 0.1 * i, 0.3, 0.05] for i in range(4)])
eng.reset_team(0, states, np.tile(RobotParams().as_array(), (4, 1)), np.zeros((4, 7)))
track = np.zeros((10, 6))
track[:, 3] = 1.0  # the leader drives at 1 m/s: an ideal link would hand that over
eng.measure(track)
lanes = eng.lanes[0]
assert np.all(lanes[:, R.v_j] == 0.0) and np.all(lanes[:, R.omega_j] == 0.0)
assert np.array_equal(lanes[:, R.psi_j], states[:, 2])
''',
"add_a_trigger_rule": r'''
import numpy as np
from nmr_env.trigger import TriggerConfig, apply_trigger
w = np.array([1.0, 1.16, 1.3, 0.9, 0.86, -0.5, -0.5, 3.0])  # 1.16: relative to u fires, to w not
cfg = TriggerConfig("command", lam=0.1, lam2=0.05)
held, events = apply_trigger(w, cfg)
u, want = None, []
for k, wk in enumerate(w):
    fire = k == 0 or abs(wk - u) >= 0.1 * abs(wk) + 0.05
    u = wk if fire else u
    want.append(fire)
assert events.tolist() == want, (events.tolist(), want)
assert not np.array_equal(events, apply_trigger(w, TriggerConfig("relative", lam=0.1, lam2=0.05))[1])
''',
}


@pytest.mark.parametrize("patch", sorted((ROOT / "docs" / "examples").glob("*.patch")), ids=lambda p: p.stem)
def test_the_worked_examples_apply_do_what_they_say_and_are_the_ones_shown(patch, tmp_path):
    import os
    import shutil
    import subprocess
    import sys

    if shutil.which("git") is None:
        pytest.skip("needs git (git apply)")
    assert patch.read_text() in (ROOT / "docs" / "architecture.md").read_text()
    assert patch.stem in _WORKED_EXAMPLE_CHECKS, f"docs/examples/{patch.name} has no check of its effect here"
    shutil.copytree(ROOT / "nmr_env", tmp_path / "nmr_env", ignore=shutil.ignore_patterns("__pycache__", "*.zip"))
    # outside any work tree (git apply inside one would skip the paths it does not track)
    git_env = {**os.environ, "GIT_CEILING_DIRECTORIES": str(tmp_path.parent)}
    subprocess.run(["git", "apply", str(patch)], cwd=tmp_path, check=True, capture_output=True, env=git_env)
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1", "PYTHONPATH": str(tmp_path)}
    run = subprocess.run([sys.executable, "-c", _WORKED_EXAMPLE_CHECKS[patch.stem]], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]


def test_the_controller_example_runs():
    import runpy

    team = runpy.run_path(str(ROOT / "examples" / "pd_controller.py"))["run"]()
    assert team["violations"] == 0 and team["rms_zd"] < 0.05
