"""nmr_env.detmath: accuracy against mpmath, IEEE special values, the range limit, and the same bits
compiled and as plain Python. (The full 10^6-point table is ``python -m benchmarks.ulp_table``.)"""

from __future__ import annotations

import hashlib
import math
import os
import subprocess
import sys

import mpmath
import numpy as np
import pytest
from numba import config, njit

from nmr_env import detmath

BOUND = 2.0  # ulp, the requirement; the measured maximum is about 1.3
RNG = np.random.default_rng(2026)
TRIG = detmath.MAX_TRIG_ARG
mpmath.mp.prec = 120


def _ulps(got: np.ndarray, ref) -> float:
    worst = 0.0
    for g, x in zip(got, ref, strict=True):
        r = float(x)
        if math.isinf(r) or r == 0.0:
            assert g == r, (g, r)
            continue
        worst = max(worst, float(abs(mpmath.mpf(float(g)) - x) / math.ulp(r)))
    return worst


def _mp(values):
    return [mpmath.mpf(float(v)) for v in values]


POINTS = {
    "exp": (detmath.exp_array, mpmath.exp, np.concatenate([RNG.uniform(-745, 709.7, 3000), RNG.uniform(-1, 1, 1000),
                                                          RNG.uniform(-1e-8, 1e-8, 200)])),
    "log": (detmath.log_array, mpmath.log, np.concatenate([np.exp(RNG.uniform(-700, 700, 3000)),
                                                          RNG.uniform(0.9, 1.1, 1000), [5e-324, 1e-310, 2.0]])),
    "tanh": (detmath.tanh_array, mpmath.tanh, np.concatenate([RNG.uniform(-20, 20, 3000), RNG.uniform(0.6, 0.65, 500),
                                                             RNG.uniform(-1e-6, 1e-6, 200)])),
    "sin": (detmath.sin_array, mpmath.sin, np.concatenate([RNG.uniform(-100, 100, 2000),
                                                          RNG.uniform(-TRIG, TRIG, 1000),
                                                          np.arange(1, 400) * (math.pi / 2)])),
    "cos": (detmath.cos_array, mpmath.cos, np.concatenate([RNG.uniform(-100, 100, 2000),
                                                          RNG.uniform(-TRIG, TRIG, 1000),
                                                          np.arange(1, 400) * (math.pi / 2)])),
}


@pytest.mark.parametrize("name", list(POINTS))
def test_unary_accuracy_against_mpmath(name):
    fn, ref, x = POINTS[name]
    assert _ulps(fn(x), [ref(v) for v in _mp(x)]) <= BOUND


def test_atan2_accuracy_against_mpmath_in_every_quadrant():
    y = np.concatenate([RNG.uniform(-5, 5, 2000), RNG.standard_normal(500) * 1e-200])
    x = np.concatenate([RNG.uniform(-5, 5, 2000), RNG.standard_normal(500) * 1e100])
    got = detmath.atan2_array(y, x)
    assert _ulps(got, [mpmath.atan2(a, b) for a, b in zip(_mp(y), _mp(x), strict=True)]) <= BOUND


@njit
def _expm1(x):
    out = np.empty_like(x)
    for i in range(x.size):
        out[i] = detmath.expm1(x[i])
    return out


def test_expm1_accuracy_against_mpmath():
    # within ln2/2 (the trigger's beta dt, its one caller) the rational; beyond, exp(x) - 1 loses up
    # to about two bits more, as its docstring says
    x = np.concatenate([RNG.uniform(-0.3465, 0.3465, 2000), RNG.uniform(-1e-6, 1e-6, 500)])
    assert _ulps(_expm1(x), [mpmath.expm1(v) for v in _mp(x)]) <= BOUND
    x = RNG.uniform(-3, 3, 2000)
    assert _ulps(_expm1(x), [mpmath.expm1(v) for v in _mp(x)]) <= 3.5


