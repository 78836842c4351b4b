"""The sweep's pure helpers (no Ray needed)."""

import pytest

from training.sweep import _apply, collect, parse_grid


def test_parse_grid_reads_numbers_and_rejects_bad_items():
    assert parse_grid(["ppo.learning_rate=3e-4,1e-4", "ppo.n_epochs=5,10"]) == {
        "ppo.learning_rate": [3e-4, 1e-4], "ppo.n_epochs": [5, 10]}
    assert parse_grid(["env.base_controller=paper,null"]) == {"env.base_controller": ["paper", None]}
    with pytest.raises(ValueError, match="KEY=V1,V2"):
        parse_grid(["ppo.learning_rate"])


def test_apply_sets_dotted_keys_and_refuses_non_sections():
    data = {"ppo": {"learning_rate": 1.0}, "seed": 0}
    _apply(data, "ppo.learning_rate", 2.0)
    _apply(data, "env.decimation", 10)
    assert data == {"ppo": {"learning_rate": 2.0}, "seed": 0, "env": {"decimation": 10}}
    with pytest.raises(ValueError, match="not a section"):
        _apply(data, "seed.x", 1)


def test_collect_groups_seeds_by_grid_point():
    rows = [{"seed": s, "overrides": {"lr": lr}, "metrics": {"m": float(s + lr)}}
            for s in (0, 1) for lr in (10, 20)]
    out = collect(rows, ["lr"])
    assert [e["point"] for e in out] == [{"lr": 10}, {"lr": 20}]
    assert out[0]["seeds"] == [0, 1] and out[0]["m"]["mean"] == pytest.approx(10.5)
    assert out[1]["m"]["ci95"] > 0
