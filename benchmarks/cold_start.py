"""Time to the first env step in a new process, with an empty code cache and with a warm one.

    python -m benchmarks.cold_start [--out docs/benchmarks/cold_start.json]

Each measurement is a fresh interpreter (``NUMBA_CACHE_DIR`` set to a new temporary directory for
the cold runs, the same directory again for the warm ones): the import of ``nmr_env``, the
construction of the env and its first ``reset`` + ``step``, for the single PettingZoo env with the
paper expert and for the vector env of 64 teams on numba's threads. ``warm after warmup`` is a
process started after ``python -m nmr_env warmup`` (what ``make setup`` runs) filled the cache.
Writes the figures as JSON and markdown beside it.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_FIRST_STEP = r'''
import json, sys, time
t0 = time.perf_counter()
import numpy as np
import nmr_env
t1 = time.perf_counter()
if sys.argv[1] == "single":
    from nmr_env.formation_v0 import parallel_env
    env = parallel_env(base_controller="paper")
    t2 = time.perf_counter()
    env.reset(seed=0)
    env.step({a: np.zeros(2, np.float32) for a in env.agents})
else:
    from nmr_env.vector_env import FormationVectorEnv
    env = FormationVectorEnv(64, base_controller="paper", parallel=True)
    t2 = time.perf_counter()
    env.reset(seed=0)
    env.step(np.zeros((64, 4, 2), np.float32))
t3 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "construct_s": t2 - t1, "first_step_s": t3 - t2, "total_s": t3 - t0}))
'''


def _measure(what: str, cache: Path) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    out = subprocess.run([sys.executable, "-c", _FIRST_STEP, what], cwd=ROOT, env=env, capture_output=True,
                         text=True, check=True)
    return {k: round(v, 2) for k, v in json.loads(out.stdout.strip().splitlines()[-1]).items()}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=None, help="JSON file (markdown beside it)")
    args = ap.parse_args(argv)
    result = {}
    for what in ("single", "vector"):
        with tempfile.TemporaryDirectory() as tmp:
            result[f"{what}_cold"] = _measure(what, Path(tmp))
            result[f"{what}_warm"] = _measure(what, Path(tmp))
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "NUMBA_CACHE_DIR": tmp}
        subprocess.run([sys.executable, "-m", "nmr_env", "warmup"], cwd=ROOT, env=env, check=True,
                       capture_output=True)
        for what in ("single", "vector"):
            result[f"{what}_warm_after_warmup"] = _measure(what, Path(tmp))
    lines = ["| process | import [s] | construct [s] | first reset + step [s] | total [s] |", "|---|---|---|---|---|"]
    for key, m in result.items():
        lines.append(f"| {key.replace('_', ' ')} | {m['import_s']} | {m['construct_s']} | {m['first_step_s']} | "
                     f"{m['total_s']} |")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1))
        Path(args.out).with_suffix(".md").write_text(text)
    return result


if __name__ == "__main__":
    main()
