"""Whole rows of transcendental functions for the compiled hot loop.

The engine and the paper controller evaluate ``exp``, ``tanh``, ``atan2``, ``sin``, ``cos`` and
``log`` for every follower at every physics step. The engine keeps each quantity as a row of
lanes (one per follower), so :func:`map_unary`, :func:`map_sincos` and :func:`map_atan2`
evaluate whole rows straight from and to the row buffer, with the deterministic functions of
:mod:`nmr_env.detmath` inlined into a loop that LLVM vectorises: the same bits on every CPU and
compile target, and with ``NUMBA_DISABLE_JIT=1``. ``exp4`` and ``tanh4`` evaluate a 4-tuple, for
scalar callers with a few independent arguments at hand.
"""

from __future__ import annotations

from numba import njit

from . import detmath
from .jit import HOT_INLINE

__all__ = ["BACKEND", "COS", "EXP", "LOG", "ROW_WIDTH", "SIN", "TANH", "exp4", "map_atan2", "map_sincos",
           "map_unary", "tanh4"]

BACKEND = "detmath"
"""Which implementation the compiled code uses: always :mod:`nmr_env.detmath` (the name is kept
for the benchmarks' machine record; it was the host-dependent ``libmvec`` variant before)."""
ROW_WIDTH = 4
"""Lanes a row is padded to by its callers (kept for their layouts; the functions here process
exactly ``n`` lanes)."""

EXP, TANH, LOG, SIN, COS = range(5)


@njit(**HOT_INLINE)
def exp4(t):
    """``exp`` of each entry of a 4-tuple (:func:`nmr_env.detmath.exp`)."""
    return detmath.exp(t[0]), detmath.exp(t[1]), detmath.exp(t[2]), detmath.exp(t[3])


@njit(**HOT_INLINE)
def tanh4(t):
    """``tanh`` of each entry of a 4-tuple (:func:`nmr_env.detmath.tanh`)."""
    return detmath.tanh(t[0]), detmath.tanh(t[1]), detmath.tanh(t[2]), detmath.tanh(t[3])


@njit(**HOT_INLINE)
def map_unary(fn, a, src, dst, n):
    """``a[dst:dst + n] = f(a[src:src + n])`` for a C-contiguous float64 row buffer ``a``, with
    ``f`` one of ``EXP, TANH, LOG, SIN, COS`` (a literal at every call site, so each compiles to
    one vectorised loop)."""
    if fn == EXP:
        for k in range(n):
            a[dst + k] = detmath.exp(a[src + k])
    elif fn == TANH:
        for k in range(n):
            a[dst + k] = detmath.tanh(a[src + k])
    elif fn == LOG:
        for k in range(n):
            a[dst + k] = detmath.log(a[src + k])
    elif fn == SIN:
        for k in range(n):
            a[dst + k] = detmath.sin(a[src + k])
    else:
        for k in range(n):
            a[dst + k] = detmath.cos(a[src + k])


@njit(**HOT_INLINE)
def map_sincos(a, src, dst_sin, dst_cos, n):
    """``a[dst_sin + k], a[dst_cos + k] = sin, cos(a[src + k])`` for ``k < n``: one argument
    reduction for both (:func:`nmr_env.detmath.sincos`)."""
    for k in range(n):
        s, c = detmath.sincos(a[src + k])
        a[dst_sin + k] = s
        a[dst_cos + k] = c


@njit(**HOT_INLINE)
def map_atan2(a, src_y, src_x, dst, n):
    """``a[dst + k] = atan2(a[src_y + k], a[src_x + k])`` for ``k < n``."""
    for k in range(n):
        a[dst + k] = detmath.atan2(a[src_y + k], a[src_x + k])
