"""PPO-Lagrangian (training.lagrangian): the dual step, the penalised reward on real env steps, the
run directory and what training.evaluate makes of it, resume, config errors, real training runs."""

from __future__ import annotations

import csv
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import yaml  # noqa: E402

from training import config as C  # noqa: E402
from training.evaluate import load_model, make_policy, run_episodes  # noqa: E402
from training.lagrangian import (  # noqa: E402
    CSV_FIELDS,
    CSV_FILE,
    DUAL_UPDATES,
    CostPenaltyVecEnv,
    Dual,
    DualState,
    LagrangianConfig,
    LagrangianRunConfig,
    dual_ascent,
    load_lagrangian_config,
    multiplier_path_of,
    normalised_error,
    pid_update,
    read_history,
    save_lagrangian_config,
    train,
)
from training.train import make_vec_env  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

# 0.5 s episodes (25 agent steps, so several end within the run), 2 copies x 4 followers, no expert.
# cost_margin 0.05: every follower starts past 5% of its bound, so the episodes cost and, with
# cost_limit 0, the multiplier must rise.
TINY = {
    "name": "tiny_lagrangian",
    "seed": 5,
    "total_timesteps": 512,
    "n_envs": 2,
    "env": {"base_controller": None, "terminate_on_violation": False, "cost_margin": 0.05,
            "episode_seconds": 0.5, "residual_limit": [150.0, 50.0]},
    "train_scenarios": [{}, {"position_noise": 0.2}],
    "ppo": {"n_steps": 32, "batch_size": 64, "n_epochs": 2, "net_arch": [16, 16],
            "zero_init_residual": False},
    "eval": {"freq": 256, "n_seeds": 2},
    "checkpoint_freq": 384,  # mid-rollout (256 agent steps each), after the first dual step
    "progress_bar": False,
}


def tiny(lagrangian: dict | None = None, **over) -> LagrangianRunConfig:
    lag = {"cost_limit": 0.0, "lr_lambda": 0.05, **(lagrangian or {})}
    return LagrangianRunConfig(C.from_dict(C.TrainConfig, {**TINY, **over}), LagrangianConfig(**lag))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    return train(tiny(), tmp_path_factory.mktemp("lag") / "tiny")


# ---------------------------------------------------------------------------
# the dual step
# ---------------------------------------------------------------------------


def test_multiplier_rises_above_the_limit_and_falls_to_zero_below():
    cfg = LagrangianConfig(cost_limit=5.0, lr_lambda=0.1)
    assert dual_ascent(1.0, [8.0, 10.0], cfg) == pytest.approx(1.0 + 0.1 * (9.0 - 5.0))
    assert dual_ascent(1.0, [1.0, 3.0], cfg) == pytest.approx(1.0 - 0.1 * (5.0 - 2.0))
    assert dual_ascent(1.0, [5.0], cfg) == 1.0  # at the limit
    assert dual_ascent(0.2, [0.0, 0.0], cfg) == 0.0  # projected: never below 0
    assert dual_ascent(0.7, [], cfg) == 0.7  # no episode ended in the rollout: no measurement
    assert dual_ascent(99.0, [1e6], LagrangianConfig(cost_limit=0.0, lambda_max=100.0)) == 100.0
    # A run of synthetic rollouts: costs above the limit, then below it.
    lam, path = 0.0, []
    for costs in [[20.0, 30.0]] * 5 + [[0.0, 1.0]] * 30:
        lam = dual_ascent(lam, costs, cfg)
        path.append(lam)
    peak = int(np.argmax(path))
    assert peak == 4 and path[peak] == pytest.approx(5 * 0.1 * 20.0)
    assert all(b < a for a, b in zip(path[peak:], path[peak + 1:], strict=False) if a > 0)
    assert path[-1] == 0.0 and min(path) >= 0.0


def test_lr_zero_keeps_the_multiplier():
    cfg = LagrangianConfig(cost_limit=1.0, lr_lambda=0.0, lambda_init=0.3)
    assert dual_ascent(0.3, [100.0], cfg) == 0.3


def _lambdas(update: str, costs: list[float], cfg: LagrangianConfig) -> list[float]:
    dual, out = Dual(cfg.lambda_init), []
    for c in costs:
        dual = DUAL_UPDATES[update](dual, [c], cfg)
        out.append(dual.lam)
    return out


