"""The batched vector env against the single env, its autoreset and its threading."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from nmr_env import engine as E
from nmr_env.env import FormationEnv
from nmr_env.layout import IN_ROWS, N_PERSISTENT
from nmr_env.vector_env import FormationVectorEnv

# Randomised plants, poses and disturbances; short episodes so autoreset happens often.
RANDOM = dict(param_spread=0.2, position_noise=0.1, heading_noise=0.05, disturbance_amplitude=2.0,
              disturbance_random=True, episode_seconds=1.0, base_controller="computed_torque")


def _stack(obs, env):
    return np.stack([obs[a] for a in env.possible_agents])


def test_teams_follow_the_single_env_episode_by_episode():
    B, seed = 3, 10
    vec = FormationVectorEnv(B, parallel=False, **RANDOM)
    singles = [FormationEnv(**RANDOM) for _ in range(B)]
    obs, _ = vec.reset(seed=seed)
    for b, env in enumerate(singles):
        np.testing.assert_array_equal(obs[b], _stack(env.reset(seed=seed + b)[0], env))
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(130):  # 50 agent steps per episode: two autoresets per team
        act = rng.uniform(-1, 1, (B, 4, 2)).astype(np.float32)
        obs, rew, term, trunc, info = vec.step(act)
        for b, env in enumerate(singles):
            o, r, te, tr, _ = env.step({a: act[b, i] for i, a in enumerate(env.possible_agents)})
            np.testing.assert_array_equal(info["agent_rewards"][b], [r[a] for a in env.possible_agents])
            assert rew[b] == pytest.approx(sum(r.values()))
            assert term[b] == te["follower_1"] and trunc[b] == tr["follower_1"]
            if not env.agents:
                ended += 1
                assert info["_final_obs"][b]
                np.testing.assert_array_equal(info["final_obs"][b], _stack(o, env))
                o, _ = env.reset()
            np.testing.assert_array_equal(obs[b], _stack(o, env))
    assert ended >= 2 * B


def test_same_step_autoreset_reports_the_ended_episode():
    vec = FormationVectorEnv(2, episode_seconds=0.1, base_controller="computed_torque")
    vec.reset(seed=0)
    act = np.zeros((2, 4, 2), np.float32)
    for _ in range(4):
        _, _, term, trunc, info = vec.step(act)
        assert "final_obs" not in info and not trunc.any()
    obs, _, term, trunc, info = vec.step(act)  # the 5th period of 20 ms ends the 0.1 s episode
    assert trunc.all() and not term.any() and info["_final_obs"].all()
    assert info["final_info"][0]["status"] == "truncated"
    assert len(info["final_info"][0]["episode_metrics"]) == 4
    # the new episode starts at rest from the nominal placement
    assert vec.engine.step_count.tolist() == [0, 0]
    np.testing.assert_array_equal(obs[0], obs[1])


def test_terminated_team_resets_alone():
    vec = FormationVectorEnv(2, base_controller=None, residual_limit=(20.0, 20.0))
    vec.reset(seed=0)
    act = np.zeros((2, 4, 2), np.float32)
    act[0, 0] = (-1.0, 0.0)  # team 0, follower 1 brakes hard while its leader moves on
    for _ in range(200):
        _, _, term, _, info = vec.step(act)
        if term.any():
            break
    assert term.tolist() == [True, False]
    assert info["final_info"][0]["status"] == "violated"
    assert info["cost"][0, 0] == 2.0 and info["cost"][1].sum() == 0.0  # past the margin all period, and violated
    assert vec.engine.step_count[0] == 0 and vec.engine.step_count[1] > 0


def test_results_do_not_depend_on_the_thread_count():
    def rollout(threads, parallel):
        numba.set_num_threads(threads)
        try:
            vec = FormationVectorEnv(20, parallel=parallel, **RANDOM)
            vec.reset(seed=3)
            rng = np.random.default_rng(1)
            out = []
            for _ in range(60):
                obs, rew, *_ = vec.step(rng.uniform(-1, 1, (20, 4, 2)))
                out.append((obs, rew))
            return out
        finally:
            numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)

    serial = rollout(1, False)
    for threads in sorted({1, numba.config.NUMBA_NUM_THREADS}):
        for (o1, r1), (o2, r2) in zip(serial, rollout(threads, True), strict=True):
            np.testing.assert_array_equal(o1, o2)
            np.testing.assert_array_equal(r1, r2)


def test_parallel_auto_uses_threads_only_for_many_teams():
    assert not FormationVectorEnv(4, base_controller="computed_torque").parallel
    assert FormationVectorEnv(16, base_controller="computed_torque").parallel
    with pytest.raises(ValueError, match="parallel"):
        FormationVectorEnv(4, parallel="yes")


def test_spaces_and_bad_input():
    vec = FormationVectorEnv(3, n_followers=2, base_controller="computed_torque")
    assert vec.single_observation_space.shape == (2, E.OBS_DIM)
    assert vec.action_space.shape == (3, 2, 2)
    with pytest.raises(RuntimeError, match="before reset"):
        vec.step(np.zeros((3, 2, 2)))
    obs, _ = vec.reset(seed=0)
    assert vec.observation_space.contains(obs)
    with pytest.raises(ValueError, match=r"shape \(3, 2, 2\)"):
        vec.step(np.zeros((3, 2)))
    bad = np.zeros((3, 2, 2))
    bad[1, 0, 1] = np.nan
    with pytest.raises(ValueError, match=r"non-finite actions at .*\[1, 0, 1\]"):
        vec.step(bad)
    with pytest.raises(ValueError, match="3 entries"):
        vec.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="num_envs"):
        FormationVectorEnv(0)
    with pytest.raises(TypeError, match="unknown argument"):
        FormationVectorEnv(2, n_folowers=3)


def test_scale_benchmark_runs_at_a_tiny_size(tmp_path):
    from benchmarks import bench_scale

    rows = bench_scale.main(["--quick", "--no-peers", "--seconds", "0.05", "--out", str(tmp_path)])
    assert {r["kind"] for r in rows} == {"single", "ours"}
    assert all("error" not in r and r["agent_steps_per_s"] > 0 for r in rows)
    assert (tmp_path / "scale.md").exists() and (tmp_path / "scale.png").exists()


def test_paper_expert_across_blocks_matches_the_single_env():
    # 40 teams fill several 64-lane blocks of vectorised lanes; the single env runs the
    # same team alone (the loops' scalar remainder): both must round alike, bit for bit.
    B, seed, teams = 40, 7, (0, 17, 39)
    kw = dict(param_spread=0.2, position_noise=0.1, disturbance_amplitude=2.0, disturbance_random=True,
              episode_seconds=2.0, base_controller="paper")
    vec = FormationVectorEnv(B, parallel=True, **kw)
    assert E.team_blocks(B, 4).shape[0] > 1
    obs, _ = vec.reset(seed=seed)
    singles = {b: FormationEnv(**kw) for b in teams}
    for b, env in singles.items():
        np.testing.assert_array_equal(obs[b], _stack(env.reset(seed=seed + b)[0], env))
    rng = np.random.default_rng(2)
    for _ in range(40):
        act = rng.uniform(-1, 1, (B, 4, 2)).astype(np.float32)
        obs, rew, *_ = vec.step(act)
        for b, env in singles.items():
            o, r, *_ = env.step({a: act[b, i] for i, a in enumerate(env.possible_agents)})
            np.testing.assert_array_equal(obs[b], _stack(o, env))
            np.testing.assert_array_equal(vec.engine.states[b], env.engine.states[0])


def test_team_blocks_hold_whole_teams_and_refuse_oversized_teams():
    for B, n in [(1, 4), (3, 4), (1024, 4), (33, 16), (5, 64), (7, 33), (1000, 3)]:
        blocks = E.team_blocks(B, n)
        assert blocks[0, 0] == 0 and blocks[-1, 0] + blocks[-1, 1] == B
        assert np.all(blocks[1:, 0] == blocks[:-1, 0] + blocks[:-1, 1])  # in order, no gaps
        assert np.all(blocks[:, 1] * n <= E.LANES) and np.all(blocks[:, 1] >= 1)
    with pytest.raises(ValueError, match="at most 64 followers per team, got 65"):
        E.team_blocks(2, 65)


def _engine_pair(B):
    kw = dict(param_spread=0.2, position_noise=0.1, episode_seconds=2.0, base_controller="paper")
    vec = FormationVectorEnv(B, parallel=False, **kw)
    vec.reset(seed=5)
    return vec.engine, vec._track


def test_a_team_whose_track_ends_mid_call_keeps_its_last_record_whatever_its_block():
    # team 0's track ends 8 steps into the call while its block-mates go on: its record and
    # observation must be what it gets alone (no measurement after the track's end)
    results = []
    for B in (1, 16):
        eng, track = _engine_pair(B)
        short = np.ascontiguousarray(track[:30])
        eng.step_count[:] = 0
        eng.step_count[0] = 21
        eng.advance(short, 20)
        assert eng.step_count[0] == 29 and (B == 1 or eng.step_count[1] == 20)
        results.append((eng.lanes[0].copy(), eng.obs[0].copy(), eng.states[0].copy()))
    for a, b in zip(*results, strict=True):
        np.testing.assert_array_equal(a, b)


def test_a_team_whose_track_ended_before_the_call_keeps_its_record_whatever_its_block():
    # a call does not copy the measured rows into a block (every sample writes them first): a team
    # that measures nothing in a call must get none of the block's rows back (the block still holds
    # what the team measured before its reset)
    for B in (1, 16):
        eng, track = _engine_pair(B)
        eng.advance(track, 3)
        lanes = eng.lanes[0]
        eng.reset_team(0, eng.states[0].copy() + 0.01, lanes[:, slice(*_group("plant"))].copy(),
                       lanes[:, slice(*_group("disturbance"))].copy())
        eng.step_count[0] = len(track) - 1
        record = eng.lanes[0].copy()
        eng.advance(track, 20)
        np.testing.assert_array_equal(eng.lanes[0], record)


def _group(name):
    from nmr_env.layout import GROUPS

    start, width = GROUPS[name]
    return start, start + width


def test_a_stopped_team_records_the_stopping_sample_and_then_keeps_it():
    eng, track = _engine_pair(2)
    eng.advance(track, 5)
    eng.states[0, 1, 0] += 50.0  # follower 2 jumps far outside (7): the team stops at the next sample
    eng.advance(track, 5)
    assert eng.status[0] == E.VIOLATED and eng.view("stopped")[0, 1] == 1.0
    assert eng.status[1] == E.RUNNING
    # every follower's record is the measurement of the (frozen) state at the stop
    pos = np.vstack([track[eng.step_count[0], :3], eng.states[0, :, :3]])
    d = np.hypot(*(pos[1:, :2] - pos[list(eng.spec.parents), :2]).T)
    np.testing.assert_allclose(eng.view("d")[0], d, rtol=1e-14)
    record, states = eng.lanes[0].copy(), eng.states[0].copy()
    eng.advance(track, 5)  # a stopped team is left alone, whatever its block-mates do
    record[:, IN_ROWS:N_PERSISTENT] = 0.0  # nothing accumulated in the period of this call
    np.testing.assert_array_equal(eng.lanes[0], record)
    np.testing.assert_array_equal(eng.states[0], states)


def test_final_info_reports_reward_terms_that_add_up_to_the_team_return():
    vec = FormationVectorEnv(3, base_controller="computed_torque", episode_seconds=0.4, parallel=False)
    vec.reset(seed=1)
    returns = np.zeros((3, 4))
    for _ in range(20):  # 20 agent steps: one whole episode per team
        _, _, term, trunc, info = vec.step(np.full((3, 4, 2), 0.3, np.float32))
        returns += info["agent_rewards"]
        if (term | trunc).all():
            break
    assert (term | trunc).all()
    for b in range(3):
        terms = info["final_info"][b]["reward_terms"]
        np.testing.assert_allclose([sum(t.values()) for t in terms], returns[b], rtol=1e-12)
