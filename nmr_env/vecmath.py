"""Vectorised transcendental functions for the compiled hot loop.

The engine and the paper controller evaluate ``exp``, ``tanh``, ``atan2``, ``sin``, ``cos`` and
``log`` for every follower at every physics step; one by one through the C library they were
half of the run time. The engine keeps each quantity as a row of lanes (one per follower), so
:func:`map_unary` and :func:`map_atan2` evaluate whole rows, ``ROW_WIDTH`` lanes per call
straight from and to the row buffer. ``exp4`` and ``tanh4`` evaluate a 4-tuple, for scalar
callers with a few independent arguments at hand.

Where glibc's vector math library ``libmvec`` and AVX2 are available (any current x86-64
Linux), a call is one ``_ZGV*`` vector call (accurate to 4 ulp, as documented by glibc; 8 lanes
with AVX-512); elsewhere it is a loop of the scalar C function. The choice is made once, from
the host CPU, and numba's on-disk cache is keyed by the host CPU too.

With ``NUMBA_DISABLE_JIT=1`` these are plain Python over :mod:`math` (debugging; results then
agree with the compiled ones to a few ulp, not bit for bit).
"""

from __future__ import annotations

import ctypes.util
import math
import platform

from numba import config, njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from .jit import HOT_INLINE

__all__ = ["BACKEND", "COS", "EXP", "LOG", "ROW_WIDTH", "SIN", "TANH", "exp4", "map_atan2", "map_unary", "tanh4"]


def _libmvec_width() -> int:
    """Lanes of the widest libmvec variant this host runs: 8 (AVX-512), 4 (AVX2) or 0 (none)."""
    if platform.system() != "Linux" or platform.machine() not in ("x86_64", "AMD64"):
        return 0
    try:
        import llvmlite.binding as llvm

        llvm.initialize_native_target()
        features = llvm.get_host_cpu_features().flatten().split(",")
        if "+avx2" not in features:
            return 0
        name = ctypes.util.find_library("mvec") or "libmvec.so.1"
        llvm.load_library_permanently(name)
    except (OSError, RuntimeError):
        return 0
    return 8 if "+avx512f" in features else 4


_WIDTH = 0 if config.DISABLE_JIT else _libmvec_width()
_LIBMVEC = _WIDTH > 0
BACKEND = {8: "libmvec-avx512", 4: "libmvec-avx2"}.get(_WIDTH, "scalar-libm")
"""Which implementation the compiled code uses: ``"libmvec-avx512"``, ``"libmvec-avx2"`` or
``"scalar-libm"`` (the tuple functions use the 4-lane AVX2 variants whenever libmvec is there)."""
ROW_WIDTH = _WIDTH or 4
"""Lanes per call of :func:`map_unary` / :func:`map_atan2`."""

_T4 = types.UniTuple(types.float64, 4)


def _c_function(builder, scalar: str, width: int, nargs: int):
    """Declare the C function that evaluates ``scalar`` (a math function of ``nargs`` doubles)
    on ``width`` lanes: the libmvec vector variant, or the scalar function when there is none.
    Returns ``(function, vector type or None)``."""
    from llvmlite import ir

    dt = ir.DoubleType()
    if not _LIBMVEC:
        return cgutils.get_or_insert_function(builder.module, ir.FunctionType(dt, [dt] * nargs), scalar), None
    vt = ir.VectorType(dt, width)
    isa = "e" if width == 8 else "d"  # the vector-ABI letters of AVX-512 and AVX2
    name = f"_ZGV{isa}N{width}{'v' * nargs}_{scalar}"
    return cgutils.get_or_insert_function(builder.module, ir.FunctionType(vt, [vt] * nargs), name), vt


def _codegen(scalar: str):
    """LLVM for ``f`` of a 4-tuple: one 4-lane vector call or four scalar calls."""
    from llvmlite import ir

    def codegen(context, builder, signature, args):
        lanes = [builder.extract_value(args[0], k) for k in range(4)]
        fn, vt = _c_function(builder, scalar, 4, 1)
        if vt is None:
            out = [builder.call(fn, [x]) for x in lanes]
        else:
            v = ir.Constant(vt, None)
            for k, x in enumerate(lanes):
                v = builder.insert_element(v, x, ir.Constant(ir.IntType(32), k))
            res = builder.call(fn, [v])
            out = [builder.extract_element(res, ir.Constant(ir.IntType(32), k)) for k in range(4)]
        return context.make_tuple(builder, signature.return_type, out)

    return codegen


def _unary(scalar: str, py):
    if config.DISABLE_JIT:
        return lambda t: tuple(py(x) for x in t)

    @intrinsic
    def fn(typingctx, t):
        return _T4(_T4), _codegen(scalar)

    return fn


def _py_log(x: float) -> float:
    if x > 0.0:
        return math.log(x)
    return -math.inf if x == 0.0 else math.nan


# Four lanes as a tuple, for scalar callers with a few independent arguments at hand
# (fuzzy.memberships, backstepping.et_commands); the engine's loops use the row functions below.
exp4 = _unary("exp", math.exp)
tanh4 = _unary("tanh", math.tanh)