def test_the_pid_multiplier_rises_falls_and_leaves_its_cap_within_20_updates():
    """Issue 19 item 4, on a synthetic cost sequence: 30 rollouts of episodes 100 times over the
    limit (a from-scratch agent's start), then 40 at half the limit. The PID multiplier rises while
    the cost is over the limit, reaches its cap, falls at once when the cost drops under it and is
    below half the cap within 20 updates, and at 0 when the integral has run out; dual ascent with the
    shipped lr_lambda (0.01) on the same sequence reaches its cap in 21 updates and is still at 99
    40 updates later (it falls by lr_lambda (cost_limit - cost) = 0.025 per update)."""
    limit, over, under = 5.0, [500.0] * 30, [2.5] * 40
    pid = LagrangianConfig(cost_limit=limit, update="pid", kp=5.0, ki=10.0, kd=5.0, lambda_max=100.0)
    lams = _lambdas("pid", over + under, pid)
    rising, falling = lams[:30], lams[30:]
    assert all(b >= a for a, b in zip(rising, rising[1:], strict=False)) and rising[0] > 0
    assert rising[-1] == 100.0  # capped
    assert all(b <= a for a, b in zip(lams[29:], lams[30:], strict=False)) and falling[0] < 100.0
    assert falling[19] <= 50.0 and falling[-1] == 0.0
    ascent = LagrangianConfig(cost_limit=limit, lr_lambda=0.01, lambda_max=100.0)
    old = _lambdas("ascent", over + under, ascent)
    assert old[20] == 100.0 and old[19] < 100.0 and old[-1] == pytest.approx(99.0)


def test_the_pid_multiplier_holds_at_the_limit_and_without_episodes():
    cfg = LagrangianConfig(cost_limit=5.0, update="pid", kp=2.0, ki=1.0, kd=0.0, lambda_max=10.0)
    dual = pid_update(pid_update(Dual(0.0), [10.0], cfg), [10.0], cfg)  # e = 0.5 twice: I = 1
    assert dual == Dual(pytest.approx(2.0 * 0.5 + 1.0), 1.0, 0.5)
    at_limit = pid_update(dual, [5.0], cfg)
    assert at_limit == Dual(1.0, 1.0, 0.0)  # e = 0: the integral's lambda, and it stays there
    assert pid_update(at_limit, [5.0, 5.0], cfg) == at_limit
    assert pid_update(at_limit, [], cfg) is at_limit  # no episode ended: no measurement
    # the integral is clipped at lambda_max / ki: no excess is remembered beyond the cap
    far = Dual(0.0)
    for _ in range(50):
        far = pid_update(far, [1e6], cfg)
    assert far.integral == 10.0 and far.lam == 10.0


def test_the_normalised_error_is_bounded():
    assert normalised_error(10.0, 5.0) == 0.5 and normalised_error(0.0, 5.0) == -1.0
    assert normalised_error(5.0, 5.0) == 0.0 and normalised_error(0.0, 0.0) == 0.0
    assert normalised_error(1e9, 5.0) < 1.0 and normalised_error(3.0, 0.0) == 1.0


# ---------------------------------------------------------------------------
# config errors name the field and the value
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(("over", "field", "value"), [
    ({"cost_limit": -1.0}, "lagrangian.cost_limit", "-1.0"),
    ({"cost_limit": math.inf}, "lagrangian.cost_limit", "inf"),
    ({"cost_limit": math.nan}, "lagrangian.cost_limit", "nan"),
    ({"lr_lambda": -0.01}, "lagrangian.lr_lambda", "-0.01"),
    ({"lr_lambda": math.inf}, "lagrangian.lr_lambda", "inf"),
    ({"lambda_max": 0.0}, "lagrangian.lambda_max", "0.0"),
    ({"lambda_init": 2.0, "lambda_max": 1.0}, "lagrangian.lambda_init", "2.0"),
    ({"lambda_init": -0.5}, "lagrangian.lambda_init", "-0.5"),
    ({"update": "pi"}, "lagrangian.update", "'pi'"),
    ({"update": "pid"}, "lagrangian.ki", "0.0"),
    ({"update": "pid", "ki": 1.0, "lambda_max": math.inf}, "lagrangian.lambda_max", "inf"),
    ({"kp": -1.0}, "lagrangian.kp", "-1.0"),
    ({"kd": math.nan}, "lagrangian.kd", "nan"),
    ({"kp": 1.0}, "lagrangian.kp", "1.0"),  # a gain of pid's with update: ascent
    ({"update": "pid", "ki": 1.0, "cost_limit": 0.0}, "lagrangian.cost_limit", "0.0"),
])
def test_config_errors_name_the_field(over, field, value):
    with pytest.raises(C.ConfigError, match=rf"{field} = {value} is invalid"):
        LagrangianConfig(**{"cost_limit": 1.0, **over})


