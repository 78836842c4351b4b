"""Accuracy of :mod:`nmr_env.detmath` against mpmath, in ulp, over 10^6 points a function.

    python -m benchmarks.ulp_table [--points N] [--out docs/benchmarks]

The points of each function span the range the engine reaches and the function's extremes:
``exp`` over its whole finite range and near 0; ``log`` log-uniformly over the normal doubles, near
1 and through the subnormals; ``sin``/``cos`` near 0, over headings of long episodes (+-1e4 rad),
over the whole supported range (+-MAX_TRIG_ARG) and at the multiples of pi/2 where the argument
reduction cancels most; ``atan2`` on random directions with magnitudes from 1e-280 to 1e280 and
ratios up to 1e20 either way, and on the axes; ``tanh`` around the switch of its two formulas
(0.625) and where it saturates; ``expm1`` inside and outside the primary range. Special values
(0, -0, +-inf, NaN, subnormals, the overflow and underflow edges) are checked for their exact
IEEE result and counted apart. The reference is mpmath at 120 bits, rounded to the nearest double; an error is
``|got - exact| / ulp(exact)``. Writes ``ulp.json`` and ``ulp.md``; the points are seeded, so
the files are the same bytes on every run.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import mpmath
import numpy as np
from numba import njit

from nmr_env import detmath

mpmath.mp.prec = 120


@njit(error_model="numpy")
def _expm1(x):
    out = np.empty_like(x)
    for i in range(x.size):
        out[i] = detmath.expm1(x[i])
    return out


def _points(name: str, n: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    q = n // 4
    if name == "exp":
        return (np.concatenate([rng.uniform(-745.1, 709.78, n - 2 * q), rng.uniform(-1, 1, q),
                                rng.uniform(-1e-6, 1e-6, q)]),)
    if name == "log":
        return (np.concatenate([np.exp(rng.uniform(-708, 709, n - 2 * q)), rng.uniform(0.5, 2.0, q),
                                rng.uniform(5e-324, 2.2e-308, q)]),)
    if name in ("sin", "cos"):
        k = rng.integers(1, 2**19, q)
        edge = k * (math.pi / 2) + rng.uniform(-1e-9, 1e-9, q)
        return (np.concatenate([rng.uniform(-4, 4, q), rng.uniform(-1e4, 1e4, q),
                                rng.uniform(-detmath.MAX_TRIG_ARG, detmath.MAX_TRIG_ARG, n - 3 * q), edge]),)
    if name == "atan2":
        ang = rng.uniform(-math.pi, math.pi, n)
        mag = 10.0 ** rng.uniform(-280, 280, n)
        ratio = 10.0 ** rng.uniform(-20, 20, n)
        return mag * np.sin(ang) * ratio, mag * np.cos(ang)
    if name == "tanh":
        return (np.concatenate([rng.uniform(-25, 25, n - 2 * q), rng.uniform(0.55, 0.7, q),
                                rng.uniform(-1e-4, 1e-4, q)]),)
    if name == "expm1, abs(x) <= ln2/2":
        return (np.concatenate([rng.uniform(-0.3465, 0.3465, n - q), rng.uniform(-1e-8, 1e-8, q)]),)
    if name == "expm1, ln2/2 < abs(x) <= 3":
        x = rng.uniform(0.3466, 3.0, n)
        return (np.where(rng.random(n) < 0.5, -x, x),)
    raise KeyError(name)


FUNCTIONS = {
    "exp": (detmath.exp_array, mpmath.exp),
    "log": (detmath.log_array, mpmath.log),
    "sin": (detmath.sin_array, mpmath.sin),
    "cos": (detmath.cos_array, mpmath.cos),
    "atan2": (detmath.atan2_array, mpmath.atan2),
    "tanh": (detmath.tanh_array, mpmath.tanh),
    "expm1, abs(x) <= ln2/2": (_expm1, mpmath.expm1),
    "expm1, ln2/2 < abs(x) <= 3": (_expm1, mpmath.expm1),
}

INF, NAN = math.inf, math.nan
SPECIAL = {
    "exp": [(0.0, 1.0), (-0.0, 1.0), (INF, INF), (-INF, 0.0), (NAN, NAN), (709.79, INF), (-745.14, 0.0),
            (-745.13, 5e-324), (5e-324, 1.0)],
    "log": [(1.0, 0.0), (0.0, -INF), (-0.0, -INF), (-1.0, NAN), (INF, INF), (-INF, NAN), (NAN, NAN),
            (5e-324, -744.4400719213812)],
    "sin": [(0.0, 0.0), (-0.0, -0.0), (INF, NAN), (-INF, NAN), (NAN, NAN), (5e-324, 5e-324)],
    "cos": [(0.0, 1.0), (-0.0, 1.0), (INF, NAN), (NAN, NAN), (5e-324, 1.0)],
    "tanh": [(0.0, 0.0), (-0.0, -0.0), (INF, 1.0), (-INF, -1.0), (NAN, NAN), (40.0, 1.0), (5e-324, 5e-324)],
}
SPECIAL_ATAN2 = [((0.0, 1.0), 0.0), ((-0.0, 1.0), -0.0), ((0.0, -1.0), math.pi), ((-0.0, -1.0), -math.pi),
                 ((0.0, -0.0), math.pi), ((-0.0, -0.0), -math.pi), ((1.0, 0.0), math.pi / 2),
                 ((-1.0, 0.0), -math.pi / 2), ((INF, INF), math.pi / 4), ((-INF, -INF), -3 * math.pi / 4),
                 ((1.0, INF), 0.0), ((1.0, -INF), math.pi), ((INF, 3.0), math.pi / 2), ((NAN, 1.0), NAN),
                 ((1.0, NAN), NAN)]


def _same(got: float, want: float) -> bool:
    if math.isnan(want):
        return math.isnan(got)
    return got == want and math.copysign(1.0, got) == math.copysign(1.0, want)


def _errors(got: np.ndarray, args: tuple[np.ndarray, ...], ref) -> np.ndarray:
    out = np.empty(got.size)
    for i in range(got.size):
        exact = ref(*(mpmath.mpf(float(a[i])) for a in args))
        r = float(exact)
        if r == 0.0 or math.isinf(r):
            out[i] = 0.0 if got[i] == r else math.inf
            continue
        out[i] = float(abs(mpmath.mpf(float(got[i])) - exact) / math.ulp(r))
    return out


def measure(n: int, seed: int = 20261219, progress=print) -> dict:
    rng = np.random.default_rng(seed)
    rows = []
    for name, (fn, ref) in FUNCTIONS.items():
        args = _points(name, n, rng)
        got = np.asarray(fn(*args)) if name == "atan2" else np.asarray(fn(args[0]))
        err = _errors(got, args, ref)
        lo = min(float(np.min(a)) for a in args)
        hi = max(float(np.max(a)) for a in args)
        specials = SPECIAL_ATAN2 if name == "atan2" else SPECIAL.get(name, [])
        if name == "atan2":
            bad = [s for s in specials if not _same(detmath.atan2_array(*s[0]), s[1])]
        else:
            bad = [s for s in specials if not _same(float(np.asarray(fn(np.array([s[0]])))[0]), s[1])]
        rows.append({"function": name, "points": int(got.size), "min_arg": lo, "max_arg": hi,
                     "max_ulp": round(float(np.max(err)), 3), "mean_ulp": round(float(np.mean(err)), 4),
                     "share_exact": round(float(np.mean(err <= 0.5)), 4),
                     "special_values": len(specials), "special_values_wrong": [repr(s) for s in bad]})
        progress(f"  {name}: max {rows[-1]['max_ulp']} ulp over {got.size} points")
    return {"reference": "mpmath 120 bits", "seed": seed, "rows": rows}


def render(result: dict) -> str:
    lines = ["# Accuracy of nmr_env.detmath", "",
             "Generated by `python -m benchmarks.ulp_table --out docs/benchmarks` (do not edit by hand). "
             f"Reference: {result['reference']}; an error is |got - exact| / ulp(exact); "
             "\"correctly rounded\" counts the errors of at most 0.5 ulp.", "",
             "| function | points | argument range | max ulp | mean ulp | correctly rounded | special values |",
             "|---|---|---|---|---|---|---|"]
    for r in result["rows"]:
        special = f"{r['special_values'] - len(r['special_values_wrong'])}/{r['special_values']} exact"
        lines.append(f"| `{r['function']}` | {r['points']:,} | [{r['min_arg']:.4g}, {r['max_arg']:.4g}] | "
                     f"{r['max_ulp']:.3f} | {r['mean_ulp']:.4f} | {100 * r['share_exact']:.2f}% | {special} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.ulp_table", description=__doc__.split("\n\n")[0])
    parser.add_argument("--points", type=int, default=1_000_000, help="points a function (default 10^6)")
    parser.add_argument("--out", type=Path, default=None, help="write ulp.json and ulp.md into this folder")
    args = parser.parse_args(argv)
    if args.points < 100:
        parser.error(f"--points must be at least 100, got {args.points}")
    result = measure(args.points, progress=lambda s: print(s, file=sys.stderr, flush=True))
    table = render(result)
    print(table)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "ulp.json").write_text(json.dumps(result, indent=1) + "\n")
        (args.out / "ulp.md").write_text(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
