"""The package as users install it (issue 21, item 7): the wheel holds every package and the
shipped configs and models, and the main job runs from it, outside the source tree."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import tomllib
from setuptools import find_packages

from nmr_env import prebuilt

ROOT = Path(__file__).resolve().parents[1]


def _data_packages(folder: str, package: str) -> set[str]:
    base = ROOT / folder
    return {package} | {f"{package}.{d.relative_to(base).as_posix().replace('/', '.')}"
                         for d in base.rglob("*") if d.is_dir() and not d.name.startswith((".", "__"))}


def test_the_package_list_is_the_source_tree_and_its_data():
    setup = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    code = set(find_packages(str(ROOT), include=["nmr_env*", "baselines*", "training*"]))
    data = _data_packages("configs", "training.configs") | _data_packages("models", "training.models")
    assert set(setup["packages"]) == code | data, "update [tool.setuptools] packages in pyproject.toml"
    assert setup["package-dir"] == {"training.configs": "configs", "training.models": "models"}
    assert set(data) - {"training.configs", "training.models"} <= set(setup["package-data"])


def test_a_shipped_config_is_taken_by_name():
    from training.cli import config_arg
    from training.shipped import CONFIGS_DIR, config_path, shipped_config_names

    assert config_path("ppo_residual") == CONFIGS_DIR / "ppo_residual.yaml"
    assert config_path("marl/mappo") == CONFIGS_DIR / "marl" / "mappo.yaml"
    assert config_path("ppo_trigger.yaml") == CONFIGS_DIR / "ppo_trigger.yaml"
    assert config_path(str(CONFIGS_DIR / "ppo_trigger.yaml")) == CONFIGS_DIR / "ppo_trigger.yaml"  # a file: itself
    for outside in ("/tmp/ppo_residual", "../ppo_residual", "configs/nothing.yaml"):
        with pytest.raises(FileNotFoundError, match="neither a file nor a shipped config"):
            config_path(outside)
    assert {"ppo_residual", "ppo_trigger", "lagrangian/ppo_lagrangian", "marl/ippo"} <= set(shipped_config_names())
    with pytest.raises(FileNotFoundError, match=r"--config ppo_nothing: neither a file nor a shipped config; "
                                                r"shipped: \['ablation/base'"):
        config_path("ppo_nothing")
    import argparse

    with pytest.raises(argparse.ArgumentTypeError, match=r"^neither a file nor a shipped config"):
        config_arg("ppo_nothing")


_PROBE = """
import json, sys
sys.path.insert(0, sys.argv[1])
import nmr_env, training
from training.shipped import CONFIGS_DIR, MODELS_DIR
print(json.dumps({"nmr_env": nmr_env.__file__, "training": training.__file__, "configs": str(CONFIGS_DIR),
                  "models": str(MODELS_DIR)}))
"""

_MAIN = """
import runpy, sys
sys.path.insert(0, sys.argv.pop(1))
sys.argv[0] = "training.main"
runpy.run_module("training.main", run_name="__main__", alter_sys=True)
"""


_PIP = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel, built from a copy of the tree (setuptools reuses a tree's build/ and would ship a
    module removed since) with the prebuilt kernels of these sources in it (made when the tree's
    are missing or stale, as ``make`` would)."""
    from nmr_env.jit import FINGERPRINT

    tmp = tmp_path_factory.mktemp("wheel")
    source, wheels = tmp / "source", tmp / "wheels"
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(".git", ".venv*", "build", "dist", "runs", "site",
                                                                 "*.egg-info", "__pycache__", "docs"))
    archive = source / "nmr_env" / prebuilt.ARCHIVE.name
    if _archive_fingerprint(archive) != FINGERPRINT:
        prebuilt.build(archive, verbose=False)
    subprocess.run([*_PIP, "wheel", "--no-deps", "--no-build-isolation", "-w", str(wheels), str(source)], check=True,
                   capture_output=True, timeout=600)
    (built,) = wheels.glob("nmr_formation-*.whl")
    return built


def _archive_fingerprint(archive: Path) -> str | None:
    import zipfile

    try:
        with zipfile.ZipFile(archive) as z:
            return json.loads(z.read("manifest.json"))["fingerprint"]
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None


def _install(wheel: Path, site: Path) -> None:
    subprocess.run([*_PIP, "install", "--no-deps", "--target", str(site), str(wheel)], check=True,
                   capture_output=True, timeout=600)


