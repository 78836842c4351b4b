"""The parent channel (nmr_env.channel): latency, jitter, loss, bursts, broadcast period and
event-triggered broadcasts, seeded per team; the ideal default is the paper's link."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nmr_env.channel import ChannelConfig, loss_sequence
from nmr_env.env import FormationEnv
from nmr_env.scenario import ScenarioConfig
from nmr_env.vector_env import FormationVectorEnv

# One physics sample per agent step, so every sample's link state can be read.
PER_SAMPLE = dict(decimation=1, base_controller="computed_torque")


def _samples(env: FormationEnv, n: int, rows: tuple[str, ...]) -> dict[str, np.ndarray]:
    """``n`` agent steps at zero residual; per step the engine rows ``rows`` of team 0, ``(n, followers)``."""
    out = {r: [] for r in rows}
    zero = {a: np.zeros(2) for a in env.possible_agents}
    for _ in range(n):
        env.step(zero)
        for r in rows:
            out[r].append(env.engine.view(r)[0].copy())
    return {r: np.array(v) for r, v in out.items()}


def test_latency_shifts_the_parents_speed_by_whole_samples():
    """Follower 1 hears the leader: its v_j at t_k is the paper leader's v0(t_k - latency)."""
    latency = 0.05  # 50 samples of 1 ms
    env = FormationEnv(channel={"latency": latency}, episode_seconds=0.5, **PER_SAMPLE)
    env.reset(seed=0)
    got = _samples(env, 400, ("v_j", "omega_j", "sample", "msg_sent"))
    track = env.scenario.leader_track()
    k = got["sample"][:, 0].astype(int)
    lag = round(latency / env.scenario.dt)
    sent = np.maximum(k - lag, 0)  # before the first message arrives the follower holds the known start
    np.testing.assert_array_equal(got["v_j"][:, 0], track[sent, 3])
    np.testing.assert_array_equal(got["omega_j"][:, 0], track[sent, 4])
    np.testing.assert_array_equal(got["msg_sent"][:, 0], sent)
    assert (got["v_j"][lag + 1:, 0] != track[k[lag + 1:], 3]).any()  # the shift is visible on this track


def test_parent_msg_age_is_observed_and_zero_on_the_ideal_link():
    ideal = FormationEnv(observe_channel=True, episode_seconds=0.2, **PER_SAMPLE)
    obs, _ = ideal.reset(seed=0)
    assert obs["follower_1"].shape == (18,)
    for _ in range(50):
        obs, *_ = ideal.step({a: np.zeros(2) for a in ideal.possible_agents})
        assert all(o[16] == 0.0 and o[17] == 1.0 for o in obs.values())  # age 0, one message a sample
    late = FormationEnv(observe_channel=True, channel={"latency": 0.02}, episode_seconds=0.2, **PER_SAMPLE)
    late.reset(seed=0)
    for _ in range(30):
        obs, *_ = late.step({a: np.zeros(2) for a in late.possible_agents})
    assert all(o[16] == pytest.approx(0.02) for o in obs.values())


def _binomial_99(p: float, n: int) -> float:
    return 2.576 * math.sqrt(p * (1 - p) / n)


@pytest.mark.parametrize("p", [0.1, 0.3, 0.6])
def test_bernoulli_loss_rate_matches_within_a_binomial_99_interval(p):
    n = 200_000
    lost = loss_sequence(ChannelConfig(loss=p), n, seed=12345, key=3)
    assert abs(lost.mean() - p) < _binomial_99(p, n)
    # independent: a loss does not make the next more likely
    assert abs(lost[1:][lost[:-1]].mean() - p) < _binomial_99(p, int(lost[:-1].sum()))


def test_the_engine_loses_messages_at_the_configured_rate():
    """With latency 0 and loss p the parent information is fresh (age 0) with probability 1 - p."""
    p, B, steps = 0.3, 32, 4000
    vec = FormationVectorEnv(B, channel={"loss": p}, observe_channel=True, episode_seconds=4.0, **PER_SAMPLE)
    vec.reset(seed=7)
    fresh = 0
    zero = np.zeros((B, 4, 2), np.float32)
    for _ in range(steps):
        obs, *_ = vec.step(zero)
        fresh += int((obs[:, :, 16] == 0.0).sum())
    n = B * 4 * steps  # >= 1e5 messages
    assert n >= 100_000
    assert abs(fresh / n - (1 - p)) < _binomial_99(p, n) * 1.5  # the first sample of each episode is known


def _runs(flags: np.ndarray) -> np.ndarray:
    """Lengths of the runs of True in ``flags``."""
    edges = np.diff(np.concatenate([[0], flags.astype(np.int8), [0]]))
    return np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)


