"""The command-line pieces every training command shares: argument types and a run's arguments."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

from .shipped import config_path

__all__ = ["config_arg", "float_list", "int_in", "run_arguments"]


def int_in(low: int, high: int | None = None) -> Callable[[str], int]:
    """argparse type: an integer in ``low .. high`` (no upper bound when ``high`` is None)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < low or (high is not None and value > high):
            allowed = f">= {low}" if high is None else f"{low} .. {high}"
            raise argparse.ArgumentTypeError(f"{value} is invalid; allowed: {allowed}")
        return value

    return parse


def float_list(text: str) -> tuple[float, ...]:
    """argparse type: comma-separated numbers (``''``: none)."""
    values = []
    for item in (t.strip() for t in text.split(",")):
        if not item:
            continue
        try:
            values.append(float(item))
        except ValueError:
            raise argparse.ArgumentTypeError(f"{item!r} is not a number") from None
    return tuple(values)


def config_arg(text: str) -> Path:
    """argparse type: a config file's path, or a shipped config's name (``ppo_residual``,
    ``marl/mappo``; :func:`training.shipped.config_path`)."""
    try:
        return config_path(text)
    except FileNotFoundError as e:
        raise argparse.ArgumentTypeError(str(e).removeprefix(f"--config {text}: ")) from None


def run_arguments(description: str, config_help: str) -> argparse.ArgumentParser:
    """The command line of an SB3 training run (``training.train``, ``training.lagrangian``)."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--config", required=True, type=config_arg, help=config_help)
    p.add_argument("--total-timesteps", type=int, default=None, help="override total_timesteps")
    p.add_argument("--seed", type=int, default=None, help="override seed")
    p.add_argument("--out", default=None, help="output directory (default runs/<name>)")
    p.add_argument("--resume", default=None, help="checkpoint .zip to continue from (into its own run's --out)")
    p.add_argument("--force", action="store_true", help="overwrite a finished run in --out")
    p.add_argument("--no-progress-bar", action="store_true", help="disable the progress bar")
    return p
