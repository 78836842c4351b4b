"""The robustness study's mechanism checks: each measures an explanation the report gives.

:func:`feedforward_check` (latency and loss act through the feed-forward only),
:func:`loss_step_check` (a message heard after a loss steps the command),
:func:`noise_trigger_check` (sensing noise makes the relative trigger fire at every sample),
:func:`mixed_fleet_check` (a wrong mass changes little) and :func:`barrier_check` (the barrier
terms on noisy errors), by name in :data:`CHECKS`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numba import njit

from nmr_env.engine import RUNNING
from nmr_env.jit import CACHED
from nmr_env.scenario import Rollout
from nmr_env.trigger import TriggerConfig

from ..backstepping import et_command
from ..config import PaperControllerConfig
from .study import (
    NO_BARRIER,
    PUSH_Z_V,
    SETTLE_S,
    STATUS,
    Runner,
    StudyConfig,
    break_point,
    constants,
    first_order,
    held_samples,
    simple_channel,
    true_errors,
)

__all__ = ["CHECKS", "barrier_check", "command_jitter", "feedforward_check", "loss_step_check", "mixed_fleet_check",
           "noise_trigger_check", "predicted_events", "rectified_push"]

def _reference(runner: Runner, config: StudyConfig, leader: str) -> Rollout:
    return runner.rollout(config.base(leader), config.first_seed)


def feedforward_check(config: StudyConfig, runner: Runner, points: Mapping[str, Any]) -> dict[str, Any] | None:
    """A first-order model of what the parent channel does to follower 1 on the paper leader.

    The messages feed only the feed-forward ``v_j cos gamma`` of (16) (range and bearing are sensed
    on board); with the held ``v_j`` short by ``e = v0(t) - v0(t_held)``, (12) reads
    ``z_d_dot = -k_d z_d + e cos gamma``. The model adds the first-order response to ``e cos gamma``
    to the ideal channel's true ``z_d`` and predicts follower 1's RMS ``z_d`` at every point of the
    channel axes (first seed, exact sensors), with the engine's loss draws. (The paper leader's
    heading is constant, so a late ``psi_j`` changes nothing.)
    """
    if "paper" not in config.leaders:
        return None
    axes = [a for a in ("latency", "loss", "burst", "combined") if a in points]
    ref = _reference(runner, config, "paper")
    z_ref, _, cos_g = true_errors(ref, config.base("paper"))
    v0 = ref.leader[:, 3]
    k_d = runner.design.k_d
    rows = []
    for axis in axes:
        for row in points[axis]["paper"]:
            world = config.world(axis, row["value"], "paper")
            if not (world.sensing.exact and simple_channel(world.channel)):
                continue
            ep = row["episodes"][0]
            if ep["ended_at_s"] is not None:
                continue
            held = held_samples(world, world.build(np.random.default_rng(ep["seed"])).noise_seed, 0)
            e = v0 - v0[held]
            z = z_ref[:, 0] + first_order(e * cos_g[:, 0], k_d, world.dt)
            rows.append({"axis": axis, "value": row["value"], "label": row["label"], "seed": ep["seed"],
                         "mean_age_ms": float((np.arange(held.size) - held).mean() * world.dt * 1000.0),
                         "measured_rms_zd1": ep["rms_zd_followers"][0],
                         "predicted_rms_zd1": float(np.sqrt(np.mean(z**2))),
                         "feedforward_rms_error": float(np.sqrt(np.mean(e**2)))})
    if not rows:
        return None
    errors = [abs(r["predicted_rms_zd1"] / r["measured_rms_zd1"] - 1.0) for r in rows]
    return {"ideal_rms_zd1": float(np.sqrt(np.mean(z_ref[:, 0] ** 2))), "points": rows,
            "max_relative_error": max(errors)}


def loss_step_check(config: StudyConfig, runner: Runner, points: Mapping[str, Any]) -> dict[str, Any] | None:
    """Why loss adds actuator events: a message heard after a loss moves the held ``v_j`` in one step,
    and (10), (16), (30) turn a step ``dv`` into a step ``dv / (delta m1bar)`` of ``rho_v``.

    Per point of the loss axes (paper leader, first seed): recovered messages (a delivery after at
    least one loss, all links), the actuator events beyond the lossless run's, their ratio, and the
    median ``rho_v`` step at follower 1's recoveries against the median actuator threshold
    ``lambda |u| + lambda2`` of the lossless run.
    """
    if "paper" not in config.leaders:
        return None
    ref = _reference(runner, config, "paper")
    v0 = ref.leader[:, 3]
    gain = 1.0 / (runner.design.delta * runner.design.nominal.m1bar)
    threshold = float(np.median(runner.trigger.lam * np.abs(ref.log["tau_v"]) + runner.trigger.lam2))
    rows = []
    for axis in ("loss", "burst"):
        for row in points.get(axis, {}).get("paper", []):
            world = config.world(axis, row["value"], "paper")
            ep = row["episodes"][0]
            if world.channel.loss == 0 or ep["ended_at_s"] is not None:
                continue
            noise_seed = world.build(np.random.default_rng(ep["seed"])).noise_seed
            recoveries, steps = 0, None
            for key in range(world.n_followers):
                held = held_samples(world, noise_seed, key)
                jump = np.flatnonzero(np.diff(held) > 1) + 1
                recoveries += jump.size
                if key == 0 and jump.size:
                    steps = np.abs(v0[held[jump]] - v0[held[jump - 1]]) * gain
            extra = ep["events"] - (ref.team["n_v"] + ref.team["n_omega"])
            rows.append({"axis": axis, "value": row["value"], "label": row["label"], "recoveries": recoveries,
                         "extra_events": extra, "extra_events_per_recovery": extra / recoveries if recoveries else None,
                         "median_rho_step": None if steps is None else float(np.median(steps))})
    if not rows:
        return None
    return {"median_threshold_v": threshold, "rho_gain_per_mps": gain, "points": rows}


@njit(**CACHED)
def _predicted_events(theta, sigma):
    # sum over samples of P(|N(0, sigma^2)| >= theta), per follower column
    total = 0.0
    for k in range(theta.shape[0]):
        for i in range(theta.shape[1]):
            total += math.erfc(theta[k, i] / (sigma[i] * math.sqrt(2.0))) if sigma[i] > 0 else 0.0
    return total


def command_jitter(w: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Per follower, the std [N m] of the command's change over one sample, ``t >= SETTLE_S``."""
    keep = t[1:] >= SETTLE_S
    return np.diff(w, axis=0)[keep].std(axis=0)


