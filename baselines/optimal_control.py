"""An optimal-control reference: the lowest RMS z_d found with the true model, by direct multiple
shooting (CasADi + IPOPT, the ``oc`` extra).

A *reference*, not a bound: IPOPT finds a local optimum, so the figure is "the best trajectory found
here" from several starting points, which classical control and learning can be held against (how
much is left). The problem of a scenario (:func:`formation_problem`):

- the state of every follower ``(x, y, psi, w1, w2)`` at every physics sample ``t_k = k dt``, the
  wheel torques ``(tau1, tau2)`` free at every sample and held over it (as the engine's channel
  holds them with the trigger ``every_sample``: no event budget, which only makes the reference
  lower), the leader on its known track;
- the dynamics: the engine's own RK4 step of eq. 1 (:func:`nmr_env.dynamics.rk4_stages`, its series
  rotation, held within ``SERIES_MAX`` a stage as the engine's fast path is, with the plant constants
  of :func:`nmr_env.dynamics.rate_constants`), run on CasADi symbols by :func:`symbolic`: one source
  of truth for the equations, so a trajectory found here and re-simulated by the engine agrees to
  round-off (:func:`resimulate`, which reads the engine's own sensing and accounting);
- the cost: the mean over followers and samples ``k = 0 .. K-1`` of ``z_d(t_k)^2``, exactly what
  the engine's ``rms_zd`` squares and averages over the same samples (it accounts a sample before it
  integrates it);
- the constraints at every sample: the barrier set ``|z_d| < kb_d``, ``|z_phi| < kb_phi`` (inside
  (7)-(8), and where the engine ends an episode), no two robots closer than two body radii (the
  engine's contact), each :data:`MARGIN` inside its bound, and the torque limits
  ``|tau1|, |tau2| <= tau_bound``. The cost is z_d alone, so without more the optimum spends z_phi
  up to its barrier bound (an RMS z_phi of 0.44 rad over the paper scenario's whole episode, 20
  times a classical controller's: ``python -m baselines.optimal_control --results
  docs/results/results.json --scenarios paper --held-out 0 --horizon 20 --starts computed_torque
  --zphi-cap none --out DIR``, about half an hour and 4.4 GB here); ``zphi_cap`` holds the RMS
  z_phi over the horizon to a budget, by default (the command) the best any named classical
  controller keeps on that episode, so that the reference's z_d is bought with no worse a bearing
  than classical control's.

The whole episode (20 s, 20,000 samples of 4 followers: 560,000 unknowns and a running sum for the
bearing budget) is a large problem; the
horizon can be cut to the transient (the first ``horizon_s`` seconds, where most of the error is),
and the reference then says so.

:func:`solve_multiple_shooting` is the transcription itself, for any discrete-time problem (its test
is a linear-quadratic problem whose optimum the Riccati recursion gives).
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
import time
import types
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines.jsonable import jsonable
from nmr_env.dynamics import SERIES_MAX, rate_constants, rk4_stages
from nmr_env.formation_v0 import parallel_env
from nmr_env.layout import group_fields
from nmr_env.scenario import ScenarioConfig
from nmr_env.worlds import HELD_OUT_SEEDS, held_out_worlds, make_world_config

__all__ = ["MARGIN", "STARTS", "FormationProblem", "Ocp", "OcpSolution", "Reference", "Resimulation",
           "UnsolvedError", "controller_start",
           "disturbance",
           "episode_rms", "episodes", "formation_problem", "hold_start", "main", "predicted", "reference",
           "resimulate", "solve_multiple_shooting", "symbolic", "torque_bound", "write_reference"]


def _casadi():
    import casadi  # casadi: the optional `oc` extra, only for this reference

    return casadi


def symbolic(fn: Callable) -> Callable:
    """The Python function of a compiled kernel (a numba dispatcher, or the function itself under
    ``NUMBA_DISABLE_JIT=1``) with every compiled kernel it calls replaced the same way, and the
    builtins ``max`` and ``abs`` by CasADi's, so that a kernel of pure arithmetic runs on CasADi symbols."""
    py = getattr(fn, "py_func", fn)
    env = dict(py.__globals__)
    for name in py.__code__.co_names:
        callee = env.get(name)
        if hasattr(callee, "py_func") or (isinstance(callee, types.FunctionType) and callee.__module__.startswith(
                "nmr_env")):
            env[name] = symbolic(callee)
    env["max"] = lambda *a: functools.reduce(_casadi().fmax, a)
    env["abs"] = lambda a: _casadi().fabs(a)
    return types.FunctionType(py.__code__, env, py.__name__, py.__defaults__, py.__closure__)


