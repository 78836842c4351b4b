"""Controller and trigger names (nmr_env.registry): registration, entry points, dotted paths (opt-in)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import venv
from pathlib import Path

import numpy as np
import pytest

from nmr_env import ComputedTorqueController, make_controller, make_trigger, register_controller
from nmr_env.formation_v0 import parallel_env
from nmr_env.registry import CONTROLLERS, Registry
from nmr_env.trigger import TriggerConfig

ROOT = Path(__file__).resolve().parents[1]


def test_builtin_and_entry_point_names():
    names = CONTROLLERS.names()
    assert {"computed_torque", "paper", "paper_continuous", "paper_no_barrier", "paper_printed"} <= set(names)
    assert isinstance(make_controller("computed_torque", k_v=12.0), ComputedTorqueController)
    paper = make_controller("paper", Gamma=50.0)
    assert paper.name == "paper" and paper.config.Gamma == 50.0 and paper.trigger.mode == "relative"
    assert make_controller("paper_continuous").trigger.mode == "every_sample"
    assert make_trigger("dynamic", beta=3.0) == TriggerConfig("dynamic", beta=3.0)


def test_unknown_name_lists_the_known_ones():
    with pytest.raises(ValueError, match=r"unknown controller 'papr'; known: \[.*'computed_torque'.*'paper'"):
        make_controller("papr")
    with pytest.raises(ValueError, match=r"unknown trigger rule 'sometimes'; known: \[.*'dynamic'"):
        make_trigger("sometimes")
    with pytest.raises(TypeError, match="must be a string"):
        make_controller(3)


def test_duplicate_registration_is_refused_unless_replaced():
    reg = Registry("widget", "nmr_env.tests_no_such_group")
    reg.register("a", dict)
    with pytest.raises(ValueError, match=r"widget 'a' is already registered"):
        reg.register("a", list)
    reg.register("a", list, replace=True)
    assert reg.make("a") == []
    with pytest.raises(ValueError, match="without ':'"):
        reg.register("pkg:thing", dict)
    with pytest.raises(TypeError, match="must be callable"):
        reg.register("b", 5)
    with pytest.raises(ValueError, match="already registered"):
        register_controller("paper", dict)  # an entry point name counts as registered once loaded


def test_dotted_module_factory_paths_need_allow_import():
    path = "nmr_env.controller:ComputedTorqueController"
    ctrl = make_controller(path, allow_import=True, k_d=4.0)
    assert isinstance(ctrl, ComputedTorqueController) and ctrl.k_d == 4.0
    with pytest.raises(ValueError, match=r"cannot import 'NoSuch' from 'nmr_env.controller'"):
        make_controller("nmr_env.controller:NoSuch", allow_import=True)
    with pytest.raises(ValueError, match=r"cannot import .* from 'no_such_package'"):
        make_controller("no_such_package:make", allow_import=True)
    with pytest.raises(ValueError, match=r"is a module path"):
        make_controller(path)
    # the env takes what files give it, so never a path (tests/test_no_code_from_data.py)
    with pytest.raises(ValueError, match=rf"base_controller = '{path}': controller '{path}' is a module path"):
        parallel_env(base_controller=path)
    from training.config import ConfigError, TrainConfig, from_dict

    assert from_dict(TrainConfig, {"env": {"base_controller": "paper_no_barrier"}}).env["base_controller"]
    with pytest.raises(ConfigError, match=r"env.base_controller = 'paperr': unknown controller 'paperr'"):
        from_dict(TrainConfig, {"env": {"base_controller": "paperr"}})


def test_evaluation_resolves_any_controller_name():
    from training.evaluate import make_policy

    assert make_policy("paper_no_barrier").env == {"base_controller": "paper_no_barrier", "trigger": None}
    assert make_policy("computed_torque").act is None
    with pytest.raises(ValueError, match="unknown policy 'expret'"):
        make_policy("expret")


def test_nmr_env_does_not_import_baselines_or_training():
    code = ("import sys, numpy as np\nfrom nmr_env.formation_v0 import parallel_env\n"
            "env = parallel_env(base_controller='computed_torque'); env.reset(seed=0)\n"
            "bad = [m for m in ('baselines', 'training') if m in sys.modules]\nassert not bad, bad\n")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


@pytest.mark.slow
def test_the_entry_point_resolves_paper_in_a_fresh_install(tmp_path):
    # A new virtual environment with the project installed from a wheel (not editable): its
    # nmr_env finds "paper" through the installed entry point. Dependencies come from this
    # interpreter's site-packages, appended to the new one's path.
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w",
                    str(wheels), str(ROOT)], check=True, capture_output=True)
    target = tmp_path / "venv"
    venv.EnvBuilder(with_pip=False).create(target)
    py = target / "bin" / "python"
    site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          check=True, capture_output=True, text=True).stdout.strip()
    ours = [p for p in sys.path if p.endswith("site-packages")][0]
    Path(site, "deps.pth").write_text(ours + "\n")
    wheel = next(wheels.glob("nmr_formation-*.whl"))
    subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps", str(wheel)],
                   check=True, capture_output=True)
    code = textwrap.dedent(f"""
        import importlib.metadata as md, nmr_env, baselines
        from nmr_env import make_controller
        assert nmr_env.__file__.startswith({site!r}), nmr_env.__file__
        assert baselines.__file__.startswith({site!r}), baselines.__file__
        eps = {{ep.name: ep.value for ep in md.entry_points(group="nmr_env.controllers")}}
        assert eps["paper"] == "baselines.registry:paper", eps
        controller = make_controller("paper")
        assert type(controller).__module__ == "baselines.paper_controller"
        print("ok", controller.name)
    """)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba")
    out = subprocess.run([str(py), "-c", code], check=True, capture_output=True, text=True, cwd=tmp_path, env=env)
    assert out.stdout.strip() == "ok paper"


def test_a_registered_user_controller_is_an_expert_by_name():
    register_controller("test_damper", lambda nominal=None: ComputedTorqueController(k_v=5.0, name="test_damper"),
                        replace=True)
    env = parallel_env(base_controller="test_damper")
    env.reset(seed=0)
    _, _, _, _, info = env.step({a: np.zeros(2) for a in env.agents})
    assert env.controller.k_v == 5.0 and np.isfinite(info["follower_1"]["tau_v"])