def predicted_events(w: np.ndarray, u: np.ndarray, t: np.ndarray, trigger: TriggerConfig) -> float:
    """Events of the relative rule (28)-(29) if ``w - u`` were pure jitter: the send at t = 0, then at
    each sample ``P(|w - u| >= lambda |u| + lambda2)`` for ``w - u ~ N(0, s^2)``, ``s`` the command's
    one-sample change (:func:`command_jitter`): when the noise dominates, the held ``u`` is the
    previous sample's command plus an independent draw, as ``w`` is."""
    theta = trigger.lam * np.abs(u[:-1]) + trigger.lam2
    return w.shape[1] + _predicted_events(np.ascontiguousarray(theta), command_jitter(w, t))


def rectified_push(sigma_rho: float, design: PaperControllerConfig, z_v: float = PUSH_Z_V, nodes: int = 80) -> float:
    """``-E[w]`` [N m] of the law (32) (:func:`baselines.backstepping.et_command`) at velocity error
    ``z_v > 0`` when ``rho`` is zero-mean Gaussian noise of std ``sigma_rho`` [N m] (Gauss-Hermite).

    (32) is ``w = -(1 + lambda)(rho tanh(z rho / eps) + ...)``, even in ``rho``: noise on ``rho`` does
    not average out but pushes ``w`` against ``z_v`` by about ``(1 + lambda) sigma sqrt(2 / pi)``.
    """
    if sigma_rho == 0:
        return float(-et_command(0.0, z_v, design.lam, design.lambar, design.eps))
    x, weight = np.polynomial.hermite_e.hermegauss(nodes)
    w = [et_command(float(sigma_rho * xi), z_v, design.lam, design.lambar, design.eps) for xi in x]
    return float(-np.dot(weight, w) / math.sqrt(2.0 * math.pi))


def noise_trigger_check(config: StudyConfig, runner: Runner, points: Mapping[str, Any]) -> dict[str, Any] | None:
    """What sensor noise does to the command and the trigger (main leader, first seed, noise axis).

    Per noise scale: the command jitter of each channel (:func:`command_jitter`, mean over
    followers), the median threshold ``lambda |u| + lambda2``, the measured events against
    :func:`predicted_events`, the share of samples whose *measured* ``|z|`` reaches the barrier bound,
    the estimate ``k_d sigma_d / (delta m1bar)`` of the noise on ``rho_v`` (range noise through
    ``h_dot = (alpha - h) / delta``) and the push it gives the law (:func:`rectified_push`).
    """
    if "noise" not in points:
        return None
    leader = config.leaders[0]
    consts = constants(runner.design, config.base(leader))
    rows = []
    for row in points["noise"][leader]:
        world = config.world("noise", row["value"], leader)
        seed = row["seeds"][0]
        r = runner.rollout(world, seed)
        out: dict[str, Any] = {"value": row["value"], "label": row["label"], "status": STATUS[r.status],
                               "rms_zd": r.team["rms_zd"], "energy": r.team["energy"]}
        for ch in ("v", "omega"):
            w, u = r.log[f"w_{ch}"], r.log[f"tau_{ch}"]
            jitter = command_jitter(w, r.t) if r.t[-1] >= SETTLE_S else None
            out[f"jitter_{ch}"] = None if jitter is None else float(np.sqrt(np.mean(jitter**2)))
            out[f"threshold_{ch}"] = float(np.median(runner.trigger.lam * np.abs(u) + runner.trigger.lam2))
            out[f"events_{ch}"] = r.team[f"n_{ch}"]
            out[f"predicted_events_{ch}"] = None if jitter is None else predicted_events(w, u, r.t, runner.trigger)
        kb_d, kb_phi = world.spec.kb_d, world.spec.kb_phi
        out["measured_beyond_barrier"] = float(np.mean((np.abs(r.log["z_d"]) >= kb_d)
                                                       | (np.abs(r.log["z_phi"]) >= kb_phi)))
        sigma_rho = consts["range_noise_gain"] * world.sensing.noise_d
        out["sigma_rho_v"] = sigma_rho
        out["push_v"] = rectified_push(sigma_rho, runner.design)
        rows.append(out)
    base = config.base(leader)
    return {"leader": leader, "z_v": PUSH_Z_V, "samples": base.n_steps * base.n_followers, "points": rows}