def _write(tmp_path: Path, section) -> Path:
    doc = {**TINY, "lagrangian": section}
    path = tmp_path / "run.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.mark.parametrize(("section", "message"), [
    ({"cost_limit": -2.0}, r"lagrangian.cost_limit = -2.0 is invalid"),
    ({"cost_limit": 1.0, "lr_lambda": "fast"}, r"lagrangian.lr_lambda must be a number, got 'fast'"),
    ({"cost_limit": 1.0, "lr_lamda": 0.1}, r"unknown key\(s\) \['lagrangian.lr_lamda'\]"),
    ({"lr_lambda": 0.1}, r"lagrangian: .*cost_limit"),
])
def test_config_file_errors_name_the_key(tmp_path, section, message):
    with pytest.raises(C.ConfigError, match=message):
        load_lagrangian_config(_write(tmp_path, section))


def test_config_file_needs_the_section(tmp_path):
    path = tmp_path / "plain.yaml"
    path.write_text(yaml.safe_dump(TINY))
    with pytest.raises(C.ConfigError, match="no 'lagrangian' section"):
        load_lagrangian_config(path)


def test_config_round_trips_and_the_shipped_one_loads(tmp_path):
    cfg = tiny({"lambda_max": math.inf})
    save_lagrangian_config(cfg, tmp_path / "c.yaml")
    assert load_lagrangian_config(tmp_path / "c.yaml") == cfg
    shipped = load_lagrangian_config(ROOT / "configs" / "lagrangian" / "ppo_lagrangian.yaml")
    assert shipped.train.env["base_controller"] is None
    assert shipped.train.env["terminate_on_violation"] is False


def test_dual_state_files_are_checked(tmp_path):
    state = DualState(0.25, (1.0, 2.5), 640, integral=3.5, error=-0.25)
    state.save(tmp_path / "s.json")
    assert DualState.load(tmp_path / "s.json") == state
    # a multiplier file of format 1 (before the pid update) reads with an empty pid memory
    (tmp_path / "v1.json").write_text(json.dumps({"format": "nmr_formation.lagrangian/1", "lambda": 0.5,
                                                  "pending": [], "timesteps": 64}))
    assert DualState.load(tmp_path / "v1.json") == DualState(0.5, (), 64)
    with pytest.raises(ValueError, match="error = 2.0 is invalid"):
        DualState(0.0, error=2.0)
    (tmp_path / "v2.json").write_text(json.dumps({"format": "nmr_formation.lagrangian/2", "lambda": 0.5,
                                                  "pending": [], "timesteps": 64}))  # its pid memory missing
    with pytest.raises(ValueError, match="KeyError: 'integral'"):
        DualState.load(tmp_path / "v2.json")
    with pytest.raises(ValueError, match="lam = -1.0 is invalid"):
        DualState(-1.0)
    (tmp_path / "bad.json").write_text('{"format": "other", "lambda": 1.0}')
    with pytest.raises(ValueError, match="format = 'other'"):
        DualState.load(tmp_path / "bad.json")
    ckpt = tmp_path / "checkpoints" / "rl_model_256_steps.zip"
    assert multiplier_path_of(ckpt).name == "rl_model_lagrangian_256_steps.json"
    assert multiplier_path_of(tmp_path / "model.zip").name == "lagrangian.json"