@pytest.mark.parametrize(("p", "burst"), [(0.3, 10.0), (0.1, 50.0), (0.5, 4.0)])
def test_gilbert_elliott_bursts_have_the_mean_length_and_the_stationary_rate(p, burst):
    n = 1_000_000
    lost = loss_sequence(ChannelConfig(loss=p, burst=burst), n, seed=99, key=1)
    runs = _runs(lost)
    leave = 1.0 / burst
    enter = p * leave / (1 - p)
    rho = 1.0 - enter - leave  # lag-one correlation of the two-state chain
    # the chain's variance of the mean (an AR(1) of correlation rho), 99%
    assert abs(lost.mean() - p) < 2.576 * math.sqrt(p * (1 - p) / n * (1 + rho) / (1 - rho))
    # runs are geometric with mean burst: the mean of len(runs) of them, 99%
    assert abs(runs.mean() - burst) < 2.576 * math.sqrt(burst * (burst - 1)) / math.sqrt(len(runs))


def test_burst_one_is_independent_loss():
    a = loss_sequence(ChannelConfig(loss=0.25, burst=1.0), 10_000, seed=5, key=0)
    b = loss_sequence(ChannelConfig(loss=0.25), 10_000, seed=5, key=0)
    np.testing.assert_array_equal(a, b)


def test_jitter_never_delivers_an_older_message_over_a_newer_one():
    env = FormationEnv(channel={"latency": 0.005, "jitter": 0.02}, episode_seconds=1.0, **PER_SAMPLE)
    env.reset(seed=3)
    got = _samples(env, 900, ("msg_sent", "sample", "v_j"))
    sent, k = got["msg_sent"], got["sample"]
    assert (np.diff(sent, axis=0) >= 0).all()  # the newest send time wins
    age = (k - sent)[30:]  # after the first messages arrived (until then the known start is held)
    assert age.min() >= 5 and age.max() <= 25  # latency .. latency + jitter samples
    assert len(np.unique(age)) > 10  # the jitter really varies the delay
    # messages overtaken by newer ones are skipped: send times jump by more than one sample
    assert (np.diff(sent, axis=0) > 1).any()


