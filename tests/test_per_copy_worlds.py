"""Per-copy worlds, a wider trigger-exponent range and validation worlds (issue 19 item 2): the
``world`` key of a ``train_scenarios`` entry, copies of different topologies in one SB3 vector env
(each drawing from its own world source, reproducibly), the exponent map of ``trigger_exponents``
and the validation set, apart from the training and held-out worlds."""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from nmr_env.detmath import exp_array  # noqa: E402
from nmr_env.env import _LN10, EnvConfig, exponent_map  # noqa: E402
from nmr_env.formation_v0 import parallel_env  # noqa: E402
from nmr_env.vector_env import FormationVectorEnv  # noqa: E402
from nmr_env.worlds import (  # noqa: E402
    HELD_OUT_SEEDS,
    TRAIN_SEEDS,
    VALIDATION_SEEDS,
    ProceduralWorldConfig,
    validation_worlds,
    world_kwargs,
)
from training import config as C  # noqa: E402
from training.sb3.envs import make_vec_env  # noqa: E402
from training.sb3.vec_adapter import PettingZooVecEnv  # noqa: E402

TREE = {"kind": "procedural", "episode_seconds": 0.3, "n_followers": 5, "parents": [0, 1, 1, 2, 3]}
MIXED = {
    "name": "mixed",
    "seed": 3,
    "n_envs": 3,
    "world": {"kind": "procedural", "episode_seconds": 0.3},
    "env": {"base_controller": "computed_torque", "residual_limit": [5.0, 1.0]},
    "train_scenarios": [{}, {"world": TREE}, {"world": None, "episode_seconds": 0.3, "leader": "circle"}],
    "eval": {"freq": 0},
    "checkpoint_freq": 0,
    "progress_bar": False,
}


def test_a_train_scenarios_entry_gives_its_copies_their_own_world():
    cfg = C.from_dict(C.TrainConfig, MIXED)
    assert [C.world_of(cfg, c) for c in range(4)] == [MIXED["world"], TREE, None, MIXED["world"]]
    assert "world" not in C.env_kwargs(cfg, copy=1) and C.env_kwargs(cfg, copy=2)["leader"] == "circle"


@pytest.mark.parametrize(
    ("over", "message"),
    [
        ({"train_scenarios": [{"world": {"kind": "procedural", "n_followers": 0}}]},
         r"train_scenarios\[0\]\.world: train_scenarios\[0\]\.world\.n_followers"),
        ({"train_scenarios": [{"world": "procedural"}]}, r"train_scenarios\[0\]\.world = 'procedural'"),
        ({"train_scenarios": [{"world": TREE, "leader": "circle"}]},
         r"train_scenarios\[0\]\.world with train_scenarios\[0\]: .*leader"),
        ({"world": None, "train_scenarios": [{}, {"world": TREE}], "batched": True}, "allowed: false with a world"),
        ({"world": None, "train_scenarios": [{"world": TREE}], "eval": {"freq": 0, "validation": True}},
         "eval.validation = True is invalid; allowed: false without a top-level world"),
        ({"train_scenarios": [{"wrold": TREE}]}, r"train_scenarios\[0\]: .*wrold"),
    ],
)
def test_per_copy_world_errors_name_the_key(over, message):
    with pytest.raises(C.ConfigError, match=message):
        C.from_dict(C.TrainConfig, {**MIXED, **over})


def _first_obs(cfg: C.TrainConfig, seed: int) -> tuple[np.ndarray, list[int | None]]:
    venv = make_vec_env(cfg)
    venv.seed(seed)
    obs = venv.reset()
    worlds = [info.get("world_seed") for info in venv.reset_infos]
    venv.close()
    return obs, worlds


def test_copies_of_one_vector_env_draw_from_their_own_world_sources_reproducibly():
    cfg = C.from_dict(C.TrainConfig, MIXED)
    venv = make_vec_env(cfg)
    # a chain of four, a tree of five, the fixed circle world of four: 13 slots, copy by copy
    assert [len(a) for a in venv.copy_agents] == [4, 5, 4] and venv.num_envs == 13 and venv.n_agents is None
    assert venv.envs[1].world_config.parents == (0, 1, 1, 2, 3)
    assert venv.envs[2].scenario.leader == "circle"
    venv.seed(11)
    venv.reset()
    drawn = [venv.reset_infos[s].get("world_seed") for s in (0, 4, 9)]
    assert drawn[0] in TRAIN_SEEDS and drawn[1] in TRAIN_SEEDS and drawn[2] is None and drawn[0] != drawn[1]
    # every slot's episode ends with its copy's; the tree's copy steps its five followers together
    act = np.zeros((venv.num_envs, 2), dtype=np.float32)
    for _ in range(20):
        venv.step_async(act)
        _, _, dones, _ = venv.step_wait()
        for lo, hi in ((0, 4), (4, 9), (9, 13)):
            assert len(set(dones[lo:hi].tolist())) == 1
    venv.close()
    # the same seed draws the same worlds and starts, another seed other ones
    a, wa = _first_obs(cfg, 11)
    b, wb = _first_obs(cfg, 11)
    c, wc = _first_obs(cfg, 12)
    assert np.array_equal(a, b) and wa == wb
    assert wc[0] != wa[0] and not np.array_equal(a[:4], c[:4])


def test_the_vector_env_refuses_copies_whose_spaces_differ():
    fns = [partial(parallel_env, episode_seconds=0.2), partial(parallel_env, episode_seconds=0.2, observe_channel=True)]
    with pytest.raises(ValueError, match="spaces differ"):
        PettingZooVecEnv(fns)


