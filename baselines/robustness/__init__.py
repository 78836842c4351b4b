"""Robustness of the paper's expert to communication and sensing imperfections (issue 10, item 7).

Usage::

    python -m baselines.robustness --out docs/robustness [--axes latency,noise] [--leaders paper]
        [--seeds 5] [--first-seed 100000] [--episode-seconds 20] [--grid latency=0,50] [--no-stress]
        [--no-figures]

The expert (``paper``: the fuzzy-adaptive event-triggered barrier backstepping controller with its
relative actuator trigger) runs full episodes (:func:`nmr_env.scenario.simulate`) on the paper
scenario, and on the circle and figure-eight leaders, while one imperfection at a time is swept
along an axis of :data:`AXES`:

================  ==================================================================================
``latency``       every parent message arrives late (0-200 ms; stress values up to 3 s)
``loss``          independent (Bernoulli) message loss, 0-60 % (stress up to 99 %)
``burst``         30 % loss in bursts (Gilbert chain) of mean length 1-200 messages (stress 5000)
``noise``         the ``noisy_sensing`` scenario's noise on range, bearing and own speeds, scaled
                  together by 0-4 (stress up to 64)
``noise_source``  each of those four noises alone, at the ``noisy_sensing`` value
``broadcast``     event-triggered broadcasts of the parent (the channel's relative threshold)
``combined``      latency, loss and noise together at a few points
``named``         the named scenarios of the evaluation suite (``mixed_fleet`` among them)
================  ==================================================================================

Each point gives, per leader, the mean and the worst over the seeds of RMS ``z_d``, ``max |z|/kb``
(over the episode and after :data:`SETTLE_S`), violations, actuator events and communication
events (``n_comm``), the episode status, and where the expert first breaks along each axis.
Mechanism checks (:data:`CHECKS`: :func:`feedforward_check`, :func:`loss_step_check`,
:func:`noise_trigger_check`, :func:`mixed_fleet_check`, :func:`barrier_check`) measure the
explanations the report gives.

The package: :mod:`~baselines.robustness.study` (axes, worlds, runner, grid, break points),
:mod:`~baselines.robustness.checks` (the mechanism checks), :mod:`~baselines.robustness.report`
(the README, from the results), :mod:`~baselines.robustness.figures` and
:mod:`~baselines.robustness.run` (the whole study and its command line).

Outputs in ``--out``: ``results.json`` (every number the report quotes), ``README.md`` (generated
from ``results.json`` by :func:`render_report`, never by hand) and the PNG figures. They are
byte-deterministic: fixed seeds, no wall-clock data. A world without random draws (exact sensors,
no loss, nominal start) gives the same episode for every seed; it is run once.
"""

from .checks import (
    CHECKS,
    barrier_check,
    feedforward_check,
    loss_step_check,
    mixed_fleet_check,
    noise_trigger_check,
    predicted_events,
    rectified_push,
)
from .report import render_report
from .run import main, run_study, write_outputs
from .study import AXES, SETTLE_S, Axis, Runner, StudyConfig, break_point, episode_summary, held_samples, true_errors

__all__ = [
    "AXES",
    "CHECKS",
    "SETTLE_S",
    "Axis",
    "Runner",
    "StudyConfig",
    "barrier_check",
    "break_point",
    "episode_summary",
    "feedforward_check",
    "held_samples",
    "loss_step_check",
    "main",
    "mixed_fleet_check",
    "noise_trigger_check",
    "predicted_events",
    "rectified_push",
    "render_report",
    "run_study",
    "true_errors",
    "write_outputs",
]
