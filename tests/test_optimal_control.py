"""The optimal-control reference: the transcription finds a known optimum (a linear-quadratic problem
and its Riccati recursion), the formation problem runs the engine's own equations (its trajectory
re-simulated by the engine gives its cost), and what it cannot model is refused."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

ca = pytest.importorskip("casadi")

import baselines.optimal_control as oc  # noqa: E402
from baselines.optimal_control import (  # noqa: E402
    Ocp,
    formation_problem,
    hold_start,
    predicted,
    reference,
    resimulate,
    solve_multiple_shooting,
    symbolic,
)
from nmr_env.dynamics import rate_constants, rk4_stages  # noqa: E402
from nmr_env.named_scenarios import SCENARIOS  # noqa: E402


def _riccati(A, B, Q, R, P, K):
    """Finite-horizon discrete Riccati recursion: the cost-to-go matrices and the feedback gains."""
    Ps, gains = [P], []
    for _ in range(K):
        G = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ (A - B @ G)
        Ps.append(P)
        gains.append(G)
    return Ps[::-1], gains[::-1]


def test_a_linear_quadratic_problem_reaches_the_riccati_optimum():
    # a double integrator (position, velocity) pushed by a force, 40 samples of 0.1 s
    h, K = 0.1, 40
    A = np.array([[1.0, h], [0.0, 1.0]])
    B = np.array([[0.5 * h * h], [h]])
    Q, R, Pf = np.diag([1.0, 0.1]), np.array([[0.01]]), np.diag([10.0, 1.0])
    x0 = np.array([1.0, -0.5])
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u", 1), ca.SX.sym("p", 1)
    ocp = Ocp(step=ca.Function("f", [x, u, p], [ca.mtimes(ca.DM(A), x) + ca.mtimes(ca.DM(B), u)]),
              stage=ca.Function("l", [x, u, p], [ca.bilin(ca.DM(Q), x, x) + ca.bilin(ca.DM(R), u, u)]),
              terminal=ca.Function("t", [x, p], [ca.bilin(ca.DM(Pf), x, x)]),
              x0=x0, horizon=K, u_lo=np.array([-np.inf]), u_hi=np.array([np.inf]), params=np.zeros((1, K + 1)))
    sol = solve_multiple_shooting(ocp, np.zeros((K + 1, 2)), np.zeros((K, 1)))
    Ps, gains = _riccati(A, B, Q, R, Pf, K)
    assert sol.success
    assert sol.cost == pytest.approx(float(x0 @ Ps[0] @ x0), rel=1e-8)
    xk = x0.copy()
    for k in range(K):  # the optimum is the Riccati feedback along its own trajectory
        uk = -gains[k] @ xk
        assert sol.u[k] == pytest.approx(uk, abs=1e-6)
        xk = A @ xk + B @ uk
    with pytest.raises(ValueError, match=r"the initial guess has shapes \(3, 2\), \(40, 1\)"):
        solve_multiple_shooting(ocp, np.zeros((3, 2)), np.zeros((K, 1)))

    # a state bound the unconstrained optimum crosses (its velocity dips to about -0.5 at k = 0 and
    # further after): held at x_1 .. x_K, not at the given x_0, and active
    free_low = float(sol.x[1:, 1].min())
    floor = free_low + 0.05
    assert free_low < floor < x0[1]
    bounded = Ocp(ocp.step, ocp.stage, x0, K, ocp.u_lo, ocp.u_hi, ocp.params, ocp.terminal,
                  path=ca.Function("v", [x, p], [x[1]]), g_lo=np.array([floor]), g_hi=np.array([np.inf]))
    low = solve_multiple_shooting(bounded, sol.x, sol.u)
    assert low.success and low.cost > sol.cost
    assert low.x[1:, 1].min() == pytest.approx(floor, abs=1e-7)  # active at some sample
    with pytest.raises(ValueError, match=r"path has 1 outputs; its bounds must be two arrays of that length"):
        Ocp(ocp.step, ocp.stage, x0, K, ocp.u_lo, ocp.u_hi, ocp.params, path=bounded.path, g_lo=np.array([0.0]))


def test_the_engines_kernels_run_on_symbols_with_the_same_numbers():
    row = np.array([0.15, 0.75, 1.2, 0.3, 0.4, 5.0, 5.0])
    k = rate_constants(row)
    assert symbolic(rate_constants)(row) == pytest.approx(k, rel=1e-15)
    state, tau = (1.0, 2.0, 0.3, 4.0, 3.5), (12.0, -7.0)
    compiled = rk4_stages(state, math.cos(0.3), math.sin(0.3), *tau, k, 1e-3, True)
    s = ca.SX.sym("s", 5)
    f = ca.Function("f", [s], [ca.vertcat(*symbolic(rk4_stages)(tuple(s[i] for i in range(5)), ca.cos(s[2]),
                                                                 ca.sin(s[2]), *tau, k, 1e-3, True))])
    assert np.asarray(f(np.array(state))).ravel() == pytest.approx(np.array(compiled), rel=1e-14, abs=1e-15)


@pytest.mark.slow  # three optimisations of 60 samples and their engine runs (~15 s each)
@pytest.mark.parametrize("scenario,seed,bound", [("paper", 0, 400.0), ("disturbance", 100_003, 400.0),
                                                 ("paper", 0, 40.0)])
def test_the_trajectory_found_re_simulated_by_the_engine_gives_its_cost(scenario, seed, bound):
    # a short horizon: 60 samples of four followers; 'disturbance' draws its wheel disturbances from
    # the seed, which the problem takes as known inputs; over 60 ms the optimum rides the torque bound
    prob = formation_problem(scenario, SCENARIOS[scenario], 0.06, bound, seed)
    ref, sol = reference(prob, starts=("computed_torque", "hold"), progress=False)
    assert all(s["status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level") for s in ref.starts.values())
    assert ref.rms_zd < min(s["start_rms_zd"] for s in ref.starts.values())  # better than where it started
    run = resimulate(prob, sol.u)
    zd, zphi = predicted(prob, sol.x)
    assert run.z_d.shape == zd[1:].shape == (60, 4)
    # the engine's own sensing of its own states; float32 actions: torques within ~1e-7 of the limit
    np.testing.assert_allclose(run.z_d, zd[1:], rtol=0, atol=1e-7)
    np.testing.assert_allclose(run.z_phi, zphi[1:], rtol=0, atol=1e-7)
    # and its own accounting of t_0 .. t_59 is the cost
    assert ref.resimulated_rms_zd == pytest.approx(ref.rms_zd, rel=1e-6)
    assert run.team["violations"] == 0 and run.team["n_contact"] == 0
    assert np.abs(sol.u).max() <= bound * (1 + 1e-9) and np.isclose(np.abs(sol.u), bound, rtol=1e-6).mean() > 0.1


def test_what_the_reference_cannot_model_is_refused():
    with pytest.raises(ValueError, match=r"scenario 'noisy_sensing' has sensing = SensingConfig"):
        formation_problem("noisy_sensing", SCENARIOS["noisy_sensing"], 0.01, 400.0, 0)
    with pytest.raises(ValueError, match=r"scenario 'loss_30' has channel = ChannelConfig"):
        formation_problem("loss_30", SCENARIOS["loss_30"], 0.01, 400.0, 0)
    with pytest.raises(ValueError, match=r"tau_bound = inf is invalid"):
        formation_problem("paper", SCENARIOS["paper"], 0.01, math.inf, 0)
    with pytest.raises(ValueError, match=r"horizon_s = 30.0 is invalid; allowed: 0.001 .. 20.0 s"):
        formation_problem("paper", SCENARIOS["paper"], 30.0, 400.0, 0)
    prob = formation_problem("paper", SCENARIOS["paper"], 0.01, 400.0, 0)
    x, u = hold_start(prob)
    assert x.shape == (11, 20) and u.shape == (10, 8) and not u.any()


@pytest.mark.slow  # two optimisations of 300 samples (~10 s each)
def test_a_bearing_budget_is_kept_and_costs_distance_error():
    # 0.3 s: long enough to turn the followers (over 60 ms the initial bearing error dominates the RMS,
    # and halving it is infeasible)
    free = formation_problem("paper", SCENARIOS["paper"], 0.3, 400.0, 0)
    ref, _ = reference(free, starts=("hold",), progress=False)
    cap = 0.5 * ref.rms_zphi  # half the bearing error the z_d-only optimum spends
    held = formation_problem("paper", SCENARIOS["paper"], 0.3, 400.0, 0, zphi_cap=cap)
    capped, _ = reference(held, starts=("hold",), progress=False)
    assert capped.rms_zphi <= cap * (1 + 1e-6) and capped.rms_zd > ref.rms_zd
    with pytest.raises(ValueError, match=r"zphi_cap = 0.0 is invalid"):
        formation_problem("paper", SCENARIOS["paper"], 0.06, 400.0, 0, zphi_cap=0.0)


def test_the_command_records_an_unsolved_episode_and_goes_on(tmp_path, monkeypatch):
    # the command's bookkeeping on a synthetic evaluation, the solver replaced: an episode IPOPT solves
    # from no start is a row "not solved" (the others keep their reference), not the end of the command

    fields = {"leader": "circle", "episode_seconds": 4.0}
    team = {"violations": 0, "length": 200, "rms_zd": 0.03, "rms_zd_ss": 0.01, "rms_zphi": 0.05, "rms_zphi_ss": 0.02,
            "peak_wheel_tau": 40.0}
    episodes = [{"policy": p, "scenario": s, "seed": 7, "team": dict(team)}
                for p in ("expert", "ppo_x") for s in ("paper", "circle")]
    doc = {"meta": {"scenarios": {"paper": {"episode_seconds": 4.0}, "circle": fields}, "seeds": [7],
                    "policies": ["expert", "ppo_x"], "models": {"ppo_x": "models/x"}, "front": {"points": ["expert"]}},
           "episodes": episodes}
    (tmp_path / "results.json").write_text(json.dumps(doc))
    monkeypatch.setattr(oc, "formation_problem", lambda name, *a: name)
    start = {"start_rms_zd": 0.05, "rms_zd": 0.04, "status": "Maximum_Iterations_Exceeded", "iterations": 3}

    def fake_reference(name, starts, max_iter):
        if name == "circle":
            raise oc.UnsolvedError("IPOPT solved 'circle' from none of ['hold']", {"hold": dict(start)})
        ref = oc.Reference(name, 7, 2.0, 40.0, 0.02, 0.0201, 0.04, {"hold": {**start, "status": "Solve_Succeeded",
                                                                            "wall_s": 1.0}}, "hold")
        return ref, None

    monkeypatch.setattr(oc, "reference", fake_reference)
    assert oc.main(["--results", str(tmp_path / "results.json"), "--scenarios", "paper,circle", "--held-out", "0",
                    "--starts", "hold", "--out", str(tmp_path / "out")]) == 0
    refs = {r["name"]: r for r in json.loads((tmp_path / "out" / "reference.json").read_text())["episodes"]}
    assert refs["paper"]["rms_zd"] == 0.02 and refs["circle"]["rms_zd"] is None
    assert refs["circle"]["starts"]["hold"]["status"] == "Maximum_Iterations_Exceeded"
    readme = (tmp_path / "out" / "README.md").read_text()
    # the policies' transient RMS (the first 2 s of 4) from their whole and steady-state RMS: 0.0412 m
    assert "| circle (seed 7) | 40 | 0.0678 | not solved | - | - | - | `expert` 0.0412 (no reference) |" in readme
    assert "| `ppo_x` | 0.0412 (+106%) | 0.0412 (no reference) |" in readme