def test_special_values():
    inf, nan = math.inf, math.nan
    e = detmath.exp_array(np.array([0.0, -0.0, inf, -inf, nan, 709.79, -745.2]))
    assert list(e[:4]) == [1.0, 1.0, inf, 0.0] and math.isnan(e[4]) and e[5] == inf and e[6] == 0.0
    lg = detmath.log_array(np.array([0.0, -0.0, -1.0, inf, nan, 1.0, 5e-324]))
    assert lg[0] == -inf and lg[1] == -inf and math.isnan(lg[2]) and lg[3] == inf and math.isnan(lg[4])
    assert lg[5] == 0.0 and lg[6] == -744.4400719213812
    t = detmath.tanh_array(np.array([0.0, -0.0, inf, -inf, nan, 30.0]))
    assert list(t[[0, 2, 3, 5]]) == [0.0, 1.0, -1.0, 1.0] and math.copysign(1, t[1]) == -1 and math.isnan(t[4])
    s = detmath.sin_array(np.array([0.0, -0.0, inf, nan]))
    assert s[0] == 0.0 and math.copysign(1, s[1]) == -1 and math.isnan(s[2]) and math.isnan(s[3])
    assert list(detmath.cos_array(np.array([0.0, -0.0]))) == [1.0, 1.0]
    pi, half = math.pi, math.pi / 2
    cases = [((0.0, 1.0), 0.0), ((-0.0, 1.0), -0.0), ((0.0, -1.0), pi), ((-0.0, -1.0), -pi), ((0.0, 0.0), 0.0),
             ((0.0, -0.0), pi), ((-0.0, -0.0), -pi), ((1.0, 0.0), half), ((-1.0, -0.0), -half),
             ((inf, inf), pi / 4), ((-inf, -inf), -3 * pi / 4), ((1.0, inf), 0.0), ((1.0, -inf), pi),
             ((inf, 1.0), half), ((-inf, -5.0), -half), ((1.0, 1.0), pi / 4)]
    for (y, x), want in cases:
        got = detmath.atan2_array(y, x)
        assert got == want and math.copysign(1, got) == math.copysign(1, want), (y, x, got, want)
    assert math.isnan(detmath.atan2_array(nan, 1.0)) and math.isnan(detmath.atan2_array(1.0, nan))


def test_trig_beyond_its_range_is_an_error_not_an_inaccuracy():
    with pytest.raises(ValueError, match="beyond"):
        detmath.sin_array([1.0, 2 * detmath.MAX_TRIG_ARG])
    with pytest.raises(ValueError, match="beyond"):
        detmath.cos_array(-1e300)

    @njit
    def compiled(x):
        return detmath.sincos(x)

    assert all(math.isnan(v) for v in compiled(2 * detmath.MAX_TRIG_ARG))  # compiled: NaN, never a wrong number


_HASH_SCRIPT = """
import hashlib, numpy as np
from nmr_env import detmath
rng = np.random.default_rng(11)
x = np.concatenate([rng.uniform(-50, 50, 20000), rng.uniform(-1e5, 1e5, 2000), [0.0, -0.0, 5e-324, 1e-310]])
h = hashlib.sha256()
for f in (detmath.exp_array, detmath.tanh_array, detmath.sin_array, detmath.cos_array):
    h.update(f(x).tobytes())
h.update(detmath.log_array(np.abs(x)).tobytes())
h.update(detmath.atan2_array(x, x[::-1]).tobytes())
print(h.hexdigest())
"""


@pytest.mark.skipif(config.DISABLE_JIT, reason="compares the compiled functions with the JIT off")
def test_compiled_and_plain_python_give_the_same_bits():
    here = subprocess.run([sys.executable, "-c", _HASH_SCRIPT], capture_output=True, text=True, check=True)
    off = subprocess.run([sys.executable, "-c", _HASH_SCRIPT], capture_output=True, text=True, check=True,
                         env={**os.environ, "NUMBA_DISABLE_JIT": "1"})
    assert here.stdout == off.stdout
    assert len(hashlib.sha256().hexdigest()) == len(here.stdout.strip())
