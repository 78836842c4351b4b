"""FormationTorchRLEnv: TorchRL's spec check, equality with the vector env across autoresets, seeding,
the global state and the episode metrics (skipped without the torchrl extra)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from torchrl.envs import StepCounter, TransformedEnv  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from nmr_env.env import FormationEnv  # noqa: E402
from nmr_env.torchrl_env import GROUP, STATUS_CODES, FormationTorchRLEnv  # noqa: E402
from nmr_env.vector_env import FormationVectorEnv  # noqa: E402

# No expert and a hard-braking follower in team 0: that team keeps ending by violation while the
# others run into the 1 s (50 agent step) truncation, so both kinds of autoreset happen.
KW = dict(base_controller=None, residual_limit=(20.0, 20.0), episode_seconds=1.0, param_spread=0.2,
          position_noise=0.1, heading_noise=0.05)
B = 3


def _actions(steps: int, seed: int = 0) -> np.ndarray:
    act = np.random.default_rng(seed).uniform(-0.3, 0.3, (steps, B, 4, 2)).astype(np.float32)
    act[:, 0, 0] = (-1.0, 0.0)
    return act


class Replay:
    """A policy that plays a fixed action sequence."""

    def __init__(self, actions: np.ndarray):
        self.actions, self.t = actions, 0

    def __call__(self, td):
        td.set((GROUP, "action"), torch.from_numpy(self.actions[self.t]))
        self.t += 1
        return td


def _rollout(env, actions, seed):
    env.set_seed(seed)
    return env.rollout(len(actions), policy=Replay(actions), break_when_any_done=False)


def test_check_env_specs():
    check_env_specs(FormationTorchRLEnv(2, **KW), seed=0)
    check_env_specs(FormationTorchRLEnv(1, base_controller="computed_torque", episode_seconds=0.1), seed=1)


def test_the_trigger_action_has_four_entries_per_follower():
    """Issue 21: the action spec was (B, n, 2) whatever trigger_action said."""
    env = FormationTorchRLEnv(2, trigger_action=True, **KW)
    assert env.action_spec[GROUP, "action"].shape == (2, 4, 4)
    check_env_specs(env, seed=0)
    vec = FormationVectorEnv(2, trigger_action=True, **KW)
    act = np.random.default_rng(0).uniform(-1, 1, (5, 2, 4, 4)).astype(np.float32)
    td = _rollout(env, act, seed=7)
    obs, _ = vec.reset(seed=7)
    for k in range(len(act)):
        obs, _, term, trunc, _ = vec.step(act[k])
        assert not (term | trunc).any()  # so the next observation is the vector env's
        np.testing.assert_array_equal(td["next", GROUP, "observation"][:, k].numpy(), obs)


def test_rollout_equals_the_vector_env_step_for_step():
    steps, seed = 130, 5
    actions = _actions(steps)
    env = FormationTorchRLEnv(B, **KW)
    td = _rollout(env, actions, seed)
    per, team = env.episode_metrics(td["next"])
    vec = FormationVectorEnv(B, **KW)
    obs, _ = vec.reset(seed=seed)
    statuses = set()
    for t in range(steps):
        np.testing.assert_array_equal(td[GROUP, "observation"][:, t].numpy(), obs)
        np.testing.assert_array_equal(td["state"][:, t].numpy(), vec.state())
        obs, _, term, trunc, info = vec.step(actions[t])
        nxt = td["next"][:, t]
        np.testing.assert_array_equal(nxt[GROUP, "reward"].squeeze(-1).numpy(),
                                      info["agent_rewards"].astype(np.float32))
        np.testing.assert_array_equal(nxt["terminated"].squeeze(-1).numpy(), term)
        np.testing.assert_array_equal(nxt["truncated"].squeeze(-1).numpy(), trunc)
        np.testing.assert_array_equal(nxt[GROUP, "done"].squeeze(-1).numpy(), np.repeat((term | trunc)[:, None], 4, 1))
        ended = term | trunc
        final = info["final_obs"] if ended.any() else obs
        np.testing.assert_array_equal(nxt[GROUP, "observation"].numpy(), final)
        if not ended.any():
            np.testing.assert_array_equal(nxt["state"].numpy(), vec.state())
        for b in np.flatnonzero(ended):
            fi = info["final_info"][b]
            statuses.add(fi["status"])
            assert team["status"][b, t] == STATUS_CODES[fi["status"]]
            assert team["rms_zd"][b, t] == pytest.approx(fi["team_metrics"]["rms_zd"], rel=1e-6)
            np.testing.assert_allclose(per["rms_zd"][b, t].numpy(), [p["rms_zd"] for p in fi["episode_metrics"]],
                                       rtol=1e-6)
            np.testing.assert_allclose(per["reward_error"][b, t].numpy(), [r["error"] for r in fi["reward_terms"]],
                                       rtol=1e-5)
        for b in np.flatnonzero(~ended):
            assert not nxt["episode_metrics"][b].any() and not nxt[GROUP, "episode_metrics"][b].any()
    assert statuses == {"violated", "truncated"}


def test_next_state_of_an_ended_episode_is_its_last_state():
    """The vector env overwrites an ended team's state in the step; the env must report the old one."""
    steps, seed = 60, 9
    actions = _actions(steps)
    env = FormationTorchRLEnv(B, **KW)
    td = _rollout(env, actions, seed)
    done = td["next", "done"].squeeze(-1)
    lengths = env.episode_metrics(td["next"])[1]["length"]
    for b in range(B):
        single = FormationEnv(**KW)
        single.reset(seed=seed + b)
        t = 0
        while single.agents:
            single.step({a: actions[t, b, i] for i, a in enumerate(single.possible_agents)})
            t += 1
        assert done[b, t - 1] and not done[b, : t - 1].any()
        np.testing.assert_array_equal(td["next", "state"][b, t - 1].numpy(), single.state())
        assert lengths[b, t - 1] == t


