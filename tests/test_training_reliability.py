"""Training reliability: resume keeps the best model and the evaluation schedule, nothing is
written before everything is checked, model directories are data only (no unpickling), errors
name their cause, and a run killed after a checkpoint resumes into a consistent directory."""

from __future__ import annotations

import base64
import csv
import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import torch  # noqa: E402
import yaml  # noqa: E402

from tests.test_training_smoke import TINY  # noqa: E402
from training import config as C  # noqa: E402
from training import evaluate as E  # noqa: E402
from training import train as T  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# 8 slots: every 8 agent steps, so evaluations (every 64) and checkpoints (every 128) land exactly.
RUN = {**TINY, "eval": {"freq": 64, "n_seeds": 2}, "checkpoint_freq": 128}


def cfg_of(**over) -> C.TrainConfig:
    return C.from_dict(C.TrainConfig, {**RUN, **over})


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    """A finished tiny run: 256 agent steps, checkpoints at 128 and 256."""
    torch.set_num_threads(1)
    return T.train(cfg_of(), tmp_path_factory.mktemp("reliable") / "run")


def copy_run(run: Path, dest: Path) -> Path:
    shutil.copytree(run, dest)
    return dest


def snapshot(d: Path) -> dict[str, bytes | None]:
    """Every file (bytes) and directory (None) under ``d``."""
    return {str(p.relative_to(d)): (p.read_bytes() if p.is_file() else None) for p in sorted(d.rglob("*"))}


def eval_rows(d: Path) -> list[list[str]]:
    with open(d / "evaluations.csv", newline="") as f:
        return list(csv.reader(f))[1:]


def write_rows(d: Path, rows: list[list[str]]) -> None:
    header = (d / "evaluations.csv").read_text().splitlines()[0].split(",")
    with open(d / "evaluations.csv", "w", newline="") as f:
        csv.writer(f).writerows([header, *rows])


def timesteps(d: Path) -> list[int]:
    return [int(r[0]) for r in eval_rows(d)]


def yaml_config(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data))
    return path


