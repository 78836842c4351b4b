"""Whole rows of transcendental functions for the compiled hot loop.

The engine and the paper controller evaluate ``exp``, ``tanh``, ``atan2``, ``sin``, ``cos`` and
``log`` for every follower at every physics step. The engine keeps each quantity as a row of
lanes (one per follower), so ``map_exp``, ``map_tanh``, ``map_log``, ``map_sin``, ``map_cos``,
:func:`map_sincos` and :func:`map_atan2` evaluate whole rows straight from and to the row buffer,
with the deterministic functions of :mod:`nmr_env.detmath` inlined into a loop that LLVM
vectorises: the same bits on every CPU and compile target, and with ``NUMBA_DISABLE_JIT=1``.
``exp4`` and ``tanh4`` evaluate a 4-tuple, for scalar callers with a few independent arguments at
hand.
"""

from __future__ import annotations

from numba import njit

from . import detmath
from .jit import HOT_INLINE

__all__ = ["BACKEND", "ROW_WIDTH", "exp4", "map_atan2", "map_cos", "map_exp", "map_log", "map_sin", "map_sincos",
           "map_tanh", "tanh4"]

BACKEND = "detmath"
"""Which implementation the compiled code uses: always :mod:`nmr_env.detmath` (the name is kept
for the benchmarks' machine record; it was the host-dependent ``libmvec`` variant before)."""
ROW_WIDTH = 4
"""Lanes a row is padded to by its callers (kept for their layouts; the functions here process
exactly ``n`` lanes)."""


@njit(**HOT_INLINE)
def exp4(t):
    """``exp`` of each entry of a 4-tuple (:func:`nmr_env.detmath.exp`)."""
    return detmath.exp(t[0]), detmath.exp(t[1]), detmath.exp(t[2]), detmath.exp(t[3])


@njit(**HOT_INLINE)
def tanh4(t):
    """``tanh`` of each entry of a 4-tuple (:func:`nmr_env.detmath.tanh`)."""
    return detmath.tanh(t[0]), detmath.tanh(t[1]), detmath.tanh(t[2]), detmath.tanh(t[3])


# One function per transcendental, not one dispatching on a constant: numba inlines a function's
# whole body at every call site before any branch on the constant is pruned, so a dispatcher
# brought every function's body to every row (measured: four rows of exp and tanh compiled in 24 s
# through the dispatcher, 2 s as direct loops; the engine's cold start went 38 s -> 107 s).


@njit(**HOT_INLINE)
def map_exp(a, src, dst, n):
    """``a[dst + k] = exp(a[src + k])`` for ``k < n``, ``a`` a C-contiguous float64 row buffer."""
    for k in range(n):
        a[dst + k] = detmath.exp(a[src + k])


@njit(**HOT_INLINE)
def map_tanh(a, src, dst, n):
    """``a[dst + k] = tanh(a[src + k])`` for ``k < n``."""
    for k in range(n):
        a[dst + k] = detmath.tanh(a[src + k])


@njit(**HOT_INLINE)
def map_log(a, src, dst, n):
    """``a[dst + k] = log(a[src + k])`` for ``k < n``."""
    for k in range(n):
        a[dst + k] = detmath.log(a[src + k])


@njit(**HOT_INLINE)
def map_sin(a, src, dst, n):
    """``a[dst + k] = sin(a[src + k])`` for ``k < n``."""
    for k in range(n):
        a[dst + k] = detmath.sin(a[src + k])


@njit(**HOT_INLINE)
def map_cos(a, src, dst, n):
    """``a[dst + k] = cos(a[src + k])`` for ``k < n``."""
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
