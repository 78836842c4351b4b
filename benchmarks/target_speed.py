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

from .compare import MEASUREMENTS, ROOT, checked_measurements, interleaved, report, run_measurement


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=9, help="interleaved rounds (medians over them)")
    ap.add_argument("--only", default=",".join(MEASUREMENTS), help=f"subset of {list(MEASUREMENTS)}")
    ap.add_argument("--out", default=None, help="also write the figures to this JSON file (and its .md)")
    args = ap.parse_args(argv)
    whats = checked_measurements(ap, args)
    sys.path.insert(0, str(ROOT))
    from nmr_env.prebuilt import ARCHIVE, TARGET_CPU

    if not ARCHIVE.is_file():
        ap.error(f"no prebuilt kernels at {ARCHIVE}: run python -m nmr_env prebuild first")
    with tempfile.TemporaryDirectory(prefix="nmr_target_") as tmp:
        # base: compiled for this host; head: the prebuilt kernels
        caches = {"base": {"NUMBA_CACHE_DIR": f"{tmp}/host", "NMR_ENV_PREBUILT": "0"},
                  "head": {"NUMBA_CACHE_DIR": f"{tmp}/prebuilt", "NMR_ENV_PREBUILT": "1"}}
        values = interleaved(lambda name, what: run_measurement(ROOT, what, caches[name]), whats, args.rounds)
    return report("kernels compiled for this host (NMR_ENV_PREBUILT=0)",
                  f"the prebuilt kernels ({TARGET_CPU}, nmr_env/prebuilt.zip)", args.rounds, values, args.out)


if __name__ == "__main__":
    main()