def mixed_fleet_check(config: StudyConfig, runner: Runner, points: Mapping[str, Any]) -> dict[str, Any] | None:
    """Per follower of ``mixed_fleet`` (main leader): the true input gains over the nominal ones the
    expert divides by in (30)-(31), RMS ``z_d`` and events beside the nominal fleet's, and the two
    torques the v channel must supply at the leader's peaks: against the damping drift of eq. 2,
    ``|f_v| / m1bar = |v| (d11 + d22) / r`` (no mass in it), and for the leader's acceleration,
    ``|v0_dot| / m1bar`` (with the true ``m1bar``)."""
    rows = {r["value"]: r for r in points.get("named", {}).get(config.leaders[0], [])}
    if "mixed_fleet" not in rows or "paper" not in rows:
        return None
    world = config.world("named", "mixed_fleet", config.leaders[0])
    lead = world.leader_trajectory.sample(np.arange(world.n_steps + 1) * world.dt)
    v_peak, a_peak = float(np.abs(lead[:, 3]).max()), float(np.abs(lead[:, 5]).max())
    nominal = runner.design.nominal
    plants = world.plants or (world.plant,) * world.n_followers
    mixed, paper = rows["mixed_fleet"]["episodes"][0], rows["paper"]["episodes"][0]
    return {"leader": config.leaders[0], "v_peak": v_peak, "a_peak": a_peak, "followers": [
        {"follower": i + 1, "m_c": p.m_c, "m1bar_ratio": p.m1bar / nominal.m1bar,
         "m2bar_ratio": p.m2bar / nominal.m2bar,
         "damping_torque_at_peak": v_peak * (p.d11 + p.d22) / (2.0 * (p.m11 + p.m12)) / p.m1bar,
         "inertial_torque_at_peak": a_peak / p.m1bar,
         "rms_zd": mixed["rms_zd_followers"][i], "rms_zd_nominal_fleet": paper["rms_zd_followers"][i],
         "events": mixed["events_followers"][i], "events_nominal_fleet": paper["events_followers"][i]}
        for i, p in enumerate(plants)]}


def barrier_check(config: StudyConfig, runner: Runner, points: Mapping[str, Any]) -> dict[str, Any] | None:
    """Is the barrier what breaks under large noise? At the noise axis's first failing value and the
    larger ones (main leader, every seed), the completed episodes of the expert and of
    :data:`NO_BARRIER`, the same controller without the BLF terms ``z / (kb^2 - z^2)`` of (30)-(31),
    which the expert evaluates on the measured errors and which change sign beyond ``kb``."""
    if "noise" not in points:
        return None
    leader = config.leaders[0]
    rows = points["noise"][leader]
    first = break_point(rows, numeric=True)["first_failure"]
    if first is None:
        return None
    out = []
    for row in (r for r in rows if r["value"] >= first["value"]):
        world = config.world("noise", row["value"], leader)
        done = [runner.rollout(world, s, NO_BARRIER).status == RUNNING for s in row["seeds"]]
        out.append({"value": row["value"], "label": row["label"], "n": len(done), "expert_completed": row["completed"],
                    "no_barrier_completed": int(sum(done))})
    return {"leader": leader, "points": out}


CHECKS: dict[str, Callable[[StudyConfig, Runner, Mapping[str, Any]], dict[str, Any] | None]] = {
    "feedforward": feedforward_check,
    "loss_steps": loss_step_check,
    "noise_trigger": noise_trigger_check,
    "mixed_fleet": mixed_fleet_check,
    "barrier": barrier_check,
}
"""Name in ``results["checks"]`` -> the check (``None`` when the grid lacks what it needs)."""
