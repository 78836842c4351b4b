"""MAPPO/IPPO on TorchRL (training.marl, training.marl_eval): config validation, the expert start,
checkpoints and resume, evaluation through training.evaluate, and short runs that must learn
(skipped without the torchrl extra)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from training.config import ConfigError, from_dict, load_config  # noqa: E402
from training.evaluate import SCENARIOS, evaluate_suite, make_policy, run_episodes  # noqa: E402
from training.marl.agent import MARLAgent, ReturnScaler, RunningNorm, marl_act  # noqa: E402
from training.marl.checkpoint import save_checkpoint  # noqa: E402
from training.marl.config import MARLConfig, load_marl_config  # noqa: E402
from training.marl.train import train  # noqa: E402
from training.marl_eval import marl_policy, table_markdown  # noqa: E402

# torchrl 0.14 announces its weight-updater renames at import of the collectors; not ours to fix
pytestmark = pytest.mark.filterwarnings("ignore:Creating .*WeightUpdater:DeprecationWarning")
ROOT = Path(__file__).resolve().parents[1]
# From scratch (no expert, zero torque at first) on 1 s episodes: the followers lag the leader until
# the policy learns to drive, so the return has a lot of room to improve in a few seconds.
SCRATCH = dict(base_controller=None, residual_limit=[20.0, 20.0], episode_seconds=1.0)
FAST_PPO = dict(n_steps=32, batch_size=512, n_epochs=10, learning_rate=1e-3, log_std_init=-1.0)


def _cfg(**over) -> MARLConfig:
    data = {"env": SCRATCH, "teams_per_scenario": 8, "ppo": FAST_PPO, "checkpoint_freq": 0, "progress_bar": False}
    return from_dict(MARLConfig, {**data, **over})


def _mean_return(env_kw, act, seeds) -> float:
    return float(np.mean([team["return"] for team, _, _ in run_episodes(env_kw, act, seeds)]))


def _rows(run: Path) -> list[dict[str, str]]:
    with open(run / "progress.csv", newline="") as f:
        return list(csv.DictReader(f))


# ---------------------------------------------------------------------------- config


def test_shipped_marl_configs_load_and_differ_only_in_the_critic():
    mappo = load_marl_config(ROOT / "configs" / "marl" / "mappo.yaml")
    ippo = load_marl_config(ROOT / "configs" / "marl" / "ippo.yaml")
    assert (mappo.algo, ippo.algo) == ("mappo", "ippo")
    sb3 = load_config(ROOT / "configs" / "ppo_residual.yaml")
    # same worlds, interface and reward as the SB3 run they are compared with
    assert dict(mappo.env) == {k: v for k, v in sb3.env.items()}
    assert list(mappo.train_scenarios) == list(sb3.train_scenarios)
    assert mappo.teams_per_scenario * mappo.ppo.n_steps == sb3.n_envs // len(sb3.train_scenarios) * sb3.ppo.n_steps
    assert mappo.ppo.batch_size == sb3.ppo.batch_size and mappo.ppo.log_std_init == sb3.ppo.log_std_init
    assert (dict(vars(mappo)) | {"algo": "-", "name": "-"}) == (dict(vars(ippo)) | {"algo": "-", "name": "-"})


@pytest.mark.parametrize("over, match", [
    ({"algo": "qmix"}, "algo = 'qmix'"),
    ({"ppo": {"learnig_rate": 1e-3}}, r"ppo\.learnig_rate"),
    ({"ppo": {"batch_size": 1022}}, r"ppo\.batch_size = 1022 .* multiple of n_followers = 4"),
    ({"teams_per_scenario": 0}, "teams_per_scenario = 0"),
    ({"train_scenarios": [{}, {"n_followers": 3}]}, "same n_followers"),
    ({"env": {"residual_limt": [1, 1]}}, "residual_limt"),
])
def test_config_errors_name_the_field(over, match):
    with pytest.raises(ConfigError, match=match):
        from_dict(MARLConfig, over)


# ---------------------------------------------------------------------------- networks and normalisation


@pytest.mark.parametrize("algo", ["mappo", "ippo"])
def test_the_initial_deterministic_policy_is_the_expert(algo):
    cfg = _cfg(algo=algo)
    agent = MARLAgent(algo, 4, 16, 45, cfg.ppo, cfg.normalize)
    obs = np.random.default_rng(0).normal(size=(12, 16)).astype(np.float32)
    assert np.array_equal(marl_act(agent)(obs), np.zeros((12, 2), np.float32))
    assert torch.allclose(agent.log_std.state_independent_scale, torch.full((2,), cfg.ppo.log_std_init))
    assert sum(p.abs().sum() for p in agent.critic_net.parameters()) > 0  # the critic is not zeroed


def test_running_norm_matches_the_batch_statistics():
    norm = RunningNorm(3, clip=10.0)
    x = torch.randn(1000, 4, 3, dtype=torch.float64) * torch.tensor([1.0, 10.0, 0.1]) + 5.0
    for chunk in x.split(100):
        norm.update(chunk)
    flat = x.reshape(-1, 3)
    torch.testing.assert_close(norm.mean, flat.mean(0), rtol=1e-6, atol=1e-6)
    torch.testing.assert_close(norm.var, flat.var(0, unbiased=False), rtol=1e-4, atol=1e-6)
    assert norm(torch.full((1, 3), 1e6)).max() == 10.0  # clipped


def test_return_scaler_restarts_returns_at_episode_ends():
    scaler = ReturnScaler(teams=1, n=1, gamma=0.5, clip=10.0)
    reward = torch.ones(1, 4, 1, 1)
    done = torch.tensor([False, True, False, False]).reshape(1, 4, 1, 1)
    scaler(reward, done)
    assert scaler.returns.item() == pytest.approx(1.5)  # 1 + 0.5 after the reset at step 1


# ---------------------------------------------------------------------------- runs and checkpoints


def test_checkpoints_resume_and_refuse_to_overwrite(tmp_path):
    cfg = _cfg(algo="ippo", total_timesteps=2048, checkpoint_freq=1024)
    run = tmp_path / "run"
    info = train(cfg, run)
    assert info["agent_steps"] == 2048 and info["iterations"] == 2
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["ckpt_1024.pt", "ckpt_2048.pt"]
    with pytest.raises(FileExistsError, match="--force"):
        train(cfg, run)
    longer = _cfg(algo="ippo", total_timesteps=4096, checkpoint_freq=1024)
    info = train(longer, run, resume=run / "checkpoints" / "ckpt_1024.pt")
    assert info["resumed_from"] == 1024 and info["agent_steps"] == 4096 and info["iterations"] == 4
    assert [int(r["agent_steps"]) for r in _rows(run)] == [1024, 2048, 3072, 4096]  # one curve
    with pytest.raises(ConfigError, match=r"differs from the run's in \['ppo\.learning_rate'\] "
                                          r"\(ppo\.learning_rate: 0\.001 -> 0\.0001\)"):
        train(_cfg(algo="ippo", total_timesteps=4096, ppo={**FAST_PPO, "learning_rate": 1e-4}), run,
              resume=run / "model.pt")
    with pytest.raises(ValueError, match="expected 'nmr_formation.marl/1'"):
        bad = tmp_path / "bad.pt"
        torch.save({"format": "other"}, bad)
        train(longer, tmp_path / "x", resume=bad)


def test_an_untrained_marl_policy_scores_exactly_as_the_expert(tmp_path):
    """Through training.evaluate: same scenarios, seeds and weights, zero residual = the expert."""
    cfg = from_dict(MARLConfig, {"env": {"base_controller": "paper", "residual_limit": [100.0, 10.0]}})
    agent = MARLAgent("mappo", 4, 16, 45, cfg.ppo, cfg.normalize)
    params = list(agent.parameters())
    save_checkpoint(tmp_path / "m.pt", cfg, agent, torch.optim.Adam(params), ReturnScaler(1, 4, 0.99, 10.0), 0, 0, 0.0)
    marl, facts = marl_policy("mappo", tmp_path / "m.pt")
    assert marl.env["residual_limit"] == (100.0, 10.0) and facts["algo"] == "mappo"
    scen = {"short": {**SCENARIOS["disturbance"], "episode_seconds": 0.4}}
    ref = {"reward": {"error": 20.0}}
    res = evaluate_suite([make_policy("expert"), marl], scen, [100_000, 100_001], ref, progress=False)
    expert, learned = res[:2], res[2:]
    for e, m in zip(expert, learned, strict=True):
        assert e.seed == m.seed and e.team.keys() == m.team.keys()
        np.testing.assert_array_equal(list(e.team.values()), list(m.team.values()))  # NaN == NaN here
    from training.evaluate import write_results

    doc = write_results(res, tmp_path / "out", {"policies": ["expert", "mappo"], "scenarios": scen,
                                                 "seeds": [100_000, 100_001], "reward": ref["reward"]})
    table = table_markdown(doc)
    assert "| mappo |" in table and "### short" in table


# ---------------------------------------------------------------------------- learning


def _learns(tmp_path, algo: str, budget: int, seeds: list[int], margin: float) -> None:
    cfg = _cfg(algo=algo, total_timesteps=budget)
    run = tmp_path / algo
    train(cfg, run)
    from training.marl.checkpoint import load_agent

    _, agent, _ = load_agent(run)
    init = MARLAgent(algo, 4, 16, 45, cfg.ppo, cfg.normalize)
    kw = {**SCRATCH, "residual_limit": (20.0, 20.0)}
    before, after = _mean_return(kw, marl_act(init), seeds), _mean_return(kw, marl_act(agent), seeds)
    assert after > before + margin, f"{algo}: return {before:.1f} -> {after:.1f}"
    rows = _rows(run)
    assert float(rows[-1]["loss_critic"]) < 0.1 * float(rows[0]["loss_critic"])


@pytest.mark.parametrize("algo", ["mappo", "ippo"])
def test_a_short_run_learns(tmp_path, algo):
    """40k agent steps (~10 s): the deterministic return improves on held-out seeds, the value loss drops."""
    _learns(tmp_path, algo, 40_000, list(range(500, 506)), margin=25.0)


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["mappo", "ippo"])
def test_a_longer_run_learns_more(tmp_path, algo):
    """200k agent steps (~45 s each): a larger margin on more seeds."""
    _learns(tmp_path, algo, 200_000, list(range(500, 520)), margin=60.0)


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["mappo", "ippo"])
def test_the_shipped_config_beats_the_expert(tmp_path, algo):
    """The shipped residual config, 300k agent steps (~2 min on 2 shared cores): the return beats the expert's."""
    cfg = load_marl_config(ROOT / "configs" / "marl" / f"{algo}.yaml", total_timesteps=300_000,
                           checkpoint_freq=0, progress_bar=False)
    train(cfg, tmp_path / algo)
    from training.marl.checkpoint import load_agent

    _, agent, _ = load_agent(tmp_path / algo)
    kw = {**{k: tuple(v) if isinstance(v, list) else v for k, v in cfg.env.items()}, "param_spread": 0.2}
    seeds = [100_000, 100_001]
    learned = [t for t, _, _ in run_episodes(kw, marl_act(agent), seeds)]
    expert = [t for t, _, _ in run_episodes(kw, None, seeds)]
    assert all(t["violations"] == 0 for t in learned)
    assert np.mean([t["return"] for t in learned]) > np.mean([t["return"] for t in expert])


@pytest.mark.parametrize("algo", ["mappo", "ippo"])
def test_a_run_with_the_learned_trigger_acts_with_four_entries(tmp_path, algo):
    """Issue 21: with ``env.trigger_action`` the actor had two outputs and the first collection
    crashed after the run files were written; its actions now follow the env's spec (residual and
    two trigger exponents), and the checkpoint loads into a policy that the evaluation runs."""
    cfg = _cfg(algo=algo, total_timesteps=1024, env={**SCRATCH, "trigger_action": True})
    info = train(cfg, tmp_path / "run")
    assert info["agent_steps"] == 1024
    marl, _ = marl_policy(algo, tmp_path / "run")
    obs = np.zeros((8, 16), np.float32)
    assert marl.act(obs).shape == (8, 4)
    res = evaluate_suite([marl], {"short": {**SCENARIOS["paper"], "episode_seconds": 0.2}}, [100_000],
                         {"reward": {"error": 20.0}}, progress=False)
    assert res[0].team["length"] > 0