# ---------------------------------------------------------------------------
# Whole rows at a time: ``a[dst + k] = f(a[src + k])`` for ``k < n``, ROW_WIDTH lanes per call
# straight from and to the array's memory.
# ---------------------------------------------------------------------------

EXP, TANH, LOG, SIN, COS = range(5)


def _row_codegen(scalar: str, nargs: int):
    """LLVM for ``a[dst:dst + W] = f(a[src1:src1 + W], ...)``: one vector call or W scalar calls."""
    from llvmlite import ir

    W = ROW_WIDTH

    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        ptrs = [builder.gep(ary.data, [off]) for off in args[1:]]
        fn, vt = _c_function(builder, scalar, W, nargs)
        if vt is None:
            for k in range(W):
                idx = ir.Constant(ir.IntType(64), k)
                xs = [builder.load(builder.gep(p, [idx])) for p in ptrs[:nargs]]
                builder.store(builder.call(fn, xs), builder.gep(ptrs[nargs], [idx]))
        else:
            vecs = [builder.load(builder.bitcast(p, vt.as_pointer()), align=8) for p in ptrs[:nargs]]
            builder.store(builder.call(fn, vecs), builder.bitcast(ptrs[nargs], vt.as_pointer()), align=8)
        return context.get_dummy_value()

    return codegen


def _row_unary(scalar: str, py):
    if config.DISABLE_JIT:
        def fn(a, src, dst):
            for k in range(ROW_WIDTH):
                a[dst + k] = py(a[src + k])
        return fn

    @intrinsic
    def fn(typingctx, a, src, dst):
        return types.void(a, types.int64, types.int64), _row_codegen(scalar, 1)

    return fn


def _ieee(fn, overflow: float):
    """``fn`` with IEEE results instead of Python's exceptions, as in the compiled code: rows are
    processed ROW_WIDTH lanes at a time, and the lanes past the caller's count may hold anything."""

    def safe(x: float) -> float:
        try:
            return fn(x)
        except OverflowError:
            return overflow
        except ValueError:  # sin/cos of an infinity
            return math.nan

    return safe


_row_exp = _row_unary("exp", _ieee(math.exp, math.inf))
_row_tanh = _row_unary("tanh", math.tanh)
_row_log = _row_unary("log", _py_log)
_row_sin = _row_unary("sin", _ieee(math.sin, math.nan))
_row_cos = _row_unary("cos", _ieee(math.cos, math.nan))

if config.DISABLE_JIT:
    def _row_atan2(a, src_y, src_x, dst):
        for k in range(ROW_WIDTH):
            a[dst + k] = math.atan2(a[src_y + k], a[src_x + k])
else:
    @intrinsic
    def _row_atan2(typingctx, a, src_y, src_x, dst):
        return types.void(a, types.int64, types.int64, types.int64), _row_codegen("atan2", 2)


@njit(**HOT_INLINE)
def _pad(a, src, n):
    """Set the lanes ``[n, n rounded up to ROW_WIDTH)`` of the row at ``src`` to 1.0.

    Those lanes go through the vector call too, and whatever a caller's scratch holds there
    (uninitialised memory, infinities, NaN, subnormals, huge arguments) sends libmvec down its
    slow path for special inputs: measured, a single env's episode took 70 ms instead of 20 ms
    in processes whose scratch happened to hold such values. 1.0 is an ordinary argument of
    every function here.
    """
    for k in range(n, -(-n // ROW_WIDTH) * ROW_WIDTH):
        a[src + k] = 1.0


@njit(**HOT_INLINE)
def map_unary(fn, a, src, dst, n):
    """``a[dst:dst + n] = f(a[src:src + n])`` for a C-contiguous float64 row buffer ``a``, with
    ``f`` one of ``EXP, TANH, LOG, SIN, COS``.

    Works ROW_WIDTH lanes at a time and rounds ``n`` up to a multiple of it: the caller's rows
    must have room for that (the engine's rows are :data:`nmr_env.controller.LANES` long). The
    source lanes past ``n`` are set to 1.0 first (:func:`_pad`).
    """
    _pad(a, src, n)
    for k in range(0, n, ROW_WIDTH):
        if fn == EXP:
            _row_exp(a, src + k, dst + k)
        elif fn == TANH:
            _row_tanh(a, src + k, dst + k)
        elif fn == LOG:
            _row_log(a, src + k, dst + k)
        elif fn == SIN:
            _row_sin(a, src + k, dst + k)
        else:
            _row_cos(a, src + k, dst + k)


@njit(**HOT_INLINE)
def map_atan2(a, src_y, src_x, dst, n):
    """``a[dst + k] = atan2(a[src_y + k], a[src_x + k])`` for ``k < n`` (rounded up to ROW_WIDTH,
    the sources' lanes past ``n`` set to 1.0 first, as in :func:`map_unary`)."""
    _pad(a, src_y, n)
    _pad(a, src_x, n)
    for k in range(0, n, ROW_WIDTH):
        _row_atan2(a, src_y + k, src_x + k, dst + k)
