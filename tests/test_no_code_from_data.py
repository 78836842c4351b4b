"""Names in configs, model directories and checkpoints never import or call code (issue 21, item 1).

Every reader of a file below is given a trigger rule (or an expert) named ``os:system`` with
``command: "touch marker"``, and a module path whose import would leave a marker of its own: each
must refuse, naming the field, before anything is imported or called.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import yaml

from nmr_env.formation_v0 import parallel_env
from nmr_env.registry import CONTROLLERS, TRIGGERS, make_controller, make_trigger, register_trigger
from nmr_env.trigger import TriggerConfig

EVIL_TRIGGER = {"mode": "os:system", "command": "touch marker"}
EVIL_MODULE = "nmr_evil_module_for_tests"


@pytest.fixture()
def sandbox(tmp_path, monkeypatch):
    """A working directory where ``touch marker`` would land, and an importable module whose import
    (and whose factory) leaves a marker of its own."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / f"{EVIL_MODULE}.py").write_text(
        "from pathlib import Path\nPath('imported').touch()\n"
        "def make(**kwargs):\n    Path('called').touch()\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield tmp_path
    sys.modules.pop(EVIL_MODULE, None)


def _untouched(where: Path) -> None:
    for marker in ("marker", "imported", "called"):
        assert not (where / marker).exists(), f"{marker} exists: code ran"
    assert EVIL_MODULE not in sys.modules


def _write_yaml(path: Path, data) -> Path:
    path.write_text(yaml.safe_dump(data))
    return path


BAD_ENVS = [
    ({"trigger": EVIL_TRIGGER}, r"trigger\.mode = 'os:system'"),
    ({"trigger": {"mode": f"{EVIL_MODULE}:make"}}, rf"trigger\.mode = '{EVIL_MODULE}:make'"),
    ({"trigger": f"{EVIL_MODULE}:make"}, rf"trigger = '{EVIL_MODULE}:make'"),
    ({"base_controller": "os:system"}, r"base_controller = 'os:system'"),
    ({"base_controller": f"{EVIL_MODULE}:make"}, rf"base_controller = '{EVIL_MODULE}:make'"),
]


@pytest.mark.parametrize(("env", "field"), BAD_ENVS)
def test_parallel_env_from_a_file_refuses_module_paths(sandbox, env, field):
    kwargs = yaml.safe_load(_write_yaml(sandbox / "env.yaml", env).read_text())
    with pytest.raises(ValueError, match=field):
        parallel_env(**kwargs)
    _untouched(sandbox)


@pytest.mark.parametrize(("env", "field"), BAD_ENVS)
def test_training_configs_refuse_module_paths(sandbox, env, field):
    from training.config import ConfigError, load_config

    with pytest.raises(ConfigError, match=rf"env\.yaml: env: {field}|env\.yaml: env\.{field}"):
        load_config(_write_yaml(sandbox / "env.yaml", {"env": env}))
    with pytest.raises(ConfigError, match=rf"train_scenarios\[1\][:.] ?{field}"):
        load_config(_write_yaml(sandbox / "scen.yaml", {"train_scenarios": [{}, env]}))
    _untouched(sandbox)


def test_a_model_directory_refuses_module_paths(sandbox):
    from training.config import ConfigError
    from training.evaluate import load_model
    from training.runs import MODEL_FILE

    model = sandbox / "model"
    model.mkdir()
    (model / MODEL_FILE).write_bytes(b"")  # never read: the config is refused first
    _write_yaml(model / "config.yaml", {"env": {"base_controller": "paper", "trigger": EVIL_TRIGGER}})
    with pytest.raises(ConfigError, match=r"config\.yaml: env: trigger\.mode = 'os:system'"):
        load_model(model)
    _untouched(sandbox)


def test_a_marl_checkpoint_refuses_module_paths(sandbox):
    import torch

    from training.config import ConfigError
    from training.marl import CHECKPOINT_FORMAT, load_agent

    path = sandbox / "model.pt"
    torch.save({"format": CHECKPOINT_FORMAT, "config": {"env": {"trigger": EVIL_TRIGGER}}}, path)
    with pytest.raises(ConfigError, match=r"env: trigger\.mode = 'os:system'"):
        load_agent(path)
    _untouched(sandbox)


def test_the_evaluation_command_line_refuses_module_paths(sandbox):
    from training.evaluate import make_policy

    with pytest.raises(ValueError, match=rf"unknown policy '{EVIL_MODULE}:make'"):
        make_policy(f"{EVIL_MODULE}:make")
    _untouched(sandbox)


def test_the_registry_refuses_module_paths_unless_the_caller_opts_in(sandbox):
    for registry in (CONTROLLERS, TRIGGERS):
        with pytest.raises(ValueError, match="module path"):
            registry.factory(f"{EVIL_MODULE}:make")
    with pytest.raises(ValueError, match="allow_import=True"):
        make_trigger(f"{EVIL_MODULE}:make")
    _untouched(sandbox)
    # a Python caller who means it: the import and the call happen
    make_controller(f"{EVIL_MODULE}:make", allow_import=True)
    assert (sandbox / "imported").exists() and (sandbox / "called").exists()


def test_a_registered_name_is_the_way_to_put_user_code_in_a_config(sandbox):
    register_trigger("test_quiet", lambda **kw: TriggerConfig("absolute", lam2=0.2), replace=True)
    env = parallel_env(**yaml.safe_load("trigger: {mode: test_quiet}\nbase_controller: computed_torque\n"))
    assert env.trigger == TriggerConfig("absolute", lam2=0.2)
