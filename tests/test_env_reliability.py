"""Reliability of the env side: pickling, lazy compilation, the code cache on read-only systems,
errors that name the field, bounded memory, property-based input checks, a short random sweep."""

from __future__ import annotations

import copy
import math
import os
import pickle
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nmr_env import ScenarioConfig, compile_kernel
from nmr_env.controller import MEAS
from nmr_env.formation_v0 import parallel_env
from nmr_env.single_agent import CentralizedFormationEnv
from nmr_env.vector_env import FormationVectorEnv

ROOT = Path(__file__).resolve().parents[1]
RANDOM = {"position_noise": 0.1, "param_spread": 0.1, "disturbance_amplitude": 2.0, "disturbance_random": True}


def _pd_law(m, params, state):
    state[0] += 1.0
    return -params[0] * m[MEAS.z_d], params[1] * m[MEAS.z_phi]


@dataclass(frozen=True, eq=False)
class LawController:  # a user controller holding its kernel as a field
    kernel: object = field(default_factory=lambda: compile_kernel(_pd_law))
    name: str = "law"
    params: np.ndarray = field(default_factory=lambda: np.array([50.0, 50.0]))
    state_size: int = 1


def _same(a, b):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    return np.array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize("expert", ["paper", "computed_torque", "law"])
def test_a_pickled_or_copied_env_continues_bit_for_bit(expert):
    env = parallel_env(base_controller=LawController() if expert == "law" else expert, **RANDOM)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(5):
        env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
    twins = [pickle.loads(pickle.dumps(env)), copy.deepcopy(env)]
    for _ in range(20):
        act = {a: rng.uniform(-1, 1, 2) for a in env.agents}
        outs = [e.step(act) for e in (env, *twins)]
        for out in outs[1:]:
            assert all(_same(x, y) for x, y in zip(outs[0][:4], out[:4], strict=True))
    np.testing.assert_array_equal(twins[0].engine.ctrl_state, env.engine.ctrl_state)
    first = [e.reset()[0] for e in (env, *twins)]  # the random stream travelled too
    assert all(_same(first[0], f) for f in first[1:])


def test_vector_env_and_gymnasium_view_pickle():
    vec = FormationVectorEnv(5, **RANDOM)
    vec.reset(seed=1)
    vec.step(np.zeros((5, 4, 2)))
    twin = pickle.loads(pickle.dumps(vec))
    rng = np.random.default_rng(1)
    for _ in range(30):  # across autoresets
        act = rng.uniform(-1, 1, (5, 4, 2))
        a, b = vec.step(act), twin.step(act)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
    central = CentralizedFormationEnv(**RANDOM)
    central.reset(seed=2)
    twin = copy.deepcopy(central)
    act = np.full(8, 0.3)
    np.testing.assert_array_equal(central.step(act)[0], twin.step(act)[0])


def test_a_rendering_env_pickles_without_its_window():
    env = parallel_env(base_controller="computed_torque", render_mode="rgb_array")
    env.reset(seed=0)
    env.step({a: np.zeros(2) for a in env.agents})
    env.render()
    twin = pickle.loads(pickle.dumps(env))
    assert twin._fig is None and twin.render().shape == env.render().shape
    env.close()
    twin.close()