# ---------------------------------------------------------------------------
# the penalised reward on real env steps
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("batched", [False, True])
def test_wrapper_reward_is_r_minus_lambda_c(batched):
    cfg = tiny(batched=batched).train
    raw, wrapped = make_vec_env(cfg), CostPenaltyVecEnv(make_vec_env(cfg), lam=2.5)
    for venv in (raw, wrapped):
        venv.seed(11)
        venv.reset()
    rng = np.random.default_rng(0)
    costs, metric_costs, episode_costs = [], [], []
    for _ in range(25):  # one whole 0.5 s episode
        act = rng.uniform(-1, 1, (raw.num_envs, 2)).astype(np.float32)
        raw.step_async(act)
        wrapped.step_async(act)
        _, r, d, infos = raw.step_wait()
        _, r_pen, d_pen, infos_pen = wrapped.step_wait()
        c = np.array([i["cost"] for i in infos])
        np.testing.assert_array_equal(r_pen, (r - 2.5 * c).astype(np.float32))
        np.testing.assert_array_equal(d, d_pen)
        costs.append(c)
        for info in infos_pen:
            if "episode_cost" in info:
                episode_costs.append(info["episode_cost"])
                metric_costs.append(info["episode_metrics"]["cost"])
    assert np.concatenate(costs).max() > 0  # the margin 0.05 makes the steps cost
    assert len(episode_costs) == raw.num_envs  # every slot ended its episode once
    np.testing.assert_allclose(episode_costs, metric_costs, rtol=1e-12)  # the env's episode metric
    np.testing.assert_allclose(episode_costs, np.sum(costs, axis=0), rtol=1e-12)
    raw.close()
    wrapped.close()


# ---------------------------------------------------------------------------
# a short real run (CI), its files, and what training.evaluate makes of it
# ---------------------------------------------------------------------------


def test_short_run_moves_lambda_and_writes_the_files(run_dir):
    for name in ("model.zip", "vecnormalize.npz", "config.yaml", "lagrangian.yaml", "lagrangian.csv",
                 "lagrangian.json", "train_info.json", "monitor.csv", "evaluations.csv"):
        assert (run_dir / name).exists(), name
    # limit 0 and every step past the cost margin: no evaluation is within the limit, so no best/
    assert not (run_dir / "best").exists()
    assert list((run_dir / "checkpoints").glob("rl_model_lagrangian_*_steps.json"))
    history = read_history(run_dir / CSV_FILE)
    measured = [r for r in history if r["episodes"] > 0]
    assert measured and all(r["episode_cost"] > 0 for r in measured)
    lams = [r["lambda"] for r in history]
    assert lams[-1] > 0 and lams == sorted(lams)  # cost above the limit 0: lambda only rises
    assert DualState.load(run_dir / "lagrangian.json").lam == lams[-1]
    progress = (run_dir / "logs/segment_0/progress.csv").read_text().splitlines()[0].split(",")
    assert {"lagrangian/lambda", "lagrangian/episode_cost", "lagrangian/cost_limit"} <= set(progress)
    assert list(run_dir.glob("logs/segment_0/events.out.tfevents.*"))
    assert C.load_config(run_dir / "config.yaml") == tiny().train
    assert load_lagrangian_config(run_dir / "lagrangian.yaml") == tiny()


def test_best_is_the_best_return_within_the_cost_limit(tmp_path):
    """Issue 21: best/ of a Lagrangian run is the best model within its cost limit, not the best
    return whatever it costs. A limit the tiny run's evaluations keep (every one of them) gives
    a best/ whose best.json records its cost; the return alone no longer decides."""
    from training.sb3.lagrangian import LagrangianHooks

    hooks = LagrangianHooks(tiny({"cost_limit": 3.0}))
    assert hooks.best_admissible({"return": -1.0, "cost_per_follower": 3.0})
    assert not hooks.best_admissible({"return": 9.0, "cost_per_follower": 3.5})
    run = train(tiny({"cost_limit": 1e9}), tmp_path / "loose")
    best = json.loads((run / "best" / "best.json").read_text())
    assert best["cost_per_follower"] > 0
    with open(run / "evaluations.csv", newline="") as f:
        rows = {int(r["timesteps"]): float(r["return"]) for r in csv.DictReader(f)}
    assert rows[best["timesteps"]] == best["return"] == max(rows.values())