_FIRST_STEP = """
import json, sys
sys.path.insert(0, sys.argv[1])
import numpy as np
import nmr_env
from nmr_env import jit, prebuilt
from nmr_env.formation_v0 import parallel_env
from nmr_env.vector_env import FormationVectorEnv
env = parallel_env(base_controller="paper")
env.reset(seed=0)
env.step({a: np.zeros(2, np.float32) for a in env.agents})
vec = FormationVectorEnv(8, base_controller="computed_torque_ff", parallel=True)
vec.reset(seed=0)
vec.step(np.zeros((8, 4, 2), np.float32))
print(json.dumps({"nmr_env": nmr_env.__file__, "status": prebuilt.status(), "compiles": jit.compiled()}))
"""


_SELFTEST = """
import sys
sys.path.insert(0, sys.argv.pop(1))
from nmr_env import jit, selftest
code = selftest.main([])
print("compiles", len(jit.compiled()))
sys.exit(code)
"""


@pytest.mark.slow
@pytest.mark.xdist_group("wheel")  # make test's --dist loadgroup: one worker builds the wheel for both
@pytest.mark.skipif(not prebuilt.host_fits(), reason="this CPU lacks a feature of x86-64-v3")
def test_two_installs_take_their_first_step_without_compiling(wheel, tmp_path):
    """Issue 18 item 2: the wheel's prebuilt kernels serve any install prefix. Two prefixes share one
    fresh cache directory (numba files each install's kernels under other folder names there): each
    install's first process fills its part from the archive, and neither it nor a later process
    compiles a kernel on the way to the first step of the single and the vector env."""
    cache, elsewhere = tmp_path / "cache", tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "NMR_ENV_"))}
    env["NUMBA_CACHE_DIR"] = str(cache)
    seen = []
    for site in (tmp_path / "prefix-a", tmp_path / "prefix-b", tmp_path / "prefix-a"):
        if not site.exists():
            _install(wheel, site)
        run = subprocess.run([sys.executable, "-I", "-c", _FIRST_STEP, str(site)], cwd=elsewhere, env=env,
                             capture_output=True, text=True, timeout=600)
        assert run.returncode == 0, run.stderr[-3000:]
        out = json.loads(run.stdout.splitlines()[-1])
        assert Path(out["nmr_env"]).resolve().is_relative_to(site.resolve())
        assert out["compiles"] == [], f"{site.name} compiled {out['compiles']} ({out['status']})"
        seen.append(out["status"])
    assert seen[0].startswith("installed ") and seen[1].startswith("installed ")
    assert seen[2] == "installed earlier (for the installing host's CPU)"
    assert "nmr_env: compiling" not in run.stderr
    # the archive's code itself: the reference trajectories hash to the committed values, compiling nothing
    check = subprocess.run([sys.executable, "-I", "-c", _SELFTEST, str(site)], cwd=elsewhere, env=env,
                           capture_output=True, text=True, timeout=600)
    assert check.returncode == 0, check.stdout + check.stderr[-3000:]
    assert check.stdout.splitlines()[-1] == "compiles 0", check.stdout


@pytest.mark.slow
@pytest.mark.xdist_group("wheel")
def test_the_wheel_runs_the_main_job_from_any_folder(wheel, tmp_path):
    """Built, installed apart from the source tree (its dependencies come from this environment),
    and run with ``python -I`` from a folder outside it: the packages and the shipped configs and
    models come from the install, and the main job's smallest configuration writes its report."""
    site, elsewhere = tmp_path / "site", tmp_path / "elsewhere"
    elsewhere.mkdir()
    _install(wheel, site)
    probe = subprocess.run([sys.executable, "-I", "-c", _PROBE, str(site)], cwd=elsewhere, capture_output=True,
                           text=True, check=True)
    where = json.loads(probe.stdout)
    for name, path in where.items():
        assert Path(path).resolve().is_relative_to(site.resolve()), f"{name} came from {path}, not the install"
    out = elsewhere / "report"
    run = subprocess.run([sys.executable, "-I", "-c", _MAIN, str(site), "--out", str(out), "--config", "ppo_residual",
                          "--total-timesteps", "64", "--n-seeds", "1", "--sweep-seeds", "1", "--scenarios", "paper",
                          "--workers", "1", "--no-progress-bar"], cwd=elsewhere, capture_output=True, text=True,
                         timeout=1800)
    assert run.returncode == 0, run.stderr[-3000:]
    report = (out / "report.md").read_text()
    doc = json.loads((out / "results.json").read_text())
    assert {"expert", "ppo_residual", "ppo_trigger", "ppo_lagrangian"} <= set(doc["meta"]["policies"])
    assert all(Path(p).resolve().is_relative_to(site.resolve()) for n, p in doc["meta"]["models"].items()
               if n != "ppo_residual")  # the shipped models are the installed ones
    assert "ppo_trigger" in report