# ---------------------------------------------------------------------------
# the transcription
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Ocp:
    """A discrete-time optimal-control problem: minimise ``sum_k stage(x_k, u_k, p_k) + terminal(x_K,
    p_K)`` over ``u_0 .. u_{K-1}`` subject to ``x_{k+1} = step(x_k, u_k, p_k)``, ``x_0`` given,
    ``u_lo <= u_k <= u_hi``, ``g_lo <= path(x_k, p_k) <= g_hi`` for ``k = 1 .. K`` (the states the
    controls reach), ``c_lo <= coupled(x_k, u_k, p_k) <= c_hi`` for ``k = 0 .. K-1`` and
    ``sum_k total(x_k, p_k) <= total_hi`` over ``k = 0 .. K-1`` (a budget over the horizon).

    ``step``, ``stage``, ``terminal``, ``path`` and ``coupled`` are CasADi functions of those
    arguments; ``params`` is ``(n_p, K + 1)``, the known time-varying data (the leader's track, the
    disturbances)."""

    step: Any
    stage: Any
    x0: np.ndarray
    horizon: int
    u_lo: np.ndarray
    u_hi: np.ndarray
    params: np.ndarray
    terminal: Any = None
    path: Any = None
    g_lo: np.ndarray | None = None
    g_hi: np.ndarray | None = None
    coupled: Any = None
    c_lo: np.ndarray | None = None
    c_hi: np.ndarray | None = None
    total: Any = None
    total_hi: float = math.inf

    def __post_init__(self) -> None:
        if self.params.shape[1:] != (self.horizon + 1,):
            raise ValueError(f"params has shape {self.params.shape}; the problem needs (n_p, {self.horizon + 1})")
        for fn, lo, hi, name in ((self.path, self.g_lo, self.g_hi, "path"),
                                 (self.coupled, self.c_lo, self.c_hi, "coupled")):
            if fn is None:
                continue
            if lo is None or hi is None or lo.shape != hi.shape or lo.shape != (fn.size1_out(0),):
                raise ValueError(f"{name} has {fn.size1_out(0)} outputs; its bounds must be two arrays of that "
                                 f"length, got {None if lo is None else lo.shape}, {None if hi is None else hi.shape}")


@dataclass(frozen=True)
class OcpSolution:
    """The optimum IPOPT returned: states ``(K + 1, nx)``, controls ``(K, nu)``, the cost."""

    x: np.ndarray
    u: np.ndarray
    cost: float
    status: str
    iterations: int
    wall_s: float

    @property
    def success(self) -> bool:
        return self.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def solve_multiple_shooting(ocp: Ocp, x_guess: np.ndarray, u_guess: np.ndarray, max_iter: int = 500,
                            tol: float = 1e-10, print_level: int = 0) -> OcpSolution:
    """Direct multiple shooting: every ``x_k`` and ``u_k`` an unknown, the step as equality
    constraints ``x_{k+1} - step(x_k, u_k) = 0`` (the sample-to-sample maps evaluated in parallel by
    ``Function.map``), solved by IPOPT with the exact Hessian from ``x_guess (K + 1, nx)``,
    ``u_guess (K, nu)``."""
    ca = _casadi()
    K = ocp.horizon
    nx, nu = ocp.x0.size, ocp.u_lo.size
    if x_guess.shape != (K + 1, nx) or u_guess.shape != (K, nu):
        raise ValueError(f"the initial guess has shapes {x_guess.shape}, {u_guess.shape}; the problem needs "
                         f"{(K + 1, nx)}, {(K, nu)}")
    X = ca.MX.sym("X", nx, K + 1)
    U = ca.MX.sym("U", nu, K)
    P = ca.DM(ocp.params)
    gaps = X[:, 1:] - ocp.step.map(K)(X[:, :K], U, P[:, :K])
    cost = ca.sum2(ocp.stage.map(K)(X[:, :K], U, P[:, :K]))
    if ocp.terminal is not None:
        cost = cost + ocp.terminal(X[:, K], P[:, K])
    g = [ca.vec(gaps)]
    lbg = [np.zeros(nx * K)]
    ubg = [np.zeros(nx * K)]
    if ocp.path is not None:
        g.append(ca.vec(ocp.path.map(K)(X[:, 1:], P[:, 1:])))
        lbg.append(np.tile(ocp.g_lo, K))
        ubg.append(np.tile(ocp.g_hi, K))
    if ocp.coupled is not None:
        g.append(ca.vec(ocp.coupled.map(K)(X[:, :K], U, P[:, :K])))
        lbg.append(np.tile(ocp.c_lo, K))
        ubg.append(np.tile(ocp.c_hi, K))
    n_s = 0
    lbs = ubs = np.zeros(0)
    if ocp.total is not None:
        # the budget as a running sum s_{k+1} = s_k + total(x_k, p_k), s_0 = 0, s_K <= total_hi: a chain
        # of sample-to-sample constraints keeps the KKT system banded (one sum over every sample would be
        # a dense row, and the factorisation's fill-in with it)
        S = ca.MX.sym("S", 1, K + 1)
        g.append(ca.vec(S[:, 1:] - S[:, :K] - ocp.total.map(K)(X[:, :K], P[:, :K])))
        lbg.append(np.zeros(K))
        ubg.append(np.zeros(K))
        n_s = K + 1
        lbs = np.concatenate([[0.0], np.full(K, -np.inf)])
        ubs = np.concatenate([[0.0], np.full(K - 1, np.inf), [ocp.total_hi]])
    w = ca.veccat(X, U, *([S] if n_s else []))
    lbx = np.concatenate([ocp.x0, np.full(nx * K, -np.inf), np.tile(ocp.u_lo, K), lbs])
    ubx = np.concatenate([ocp.x0, np.full(nx * K, np.inf), np.tile(ocp.u_hi, K), ubs])
    solver = ca.nlpsol("ms", "ipopt", {"x": w, "f": cost, "g": ca.vertcat(*g)},
                       {"ipopt": {"max_iter": max_iter, "tol": tol, "print_level": print_level,
                                  "mu_strategy": "adaptive", "linear_solver": "mumps"},
                        "print_time": False})
    w0 = np.concatenate([x_guess.T.ravel(order="F"), u_guess.T.ravel(order="F"), np.zeros(n_s)])
    t0 = time.perf_counter()
    sol = solver(x0=w0, lbx=lbx, ubx=ubx, lbg=np.concatenate(lbg), ubg=np.concatenate(ubg))
    wall = time.perf_counter() - t0
    stats = solver.stats()
    wv = np.asarray(sol["x"]).ravel()
    x = wv[:nx * (K + 1)].reshape(K + 1, nx)
    u = wv[nx * (K + 1):nx * (K + 1) + nu * K].reshape(K, nu)
    return OcpSolution(x, u, float(sol["f"]), str(stats["return_status"]), int(stats["iter_count"]), wall)


