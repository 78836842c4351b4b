"""Shared fixtures of the nmr_env test suite.

The env tests pass ``base_controller="computed_torque"`` (the reference expert shipped in
``nmr_env``) so they do not depend on the baselines package; the default expert (``"paper"``)
is covered by a separate test that is skipped while ``baselines.make_baseline`` is missing.
"""

from __future__ import annotations

import importlib

import pytest

from nmr_env import formation_v0
from nmr_env.dynamics import RobotParams


@pytest.fixture
def randomised() -> dict:
    """Scenario keywords that switch on every kind of per-reset randomisation."""
    return {
        "param_spread": 0.2,
        "position_noise": 0.1,
        "heading_noise": 0.05,
        "disturbance_amplitude": 2.0,
        "disturbance_random": True,
    }


@pytest.fixture
def require_make_baseline() -> None:
    """Skip the test while the default expert (``baselines.make_baseline``) does not exist."""
    try:
        module = importlib.import_module("baselines")
    except ImportError:
        pytest.skip("package baselines is not importable")
    if not hasattr(module, "make_baseline"):
        pytest.skip("baselines.make_baseline does not exist yet (default expert 'paper')")


@pytest.fixture
def paper_params() -> RobotParams:
    return RobotParams.paper()


@pytest.fixture
def make_env():
    """Factory for ``formation_v0.parallel_env`` with the reference expert; closes every env."""
    envs = []

    def _make(**kwargs):
        kwargs.setdefault("base_controller", "computed_torque")
        env = formation_v0.parallel_env(**kwargs)
        envs.append(env)
        return env

    yield _make
    for env in envs:
        env.close()


@pytest.fixture
def ct_env(make_env):
    """The default 4-follower env with the reference expert, reset with seed 0."""
    env = make_env()
    env.reset(seed=0)
    return env
