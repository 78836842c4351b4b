"""``NUMBA_DISABLE_JIT=1`` runs the same code as plain Python (for debugging) with the same results."""

import json
import os
import subprocess
import sys

SCRIPT = """
import json
from nmr_env import ScenarioConfig, simulate
from baselines import make_baseline
controller, trigger = make_baseline("paper")
scenario = ScenarioConfig(episode_seconds=0.3, param_spread=0.2, disturbance_amplitude=2.0)
r = simulate(scenario, controller, trigger, seed=4)
print(json.dumps({"status": r.status, "n": r.n_samples, "team": r.team, "x": r.log["x"][-1].tolist()}))
"""


def _run(disable: bool) -> dict:
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1" if disable else "0"}
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=300,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_disabled_jit_gives_the_compiled_results():
    compiled, python = _run(False), _run(True)
    assert compiled["status"] == python["status"] == 0 and compiled["n"] == python["n"] == 300
    assert python["team"]["n_v"] == compiled["team"]["n_v"]
    for key in ("rms_zd", "rms_zphi", "energy"):
        assert abs(python["team"][key] - compiled["team"][key]) <= 1e-9 * max(1.0, abs(compiled["team"][key]))
    assert max(abs(a - b) for a, b in zip(python["x"], compiled["x"], strict=True)) < 1e-9