def test_the_dual_table_reads_a_run(run_dir, tmp_path):
    from training.reports.dual_table import dual_row, main

    history = [r for r in read_history(run_dir / CSV_FILE) if r["episodes"] > 0]
    row = dual_row(run_dir, last=2)
    assert row[:4] == ("tiny", "ascent (lr 0.05)", "5", str(len(history)))
    assert row[6] == f"{history[-1]['lambda']:.1f}" and row[7].endswith(" / 0")
    mean = sum(r["episode_cost"] for r in history[-2:]) / len(history[-2:])
    assert row[7] == f"{mean:.2f} / 0"
    table = main([str(run_dir), "--out", str(tmp_path / "t.md")])
    assert (tmp_path / "t.md").read_text() == table and table.count("\n") == 3
    with pytest.raises(SystemExit, match=r"dual_table: .*No such file or directory: .*lagrangian.yaml"):
        main([str(tmp_path)])


def test_run_loads_in_evaluate_without_the_expert(run_dir):
    cfg, model, vecnorm = load_model(run_dir)
    policy = make_policy(f"lag={run_dir}")
    assert policy.env["base_controller"] is None
    # a from-scratch policy trained past violations is scored that way (AGENT_INTERFACE_KEYS)
    assert cfg.env["terminate_on_violation"] is False and policy.env["terminate_on_violation"] is False
    kw = {**C.env_kwargs(cfg), **policy.env}
    (team, per, _), = run_episodes(kw, policy.act, [3])
    assert team["length"] == 25 and team["cost"] == pytest.approx(sum(p["cost"] for p in per))


def test_resume_restores_lambda(run_dir, tmp_path):
    """The checkpoint's multiplier, not lambda_init, is where a resumed run's dual ascent goes on
    from: the checkpoint's multiplier file is set to 42 (the tiny run's own is below 1, and with
    its limit 0 the ascent only rises), and every update after the checkpoint starts there. The
    resume uses the run's own config (anything else but the allowed fields is refused)."""
    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    for name in ("model.zip", "train_info.json"):  # as if killed after its first checkpoint
        (run / name).unlink()
    ckpt = sorted((run / "checkpoints").glob("rl_model_*_steps.zip"))[0]
    saved = DualState.load(multiplier_path_of(ckpt))
    assert 0 < saved.lam < 42.0
    DualState(42.0, saved.pending, saved.timesteps).save(multiplier_path_of(ckpt))
    rows = (run / CSV_FILE).read_text().splitlines()
    (run / CSV_FILE).write_text("\n".join(rows + ["99999,0,nan,nan,7.0"]) + "\n")  # an abandoned row
    train(tiny(total_timesteps=768), run, resume=ckpt)
    history = read_history(run / CSV_FILE)
    before = [r for r in history if r["timesteps"] <= saved.timesteps]
    after = [r for r in history if r["timesteps"] > saved.timesteps]
    assert before and after and all(r["timesteps"] != 99999 for r in history)
    assert all(r["lambda"] >= 42.0 for r in after)
    assert DualState.load(run / "lagrangian.json").lam >= 42.0


def test_a_pid_run_keeps_its_integral_across_a_resume(tmp_path):
    """The pid update in a real run: its memory (integral, last error) is in every multiplier file,
    and a resumed run goes on from the checkpoint's, not from zero."""
    pid = {"update": "pid", "kp": 0.5, "ki": 0.2, "kd": 0.0, "lambda_max": 10.0, "cost_limit": 1e-3,
           "lambda_init": 0.4}
    run = train(tiny(pid), tmp_path / "pid")
    final = DualState.load(run / "lagrangian.json")
    e = final.error
    assert final.integral > 2.0 and e > 0.99  # every episode costs far more than the limit
    assert final.lam == pytest.approx(min(0.5 * e + 0.2 * final.integral, 10.0))
    first = next(r for r in read_history(run / CSV_FILE) if r["episodes"])
    e1 = normalised_error(first["episode_cost"], 1e-3)
    # it went on from lambda_init: the integral starts at 0.4 / 0.2 = 2 (from 0 it would be 0.5 e1 + 0.2 e1)
    assert first["lambda"] == pytest.approx(0.5 * e1 + 0.2 * (2.0 + e1))
    ckpt = sorted((run / "checkpoints").glob("rl_model_*_steps.zip"))[0]
    saved = DualState.load(multiplier_path_of(ckpt))
    assert 0 < saved.integral <= final.integral
    for name in ("model.zip", "train_info.json"):  # as if killed after its first checkpoint
        (run / name).unlink()
    train(tiny(pid, total_timesteps=768), run, resume=ckpt)
    resumed = DualState.load(run / "lagrangian.json")
    updates = sum(1 for r in read_history(run / CSV_FILE) if r["timesteps"] > saved.timesteps and r["episodes"])
    assert resumed.integral == pytest.approx(saved.integral + updates * e, rel=0.01)


