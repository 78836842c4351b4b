"""Time to the first env step in a new process: without a cache, with the prebuilt kernels, warm.

    python -m benchmarks.cold_start [--repeat 3] [--out docs/benchmarks/cold_start.json]

Each measurement is a fresh interpreter: the import of ``nmr_env``, the construction of the env and
its first ``reset`` + ``step``, for the single PettingZoo env with the paper expert and for the
vector env of 64 teams on numba's threads, and the number of functions numba compiled on the way
(:func:`nmr_env.jit.compiled`; loads from the cache are not compiles). Three kinds of process,
each ``--repeat`` times (figures: medians):

- ``empty cache``: ``NUMBA_CACHE_DIR`` a new temporary directory each time and the prebuilt
  kernels off (``NMR_ENV_PREBUILT=0``): everything compiles, as on a machine the archive does not
  fit (:mod:`nmr_env.prebuilt`);
- ``prebuilt``: a new temporary directory each time, which ``nmr_env`` fills from
  ``nmr_env/prebuilt.zip`` at import (a fresh install's first process);
- ``warm``: the directory of an earlier ``prebuilt`` run again (every later process).

Writes the figures as JSON and markdown beside it.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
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
from nmr_env import jit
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
print(json.dumps({"import_s": t1 - t0, "construct_s": t2 - t1, "first_step_s": t3 - t2, "total_s": t3 - t0,
                  "compiles": len(jit.compiled())}))
'''

KINDS = ("empty cache", "prebuilt", "warm")
FIELDS = ("import_s", "construct_s", "first_step_s", "total_s", "compiles")


def _measure(what: str, cache: Path, prebuilt: bool) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "NMR_ENV_PREBUILT": "1" if prebuilt else "0"}
    out = subprocess.run([sys.executable, "-c", _FIRST_STEP, what], cwd=ROOT, env=env, capture_output=True,
                         text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3, help="fresh processes per figure (medians over them)")
    ap.add_argument("--out", default=None, help="JSON file (markdown beside it)")
    args = ap.parse_args(argv)
    if args.repeat < 1:
        ap.error(f"--repeat must be >= 1, got {args.repeat}")
    sys.path.insert(0, str(ROOT))
    from nmr_env.prebuilt import ARCHIVE

    if not ARCHIVE.is_file():
        ap.error(f"no prebuilt kernels at {ARCHIVE}: run python -m nmr_env prebuild first")
    runs: dict[str, list[dict]] = {f"{what} {kind}": [] for what in ("single", "vector") for kind in KINDS}
    for k in range(args.repeat):
        for what in ("single", "vector"):
            with tempfile.TemporaryDirectory() as tmp:
                runs[f"{what} empty cache"].append(_measure(what, Path(tmp), prebuilt=False))
            with tempfile.TemporaryDirectory() as tmp:
                runs[f"{what} prebuilt"].append(_measure(what, Path(tmp), prebuilt=True))
                runs[f"{what} warm"].append(_measure(what, Path(tmp), prebuilt=True))
        done = ", ".join(f"{key} {r[-1]['total_s']:.2f} s" for key, r in runs.items())
        print(f"round {k + 1}/{args.repeat}: {done}", flush=True)
    result = {"repeat": args.repeat, "runs": runs,
              "medians": {key: {f: statistics.median(r[f] for r in rs) for f in FIELDS} for key, rs in runs.items()}}
    lines = [f"Medians of {args.repeat} fresh processes each (`python -m benchmarks.cold_start`).", "",
             "| process | import [s] | construct [s] | first reset + step [s] | total [s] | kernels compiled |",
             "|---|---|---|---|---|---|"]
    for key, m in result["medians"].items():
        lines.append(f"| {key} | {m['import_s']:.2f} | {m['construct_s']:.2f} | {m['first_step_s']:.2f} | "
                     f"{m['total_s']:.2f} | {m['compiles']:g} |")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1))
        Path(args.out).with_suffix(".md").write_text(text)
    return result


if __name__ == "__main__":
    main()
