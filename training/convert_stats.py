"""Convert pickled ``VecNormalize`` statistics (``*.pkl``) to the data-only ``.npz`` format.

``python -m training.convert_stats DIR [DIR ...]``

This is the only place in the project that unpickles a file, and unpickling runs whatever code
the file names: convert only statistics you trust (ones you trained, or from a source you
trust). Each ``vecnormalize.pkl`` and checkpoint ``*_vecnormalize_<N>_steps.pkl`` under DIR (or
DIR itself, when it is such a file) is unpickled, written as the ``.npz`` beside it
(:class:`training.runs.NormStats`), read back and compared, and then removed.
"""

from __future__ import annotations

import argparse
import pickle
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .runs import NormStats

__all__ = ["convert", "pickled_stats_under"]

_STATS_PICKLE = re.compile(r"vecnormalize\.pkl|.*_vecnormalize_\d+_steps\.pkl")


def pickled_stats_under(path: Path) -> list[Path]:
    """The pickled statistics files at or under ``path``."""
    if path.is_file():
        return [path] if _STATS_PICKLE.fullmatch(path.name) else []
    return sorted(p for p in path.rglob("*.pkl") if _STATS_PICKLE.fullmatch(p.name))


def convert(pkl: Path) -> Path:
    """Unpickle ``pkl`` (runs its code: trusted files only), write the ``.npz``, check it, remove ``pkl``."""
    with open(pkl, "rb") as f:
        vecnorm = pickle.load(f)  # the one deliberate unpickling of the project (see the module docstring)
    stats = NormStats.of(vecnorm)
    out = pkl.with_suffix(".npz")
    stats.save(out)
    back = NormStats.load(out)
    probe = np.random.default_rng(0).normal(scale=3.0, size=(64, back.obs_mean.size)).astype(np.float32)
    vecnorm.training = False
    if not np.array_equal(back.vecnormalize().normalize_obs(probe), vecnorm.normalize_obs(probe)):
        out.unlink()
        raise RuntimeError(f"{pkl}: the converted statistics normalise differently; kept the pickle")
    pkl.unlink()
    return out


def main(argv: Sequence[str] | None = None) -> list[Path]:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("paths", nargs="+", type=Path, help="run, model or checkpoint directories (or .pkl files)")
    a = p.parse_args(argv)
    missing = [str(d) for d in a.paths if not d.exists()]
    if missing:
        p.error(f"no such file or directory: {', '.join(missing)}")
    done = []
    for d in a.paths:
        files = pickled_stats_under(d)
        if not files:
            print(f"{d}: no pickled statistics (vecnormalize.pkl, *_vecnormalize_<N>_steps.pkl)")
        for pkl in files:
            print(f"unpickling {pkl} (this runs any code inside it: convert only files you trust)", flush=True)
            done.append(convert(pkl))
            print(f"  -> {done[-1]}")
    return done


if __name__ == "__main__":
    main()
