"""The row functions of the hot loop: each lane is exactly :mod:`nmr_env.detmath`'s scalar function,
and nothing outside the destination lanes is written."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from nmr_env import detmath, vecmath
from nmr_env.vecmath import exp4, tanh4

SCALAR = {vecmath.map_exp: detmath.exp_array, vecmath.map_tanh: detmath.tanh_array,
          vecmath.map_log: detmath.log_array, vecmath.map_sin: detmath.sin_array, vecmath.map_cos: detmath.cos_array}


@njit
def _apply_tuple(kind, x):
    out = np.empty_like(x)
    for i in range(0, x.shape[0], 4):
        t = (x[i], x[i + 1], x[i + 2], x[i + 3])
        r = exp4(t) if kind == 0 else tanh4(t)
        for k in range(4):
            out[i + k] = r[k]
    return out


@pytest.mark.parametrize("n", [1, 4, 5, 8, 37])
def test_rows_equal_the_scalar_functions_and_leave_other_lanes_alone(n):
    L = 64
    rng = np.random.default_rng(n)
    a = rng.uniform(-3, 3, 5 * L)
    a[L:2 * L] = rng.uniform(0.1, 5, L)
    for row_fn, scalar in SCALAR.items():
        src = L if row_fn is vecmath.map_log else 0
        before = a.copy()
        row_fn(a, src, 2 * L, n)
        np.testing.assert_array_equal(a[2 * L:2 * L + n], scalar(a[src:src + n]))
        np.testing.assert_array_equal(np.delete(a, np.arange(2 * L, 2 * L + n)),
                                      np.delete(before, np.arange(2 * L, 2 * L + n)))
    before = a.copy()
    vecmath.map_atan2(a, 0, L, 3 * L, n)
    np.testing.assert_array_equal(a[3 * L:3 * L + n], detmath.atan2_array(a[:n], a[L:L + n]))
    np.testing.assert_array_equal(a[3 * L + n:], before[3 * L + n:])
    before = a.copy()
    vecmath.map_sincos(a, 0, 3 * L, 4 * L, n)
    np.testing.assert_array_equal(a[3 * L:3 * L + n], detmath.sin_array(a[:n]))
    np.testing.assert_array_equal(a[4 * L:4 * L + n], detmath.cos_array(a[:n]))
    np.testing.assert_array_equal(a[:3 * L], before[:3 * L])


def test_tuples_equal_the_scalar_functions():
    x = np.random.default_rng(3).uniform(-20, 20, 400)
    np.testing.assert_array_equal(_apply_tuple(0, x), detmath.exp_array(x))
    np.testing.assert_array_equal(_apply_tuple(1, x), detmath.tanh_array(x))


def test_backend_is_the_deterministic_one():
    assert vecmath.BACKEND == "detmath"
