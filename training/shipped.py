"""Where the shipped training configs and models live.

In a source checkout they are the folders ``configs/`` and ``models/`` beside the packages; in an
installed wheel they are package data, ``training.configs`` and ``training.models`` (the same
folders, mapped into the package by ``pyproject.toml``), read through :mod:`importlib.resources`.
A command line takes a shipped config by name (``--config ppo_residual``,
``--config marl/mappo``) as well as by path (:func:`config_path`).
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

__all__ = ["CONFIGS_DIR", "MODELS_DIR", "config_path", "shipped_config_names"]


def _shipped(folder: str, package: str) -> Path:
    source = Path(__file__).resolve().parents[1] / folder
    if source.is_dir():  # a checkout (or an editable install of one): the folder itself
        return source
    return Path(str(importlib.resources.files(package)))


CONFIGS_DIR = _shipped("configs", "training.configs")
"""The shipped training configs (``configs/`` of the checkout, or the installed package data)."""
MODELS_DIR = _shipped("models", "training.models")
"""The shipped policies (``models/`` of the checkout, or the installed package data)."""


def shipped_config_names() -> list[str]:
    """The names :func:`config_path` takes: each shipped YAML file's path under
    :data:`CONFIGS_DIR` without ``.yaml`` (``ppo_residual``, ``marl/mappo``, ...)."""
    return sorted(p.relative_to(CONFIGS_DIR).with_suffix("").as_posix() for p in CONFIGS_DIR.rglob("*.yaml"))


def config_path(spec: str | Path) -> Path:
    """A config file: ``spec`` itself when it is an existing file or looks like a path (has a
    suffix), else the shipped config of that name; ``FileNotFoundError`` naming the shipped ones."""
    path = Path(spec)
    if path.is_file() or path.suffix:
        return path
    shipped = CONFIGS_DIR / f"{path.as_posix()}.yaml"
    if shipped.is_file():
        return shipped
    raise FileNotFoundError(f"--config {spec}: neither a file nor a shipped config; shipped: "
                            f"{shipped_config_names()} (in {CONFIGS_DIR})")