def test_resume_with_other_lagrangian_settings_is_refused(run_dir, tmp_path):
    """Issue 21: the allowed list covers the Lagrangian section too: a resume with another cost
    limit or dual step would mix two constrained problems in one run."""
    ckpt = sorted((run_dir / "checkpoints").glob("rl_model_*_steps.zip"))[0]
    with pytest.raises(C.ConfigError, match=r"differs from the run's in \['cost_limit', 'lr_lambda'\] "
                                            r"\(cost_limit: 0\.0 -> 5\.0; lr_lambda: 0\.05 -> 0\.0\)"):
        train(tiny({"cost_limit": 5.0, "lr_lambda": 0.0}), tmp_path / "out", resume=ckpt)
    assert not (tmp_path / "out").exists()


def test_resume_needs_the_multiplier(run_dir, tmp_path):
    ckpt = sorted((run_dir / "checkpoints").glob("rl_model_*_steps.zip"))[0]
    other = tmp_path / "plain" / ckpt.name
    other.parent.mkdir()
    other.write_bytes(ckpt.read_bytes())
    for name in ("config.yaml", "lagrangian.yaml"):  # the run's config, without the multiplier files
        shutil.copy(run_dir / name, other.parent / name)
    with pytest.raises(FileNotFoundError, match="rl_model_lagrangian_.*_steps.json: missing"):
        train(tiny(), tmp_path / "out", resume=other)
    assert not (tmp_path / "out").exists()  # nothing written


def test_a_finished_run_is_not_overwritten(run_dir):
    with pytest.raises(FileExistsError, match="holds a finished run"):
        train(tiny(), run_dir)


def test_lambda_rows_match_the_tensorboard_scalars(run_dir):
    with open(run_dir / "logs/segment_0/progress.csv") as f:
        progress = list(csv.DictReader(f))
    logged = [float(r["lagrangian/lambda"]) for r in progress if r.get("lagrangian/lambda")]
    assert logged == [r["lambda"] for r in read_history(run_dir / CSV_FILE)]


# ---------------------------------------------------------------------------
# a longer real run
# ---------------------------------------------------------------------------


@pytest.mark.slow
def test_shipped_config_short_run_raises_lambda_while_cost_exceeds_the_limit(tmp_path):
    """The shipped config, 150k agent steps (~20 s): the untrained policy's episodes cost far more
    than the limit, so lambda rises at every measured rollout."""
    cfg = load_lagrangian_config(ROOT / "configs" / "lagrangian" / "ppo_lagrangian.yaml", total_timesteps=150_000,
                                 checkpoint_freq=0, progress_bar=False, eval={"freq": 0})
    history = read_history(train(cfg, tmp_path / "short") / CSV_FILE)
    measured = [r for r in history if r["episodes"] > 0]
    assert len(measured) >= 4
    assert all(r["episode_cost"] > cfg.lagrangian.cost_limit for r in measured)
    lams = [r["lambda"] for r in measured]
    assert lams == sorted(lams) and lams[-1] > lams[0] > 0


def test_resume_history_drops_the_update_the_checkpoint_does_not_have(tmp_path):
    # a checkpoint at a rollout's last step is written before that rollout's dual update (SB3 calls
    # on_step before on_rollout_end): its row goes, the resumed run redoes the update
    from training.lagrangian import keep_history
    from training.runs import csv_bytes

    path = tmp_path / CSV_FILE
    path.write_bytes(csv_bytes([CSV_FIELDS, [256, 8, 3.0, -5.0, 0.5], [512, 8, 2.0, -4.0, 0.4],
                                [768, 8, 1.0, -3.0, 0.3]]))
    keep_history(path, 512)
    assert [r["timesteps"] for r in read_history(path)] == [256.0]