def test_the_default_exponent_range_is_the_action_itself_and_a_wider_one_maps_affinely():
    assert exponent_map((-1.0, 1.0)) == (0.0, 1.0)
    m, h = exponent_map((-1.0, 2.0))
    a = np.array([-1.0, 0.0, 1.0])
    assert np.allclose(m + h * a, [-1.0, 0.5, 2.0])
    assert EnvConfig(trigger_action=True, trigger_exponents=[-1, 2]).trigger_exponents == (-1.0, 2.0)
    for bad in ((1.0, 1.0), (-7.0, 1.0), (0.0,), (float("nan"), 1.0)):
        with pytest.raises(ValueError, match="trigger_exponents"):
            EnvConfig(trigger_action=True, trigger_exponents=bad)
    with pytest.raises(ValueError, match="needs trigger_action=True"):
        EnvConfig(trigger_exponents=(-1.0, 2.0))


def _scales(exponents: tuple[float, float] | None, a: float) -> np.ndarray:
    kw = {} if exponents is None else {"trigger_exponents": exponents}
    env = parallel_env(trigger_action=True, episode_seconds=0.1, **kw)
    env.reset(seed=0)
    env.step({ag: np.array([0.0, 0.0, a, -a], dtype=np.float32) for ag in env.agents})
    scale = env.engine.view("trigger_scale")[0].copy()
    env.close()
    return scale


def test_the_threshold_factor_follows_the_exponent_range():
    # the default range gives the bits of 10**a as the env wrote them before trigger_exponents existed
    a = np.float32(0.37)
    before = exp_array(np.array([a, -a], dtype=np.float64) * _LN10)  # the env clips actions in float64
    for scales in (_scales(None, float(a)), _scales((-1.0, 1.0), float(a))):
        assert np.array_equal(scales, np.broadcast_to(before, scales.shape))  # every follower's
    assert np.allclose(_scales(None, 0.5), [10**0.5, 10**-0.5])
    # (-1, 2): a = 1 is 10**2, a = -1 is 10**-1, a = 0 the middle 10**0.5
    assert np.allclose(_scales((-1.0, 2.0), 1.0), [100.0, 0.1])
    assert np.allclose(_scales((-1.0, 2.0), 0.0), [10**0.5, 10**0.5])


def test_the_vector_env_maps_the_exponents_as_the_single_env_does():
    kw = {"trigger_action": True, "trigger_exponents": (-1.0, 2.0), "episode_seconds": 0.2,
          "base_controller": "computed_torque"}
    single = parallel_env(**kw)
    single.reset(seed=3)
    vec = FormationVectorEnv(2, parallel=False, **kw)
    vec.reset(seed=[3, 4])
    act = np.array([[0.1, -0.2, 0.9, -0.6]] * single.num_agents, dtype=np.float32)
    for _ in range(5):
        single.step({ag: act[i] for i, ag in enumerate(single.agents)})
        vec.step(np.stack([act, act]))
    assert np.array_equal(vec.engine.view("trigger_scale")[0], single.engine.view("trigger_scale")[0])
    assert np.array_equal(vec.engine.view("u_v")[0], single.engine.view("u_v")[0])
    assert np.allclose(single.engine.view("trigger_scale")[0][:, 0], 10 ** (0.5 + 1.5 * 0.9))


def test_a_top_level_world_no_copy_uses_is_refused_and_is_always_checked():
    over = {"train_scenarios": [{"world": TREE}, {"world": None}]}
    with pytest.raises(C.ConfigError, match=r"world = .* allowed: null when every train_scenarios entry"):
        C.from_dict(C.TrainConfig, {**MIXED, **over})
    C.from_dict(C.TrainConfig, {**MIXED, **over, "eval": {"freq": 0, "validation": True}})  # used for validation
    with pytest.raises(C.ConfigError, match=r"world: world\.n_followers"):
        C.from_dict(C.TrainConfig, {**MIXED, **over, "eval": {"freq": 0, "validation": True},
                                    "world": {"kind": "procedural", "n_followers": 0}})
    with pytest.raises(C.ConfigError, match=r"world with eval.scenario: .*leader"):
        C.from_dict(C.TrainConfig, {**MIXED, "eval": {"freq": 0, "validation": True, "scenario": {"leader": "circle"}}})


def test_every_shipped_config_with_a_world_draws_each_copys_own():
    from training.config import CONFIGS_DIR
    from training.world_acceptance import acceptance_table

    rows = acceptance_table(sorted(CONFIGS_DIR.rglob("*.yaml")), 1)
    ctff = [r["copy"] for r in rows if r["config"].name == "ppo_trigger_ctff.yaml"]
    assert ctff == [0, 1, 2, 3]  # the four procedural copies, not the two fixed worlds
    assert all(r["infeasible"] == 0 for r in rows)


def test_validation_worlds_are_neither_training_nor_held_out_worlds():
    config = ProceduralWorldConfig(episode_seconds=0.5)
    assert VALIDATION_SEEDS.start >= HELD_OUT_SEEDS.stop and HELD_OUT_SEEDS.start >= TRAIN_SEEDS.stop
    worlds = validation_worlds(config, 3)
    assert worlds[1] == world_kwargs(config, VALIDATION_SEEDS.start + 1)
    assert worlds[0] != world_kwargs(config, HELD_OUT_SEEDS.start)
    assert validation_worlds(config, 2, first=1) == worlds[1:]
    with pytest.raises(ValueError, match="first"):
        validation_worlds(config, 2, first=len(VALIDATION_SEEDS))