def test_broadcast_period_spaces_the_messages():
    env = FormationEnv(channel={"period": 0.01}, episode_seconds=0.5, **PER_SAMPLE)
    env.reset(seed=0)
    got = _samples(env, 300, ("msg_sent", "n_comm", "sample"))
    assert set(np.unique(got["msg_sent"] % 10)) == {0}
    # broadcasts at samples 0, 10, ... before the last (the observation's sample is counted by the next call)
    last = int(got["sample"][-1, 0])
    np.testing.assert_array_equal(got["n_comm"][-1], np.full(4, (last - 1) // 10 + 1))


def test_event_triggered_broadcasts_fire_only_on_the_threshold():
    """Follower 1's parent is the leader: a broadcast is due exactly when one of (v, omega, psi) moved
    from its last broadcast by at least trigger |x_tx| + floor."""
    trig, floor = 0.05, 0.002
    env = FormationEnv(channel={"trigger": trig, "trigger_floor": floor}, episode_seconds=3.0, **PER_SAMPLE)
    env.reset(seed=0)
    got = _samples(env, 2500, ("tx_sample", "tx_v", "tx_omega", "tx_psi", "sample", "n_comm"))
    track = env.scenario.leader_track()
    # after an agent step ending at sample k the link has run samples up to k - 1 (the observation's
    # sample k is only read, and run by the next step): the broadcast decided at k - 1 is compared
    # with the broadcast held after the previous step
    k = got["sample"][:, 0].astype(int) - 1
    x = np.stack([track[k, 3], track[k, 4], track[k, 2]], axis=1)[1:]
    x_tx = np.stack([got["tx_v"][:-1, 0], got["tx_omega"][:-1, 0], got["tx_psi"][:-1, 0]], axis=1)
    due = (np.abs(x - x_tx) >= trig * np.abs(x_tx) + floor).any(axis=1)
    sent = got["tx_sample"][1:, 0] == k[1:]
    np.testing.assert_array_equal(sent, due)
    assert 10 < sent.sum() < 0.5 * len(sent)  # far fewer than one a sample, but some
    # the first sample's message (sample 0, the first step's k) and then one per broadcast
    assert k[0] == 0 and got["n_comm"][-1, 0] == 1 + sent.sum()


def _episode_obs(env, seed, steps=200):
    obs, _ = env.reset(seed=seed)
    out = [np.stack(list(obs.values()))]
    rng = np.random.default_rng(0)
    for _ in range(steps):
        obs, *_ = env.step({a: rng.uniform(-1, 1, 2) for a in env.possible_agents})
        out.append(np.stack(list(obs.values())))
    return np.array(out)


NOISY_NET = dict(channel={"latency": 0.03, "jitter": 0.01, "loss": 0.2, "burst": 5.0},
                 sensing={"noise_d": 0.01, "noise_phi": 0.005, "noise_v": 0.01, "noise_omega": 0.01},
                 observe_channel=True, episode_seconds=1.0, decimation=5)


def test_same_seed_same_episode_other_seed_other_episode():
    env = FormationEnv(**NOISY_NET)
    a, b, c = _episode_obs(env, 11), _episode_obs(env, 11), _episode_obs(env, 12)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_vector_env_equals_the_single_env_on_a_noisy_network():
    B, seed = 3, 40
    vec = FormationVectorEnv(B, parallel=False, **NOISY_NET)
    singles = [FormationEnv(**NOISY_NET) for _ in range(B)]
    obs, _ = vec.reset(seed=seed)
    for b, env in enumerate(singles):
        o, _ = env.reset(seed=seed + b)
        np.testing.assert_array_equal(obs[b], np.stack(list(o.values())))
    rng = np.random.default_rng(1)
    for _ in range(300):  # past one autoreset (200 agent steps an episode)
        act = rng.uniform(-1, 1, (B, 4, 2)).astype(np.float32)
        obs, *_ = vec.step(act)
        for b, env in enumerate(singles):
            o, _, te, tr, _ = env.step({a: act[b, i] for i, a in enumerate(env.possible_agents)})
            if not env.agents:
                o, _ = env.reset()
            np.testing.assert_array_equal(obs[b], np.stack(list(o.values())))


def test_a_non_ideal_world_draws_its_noise_seed_after_everything_else():
    """The initial conditions of an episode do not depend on whether the channel is ideal."""
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    a = ScenarioConfig(position_noise=0.2, param_spread=0.1).build(rng_a)
    b = ScenarioConfig(position_noise=0.2, param_spread=0.1, channel={"loss": 0.1}).build(rng_b)
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.plant_rows, b.plant_rows)
    assert a.noise_seed == 0 and b.noise_seed > 0


@pytest.mark.parametrize(
    ("channel", "match"),
    [
        ({"latency": -0.01}, r"channel\.latency must be a delay >= 0 \[s\], got -0\.01"),
        ({"jitter": -1}, r"channel\.jitter must be a delay >= 0"),
        ({"loss": 1.0}, r"channel\.loss must be a probability in \[0, 1\), got 1\.0"),
        ({"loss": -0.1}, r"channel\.loss must be a probability"),
        ({"loss": float("nan")}, r"channel\.loss must be a probability in \[0, 1\), got nan"),
        ({"burst": 0.5}, r"channel\.burst must be a mean run of losses >= 1 \[messages\], got 0\.5"),
        ({"loss": 0.9, "burst": 2.0}, r"channel\.burst=2\.0 is too short for loss=0\.9"),
        ({"period": 0.0}, r"channel\.period must be a broadcast period > 0"),
        ({"trigger": -1.0}, r"channel\.trigger must be a relative threshold >= 0"),
        ({"latency": 25.0}, r"channel\.latency \+ channel\.jitter = 25\.0 s is not shorter than the episode"),
        ({"latncy": 0.1}, r"unknown channel field\(s\) \['latncy'\]"),
        ("fast", r"channel must be a ChannelConfig or a mapping"),
    ],
)
def test_bad_channel_input_names_the_field(channel, match):
    with pytest.raises(ValueError, match=match):
        ScenarioConfig(channel=channel)


def test_a_links_ring_has_more_slots_than_its_delay_and_a_power_of_two():
    from nmr_env.channel import ring_slots

    assert ring_slots(0) == 1  # no delay, no ring
    for delay in range(1, 300):
        slots = ring_slots(delay)
        assert slots > delay and slots & (slots - 1) == 0 and slots <= 2 * delay + 1
    assert ChannelConfig(latency=0.05, jitter=0.01).params(1e-3)[2] == 64


def test_a_ring_that_would_not_fit_in_memory_is_refused_naming_the_delay():
    """Issue 21: the rings keep a slot per sample of delay, so a 2000 s latency took 512 MiB for one
    team of four and a half-hour one on 64 teams asked numpy for 32 GiB (a MemoryError, or on an
    overcommitting machine an engine that touches it all); above 256 MiB it is a ValueError naming
    the fields and the memory, raised before anything is allocated."""
    from nmr_env.channel import MAX_RING_BYTES, check_ring

    assert check_ring(ChannelConfig(latency=3.0), 1e-3, 4) == 4096  # the robustness study's longest: 1 MiB
    assert check_ring(ChannelConfig(latency=1000.0), 1e-3, 4) == 2**20  # 256 MiB: still allowed
    with pytest.raises(ValueError, match=r"channel\.latency \+ channel\.jitter = 2000 \+ 0 s is 2000000 samples of "
                                         r"dt = 0\.001 s: the messages in flight on 4 links would take 0\.5 GiB "
                                         r"\(2097152 slots of 64 B a link\), more than the 256 MiB allowed"):
        FormationEnv(channel={"latency": 2000.0}, episode_seconds=2050.0, base_controller=None).reset(seed=0)
    with pytest.raises(ValueError, match=r"1790000 samples of dt = 0\.001 s: the messages in flight on 256 links "
                                         r"would take 32 GiB"):
        FormationVectorEnv(64, channel={"latency": 1790.0}, episode_seconds=1800.0, base_controller=None)
    assert check_ring(ChannelConfig(latency=0.05, jitter=0.01), 1e-3, 4 * 4096) * 4 * 4096 * 64 <= MAX_RING_BYTES