class Plant:
    """A pickle that creates ``marker`` when unpickled: what a crafted model file could do."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return open, (str(self.marker), "w")


# ---------------------------------------------------------------------------
# 1. resume keeps the best model and the evaluation schedule
# ---------------------------------------------------------------------------


def test_a_fresh_run_evaluates_on_schedule_once_each(run):
    assert timesteps(run) == [0, 64, 128, 192, 256]  # the end of the run is not evaluated twice
    best = json.loads((run / "best" / "best.json").read_text())
    assert best["return"] == max(float(r[1]) for r in eval_rows(run))
    assert str(best["timesteps"]) in [r[0] for r in eval_rows(run) if float(r[1]) == best["return"]]


@pytest.mark.parametrize("record", ["best_json", "evaluations_csv"])
def test_resume_keeps_the_best_model_and_the_schedule(run, tmp_path, record):
    d = copy_run(run, tmp_path / "killed")
    for name in ("model.zip", "train_info.json"):  # as if killed after its last checkpoint
        (d / name).unlink()
    # best/ scored higher than anything the resumed run reaches: it must stay as it is.
    rows = eval_rows(d)
    if record == "best_json":
        info = json.loads((d / "best" / "best.json").read_text())
        # an evaluation the resumed run keeps (at or before its checkpoint; a later one is rewound,
        # test_a_best_model_saved_after_the_checkpoint_is_rewound_to_the_checkpoints)
        (d / "best" / "best.json").write_text(json.dumps({**info, "return": 1e6, "timesteps": 64}))
    else:  # a run from before best.json: best/ holds the best row's model
        (d / "best" / "best.json").unlink(missing_ok=True)
        rows[1][1] = "1000000.0"
        write_rows(d, rows)
    best_before = snapshot(d / "best")
    T.train(cfg_of(total_timesteps=384), d, resume=d / "checkpoints" / "rl_model_128_steps.zip")
    # no row at 0 and no back-to-back evaluations: the schedule carries on after the checkpoint,
    # and the abandoned rows past it (192, 256) are replaced by the resumed run's
    assert timesteps(d) == [0, 64, 128, 192, 256, 320, 384]
    assert eval_rows(d)[:3] == rows[:3]
    assert snapshot(d / "best") == best_before


def test_a_best_model_saved_after_the_checkpoint_is_rewound_to_the_checkpoints(run, tmp_path):
    """Issue 21: with checkpoints rarer than evaluations, a run killed after a new best (saved at
    192, say) and resumed from its last checkpoint (128) kept a best/ whose score no row of the
    trimmed evaluations.csv has. The checkpoint keeps a copy of best/ as it was, and the resume
    restores it."""
    d = copy_run(run, tmp_path / "killed")
    for name in ("model.zip", "train_info.json"):
        (d / name).unlink()
    copy = d / "checkpoints" / "rl_model_128_steps.best"
    # the copy is the best of every evaluation up to the checkpoint, the one at 128 included (the
    # evaluator runs before the checkpoint at a step where both fall)
    upto = {int(r[0]): float(r[1]) for r in eval_rows(d) if int(r[0]) <= 128}
    kept = json.loads((copy / "best.json").read_text())
    assert kept["timesteps"] <= 128 and kept["return"] == max(upto.values())
    future = json.loads((d / "best" / "best.json").read_text())
    (d / "best" / "best.json").write_text(json.dumps({**future, "timesteps": 192, "return": 1e6}))
    T.train(cfg_of(total_timesteps=256), d, resume=d / "checkpoints" / "rl_model_128_steps.zip")
    best = json.loads((d / "best" / "best.json").read_text())
    assert best["return"] < 1e6
    rows = {int(r[0]): float(r[1]) for r in eval_rows(d)}
    assert rows[best["timesteps"]] == best["return"] == max(rows.values())


def test_resume_with_a_changed_config_is_refused_naming_the_fields(run, tmp_path):
    """Issue 21: a resume with another reward (or expert, seeds, gamma) was accepted and mixed two
    runs in one evaluations.csv; only total steps, checkpoint frequency, progress bar and threads
    may change."""
    d = copy_run(run, tmp_path / "killed")
    for name in ("model.zip", "train_info.json"):
        (d / name).unlink()
    before = snapshot(d)
    ckpt = d / "checkpoints" / "rl_model_128_steps.zip"
    changed = cfg_of(env={**RUN["env"], "reward": {"error": 99.0}}, ppo={**RUN.get("ppo", {}), "gamma": 0.5})
    with pytest.raises(C.ConfigError, match=r"differs from the run's in \['env\.reward', 'ppo\.gamma'\] "
                                            r"\(env\.reward: None -> \{'error': 99\.0\}; ppo\.gamma: .* -> 0\.5\)"):
        T.train(changed, d, resume=ckpt)
    assert snapshot(d) == before
    T.train(cfg_of(total_timesteps=320, progress_bar=False), d, resume=ckpt)  # what may change, changes


def test_two_runs_into_one_directory_cannot_mix(tmp_path):
    """Issue 21: two runs started into one --out both ran and interleaved their files. The second
    fails at once while the first holds the directory's lock; the kernel drops a lock when its
    process dies, so a run killed with SIGKILL leaves none behind."""
    from training.runs import RunLock, RunLockedError

    out = tmp_path / "run"
    with RunLock(out), pytest.raises(RunLockedError, match=rf"--out {out} is being written by another run \(pid "
                                                          rf"{os.getpid()}\)"):
        T.train(cfg_of(), out)
    assert sorted(p.name for p in out.iterdir()) == [".run.lock"]  # the second run wrote nothing
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from training.runs import RunLock; "
                               f"RunLock({str(out)!r}).__enter__(); print('locked', flush=True); time.sleep(60)"],
                              cwd=ROOT, stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "locked"
    with pytest.raises(RunLockedError, match=rf"pid {holder.pid}\)"), RunLock(out):
        pass
    holder.send_signal(signal.SIGKILL)
    holder.wait()
    with RunLock(out):  # no stale lock
        pass


def test_resume_writes_the_evaluation_a_killed_run_missed(run, tmp_path):
    d = copy_run(run, tmp_path / "killed")
    for name in ("model.zip", "train_info.json"):
        (d / name).unlink()
    # killed after checkpoint 128 but before its evaluation, in the middle of writing that row
    write_rows(d, eval_rows(d)[:2])
    with open(d / "evaluations.csv", "a") as f:
        f.write("128,-0.5")
    T.train(cfg_of(total_timesteps=256), d, resume=d / "checkpoints" / "rl_model_128_steps.zip")
    assert timesteps(d) == [0, 64, 128, 192, 256]
    assert all(len(r) == 11 for r in eval_rows(d))


def test_resume_into_a_new_directory_starts_its_curve_at_the_checkpoint(run, tmp_path):
    ckpt = run / "checkpoints" / "rl_model_128_steps.zip"
    out = T.train(cfg_of(total_timesteps=256), tmp_path / "branch", resume=ckpt)
    assert timesteps(out) == [128, 192, 256]
    assert (out / "best" / "best.json").exists()


# ---------------------------------------------------------------------------
# 2. nothing written before everything is checked; finished runs are not overwritten
# ---------------------------------------------------------------------------


def test_a_finished_run_is_not_overwritten_without_force(run, tmp_path):
    d = copy_run(run, tmp_path / "finished")
    before = snapshot(d)
    other = yaml_config(tmp_path / "other.yaml", {**RUN, "env": {**RUN["env"], "residual_limit": [5.0, 1.0]}})
    with pytest.raises(FileExistsError, match=r"holds a finished run \(model.zip, train_info.json\).*--force"):
        T.main(["--config", str(other), "--out", str(d)])
    assert snapshot(d) == before
    assert C.env_kwargs(E.load_model(d)[0])["residual_limit"] == (20.0, 5.0)

    for name in ("model.zip", "train_info.json"):
        (d / name).unlink()
    before = snapshot(d)
    with pytest.raises(FileExistsError, match=r"holds an unfinished run .*--resume"):
        T.train(cfg_of(), d)
    assert snapshot(d) == before

    T.train(cfg_of(seed=5, total_timesteps=128), d, force=True)
    assert timesteps(d) == [0, 64, 128]  # the old run's rows and checkpoints are gone
    assert sorted(p.name for p in (d / "checkpoints").iterdir()) == [
        "rl_model_128_steps.best", "rl_model_128_steps.zip", "rl_model_vecnormalize_128_steps.npz"]
    assert json.loads((d / "train_info.json").read_text())["timesteps"] == 128


@pytest.mark.parametrize(
    ("over", "message"),
    [
        ({"device": "cpux"}, r"device = 'cpux' is invalid"),
        ({"seed": -1}, r"seed = -1 is invalid"),
        ({"n_envs": 0}, r"n_envs = 0 is invalid"),
        # the env's own checks (ScenarioConfig, else the engine when the copies are built)
        ({"env": {**TINY["env"], "n_followers": 65}}, r"followers.*65"),
        ({"env": {**TINY["env"], "episode_seconds": 0.0}}, r"episode_seconds"),
        ({"env": {**TINY["env"], "base_controller": "paper_typo"}}, r"base_controller = 'paper_typo'"),
        ({"eval": {"first_seed": -1}}, r"eval.first_seed = -1 is invalid"),
    ],
)
def test_invalid_settings_fail_before_anything_is_written(tmp_path, over, message):
    path = yaml_config(tmp_path / "bad.yaml", {**RUN, **over})
    with pytest.raises(ValueError, match=message):
        T.main(["--config", str(path), "--out", str(tmp_path / "out")])
    assert not (tmp_path / "out").exists()


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_an_unavailable_device_fails_before_anything_is_written(tmp_path):
    with pytest.raises(C.ConfigError, match=r"device = 'cuda' is not available"):
        T.train(cfg_of(device="cuda"), tmp_path / "out")  # SB3 alone would train on the CPU
    assert not (tmp_path / "out").exists()


def test_missing_statistics_are_an_error_when_the_config_normalises(run, tmp_path):
    d = copy_run(run, tmp_path / "nostats")
    for p in d.glob("vecnormalize.*"):
        p.unlink()
    with pytest.raises(FileNotFoundError, match=r"vecnormalize.npz: missing; its config.yaml has normalize.obs"):
        E.load_model(d)
    data = yaml.safe_load((d / "config.yaml").read_text())
    data["normalize"] = {"obs": False, "reward": False}
    (d / "config.yaml").write_text(yaml.safe_dump(data))
    assert E.load_model(d)[2] is None  # a policy trained on raw observations needs none


# ---------------------------------------------------------------------------
# 3. model directories are data only
# ---------------------------------------------------------------------------


def test_a_run_writes_no_pickles(run):
    assert not list(run.rglob("*.pkl"))
    stats = [run / "vecnormalize.npz", run / "best" / "vecnormalize.npz",
             *sorted((run / "checkpoints").glob("rl_model_vecnormalize_*_steps.npz"))]
    assert len(stats) == 4
    for p in stats:
        with np.load(p, allow_pickle=False) as z:
            assert {"obs_mean", "obs_var", "obs_count", "ret_var", "clip_obs", "norm_obs"} <= set(z.files)


@pytest.mark.parametrize("model", ["run", *sorted(f"models/{d.name}" for d in (ROOT / "models").iterdir()
                                                   if (d / "model.zip").exists())])
def test_loading_a_model_directory_never_unpickles(run, model, monkeypatch):
    import cloudpickle

    d = run if model == "run" else ROOT / model
    _, ref_model, ref_norm = E.load_model(d)
    obs = np.random.default_rng(0).normal(size=(32, 16)).astype(np.float32)
    expected = E.sb3_act(ref_model, ref_norm)(obs)

    def refuse(*args, **kwargs):
        raise AssertionError("a model directory was unpickled")

    for module, name in ((pickle, "load"), (pickle, "loads"), (cloudpickle, "loads"), (cloudpickle, "load")):
        monkeypatch.setattr(module, name, refuse)
    _, model_, vecnorm = E.load_model(d)
    np.testing.assert_array_equal(E.sb3_act(model_, vecnorm)(obs), expected)


def test_pickled_statistics_are_refused_unread(run, tmp_path):
    d = copy_run(run, tmp_path / "crafted")
    for p in d.glob("vecnormalize.*"):
        p.unlink()
    marker = tmp_path / "ran"
    (d / "vecnormalize.pkl").write_bytes(pickle.dumps(Plant(marker)))
    with pytest.raises(ValueError, match=r"vecnormalize.pkl is a pickle, which can run code.*"
                                         r"python -m training.convert_stats"):
        E.load_model(d)
    assert not marker.exists()


def _rewrite_data(path: Path, edit) -> None:
    with zipfile.ZipFile(path) as z:
        members = {n: z.read(n) for n in z.namelist()}
    data = json.loads(members["data"])
    edit(data)
    members["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(path, "w") as z:
        for n, b in members.items():
            z.writestr(n, b)


def test_a_crafted_model_zip_runs_no_code(run, tmp_path):
    d = copy_run(run, tmp_path / "crafted")
    marker = tmp_path / "ran"
    payload = {":type:": "<class 'functools.partial'>",
               ":serialized:": base64.b64encode(pickle.dumps(Plant(marker))).decode()}
    _rewrite_data(d / "model.zip", lambda data: data.update(lr_schedule=payload, learning_rate=payload))
    E.load_model(d)  # the schedules are rebuilt from config.yaml, never unpickled
    assert not marker.exists()
    _rewrite_data(d / "model.zip", lambda data: data.update(surprise=payload))
    with pytest.raises(ValueError, match=r"pickled entries \['surprise'\].*refusing to unpickle"):
        E.load_model(d)
    assert not marker.exists()


def test_convert_stats_converts_trusted_pickles_exactly(tmp_path, capsys):
    from training.convert_stats import main as convert_main
    from training.runs import PickledStatsError

    cfg = cfg_of(n_envs=1, ppo={**RUN["ppo"], "zero_init_residual": False})
    venv = T.wrap(T.make_vec_env(cfg), cfg, None)
    model = T.build_model(cfg, venv)
    venv.reset()
    for _ in range(5):  # move the statistics away from their initial values
        venv.step(np.zeros((venv.num_envs, 2), np.float32))
    T.save_run(model, cfg, tmp_path / "new")
    old = copy_run(tmp_path / "new", tmp_path / "old")
    (old / "vecnormalize.npz").unlink()
    venv.save(str(old / "vecnormalize.pkl"))  # SB3's own pickle, as the shipped models had
    (old / "checkpoints").mkdir()
    venv.save(str(old / "checkpoints" / "rl_model_vecnormalize_8_steps.pkl"))
    with pytest.raises(PickledStatsError, match="convert_stats"):
        E.load_model(old)

    convert_main([str(old)])
    printed = capsys.readouterr().out
    assert "unpickling" in printed and "convert only files you trust" in printed
    assert not list(old.rglob("*.pkl"))
    assert (old / "checkpoints" / "rl_model_vecnormalize_8_steps.npz").exists()
    obs = np.random.default_rng(1).normal(scale=3.0, size=(64, 16)).astype(np.float32)
    _, m_old, n_old = E.load_model(old)
    _, m_new, n_new = E.load_model(tmp_path / "new")
    venv.training = False
    np.testing.assert_array_equal(n_old.normalize_obs(obs), venv.normalize_obs(obs))
    np.testing.assert_array_equal(n_new.normalize_obs(obs), venv.normalize_obs(obs))
    a = E.sb3_act(model, venv)(obs)
    assert np.abs(a).max() > 0
    np.testing.assert_array_equal(E.sb3_act(m_old, n_old)(obs), a)
    np.testing.assert_array_equal(E.sb3_act(m_new, n_new)(obs), a)


# ---------------------------------------------------------------------------
# 4. errors that name their cause
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("damage", ["half", "most", "last_byte", "zeroed"])
def test_a_damaged_model_zip_names_the_cause(run, tmp_path, damage):
    d = copy_run(run, tmp_path / "damaged")
    b = bytearray((d / "model.zip").read_bytes())
    if damage == "zeroed":
        b[len(b) // 3: len(b) // 3 + 64] = bytes(64)
    else:
        b = b[: {"half": len(b) // 2, "most": len(b) * 9 // 10, "last_byte": len(b) - 1}[damage]]
    (d / "model.zip").write_bytes(bytes(b))
    with pytest.raises(ValueError, match=r"model.zip is truncated or corrupt"):
        E.load_model(d)
    out = tmp_path / "resumed"
    (d / "checkpoints" / "rl_model_128_steps.zip").write_bytes(bytes(b))
    with pytest.raises(ValueError, match=r"rl_model_128_steps.zip is truncated or corrupt"):
        T.train(cfg_of(), out, resume=d / "checkpoints" / "rl_model_128_steps.zip")
    assert not out.exists()


def test_resume_from_a_missing_checkpoint_names_it(tmp_path):
    ckpt = tmp_path / "checkpoints" / "rl_model_128_steps.zip"
    with pytest.raises(FileNotFoundError, match=r"--resume .*rl_model_128_steps.zip: the checkpoint does not exist"):
        T.main(["--config", str(yaml_config(tmp_path / "c.yaml", RUN)), "--out", str(tmp_path / "out"),
                "--resume", str(ckpt)])
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--n-seeds", "0"], "argument --n-seeds: 0 is invalid; allowed: >= 1"),
        (["--n-seeds", "two"], "argument --n-seeds: 'two' is not an integer"),
        (["--first-seed", "-1"], "argument --first-seed: -1 is invalid; allowed: 0 .. 4294967295"),
    ],
)
def test_evaluate_cli_rejects_bad_numbers(tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit) as e:
        E.main(["--policies", "expert", "--scenarios", "paper", "--no-plots", "--n-seeds", "1",
                "--out", str(tmp_path / "eval"), *argv])
    assert e.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "eval").exists()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_seeds": 0}, r"n_seeds = 0 is invalid; allowed: an integer in 1 \.\. "),
        ({"first_seed": -5}, r"first_seed = -5 is invalid"),
        ({"first_seed": 2**32 - 1, "n_seeds": 2}, r"first_seed = 4294967295 is invalid"),
        ({"policies": []}, r"policies is empty"),
    ],
)
def test_evaluate_main_rejects_bad_numbers(tmp_path, kwargs, message):
    kw = {"policies": ["expert"], "out": tmp_path / "eval", "scenarios": ["paper"], "plots": False, **kwargs}
    with pytest.raises(ValueError, match=message):
        E.evaluate_main(**kw)
    assert not (tmp_path / "eval").exists()


# ---------------------------------------------------------------------------
# 5. kill and resume
# ---------------------------------------------------------------------------


def _check_intact(d: Path, cfg: C.TrainConfig) -> None:
    """Every file a killed run saved reads back whole."""
    from training.runs import NormStats, stats_path_of

    space = T.make_vec_env(cfg, n_envs=1)
    for ckpt in sorted((d / "checkpoints").glob("rl_model_*_steps.zip")):
        NormStats.load(stats_path_of(ckpt))
        T.load_ppo(ckpt, cfg, space.observation_space, space.action_space)
    space.close()
    E.load_model(d / "best")
    C.load_config(d / "config.yaml")
    assert all(len(r) == 11 for r in eval_rows(d)[:-1])  # a killed run may leave a partial last row


def test_a_killed_run_resumes_into_a_consistent_directory(tmp_path):
    cfg_path = yaml_config(tmp_path / "run.yaml", {**RUN, "total_timesteps": 10**7})
    out = tmp_path / "run"
    with open(tmp_path / "train.log", "wb") as log:
        proc = subprocess.Popen([sys.executable, "-m", "training.train", "--config", str(cfg_path), "--out", str(out),
                                 "--no-progress-bar"], cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + 300
            while not (out / "checkpoints" / "rl_model_256_steps.zip").exists():
                assert proc.poll() is None, (tmp_path / "train.log").read_text()
                assert time.monotonic() < deadline, "no checkpoint within 300 s"
                time.sleep(0.02)
        finally:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
    cfg = cfg_of()
    _check_intact(out, cfg)
    ckpts = sorted((out / "checkpoints").glob("rl_model_*_steps.zip"), key=lambda p: int(p.name.split("_")[2]))
    last = ckpts[-1]
    n = int(last.name.split("_")[2])
    rows_before = eval_rows(out)
    best_before = json.loads((out / "best" / "best.json").read_text())
    assert not (out / "model.zip").exists()  # killed, not finished: resuming there needs no --force

    total = n + 256
    T.train(cfg_of(total_timesteps=total), out, resume=last)

    info = json.loads((out / "train_info.json").read_text())
    assert info["timesteps"] == total and info["resumed_from"] == str(last)
    rows = eval_rows(out)
    assert timesteps(out) == list(range(0, total + 1, 64))  # no row at 0 after resume, none twice
    kept = [r for r in rows_before if int(r[0]) <= n]
    assert rows[: len(kept)] == kept  # the first run's rows up to its checkpoint, unchanged
    best = json.loads((out / "best" / "best.json").read_text())
    assert best["return"] >= best_before["return"]  # never lowered
    assert best["return"] == max([best_before["return"], *(float(r[1]) for r in rows[len(kept):])])
    # best/ is the model that scored best.json's return on the evaluation seeds
    bcfg, bmodel, bnorm = E.load_model(out / "best")
    seeds = range(bcfg.eval.first_seed, bcfg.eval.first_seed + bcfg.eval.n_seeds)
    teams = [t for t, _, _ in E.run_episodes(C.env_kwargs(bcfg, bcfg.eval.scenario), E.sb3_act(bmodel, bnorm),
                                             list(seeds))]
    assert np.mean([t["return"] for t in teams]) == pytest.approx(best["return"], rel=1e-9, abs=1e-9)
    _check_intact(out, cfg)
    E.load_model(out)


def test_a_second_main_job_keeps_the_first(tmp_path):
    from training.main import keep_earlier_job

    out = tmp_path / "report"
    (out / "train").mkdir(parents=True)
    (out / "report.md").write_text("first job")
    kept = keep_earlier_job(out)
    assert not out.exists() and (kept / "report.md").read_text() == "first job"
    out.mkdir()
    (out / "report.md").write_text("second job")
    again = keep_earlier_job(out)
    assert again != kept and (again / "report.md").read_text() == "second job"
    assert keep_earlier_job(tmp_path / "nothing") is None