def test_seeding_per_team():
    actions = _actions(70)
    a = _rollout(FormationTorchRLEnv(B, **KW), actions, 11)
    b = _rollout(FormationTorchRLEnv(B, **KW), actions, 11)
    c = _rollout(FormationTorchRLEnv(B, **KW), actions, 12)
    for key in a.keys(True, True):  # episode metrics may be NaN (e.g. a steady-state RMS of a short episode)
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, equal_nan=True)
    assert not torch.equal(a[GROUP, "observation"], c[GROUP, "observation"])
    # team 1 of seed 11 is team 0 of seed 12 (the vector env's s + b), across the autoreset
    one = _rollout(FormationTorchRLEnv(1, **KW), actions[:, 1:2], 12)
    torch.testing.assert_close(a[1:2][GROUP, "observation"], one[GROUP, "observation"], rtol=0, atol=0)
    # a full reset without a seed continues each team's generator: new episodes, still reproducible
    firsts, seconds = [], []
    for _ in range(2):
        env = FormationTorchRLEnv(B, **KW)
        env.set_seed(3)
        firsts.append(env.reset()[GROUP, "observation"])
        seconds.append(env.reset()[GROUP, "observation"])
    assert torch.equal(firsts[0], firsts[1]) and torch.equal(seconds[0], seconds[1])
    assert not torch.equal(firsts[0], seconds[0])


def test_state_entry():
    env = FormationTorchRLEnv(B, **KW)
    td = env.reset(seed=0)
    assert td["state"].shape == (B, 5 + 10 * 4) and td["state"].dtype == torch.float32
    assert env.observation_spec["state"].shape == (B, 45)
    np.testing.assert_array_equal(td["state"].numpy(), env.vector_env.state())
    assert env.observation_spec["state"].is_in(td["state"])


def test_forced_reset_of_a_running_team_draws_its_next_episode():
    """A StepCounter truncation resets a team the vector env did not end: it gets its next episode."""
    kw = dict(KW, episode_seconds=2.0)
    env = TransformedEnv(FormationTorchRLEnv(2, **kw), StepCounter(max_steps=7))
    env.set_seed(4)
    td = env.rollout(10, break_when_any_done=False, policy=Replay(np.zeros((10, 2, 4, 2), np.float32)))
    single = FormationEnv(**kw)
    single.reset(seed=4)
    for _ in range(7):
        single.step({a: np.zeros(2, np.float32) for a in single.possible_agents})
    start = single.reset()[0]
    assert td["next", "truncated"][0, 6] and not td["next", "truncated"][0, :6].any()
    np.testing.assert_array_equal(td[GROUP, "observation"][0, 7].numpy(),
                                  np.stack([start[a] for a in single.possible_agents]))


def test_reset_mask_must_be_whole_teams():
    env = FormationTorchRLEnv(2, **KW)
    td = env.reset(seed=0)
    mask = torch.zeros(2, 4, 1, dtype=torch.bool)
    mask[0, 1] = True
    td.set((GROUP, "_reset"), mask)
    with pytest.raises(ValueError, match="all-or-none within a team"):
        env.reset(td)


def test_nmr_env_does_not_import_torch():
    code = "import sys, nmr_env, nmr_env.vector_env; assert 'torch' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_device_cpu_is_accepted_and_another_device_refused():
    """Issue 21: TorchRL's envs take ``device``; this one lives on the CPU, and says so."""
    for device in ("cpu", torch.device("cpu"), None):  # None: TorchRL's default, "unspecified"
        env = FormationTorchRLEnv(1, device=device, **KW)
        assert env.device == torch.device("cpu")
        assert env.reset(seed=0)[GROUP, "observation"].device == torch.device("cpu")
    for device in ("cuda", "cuda:1", "meta", "no_such_device"):
        with pytest.raises(ValueError, match=rf"device must be the CPU \('cpu'\), got '{device}': the engine is numpy"):
            FormationTorchRLEnv(1, device=device, **KW)