# ---------------------------------------------------------------------------
# the formation problem
# ---------------------------------------------------------------------------

MARGIN = 1e-3
"""Every state constraint is held this share inside its bound: the engine's own tests are strict
(``|z| < kb``), and an optimum on a bound would fail them by round-off."""


@dataclass(frozen=True)
class FormationProblem:
    """One episode's formation problem (module docstring) and what re-simulates it."""

    name: str
    ocp: Ocp
    n_followers: int
    dt: float
    tau_bound: float
    """The wheel torque bound [N m]."""
    kwargs: dict[str, Any]
    """The env keyword arguments of the scenario (its ``ScenarioConfig`` fields)."""
    seed: int
    """The episode's seed (its initial poses, plants and disturbances where the scenario draws them)."""
    z: Any
    """CasADi function ``(x, p) -> (z_d, z_phi)`` of every follower."""

    @property
    def horizon_s(self) -> float:
        return self.ocp.horizon * self.dt


def _scenario_env(kwargs: Mapping[str, Any], base_controller: str | None, tau_limit: float,
                  tau_max: float = math.inf):
    """The scenario's env with torques updated at every sample (decimation 1, trigger ``every_sample``);
    with ``base_controller=None`` an action is the body torques over ``tau_limit``; the plant clips
    its wheel torques at ``tau_max``."""
    return parallel_env(**kwargs, base_controller=base_controller, decimation=1, tau_max=tau_max,
                        trigger={"mode": "every_sample"}, residual_limit=(tau_limit, tau_limit))


