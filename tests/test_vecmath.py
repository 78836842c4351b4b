"""The four-lane math of the hot loop against the C library, lane by lane."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from nmr_env import vecmath
from nmr_env.vecmath import atan2_4, cos4, exp4, log4, sin4, tanh4

ULP_BOUND = 4  # glibc's documented bound for libmvec


@njit
def _apply(kind, x, y):
    out = np.empty_like(x)
    for i in range(0, x.shape[0], 4):
        t = (x[i], x[i + 1], x[i + 2], x[i + 3])
        if kind == 0:
            r = exp4(t)
        elif kind == 1:
            r = tanh4(t)
        elif kind == 2:
            r = log4(t)
        elif kind == 3:
            r = sin4(t)
        elif kind == 4:
            r = cos4(t)
        else:
            r = atan2_4(t, (y[i], y[i + 1], y[i + 2], y[i + 3]))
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


def test_backend_is_reported():
    assert vecmath.BACKEND in ("libmvec-avx512", "libmvec-avx2", "scalar-libm")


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
    # the source rows are untouched; only the destination rows (rounded up to the width) change
    np.testing.assert_array_equal(a[:2 * L], before[:2 * L])
    width = -(-n // vecmath.ROW_WIDTH) * vecmath.ROW_WIDTH
    np.testing.assert_array_equal(a[2 * L + width:3 * L], 0.0)
