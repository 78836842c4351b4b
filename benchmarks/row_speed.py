"""Time per element of the engine's row functions: nmr_env.detmath against glibc's libmvec.

    python -m benchmarks.row_speed [--out docs/benchmarks/row_speed.json]

Each function runs over a row of 4096 lanes (the batched env's B = 1024 teams of 4) in a compiled
loop, 200 times per sample, best of 7 samples: ``detmath`` is the loop the engine compiles
(:mod:`nmr_env.vecmath`'s ``map_*``, the function inlined and vectorised by LLVM); ``libmvec`` is
glibc's AVX2 vector variant (``_ZGVdN4v_*``) called on 4 lanes at a time, what the engine called
until issue 17 (skipped where there is no libmvec or no AVX2). Arguments are uniform in [-3, 3]
(log: [0.1, 5]); atan2 is ``atan2(x, 1 + |x|)``.
"""

from __future__ import annotations

import argparse
import ctypes.util
import json
import platform
import time
from pathlib import Path

import numpy as np
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from nmr_env import vecmath

N, REPS, SAMPLES = 4096, 200, 7


def _libmvec() -> bool:
    if platform.system() != "Linux" or platform.machine() not in ("x86_64", "AMD64"):
        return False
    import llvmlite.binding as llvm

    llvm.initialize_native_target()
    if "+avx2" not in llvm.get_host_cpu_features().flatten().split(","):
        return False
    try:
        llvm.load_library_permanently(ctypes.util.find_library("mvec") or "libmvec.so.1")
    except RuntimeError:
        return False
    return True


_T4 = types.UniTuple(types.float64, 4)


def _vector(name: str, nargs: int):
    """``_ZGVdN4<v..>_name`` on 4-tuples (one or two arguments)."""

    def codegen(context, builder, signature, args):
        from llvmlite import ir

        vt = ir.VectorType(ir.DoubleType(), 4)
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(vt, [vt] * nargs),
                                            f"_ZGVdN4{'v' * nargs}_{name}")
        vecs = []
        for a in args:
            v = ir.Constant(vt, None)
            for k in range(4):
                v = builder.insert_element(v, builder.extract_value(a, k), ir.Constant(ir.IntType(32), k))
            vecs.append(v)
        res = builder.call(fn, vecs)
        out = [builder.extract_element(res, ir.Constant(ir.IntType(32), k)) for k in range(4)]
        return context.make_tuple(builder, signature.return_type, out)

    if nargs == 1:
        @intrinsic
        def f(typingctx, t):
            return _T4(_T4), codegen
    else:
        @intrinsic
        def f(typingctx, a, b):
            return _T4(_T4, _T4), codegen
    return f


def _detmath_loops():
    def unary(row):  # the engine's row function, in place over a copy of the row
        @njit(error_model="numpy")
        def loop(a, o, reps):
            for _ in range(reps):
                o[:a.size] = a
                row(o, 0, 0, a.size)
        return loop

    @njit(error_model="numpy")
    def sincos(a, o, reps):
        for _ in range(reps):
            o[:a.size] = a
            vecmath.map_sincos(o, 0, a.size, 2 * a.size, a.size)

    @njit(error_model="numpy")
    def atan2(a, o, reps):
        n = a.size
        for _ in range(reps):
            for k in range(n):
                o[k] = a[k]
                o[n + k] = 1.0 + abs(a[k])
            vecmath.map_atan2(o, 0, n, 2 * n, n)

    return {"exp": unary(vecmath.map_exp), "tanh": unary(vecmath.map_tanh), "log": unary(vecmath.map_log),
            "sin": unary(vecmath.map_sin), "sincos": sincos, "atan2": atan2}


def _libmvec_loops():
    f = {name: _vector(name, 1) for name in ("exp", "tanh", "log", "sin", "cos")}
    f["atan2"] = _vector("atan2", 2)

    def unary(fn):
        @njit(error_model="numpy")
        def loop(a, o, reps):
            for _ in range(reps):
                o[:a.size] = a  # the same copy as the detmath loops (which work in place)
                for i in range(0, a.size, 4):
                    r = fn((o[i], o[i + 1], o[i + 2], o[i + 3]))
                    o[i], o[i + 1], o[i + 2], o[i + 3] = r
        return loop

    ex, ln, th, sn, cs, at = f["exp"], f["log"], f["tanh"], f["sin"], f["cos"], f["atan2"]

    @njit(error_model="numpy")
    def sincos(a, o, reps):
        for _ in range(reps):
            o[:a.size] = a
            for i in range(0, a.size, 4):
                t = (o[i], o[i + 1], o[i + 2], o[i + 3])
                s, c = sn(t), cs(t)
                o[i], o[i + 1], o[i + 2], o[i + 3] = s
                o[a.size + i], o[a.size + i + 1], o[a.size + i + 2], o[a.size + i + 3] = c

    @njit(error_model="numpy")
    def atan2(a, o, reps):
        n = a.size
        for _ in range(reps):
            for k in range(n):  # the same fill as the detmath loop
                o[k] = a[k]
                o[n + k] = 1.0 + abs(a[k])
            for i in range(0, n, 4):
                y = (o[i], o[i + 1], o[i + 2], o[i + 3])
                x = (o[n + i], o[n + i + 1], o[n + i + 2], o[n + i + 3])
                o[2 * n + i], o[2 * n + i + 1], o[2 * n + i + 2], o[2 * n + i + 3] = at(y, x)

    return {"exp": unary(ex), "tanh": unary(th), "log": unary(ln), "sin": unary(sn), "sincos": sincos,
            "atan2": atan2}


def _time(loop, a) -> float:
    o = np.empty(3 * a.size)
    loop(a, o, 1)
    best = np.inf
    for _ in range(SAMPLES):
        t0 = time.perf_counter()
        loop(a, o, REPS)
        best = min(best, time.perf_counter() - t0)
    return best / REPS / a.size * 1e9


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, default=None, help="JSON file (markdown beside it)")
    args = p.parse_args(argv)
    rng = np.random.default_rng(0)
    x = rng.uniform(-3.0, 3.0, N)
    args_of = {"log": rng.uniform(0.1, 5.0, N)}
    mine = _detmath_loops()
    theirs = _libmvec_loops() if _libmvec() else {}
    rows = []
    for name, loop in mine.items():
        a = args_of.get(name, x)
        row = {"function": name, "detmath_ns": _time(loop, a)}
        if name in theirs:
            row["libmvec_ns"] = _time(theirs[name], a)
        rows.append(row)
    doc = {"lanes": N, "reps": REPS, "samples": SAMPLES, "rows": rows, "libmvec": bool(theirs),
           "detmath_backend": vecmath.BACKEND}
    lines = ["| function | detmath [ns/element] | libmvec AVX2 [ns/element] | ratio |", "|---|---|---|---|"]
    for r in rows:
        mine_ns, lib = r["detmath_ns"], r.get("libmvec_ns")
        theirs_text = "n/a" if lib is None else f"{lib:.2f}"
        ratio = "n/a" if lib is None else f"{mine_ns / lib:.2f}"
        lines.append(f"| {r['function']} | {mine_ns:.2f} | {theirs_text} | {ratio} |")
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if args.out is not None:
        args.out.write_text(json.dumps(doc, indent=2) + "\n")
        args.out.with_suffix(".md").write_text(
            "# Row functions: nmr_env.detmath against libmvec\n\nGenerated by `python -m benchmarks.row_speed "
            f"--out {args.out}`; a row of {N} lanes, best of {SAMPLES} samples of {REPS} passes.\n\n" + text)
    return doc


if __name__ == "__main__":
    main()
