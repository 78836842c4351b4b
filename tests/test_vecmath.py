"""The vector math of the hot loop (rows, and the four-lane tuples) against the C library."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from numba import njit

from nmr_env import vecmath
from nmr_env.vecmath import exp4, tanh4

ULP_BOUND = 4  # glibc's documented bound for libmvec


ATAN2 = 5


def _apply(kind, x, y):
    """``f(x)`` (or ``atan2(x, y)``) through the row functions the kernels use."""
    n = x.size
    L = -(-n // vecmath.ROW_WIDTH) * vecmath.ROW_WIDTH
    a = np.zeros(3 * L)
    a[:n] = x
    a[L:L + n] = y
    if kind == ATAN2:
        vecmath.map_atan2(a, 0, L, 2 * L, n)
    else:
        vecmath.map_unary(kind, a, 0, 2 * L, n)
    return a[2 * L:2 * L + n]


@njit
def _apply_tuple(kind, x):
    out = np.empty_like(x)
    for i in range(0, x.shape[0], 4):
        t = (x[i], x[i + 1], x[i + 2], x[i + 3])
        r = exp4(t) if kind == 0 else tanh4(t)
        for k in range(4):
            out[i + k] = r[k]
    return out


def _ulps(got, want):
    got, want = np.asarray(got), np.asarray(want)
    same = (got == want) | (np.isnan(got) & np.isnan(want))
    spacing = np.spacing(np.maximum(np.abs(want), np.finfo(float).tiny))
    with np.errstate(invalid="ignore"):
        return np.where(same, 0.0, np.abs(got - want) / spacing)


RNG = np.random.default_rng(7)
CASES = [
    (0, math.exp, np.concatenate([RNG.uniform(-30, 30, 4000), [0.0, -0.0, 709.0, -745.0, 800.0, -800.0]])),
    (1, math.tanh, np.concatenate([RNG.uniform(-3, 3, 4000), RNG.uniform(-1e-3, 1e-3, 400), [0.0, 25.0, -25.0]])),
    (2, math.log, np.concatenate([RNG.uniform(1e-6, 50, 4000), [1.0, 1e-300, 1e300, 2.0]])),
    (3, math.sin, np.concatenate([RNG.uniform(-50, 50, 4000), [0.0, math.pi, -math.pi / 2]])),
    (4, math.cos, np.concatenate([RNG.uniform(-50, 50, 4000), [0.0, math.pi, math.pi / 2]])),
]


@pytest.mark.parametrize(("kind", "fn", "x"), CASES, ids=["exp", "tanh", "log", "sin", "cos"])
def test_unary_lanes_match_the_c_library(kind, fn, x):
    x = np.ascontiguousarray(x[: len(x) // 4 * 4])
    want = np.array([fn(v) if not (kind == 0 and v > 709.7) else math.inf for v in x])
    assert _ulps(_apply(kind, x, x), want).max() <= ULP_BOUND


def test_atan2_lanes_cover_every_quadrant_and_the_axes():
    y = np.concatenate([RNG.uniform(-5, 5, 2000), [0.0, 0.0, 1.0, -1.0, 0.0, -0.0, 3.0, -3.0]])
    x = np.concatenate([RNG.uniform(-5, 5, 2000), [1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 1e-300, -1e-300]])
    want = np.array([math.atan2(a, b) for a, b in zip(y, x, strict=True)])
    assert _ulps(_apply(5, y, x), want).max() <= ULP_BOUND


def test_special_values_propagate():
    x = np.array([math.nan, math.inf, -math.inf, 0.0])
    assert np.isnan(_apply(0, x, x)[0]) and _apply(0, x, x)[1] == math.inf and _apply(0, x, x)[2] == 0.0
    assert list(_apply(1, x, x)[1:3]) == [1.0, -1.0]
    logs = _apply(2, np.array([0.0, -1.0, math.inf, 1.0]), x)
    assert logs[0] == -math.inf and np.isnan(logs[1]) and logs[2] == math.inf and logs[3] == 0.0
    assert np.isnan(_apply(3, x, x)[:3]).all()


@pytest.mark.parametrize(("kind", "fn", "x"), CASES[:2], ids=["exp", "tanh"])
def test_tuple_lanes_match_the_c_library(kind, fn, x):
    # exp4 / tanh4: the four-lane tuples that the scalar kernels (fuzzy.memberships, et_command) use
    x = np.ascontiguousarray(x[: len(x) // 4 * 4])
    want = np.array([fn(v) if not (kind == 0 and v > 709.7) else math.inf for v in x])
    assert _ulps(_apply_tuple(kind, x), want).max() <= ULP_BOUND


@pytest.mark.skipif(os.environ.get("NUMBA_DISABLE_JIT") == "1", reason="plain Python math without JIT")
def test_vector_library_is_used_where_the_host_has_it():
    # a libmvec that failed to load would fall back to scalar libm silently and slowly
    import platform

    import llvmlite.binding as llvm

    features = llvm.get_host_cpu_features().flatten().split(",")
    backend, row_width = vecmath.BACKEND, vecmath.ROW_WIDTH
    if platform.system() == "Linux" and platform.machine() == "x86_64" and "+avx2" in features:
        assert backend == ("libmvec-avx512" if "+avx512f" in features else "libmvec-avx2")
    assert row_width == (8 if backend == "libmvec-avx512" else 4)


@pytest.mark.parametrize("n", [1, 5, 8, 37])
def test_rows_match_the_c_library_and_leave_other_rows_alone(n):
    # map_unary / map_atan2 work ROW_WIDTH lanes at a time straight on a row buffer
    L = 64
    rng = np.random.default_rng(n)
    a = np.zeros(4 * L)
    a[:L] = rng.uniform(-3, 3, L)
    a[L:2 * L] = rng.uniform(0.1, 5, L)
    before = a.copy()
    for fn, f, src in ((vecmath.EXP, math.exp, 0), (vecmath.TANH, math.tanh, 0), (vecmath.SIN, math.sin, 0),
                       (vecmath.COS, math.cos, 0), (vecmath.LOG, math.log, L)):
        vecmath.map_unary(fn, a, src, 2 * L, n)
        want = np.array([f(x) for x in a[src:src + n]])
        assert _ulps(a[2 * L:2 * L + n], want).max() <= ULP_BOUND
    vecmath.map_atan2(a, 0, L, 3 * L, n)
    want = np.array([math.atan2(y, x) for y, x in zip(a[:n], a[L:L + n], strict=True)])
    assert _ulps(a[3 * L:3 * L + n], want).max() <= ULP_BOUND
    # the sources' lanes < n are untouched and the lanes up to the width are padded with 1.0 (no
    # special input reaches the vector call); past the width nothing changes
    width = -(-n // vecmath.ROW_WIDTH) * vecmath.ROW_WIDTH
    for row in (0, L):
        np.testing.assert_array_equal(a[row:row + n], before[row:row + n])
        np.testing.assert_array_equal(a[row + n:row + width], 1.0)
        np.testing.assert_array_equal(a[row + width:row + L], before[row + width:row + L])
    np.testing.assert_array_equal(a[2 * L + width:3 * L], 0.0)
