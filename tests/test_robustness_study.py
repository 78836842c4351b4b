"""The robustness study (``python -m baselines.robustness``, issue 10 item 7) on a tiny grid.

Two values on each of three axes, one seed, 1.5 s episodes, the paper leader: the study writes its
results, figures and report; the report is rendered from ``results.json`` alone; two runs give the
same bytes; bad command lines fail with a message naming the bad value.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from baselines import make_baseline
from baselines import robustness as rs
from nmr_env.engine import Engine
from nmr_env.scenario import ScenarioConfig

TINY = ["--axes", "latency,noise,named", "--grid", "latency=0,50", "--grid", "noise=0,1",
        "--grid", "named=paper,mixed_fleet", "--leaders", "paper", "--seeds", "1", "--episode-seconds", "1.5"]


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("robustness")
    assert rs.main(["--out", str(out), *TINY]) == 0
    return out


def test_outputs_exist(study):
    results = json.loads((study / "results.json").read_text(encoding="utf-8"))
    assert set(results["points"]) == {"latency", "noise", "named"}
    assert [r["value"] for r in results["points"]["latency"]["paper"]] == [0, 50]
    assert results["figures"] == ["fig_latency.png", "fig_noise.png", "fig_age.png", "fig_noise_trigger.png"]
    for name in results["figures"]:
        assert (study / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    report = (study / "README.md").read_text(encoding="utf-8")
    for name in results["figures"]:
        assert f"]({name})" in report
    assert "## Where the expert breaks" in report
    # the 50 ms point's held parent state is 50 ms old once the first message arrived
    age = results["points"]["latency"]["paper"][1]["mean"]["mean_age_ms"]
    assert 45.0 < age <= 50.0


def test_report_is_rendered_from_results(study):
    results = json.loads((study / "results.json").read_text(encoding="utf-8"))
    assert (study / "README.md").read_text(encoding="utf-8") == rs.render_report(results)
    # a number changed in results.json changes the table: nothing in it is typed by hand
    row = results["points"]["latency"]["paper"][1]
    row["mean"]["rms_zd"] = 1.23456
    row["worst"]["events"] = 987654
    report = rs.render_report(results)
    assert "| 50 ms | 1/1* | 1.2346 / " in report
    assert "987,654" in report


def test_same_bytes_twice(study, tmp_path):
    assert rs.main(["--out", str(tmp_path), *TINY]) == 0
    for path in sorted(study.iterdir()):
        assert (tmp_path / path.name).read_bytes() == path.read_bytes(), path.name


@pytest.mark.parametrize(("argv", "message"), [
    (["--axes", "latncy"], "unknown axis ['latncy']"),
    (["--seeds", "0"], "n_seeds must be an integer in [1, 100], got 0"),
    (["--episode-seconds", "-1"], "episode_seconds must be a horizon in (0, 600] s"),
    (["--leaders", "spiral"], "unknown leader 'spiral'"),
    (["--axes", "latency", "--grid", "latency=abc"], "axis 'latency': 'abc' is not a number"),
    (["--axes", "latency", "--grid", "latency=-5"], "axis 'latency' value must be a number in [0, inf)"),
    (["--axes", "loss", "--grid", "loss=100"], "axis 'loss' value must be a number in [0, 100)"),
    (["--axes", "latency", "--grid", "loss=10"], "grid names axis 'loss', which is not among the axes run"),
    (["--axes", "latency", "--grid", "latencyy=10"], "expected AXIS=v1,v2,..."),
    (["--axes", "named", "--grid", "named=nowhere"], "axis 'named': unknown value 'nowhere'"),
    (["--axes", "latency", "--grid", "latency=2000", "--episode-seconds", "1"], "channel.latency"),
])
def test_bad_command_lines(argv, message, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        rs.main(["--out", str(tmp_path), *argv])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # nothing runs or is written before the grid is valid


def test_break_point_names_first_failure_and_last_complete():
    def row(value, completed, n=5):
        end = None if completed == n else {"seed": 1, "status": "constraint_violated", "at_s": 2.5}
        return {"value": value, "completed": completed, "n": n, "first_end": end}

    b = rs.break_point([row(1, 5), row(2, 5), row(4, 3), row(8, 0)], numeric=True)
    assert b["first_failure"] == {"value": 4, "failed_seeds": 2, "n": 5, "seed": 1, "status": "constraint_violated",
                                  "at_s": 2.5}
    assert b["last_complete"] == 2 and b["tested_max"] == 8
    assert rs.break_point([row(1, 5), row(2, 5)], numeric=True)["first_failure"] is None
    assert rs.break_point([row("a", 5), row("b", 4)], numeric=False)["failures"][0]["value"] == "b"


def test_held_samples_delay_and_loss():
    late = ScenarioConfig(channel={"latency": 0.05}, episode_seconds=1.0)
    held = rs.held_samples(late, noise_seed=7, key=0)
    k = np.arange(held.size)
    assert np.array_equal(held, np.maximum(k - 50, 0))
    lossy = ScenarioConfig(channel={"loss": 0.5}, episode_seconds=10.0)
    age = np.arange(lossy.n_steps) - rs.held_samples(lossy, noise_seed=7, key=0)
    assert abs(age.mean() - 1.0) < 0.1  # independent losses at p: p / (1 - p) samples on average


def test_rectified_push_is_even_noise_against_the_error():
    design = rs.Runner(echo=lambda s: None).design
    sigma = 200.0  # |z_v sigma| >> eps: the law is -(1 + lambda) |rho| sign(z_v)
    expected = (1.0 + design.lam) * sigma * math.sqrt(2.0 / math.pi)
    assert rs.rectified_push(sigma, design, z_v=0.5) == pytest.approx(expected, rel=0.02)
    assert rs.rectified_push(sigma, design, z_v=-0.5) == pytest.approx(-expected, rel=0.02)


@pytest.mark.parametrize("channel", [{"loss": 0.3, "burst": 20.0}, {"latency": 0.02, "loss": 0.5}])
def test_held_samples_are_the_engines(channel):
    # the engine's own record of which sample's message each follower holds, one sample at a time
    world = ScenarioConfig(channel=channel, episode_seconds=0.3)
    episode = world.build(np.random.default_rng(100003))
    engine = Engine(world.spec, *make_baseline("paper"), dt=world.dt, channel=world.channel,
                    robot_radius=world.radius)
    engine.reset_team(0, episode.states, episode.plant_rows, episode.dist_rows, noise_seed=episode.noise_seed)
    track = world.leader_track()
    heard = []
    for _ in range(world.n_steps - 1):
        engine.advance(track, 1)
        heard.append(engine.view("msg_sent")[0].copy())  # read at the next sample (the observation's)
    model = np.stack([rs.held_samples(world, episode.noise_seed, i) for i in range(world.n_followers)], axis=1)
    assert np.array_equal(np.array(heard), model[1:])
