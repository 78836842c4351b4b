"""Where the shipped training configs and models live.

In a source checkout they are the folders ``configs/`` and ``models/`` beside the packages (the
checkout is recognised by its ``pyproject.toml``); in an installed wheel they are package data,
``training.configs`` and ``training.models`` (the same folders, mapped into the package by
``pyproject.toml``), found through :mod:`importlib` (they are namespace packages, data only). A
command line takes a shipped config by name (``--config ppo_residual``, ``--config marl/mappo``)
as well as by path (:func:`config_path`).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

__all__ = ["CONFIGS_DIR", "MODELS_DIR", "config_path", "shipped_config_names"]

_CHECKOUT = Path(__file__).resolve().parents[1]


def _shipped(folder: str, package: str) -> Path:
    if (_CHECKOUT / "pyproject.toml").is_file() and (_CHECKOUT / folder).is_dir():
        return _CHECKOUT / folder  # a checkout, or an editable install of one
    spec = importlib.util.find_spec(package)
    if spec is None or not spec.submodule_search_locations:
        raise ImportError(f"{package} (the shipped {folder}) is not installed with this package")
    return Path(next(iter(spec.submodule_search_locations)))


CONFIGS_DIR = _shipped("configs", "training.configs")
"""The shipped training configs (``configs/`` of the checkout, or the installed package data)."""
MODELS_DIR = _shipped("models", "training.models")
"""The shipped policies (``models/`` of the checkout, or the installed package data)."""


def shipped_config_names() -> list[str]:
    """The names :func:`config_path` takes: each shipped YAML file's path under
    :data:`CONFIGS_DIR` without ``.yaml`` (``ppo_residual``, ``marl/mappo``, ...)."""
    return sorted(p.relative_to(CONFIGS_DIR).with_suffix("").as_posix() for p in CONFIGS_DIR.rglob("*.yaml"))


def config_path(spec: str | Path) -> Path:
    """A config file: ``spec`` itself when it is an existing file, else the shipped config of that
    name (``ppo_residual`` or ``ppo_residual.yaml``, ``marl/mappo``); anything else is a
    ``FileNotFoundError`` naming the shipped ones (a name never reaches outside :data:`CONFIGS_DIR`)."""
    path = Path(spec)
    if path.is_file():
        return path
    name = path.as_posix().removesuffix(".yaml")
    if name in shipped_config_names():
        return CONFIGS_DIR / f"{name}.yaml"
    raise FileNotFoundError(f"--config {spec}: neither a file nor a shipped config; shipped: "
                            f"{shipped_config_names()} (in {CONFIGS_DIR})")