def test_nothing_compiles_at_import():
    code = ("import baselines.paper_controller as p, nmr_env.controller as c\n"
            "assert p._paper_kernel_compiled._cfunc is None and c.ZERO_KERNEL._cfunc is None\n"
            "from nmr_env import make_controller\nk = make_controller('paper').kernel\n"
            "assert k._cfunc is None\nassert k.address > 0 and k._cfunc is not None\nprint('ok')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "ok"


def _run_with(env_overrides: dict, tmp_path: Path, prelude: str = "") -> subprocess.CompletedProcess:
    code = (prelude + "import numpy as np\nfrom nmr_env import jit\nfrom nmr_env.formation_v0 import parallel_env\n"
            "env = parallel_env(base_controller='computed_torque', episode_seconds=0.1)\nenv.reset(seed=0)\n"
            "env.step({a: np.zeros(2) for a in env.agents})\nprint('cache', jit.CACHE_DIR)\n")
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME")}
    env.update(env_overrides)
    return subprocess.run([sys.executable, "-W", "always::RuntimeWarning", "-c", code], capture_output=True,
                          text=True, check=True, cwd=tmp_path, env=env)


def test_an_unwritable_home_falls_back_to_the_temporary_directory(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")  # nothing can be created below a file, even by root
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    out = _run_with({"HOME": str(blocker / "home"), "TMPDIR": str(tmp)}, tmp_path)
    assert f"cache {tmp}" in out.stdout


@pytest.mark.slow
def test_nothing_writable_runs_uncached_with_one_warning(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    # tempfile.tempdir replaces the system's temporary directory, which is always writable for root
    prelude = f"import tempfile\ntempfile.tempdir = {str(blocker)!r}\n"
    out = _run_with({"HOME": str(blocker / "home")}, tmp_path, prelude)
    assert "cache None" in out.stdout
    assert out.stderr.count("no writable directory for numba's cache") == 1


def test_numba_cache_dir_is_honoured(tmp_path):
    out = _run_with({"NUMBA_CACHE_DIR": str(tmp_path / "mine")}, tmp_path)
    assert f"cache {tmp_path / 'mine'}" in out.stdout
    assert any((tmp_path / "mine").glob("nmr_env-*/**/*.nbi"))


@pytest.mark.parametrize(("kwargs", "error", "match"), [
    ({"dt": "0.001"}, ValueError, r"dt must be a number .* got '0\.001' \(str\)"),
    ({"reward": 5}, ValueError, r"reward must be a RewardWeights or a mapping of its terms"),
    ({"scenario": 5}, TypeError, r"scenario must be a ScenarioConfig, a scenario name or None, got int 5"),
    ({"config": "x"}, TypeError, r"config must be an EnvConfig \(or None\), got str 'x'"),
    ({"residual_limit": (1, 2, 3)}, ValueError, r"residual_limit must be a positive number or two of them"),
    ({"heading_offsets": ()}, ValueError, r"heading_offsets must be a non-empty sequence"),
    ({"leader": lambda t: None}, ValueError, r"leader callable .* must return 5 or 6 values .* got NoneType None"),
    ({"leader": lambda t: (t, t, t, t, np.zeros(7))}, ValueError, r"omega has shape \(7,\), which does not fit"),
    ({"v_scale": math.inf}, ValueError, r"v_scale must be a finite number > 0, got inf"),
    ({"obs_k_d": math.inf}, ValueError, r"obs_k_d must be a finite number > 0, got inf"),
    ({"episode_seconds": 1e5}, ValueError, r"100,000,000 samples, more than the 2,097,152"),
    ({"d_des": "4"}, ValueError, r"d_des must be real numbers, got '4'"),
    ({"reward": {"eror": 1.0}}, ValueError, r"unknown reward term\(s\) \['eror'\]"),
])
def test_bad_configuration_names_the_field(kwargs, error, match):
    kwargs.setdefault("base_controller", "computed_torque")
    with pytest.raises(error, match=match):
        parallel_env(**kwargs).reset(seed=0)


def test_bad_calls_name_the_cause():
    with pytest.raises(ValueError, match=r"num_envs must be an integer, got True \(bool\)"):
        FormationVectorEnv(True)
    env = parallel_env(base_controller="computed_torque")
    with pytest.raises(RuntimeError, match=r"render\(\) called before reset\(\)"):
        env.render()
    env.reset(seed=0)
    for bad in (["1.0", "2"], np.array([1 + 1j, 0]), "ab", [None, 1.0]):
        with pytest.raises(ValueError, match=r"each action must be a sequence of 2 numbers; follower_1"):
            env.step({a: bad for a in env.agents})
    vec = FormationVectorEnv(2, base_controller="computed_torque")
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="actions must be real numbers"):
        vec.step(np.full((2, 4, 2), "0.5"))
    with pytest.raises(ValueError, match="action must be real numbers"):
        CentralizedFormationEnv(base_controller="computed_torque").step(np.full(8, 1j))


def test_the_training_config_shares_the_episode_limit():
    from training.config import ConfigError, TrainConfig, from_dict

    with pytest.raises(ConfigError, match=r"env: episode_seconds=100000\.0 at dt=0\.001 is 100,000,000 samples"):
        from_dict(TrainConfig, {"env": {"episode_seconds": 1e5}})


# ---------------------------------------------------------------------------
# Property-based: valid inputs run, invalid ones raise ValueError/TypeError naming the field
# ---------------------------------------------------------------------------

FIELDS = {  # field -> a strategy of valid values (d_des comes with spacing = d_des: a feasible start)
    "d_des": st.floats(3.2, 4.8),
    "phi_des": st.floats(-0.2, 0.2),
    "position_noise": st.floats(0.0, 0.05),
    "param_spread": st.floats(0.0, 0.5),
    "disturbance_amplitude": st.floats(0.0, 20.0),
    "decimation": st.integers(1, 50),
    "residual_limit": st.floats(0.1, 200.0),
    "tau_scale": st.floats(0.1, 100.0),
    "episode_seconds": st.floats(0.05, 1.0),
}
JUNK = st.one_of(st.text(max_size=3), st.booleans(), st.none(), st.complex_numbers(allow_nan=False),
                 st.just(math.nan), st.just(-math.inf), st.lists(st.integers(), min_size=3, max_size=3))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.fixed_dictionaries({}, optional=FIELDS))
def test_valid_configurations_run(kwargs):
    if "d_des" in kwargs:
        kwargs["spacing"] = (kwargs["d_des"],)
    env = parallel_env(base_controller="computed_torque", **kwargs)
    env.reset(seed=0)
    obs, rew, *_ = env.step({a: np.zeros(2) for a in env.agents})
    assert all(np.isfinite(r) for r in rew.values())
    assert all(env.observation_space(a).contains(o) for a, o in obs.items())


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(sorted(FIELDS)), JUNK)
def test_invalid_values_raise_an_error_naming_the_field(name, value):
    try:
        parallel_env(base_controller="computed_torque", **{name: value})
    except (ValueError, TypeError) as e:
        assert name in str(e), f"{name}={value!r}: {e}"
    else:  # a junk value that is valid after all, e.g. residual_limit=[1, 2, 3] is not; None may be a default
        assert value is None and name not in ScenarioConfig.field_names() | {"decimation", "residual_limit"}, \
            f"{name}={value!r} was accepted"


@settings(max_examples=60, deadline=None)
@given(st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**6, 10**6), JUNK),
                min_size=0, max_size=4))
def test_actions_are_two_finite_real_numbers_or_rejected(action):
    env = parallel_env(base_controller="computed_torque", episode_seconds=0.2)
    env.reset(seed=0)
    t0 = env.time
    arr = np.asarray(action, dtype=object)
    # bools are numbers, as for Gymnasium's Box (numpy casts them to float); strings and complex are not
    valid = len(action) == 2 and all(isinstance(x, (int, float)) and math.isfinite(x) for x in action)
    acts = {a: action for a in env.agents}
    if valid:
        obs, *_ = env.step(acts)
        assert all(env.observation_space(a).contains(o) for a, o in obs.items())
    else:
        with pytest.raises(ValueError, match=r"action"):
            env.step(acts)
        assert env.time == t0, arr


def test_a_short_random_sweep_finds_nothing():
    from benchmarks.robustness_sweep import sweep

    result = sweep(30_000, seed=11, teams=16)
    assert result["n_failures"] == 0, result["failures"]
    assert result["worlds"] >= 3 and result["team_steps"] >= 30_000
