"""Ray: RLlib multi-agent PPO on ParallelPettingZooEnv, and the Tune sweep.

Ray pins gymnasium 1.2.2, so these run in the second venv (``make test`` runs this file and the
env API tests there); in the main venv they are skipped for want of Ray.
"""

from __future__ import annotations

import json

import pytest

ray = pytest.importorskip("ray")


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, ignore_reinit_error=True, log_to_driver=False)
    yield
    ray.shutdown()


def test_gymnasium_is_rays_pin():
    import gymnasium

    assert gymnasium.__version__ == "1.2.2"


def test_rllib_ppo_builds_and_trains_one_iteration(local_ray):
    from training.rllib_example import build_config

    config = build_config({"base_controller": "computed_torque", "episode_seconds": 2.0},
                          train_batch_size=400, minibatch_size=100, num_epochs=1)
    algo = config.build_algo()
    try:
        result = algo.train()
        assert result["num_env_steps_sampled_lifetime"] >= 400
        assert set(algo.config.policies) == {"shared"}
        # every follower's transitions trained the one shared module
        assert "shared" in result["learners"]
    finally:
        algo.stop()


def test_tune_sweep_runs_one_trial_per_seed_and_collects(local_ray, tmp_path):
    from training.sweep import main

    summary = main(["--seeds", "0", "1", "--total-timesteps", "256", "--eval-seeds", "1",
                    "--out", str(tmp_path)])
    assert len(summary) == 1 and summary[0]["seeds"] == [0, 1]
    assert {"expert/paper/rms_zd", "ppo_residual/perturbed_plant/events"} <= set(summary[0])
    assert json.loads((tmp_path / "sweep.json").read_text()) == summary
    assert len(list((tmp_path / "trials").iterdir())) == 2
