"""Named worlds: the scenarios the evaluation suite, the robustness study and users refer to by name.

Each name is a set of :class:`~nmr_env.scenario.ScenarioConfig` field overrides in plain data
(numbers, strings, mappings, lists), so it can be written to a results file as it is, and
``parallel_env(scenario="tree_7")`` (or :func:`scenario`) builds it. Keyword arguments given beside
a name override its fields.

The first six are the suite the shipped policies were evaluated on; the others stress what the
paper assumes away:

==================  ==========================================================================
``latency_100ms``   every parent message arrives 100 ms late (:mod:`nmr_env.channel`)
``loss_30``         30% of the messages are lost, independently
``bursty_loss``     30% lost in runs of 50 messages (50 ms) on average (a Gilbert chain)
``noisy_sensing``   Gaussian noise on range (2 cm), bearing (0.01 rad) and own speeds (0.02)
``mixed_fleet``     follower 2 has twice the body mass and inertia, follower 3 0.6 times; the
                    expert still assumes the nominal robot
``tree_7``          seven followers in a binary tree ``parents = (0, 1, 1, 2, 2, 3, 3)``,
                    siblings at distinct bearings so that no two desired positions coincide
==================  ==========================================================================
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any

from .dynamics import RobotParams
from .scenario import ScenarioConfig

__all__ = ["SCENARIOS", "scenario", "scenario_names"]

_NOMINAL = RobotParams()

SCENARIOS: dict[str, dict[str, Any]] = {
    "paper": {},
    "circle": {"leader": "circle"},
    "figure_eight": {"leader": "figure_eight"},
    "plant_pm20": {"param_spread": 0.2},
    "disturbance": {"disturbance_amplitude": 5.0, "disturbance_random": True},
    "random_init": {"position_noise": 0.3, "heading_noise": 0.15},
    "latency_100ms": {"channel": {"latency": 0.1}},
    "loss_30": {"channel": {"loss": 0.3}},
    "bursty_loss": {"channel": {"loss": 0.3, "burst": 50.0}},
    "noisy_sensing": {"sensing": {"noise_d": 0.02, "noise_phi": 0.01, "noise_v": 0.02, "noise_omega": 0.02}},
    "mixed_fleet": {"plants": [{}, {"m_c": 2.0 * _NOMINAL.m_c, "I_c": 2.0 * _NOMINAL.I_c},
                               {"m_c": 0.6 * _NOMINAL.m_c, "I_c": 0.6 * _NOMINAL.I_c}, {}]},
    # Children of follower 2 lie below it (phi_des > 0 puts the parent to the follower's left),
    # those of follower 3 above: the four grandchildren end up 2.4-3.5 m apart. Headings start
    # 0.1 rad off, inside the bearing barrier of the outer grandchildren (kb_phi = 0.3).
    "tree_7": {"n_followers": 7, "parents": [0, 1, 1, 2, 2, 3, 3], "phi_des": [0.0, 0.35, -0.35, 0.7, 0.1, -0.1, -0.7],
               "heading_offsets": [0.1, -0.1]},
}
"""Name -> ScenarioConfig field overrides (plain data)."""


def scenario_names() -> list[str]:
    return list(SCENARIOS)


def _tuples(value: Any) -> Any:
    """Lists as tuples (the frozen config's sequence fields), mappings kept."""
    if isinstance(value, list):
        return tuple(_tuples(v) for v in value)
    return value


def overrides(name: str) -> dict[str, Any]:
    """The field overrides of ``name`` as ScenarioConfig takes them."""
    if not isinstance(name, str) or name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; named scenarios: {scenario_names()}")
    return {k: _tuples(v) for k, v in SCENARIOS[name].items()}


def scenario(name: str, base: ScenarioConfig | None = None, **fields: Any) -> ScenarioConfig:
    """The named world ``name`` (on top of ``base``, default :class:`ScenarioConfig`), with ``fields``
    overriding it."""
    merged: Mapping[str, Any] = {**overrides(name), **fields}
    return replace(base or ScenarioConfig(), **merged)
