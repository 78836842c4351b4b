"""Speed of the kernels compiled for this host against the prebuilt ones, side by side.

    python -m benchmarks.target_speed [--rounds 9] [--only single_env,...] [--out FILE.json]

One tree, two numba caches in fresh temporary directories: ``host`` compiled here for this CPU
(``NMR_ENV_PREBUILT=0``), ``prebuilt`` filled from ``nmr_env/prebuilt.zip`` (compiled for
``x86-64-v3``, :mod:`nmr_env.prebuilt`). The measurements and their interleaving are those of
:mod:`benchmarks.compare` (base = host, head = prebuilt); both caches are warmed before the first
round. The results are the same bits either way (``tests/test_determinism.py``); this is what the
generic tuning costs or saves.
"""

from __future__ import annotations

import argparse
import sys
import tempfile

from .compare import MEASUREMENTS, ROOT, _run, report


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=9, help="interleaved rounds (medians over them)")
    ap.add_argument("--only", default=",".join(MEASUREMENTS), help=f"subset of {list(MEASUREMENTS)}")
    ap.add_argument("--out", default=None, help="also write the figures to this JSON file (and its .md)")
    args = ap.parse_args(argv)
    if args.rounds < 1:
        ap.error(f"--rounds must be >= 1, got {args.rounds}")
    whats = [w for w in args.only.split(",") if w]
    unknown = [w for w in whats if w not in MEASUREMENTS]
    if unknown:
        ap.error(f"unknown measurement(s) {unknown}; known: {list(MEASUREMENTS)}")
    sys.path.insert(0, str(ROOT))
    from nmr_env.prebuilt import ARCHIVE, TARGET_CPU

    if not ARCHIVE.is_file():
        ap.error(f"no prebuilt kernels at {ARCHIVE}: run python -m nmr_env prebuild first")
    with tempfile.TemporaryDirectory(prefix="nmr_target_") as tmp:
        # base: compiled for this host; head: the prebuilt kernels
        caches = {"base": {"NUMBA_CACHE_DIR": f"{tmp}/host", "NMR_ENV_PREBUILT": "0"},
                  "head": {"NUMBA_CACHE_DIR": f"{tmp}/prebuilt", "NMR_ENV_PREBUILT": "1"}}
        for name, env in caches.items():
            for what in whats:
                _run(ROOT, what, env)
            print(f"warmed up {name}", flush=True)
        values = {w: {"base": [], "head": []} for w in whats}
        for k in range(args.rounds):
            order = ("base", "head") if k % 2 == 0 else ("head", "base")
            for what in whats:
                for name in order:
                    values[what][name].append(_run(ROOT, what, caches[name]))
            print(f"round {k + 1}/{args.rounds}: " + ", ".join(
                f"{w} {values[w]['base'][-1]:,.1f} -> {values[w]['head'][-1]:,.1f}" for w in whats), flush=True)
    return report("kernels compiled for this host (NMR_ENV_PREBUILT=0)",
                  f"the prebuilt kernels ({TARGET_CPU}, nmr_env/prebuilt.zip)", args.rounds, values, args.out)


if __name__ == "__main__":
    main()
