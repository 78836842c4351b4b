"""Four-lane transcendental functions for the compiled hot loop.

The engine and the paper controller make about thirty calls to ``exp``, ``tanh``, ``atan2``,
``sin``, ``cos`` and ``log`` per robot physics step; one by one through the C library they were
half of the run time. Most of them come in independent groups (the three exponentials of each
fuzzy channel, the four ``tanh`` of the event-triggered law, the headings of a team's
followers), so they are evaluated four at a time.

Each function takes and returns 4-tuples of float64, e.g. ``exp4((a, b, c, d))``, usable inside
``@njit`` code only. Where glibc's vector math library ``libmvec`` and AVX2 are available (any
current x86-64 Linux), a call is one ``_ZGVdN4v_*`` vector call (accurate to 4 ulp, as
documented by glibc); elsewhere it is four calls of the scalar C function. The choice is made
once, from the host CPU, and numba's on-disk cache is keyed by the host CPU too.

With ``NUMBA_DISABLE_JIT=1`` these are plain Python over :mod:`math` (debugging; results then
agree with the compiled ones to a few ulp, not bit for bit).
"""

from __future__ import annotations

import ctypes.util
import math
import platform

from numba import config, types
from numba.core import cgutils
from numba.extending import intrinsic

__all__ = ["BACKEND", "atan2_4", "cos4", "exp4", "log4", "sin4", "tanh4"]


def _load_libmvec() -> bool:
    if platform.system() != "Linux" or platform.machine() not in ("x86_64", "AMD64"):
        return False
    try:
        import llvmlite.binding as llvm

        llvm.initialize_native_target()
        if "+avx2" not in llvm.get_host_cpu_features().flatten().split(","):
            return False
        name = ctypes.util.find_library("mvec") or "libmvec.so.1"
        llvm.load_library_permanently(name)
    except (OSError, RuntimeError):
        return False
    return True


_LIBMVEC = False if config.DISABLE_JIT else _load_libmvec()
BACKEND = "libmvec-avx2" if _LIBMVEC else "scalar-libm"
"""Which implementation the compiled code uses: ``"libmvec-avx2"`` or ``"scalar-libm"``."""

_T4 = types.UniTuple(types.float64, 4)


def _codegen(scalar: str, nargs: int):
    """LLVM for one 4-lane call of ``scalar`` (a C math function of ``nargs`` doubles)."""
    from llvmlite import ir

    def codegen(context, builder, signature, args):
        lanes = [[builder.extract_value(a, k) for k in range(4)] for a in args]
        if _LIBMVEC:
            vt = ir.VectorType(ir.DoubleType(), 4)
            fn = cgutils.get_or_insert_function(
                builder.module, ir.FunctionType(vt, [vt] * nargs), f"_ZGVdN4{'v' * nargs}_{scalar}"
            )
            vecs = []
            for lane in lanes:
                v = ir.Constant(vt, None)
                for k, x in enumerate(lane):
                    v = builder.insert_element(v, x, ir.Constant(ir.IntType(32), k))
                vecs.append(v)
            res = builder.call(fn, vecs)
            out = [builder.extract_element(res, ir.Constant(ir.IntType(32), k)) for k in range(4)]
        else:
            dt = ir.DoubleType()
            fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(dt, [dt] * nargs), scalar)
            out = [builder.call(fn, [lane[k] for lane in lanes]) for k in range(4)]
        return context.make_tuple(builder, signature.return_type, out)

    return codegen


def _unary(scalar: str, py):
    if config.DISABLE_JIT:
        return lambda t: tuple(py(x) for x in t)

    @intrinsic
    def fn(typingctx, t):
        return _T4(_T4), _codegen(scalar, 1)

    return fn


def _py_log(x: float) -> float:
    if x > 0.0:
        return math.log(x)
    return -math.inf if x == 0.0 else math.nan


exp4 = _unary("exp", math.exp)
tanh4 = _unary("tanh", math.tanh)
log4 = _unary("log", _py_log)
sin4 = _unary("sin", math.sin)
cos4 = _unary("cos", math.cos)

if config.DISABLE_JIT:
    def atan2_4(y, x):
        """Lane-wise ``atan2(y, x)``."""
        return tuple(math.atan2(a, b) for a, b in zip(y, x, strict=True))
else:
    @intrinsic
    def atan2_4(typingctx, y, x):
        """Lane-wise ``atan2(y, x)``."""
        return _T4(_T4, _T4), _codegen("atan2", 2)