def formation_problem(name: str, kwargs: Mapping[str, Any], horizon_s: float, tau_bound: float,
                      seed: int, zphi_cap: float = math.inf) -> FormationProblem:
    """The multiple-shooting problem of the episode ``seed`` of the scenario ``kwargs`` (its
    ``ScenarioConfig`` fields: a named scenario's, a procedural world's) over its first ``horizon_s``
    seconds, wheel torques bounded by ``tau_bound`` [N m], and the RMS z_phi over the same samples
    at most ``zphi_cap`` [rad] (``inf``: only the barrier bound).

    The episode is one known world once its seed is drawn (initial poses, plants, disturbance
    phases); noisy sensing or a non-ideal channel is not, and is refused, naming the field."""
    ca = _casadi()
    if isinstance(tau_bound, bool) or not (isinstance(tau_bound, (int, float)) and math.isfinite(tau_bound)
                                           and tau_bound > 0):
        raise ValueError(f"tau_bound = {tau_bound!r} is invalid; allowed: a finite torque > 0 [N m]")
    if isinstance(zphi_cap, bool) or not (isinstance(zphi_cap, (int, float)) and zphi_cap > 0):
        raise ValueError(f"zphi_cap = {zphi_cap!r} is invalid; allowed: an RMS bearing error > 0 [rad], or inf")
    env = _scenario_env(kwargs, None, 2.0 * tau_bound)
    env.reset(seed=seed)
    e = env.unwrapped
    cfg: ScenarioConfig = e.scenario
    if not cfg.sensing.exact:
        raise ValueError(f"scenario {name!r} has sensing = {cfg.sensing}; the reference needs exact sensing")
    if not cfg.channel.ideal:
        raise ValueError(f"scenario {name!r} has channel = {cfg.channel}; the reference needs an ideal channel")
    dt = float(cfg.dt)
    K = int(round(horizon_s / dt))
    if isinstance(horizon_s, bool) or not 1 <= K <= int(round(cfg.episode_seconds / dt)):
        raise ValueError(f"horizon_s = {horizon_s!r} is invalid; allowed: {dt} .. {cfg.episode_seconds} s")
    spec = e.engine.spec
    n = spec.n_followers
    consts = [symbolic(rate_constants)(row) for row in np.asarray(e.engine.plant[0])]
    kb_d, kb_phi = np.asarray(spec.kb_d, dtype=np.float64), np.asarray(spec.kb_phi, dtype=np.float64)
    contact = 2.0 * cfg.radius
    x0 = np.asarray(e.engine.states[0], dtype=np.float64).ravel()
    times = np.arange(K + 1) * dt
    params = np.vstack([cfg.leader_trajectory.sample(times)[:, :2].T,  # the leader's x, y
                        disturbance(np.asarray(e.engine.dist[0]), times)])  # every wheel's tau_d
    env.close()

    rk4 = symbolic(rk4_stages)
    xs = ca.SX.sym("x", 5 * n)
    us = ca.SX.sym("u", 2 * n)
    ps = ca.SX.sym("p", 2 + 2 * n)
    nxt, turns, zd, zphi = [], [], [], []
    for i in range(n):
        x, y, psi, w1, w2 = (xs[5 * i + c] for c in range(5))
        out = rk4((x, y, psi, w1, w2), ca.cos(psi), ca.sin(psi), us[2 * i] + ps[2 + 2 * i],
                  us[2 * i + 1] + ps[3 + 2 * i], consts[i], dt, True)
        nxt += list(out[:5])
        turns.append(out[5])
        j = int(spec.parents[i])
        xj, yj = (ps[0], ps[1]) if j == 0 else (xs[5 * (j - 1)], xs[5 * (j - 1) + 1])
        dx, dy = xj - x, yj - y
        zd.append(ca.sqrt(dx * dx + dy * dy) - _per(spec.d_des, n)[i])  # (4), (9)
        phi = ca.atan2(-ca.sin(psi) * dx + ca.cos(psi) * dy, ca.cos(psi) * dx + ca.sin(psi) * dy)  # (5)-(6)
        zphi.append(phi - _per(spec.phi_des, n)[i])
    zvec, zphivec = ca.vertcat(*zd), ca.vertcat(*zphi)
    pos = [(ps[0], ps[1])] + [(xs[5 * i], xs[5 * i + 1]) for i in range(n)]  # the leader, then the followers
    gaps = [ca.sqrt((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2) for k, a in enumerate(pos) for b in pos[k + 1:]]
    step = ca.Function("step", [xs, us, ps], [ca.vertcat(*nxt)])
    stage = ca.Function("stage", [xs, us, ps], [ca.sumsqr(zvec) / (n * K)])
    path = ca.Function("path", [xs, ps], [ca.vertcat(zvec, zphivec, *gaps)])
    inner = 1.0 - MARGIN
    g_lo = np.concatenate([-inner * kb_d, -inner * kb_phi, np.full(len(gaps), contact / inner)])
    g_hi = np.concatenate([inner * kb_d, inner * kb_phi, np.full(len(gaps), np.inf)])
    turn = ca.Function("turn", [xs, us, ps], [ca.vertcat(*turns)])
    total = None if math.isinf(zphi_cap) else ca.Function("zphi2", [xs, ps], [ca.sumsqr(zphivec) / (n * K)])
    ocp = Ocp(step, stage, x0, K, np.full(2 * n, -float(tau_bound)), np.full(2 * n, float(tau_bound)), params,
              None, path, g_lo, g_hi, turn, np.zeros(n), np.full(n, SERIES_MAX), total, float(zphi_cap) ** 2)
    return FormationProblem(name, ocp, n, dt, float(tau_bound), dict(kwargs), int(seed),
                            ca.Function("z", [xs, ps], [zvec, zphivec]))


def _per(value: Any, n: int) -> np.ndarray:
    """A formation field, scalar or per follower, as one value per follower."""
    return np.broadcast_to(np.asarray(value, dtype=np.float64), (n,))


def disturbance(rows: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Every wheel's disturbance torque ``bias + amp sin(2 pi f t + phase)`` [N m] at ``times``,
    ``(2 n, T)`` (wheels 1 and 2 of follower 1, then of follower 2, ...), from the engine's
    disturbance rows ``(n, 7)`` (columns named by :func:`nmr_env.layout.group_fields`); the engine
    holds it over each sample, as it holds the torques."""
    col = {name: k for k, name in enumerate(group_fields("disturbance"))}
    out = np.empty((2 * rows.shape[0], times.size))
    for i, row in enumerate(rows):
        arg = 2.0 * math.pi * row[col["dist_freq"]] * times
        for w in (1, 2):
            out[2 * i + w - 1] = row[col[f"dist_bias{w}"]] + row[col[f"dist_amp{w}"]] * np.sin(
                arg + row[col[f"dist_phase{w}"]])
    return out


def controller_start(problem: FormationProblem, base_controller: str) -> tuple[np.ndarray, np.ndarray]:
    """A starting point: the states and wheel torques of ``base_controller`` updated at every sample
    (the engine's episode) on a plant that clips its wheel torques at the problem's bound, so that
    the start is a trajectory of the problem's dynamics."""
    env = _scenario_env(problem.kwargs, base_controller, 1.0, problem.tau_bound)
    env.reset(seed=problem.seed)
    e = env.unwrapped
    agents = env.possible_agents
    K, n = problem.ocp.horizon, problem.n_followers
    x = np.empty((K + 1, 5 * n))
    u = np.empty((K, 2 * n))
    x[0] = np.asarray(e.engine.states[0]).ravel()
    zero = {a: np.zeros(2, dtype=np.float32) for a in agents}
    for k in range(K):
        _, _, term, trunc, infos = env.step(zero)
        for i, a in enumerate(agents):
            tv, tw = infos[a]["tau_v"], infos[a]["tau_omega"]
            u[k, 2 * i:2 * i + 2] = (0.5 * (tv + tw), 0.5 * (tv - tw))
        x[k + 1] = np.asarray(e.engine.states[0]).ravel()
        if k + 1 < K and (any(term.values()) or any(trunc.values())):
            raise RuntimeError(f"{base_controller} ended its episode at sample {k + 1}; no starting point")
    env.close()
    return x, np.clip(u, -problem.tau_bound, problem.tau_bound)


def hold_start(problem: FormationProblem) -> tuple[np.ndarray, np.ndarray]:
    """A starting point with nothing of a controller: every state held at the initial one, no torque."""
    K = problem.ocp.horizon
    return np.tile(problem.ocp.x0, (K + 1, 1)), np.zeros((K, problem.ocp.u_lo.size))


@dataclass(frozen=True)
class Resimulation:
    """What the engine makes of a torque sequence: its own measurements and accounting."""

    z_d: np.ndarray
    """``(K, n)``: every follower's z_d at ``t_1 .. t_K`` as the engine senses it."""
    z_phi: np.ndarray
    team: dict[str, float]
    """The engine's episode metrics of the ``K`` samples run (``rms_zd`` over ``t_0 .. t_{K-1}``)."""


def resimulate(problem: FormationProblem, u: np.ndarray) -> Resimulation:
    """Run the wheel torques ``u (K, 2 n)`` in the engine, held sample by sample: an env without a
    controller whose action is the body torques ``tau_v = tau1 + tau2``, ``tau_omega = tau1 - tau2``
    over its residual limit (float32, as every action: the torques agree to about 1e-7 of the
    limit). An episode the engine ends before the last sample (a barrier exit, a violation) is an
    error naming the sample."""
    limit = 2.0 * problem.tau_bound
    env = _scenario_env(problem.kwargs, None, limit)
    env.reset(seed=problem.seed)
    agents = env.possible_agents
    K = u.shape[0]
    zd, zphi = np.empty((K, len(agents))), np.empty((K, len(agents)))
    for k in range(K):
        _, _, term, trunc, infos = env.step(
            {a: np.array([(u[k, 2 * i] + u[k, 2 * i + 1]) / limit, (u[k, 2 * i] - u[k, 2 * i + 1]) / limit],
                         dtype=np.float32) for i, a in enumerate(agents)})
        zd[k] = [infos[a]["z_d"] for a in agents]
        zphi[k] = [infos[a]["z_phi"] for a in agents]
        if any(term.values()) or (k + 1 < K and any(trunc.values())):
            status = infos[agents[0]].get("status", "ended")
            raise RuntimeError(f"the engine ended the episode of {problem.name!r} at sample {k + 1} of {K} ({status}); "
                               "the torques found leave the constraints")
    team = dict(env.unwrapped.episode_metrics()[1])
    env.close()
    return Resimulation(zd, zphi, team)


def predicted(problem: FormationProblem, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(z_d, z_phi)`` of every follower along states ``x (T, 5 n)`` (the problem's own geometry),
    each ``(T, n)``."""
    zd, zphi = problem.z.map(x.shape[0])(x.T, problem.ocp.params[:, :x.shape[0]])
    return np.asarray(zd).T, np.asarray(zphi).T


STARTS = ("computed_torque", "paper_tuned", "hold")
"""The starting points tried: two classical controllers' episodes, and the initial state held."""


@dataclass(frozen=True)
class Reference:
    """The best trajectory found on one episode, and how it was found."""

    name: str
    seed: int
    horizon_s: float
    tau_bound: float
    rms_zd: float
    """sqrt of the cost: RMS z_d over followers and the horizon's samples [m]."""
    resimulated_rms_zd: float
    """The engine's ``rms_zd`` of the torques found, run for the horizon's samples."""
    rms_zphi: float
    """The engine's RMS z_phi of the same run [rad] (not in the cost)."""
    starts: dict[str, dict[str, Any]]
    """Per starting point: its own RMS z_d, the optimum's, IPOPT's status, iterations and time."""
    best: str


class UnsolvedError(RuntimeError):
    """IPOPT solved a problem from none of its starting points; ``starts`` is what each reached."""

    def __init__(self, message: str, starts: dict[str, dict[str, Any]]):
        super().__init__(message)
        self.starts = starts


def reference(problem: FormationProblem, starts: Sequence[str] = STARTS, max_iter: int = 500,
              progress: bool = True) -> tuple[Reference, OcpSolution]:
    """Solve ``problem`` from every starting point (a controller's episode, or ``hold``), keep the
    lowest cost IPOPT reports as solved, and re-simulate its torques in the engine."""
    found: dict[str, OcpSolution] = {}
    report: dict[str, dict[str, Any]] = {}
    K = problem.ocp.horizon
    for start in starts:
        xg, ug = hold_start(problem) if start == "hold" else controller_start(problem, start)
        sol = solve_multiple_shooting(problem.ocp, xg, ug, max_iter=max_iter)
        found[start] = sol
        report[start] = {"start_rms_zd": float(np.sqrt(np.mean(predicted(problem, xg)[0][:K] ** 2))),
                         "rms_zd": math.sqrt(max(sol.cost, 0.0)), "status": sol.status,
                         "iterations": sol.iterations, "wall_s": round(sol.wall_s, 1)}
        if progress:
            r = report[start]
            print(f"  {problem.name} (seed {problem.seed}): from {start}: RMS z_d {r['start_rms_zd']:.5f} -> "
                  f"{r['rms_zd']:.5f} m ({sol.status}, {sol.iterations} iterations, {sol.wall_s:.0f} s)", flush=True)
    ok = {k: s for k, s in found.items() if s.success}
    if not ok:
        raise UnsolvedError(f"IPOPT solved {problem.name!r} from none of {list(starts)}: "
                            f"{ {k: s.status for k, s in found.items()} }", report)
    best = min(ok, key=lambda k: ok[k].cost)
    run = resimulate(problem, ok[best].u)
    return (Reference(problem.name, problem.seed, problem.horizon_s, problem.tau_bound, math.sqrt(ok[best].cost),
                      float(run.team["rms_zd"]), float(run.team["rms_zphi"]), report, best), ok[best])


# ---------------------------------------------------------------------------
# the command: references of an evaluation's episodes, the policies beside them
# ---------------------------------------------------------------------------

def episodes(meta: Mapping[str, Any], scenarios: Sequence[str], held_out: int
             ) -> list[tuple[str, dict[str, Any], int, str]]:
    """``(name, ScenarioConfig fields, seed, the evaluation's scenario name)`` of the first episode
    (the first seed of ``meta["seeds"]``) of each named scenario and of the first ``held_out``
    worlds of the evaluation's held-out set (``meta["held_out"]``: world ``k`` ran with seed
    ``seeds[k]``, from the generator config and world seeds it records)."""
    known = list(meta["scenarios"])
    unknown = [s for s in scenarios if s not in known]
    if unknown:
        raise ValueError(f"scenario(s) {unknown} are not in the evaluation; it has {known}")
    seeds = list(meta["seeds"])
    out = [(s, dict(meta["scenarios"][s]), int(seeds[0]), s) for s in scenarios]
    if held_out:
        sets = meta.get("held_out", {})
        if len(sets) != 1:
            raise ValueError(f"the evaluation has {len(sets)} held-out sets {list(sets)}; --held-out needs one")
        (name, held), = sets.items()
        if held_out > len(seeds):
            raise ValueError(f"held_out = {held_out} is invalid; the evaluation ran {len(seeds)} worlds")
        first = int(held["world_seeds"][0]) - HELD_OUT_SEEDS.start
        worlds = held_out_worlds(make_world_config(held["config"]), held_out, first)
        out += [(f"{name}_{k}", dict(fields), int(seeds[k]), name) for k, fields in enumerate(worlds.values())]
    return out


def episode_rms(team: Mapping[str, float], cfg: ScenarioConfig, horizon_s: float, full_length: int,
                error: str = "zd") -> float:
    """An evaluation episode's RMS ``error`` (``zd`` or ``zphi``) over the reference's horizon: the
    whole episode's ``rms_<error>`` when the horizon is the episode, the transient's (the samples
    before ``steady_after``, from ``rms_<error>`` and ``rms_<error>_ss``, the steady state's) when it
    is ``steady_after``; NaN for another horizon, or an episode shorter than ``full_length`` agent
    steps or with a violation (its RMS is over fewer samples)."""
    if team["violations"] > 0 or team["length"] < full_length:
        return math.nan
    total = int(round(cfg.episode_seconds / cfg.dt))
    transient = int(round(cfg.steady_after / cfg.dt))
    k = int(round(horizon_s / cfg.dt))
    whole, steady = team[f"rms_{error}"], team[f"rms_{error}_ss"]
    if k == total:
        return float(whole)
    if k == transient:
        ms = (total * whole ** 2 - (total - transient) * steady ** 2) / transient
        return math.sqrt(max(ms, 0.0))
    return math.nan


def torque_bound(doc: Mapping[str, Any], scenario: str, seed: int) -> float:
    """The largest ``peak_wheel_tau`` of any policy's episode ``seed`` on ``scenario`` in an evaluation
    ``doc`` (each an upper bound of that episode's wheel torques): every evaluated policy's torques
    stayed within it."""
    peaks = [e["team"]["peak_wheel_tau"] for e in doc["episodes"]
             if e["scenario"] == scenario and e["seed"] == seed and "peak_wheel_tau" in e["team"]]
    if not peaks:
        raise ValueError(f"the evaluation has no episode of seed {seed} on {scenario!r} with a peak_wheel_tau; "
                         "give --tau-bound")
    return float(max(peaks))


def write_reference(out: Path, refs: Sequence[dict[str, Any]], meta: Mapping[str, Any]) -> Path:
    """``out/reference.json`` and ``out/README.md`` (its table, generated from it)."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "reference.json").write_text(json.dumps(jsonable({"meta": dict(meta), "episodes": list(refs)}), indent=1,
                                                   sort_keys=True, allow_nan=False) + "\n")
    horizon = meta["horizon_s"]
    what = "whole-episode" if meta["whole_episode"] else f"first {horizon:g} s (the transient)"
    lines = ["# Optimal-control reference", "",
             "Generated by `python -m baselines.optimal_control` (`baselines/optimal_control.py`; the command and its "
             f"options are in `reference.json`'s `meta.command`). RMS z_d over the {what}, every follower, of one "
             "evaluation episode per row: the lowest found by direct multiple shooting (CasADi + IPOPT) with the "
             "engine's own RK4 step of eq. 1, the barrier set |z| < kb (inside (7)-(8)) and no contact at every "
             f"sample (each {meta['margin']:g} inside its bound), wheel torques free at every sample within the bound "
             + ("(the largest `peak_wheel_tau`, a bound of the wheel torques, of any evaluated policy in that episode) "
                if meta["tau_bound"] == "results" else f"({meta['tau_bound']:g} N m, given) ")
             + "and updated at every sample (no event budget), from the starting points "
             f"{', '.join(f'`{s}`' for s in meta['starts'])}. A local optimum, so a reference, not a bound. "
             "`engine` is the engine's own `rms_zd` of the torques found, run for the same samples. The cost is z_d "
             "alone; "
             + ("its RMS z_phi over the same samples is held to the cap, the lowest any named classical policy keeps "
                "on that episode, so the reference's z_d is not bought with a worse bearing than classical control's. "
                if meta["zphi_cap"] == "best-classical" else
                "its RMS z_phi is held only by the barrier bound, so the optimum spends bearing error for distance "
                "error (its RMS z_phi is beside it). ")
             + "Then the best classical point (of the evaluation's "
             "classical front: every family at every threshold) and the best learned policy of the evaluation "
             f"`{meta['results']}` on the same episode, and how far above the reference each is.", ""]
    lines += ["| episode | τ bound [N m] | z_phi cap [rad] | reference RMS z_d [m] | engine [m] | its RMS z_phi [rad] "
              "| best start | best classical | best learned |", "|---|---|---|---|---|---|---|---|---|"]
    for r in refs:
        cells = []
        for group in ("classical", "learned"):
            mine = {p: v for p, v in r["policies"].items() if p in meta[group] and _finite(v)}
            if mine:
                best = min(mine, key=mine.get)
                cells.append(f"`{best}` {mine[best]:.4f} ({_excess(mine[best], r['rms_zd'])})")
            else:
                cells.append("-")
        cap = "-" if r["zphi_cap"] is None else f"{r['zphi_cap']:.4f}"
        found = ("not solved | - | - | -" if r["rms_zd"] is None else
                 f"{r['rms_zd']:.4f} | {r['resimulated_rms_zd']:.4f} | {r['rms_zphi']:.4f} | {r['best']}")
        lines.append(f"| {r['name']} (seed {r['seed']}) | {r['tau_bound']:.0f} | {cap} | {found} | {cells[0]} | "
                     f"{cells[1]} |")
    pols = [p for p in meta["named"] if any(p in r["policies"] for r in refs)]
    lines += ["", "The named policies on every episode, RMS z_d [m] (and its excess over the reference; `-`: the "
              "episode ended early or had a violation):", "",
              "| policy | " + " | ".join(r["name"] for r in refs) + " |", "|---|" + "---|" * len(refs)]
    for p in pols:
        cells = []
        for r in refs:
            v = r["policies"].get(p, math.nan)
            cells.append(f"{v:.4f} ({_excess(v, r['rms_zd'])})" if _finite(v) else "-")
        lines.append(f"| `{p}` | " + " | ".join(cells) + " |")
    lines += ["", "Starting points (RMS z_d of the start → of the optimum IPOPT reached from it, its status and "
              "iterations):", "", "| episode | " + " | ".join(meta["starts"]) + " |",
              "|---|" + "---|" * len(meta["starts"])]
    for r in refs:
        lines.append(f"| {r['name']} | " + " | ".join(
            f"{s['start_rms_zd']:.4f} → {s['rms_zd']:.4f} ({s['status']}, {s['iterations']})"
            for s in (r["starts"][k] for k in meta["starts"])) + " |")
    path = out / "README.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v)


def _excess(value: float, ref: float | None) -> str:
    """``value`` above the reference ``ref`` in percent (``no reference`` when it was not solved)."""
    if ref is None:
        return "no reference"
    return f"{100 * (value / ref - 1):+.0f}%".replace("-", "\u2212")


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--results", required=True, help="an evaluation's results.json (training.evaluate): its episodes "
                                                     "are the ones optimised and its policies are placed beside them")
    p.add_argument("--scenarios", default="paper,circle,figure_eight", help="comma-separated named scenarios")
    p.add_argument("--held-out", type=int, default=2, help="how many held-out procedural worlds (the first ones)")
    p.add_argument("--horizon", type=float, default=2.0,
                   help="seconds optimised from the start: the scenario's steady_after (the transient, default) "
                        "or its whole episode")
    p.add_argument("--tau-bound", type=float, default=None,
                   help="wheel torque bound [N m] (default: the largest peak_wheel_tau of the episode in the results)")
    p.add_argument("--zphi-cap", default="best-classical", choices=("best-classical", "none"),
                   help="hold the reference's RMS z_phi over the horizon to the lowest a named classical policy keeps "
                        "on the episode (default), or only to the barrier bound (none)")
    p.add_argument("--starts", default=",".join(STARTS), help="comma-separated starting points: controllers or hold")
    p.add_argument("--max-iter", type=int, default=500, help="IPOPT's iteration limit")
    p.add_argument("--out", required=True, help="output directory (reference.json, README.md)")
    a = p.parse_args(argv)
    if a.held_out < 0:
        p.error(f"--held-out {a.held_out} is invalid; allowed: 0 or more")
    if a.max_iter < 1:
        p.error(f"--max-iter {a.max_iter} is invalid; allowed: 1 or more")
    doc = json.loads(Path(a.results).read_text())
    meta = doc["meta"]
    if "front" not in meta:
        p.error(f"--results {a.results} has no classical front (meta.front): evaluate with a lambda sweep")
    classical = set(meta["front"]["points"])
    learned = set(meta.get("models", {}))
    swept = {q for sw in meta.get("sweeps", {}).values() for q in sw.get("points", {})} - set(meta.get("sweeps", {}))
    starts = [s for s in a.starts.split(",") if s]
    refs = []
    t0 = time.perf_counter()
    try:
        plan = episodes(meta, [s for s in a.scenarios.split(",") if s], a.held_out)
    except ValueError as e:
        p.error(str(e))
    named_classical = [q for q in meta["policies"] if q in classical and q not in swept]
    for name, fields, seed, scen in plan:
        cfg = ScenarioConfig(**fields)
        if not (math.isclose(a.horizon, cfg.steady_after) or math.isclose(a.horizon, cfg.episode_seconds)):
            p.error(f"--horizon {a.horizon} is neither steady_after ({cfg.steady_after} s) nor the episode "
                    f"({cfg.episode_seconds} s) of {name}: the policies' RMS over it is not in the results")
        mine = {e["policy"]: e["team"] for e in doc["episodes"] if e["scenario"] == scen and e["seed"] == seed}
        full = max(t["length"] for t in mine.values())
        zphi = {q: episode_rms(t, cfg, a.horizon, full, "zphi") for q, t in mine.items()}
        cap = math.inf
        if a.zphi_cap == "best-classical":
            kept = [zphi[q] for q in named_classical if q in zphi and math.isfinite(zphi[q])]
            if not kept:
                p.error(f"no named classical policy of the results ran the whole episode {name} (seed {seed}); "
                        "give --zphi-cap none")
            cap = min(kept)
        bound = a.tau_bound if a.tau_bound is not None else torque_bound(doc, scen, seed)
        prob = formation_problem(name, fields, a.horizon, bound, seed, cap)
        try:
            ref, _ = reference(prob, starts, max_iter=a.max_iter)
            found = {"rms_zd": ref.rms_zd, "resimulated_rms_zd": ref.resimulated_rms_zd, "rms_zphi": ref.rms_zphi,
                     "best": ref.best, "starts": ref.starts}
        except UnsolvedError as e:  # recorded as unsolved: the other episodes still get their reference
            print(f"  {name}: {e}", flush=True)
            found = {"rms_zd": None, "resimulated_rms_zd": None, "rms_zphi": None, "best": None, "starts": e.starts}
        refs.append({"name": name, "scenario": scen, "seed": seed, "tau_bound": bound,
                     "zphi_cap": None if math.isinf(cap) else cap, **found,
                     "starts": {k: {kk: vv for kk, vv in v.items() if kk != "wall_s"}
                                for k, v in found["starts"].items()},
                     "policies": {q: episode_rms(t, cfg, a.horizon, full) for q, t in mine.items()
                                  if q in classical or q in learned},
                     "policies_zphi": {q: v for q, v in zphi.items() if q in classical or q in learned}})
    args = list(argv) if argv is not None else sys.argv[1:]
    whole = all(math.isclose(a.horizon, ScenarioConfig(**f).episode_seconds) for _, f, _, _ in plan)
    out_meta = {"command": "python -m baselines.optimal_control " + " ".join(args), "results": a.results,
                "horizon_s": a.horizon, "whole_episode": whole, "starts": starts, "max_iter": a.max_iter,
                "zphi_cap": a.zphi_cap, "tau_bound": "results" if a.tau_bound is None else a.tau_bound,
                "margin": MARGIN, "classical": sorted(classical), "learned": sorted(learned),
                "named": [q for q in meta["policies"] if q in learned or q in named_classical]}
    path = write_reference(Path(a.out), refs, out_meta)
    print(f"wrote {path} ({time.perf_counter() - t0:.0f} s)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
