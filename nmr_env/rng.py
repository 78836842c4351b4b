"""Counter-based random numbers for the compiled engine.

A draw is a pure function of ``(team seed, lane key, sample, stream)``: the SplitMix64 finaliser
(Steele, Lea and Flood, OOPSLA 2014) of a combination of the four. There is no generator state to
carry between calls, so a team's draws do not depend on its block, its lane, the thread count or
how a run is split into calls (the vector env equals the single env), and a draw can be repeated
anywhere from its counter. The team seed is drawn at reset from the episode's ``numpy`` generator.

Uniforms are in ``[0, 1)`` with 53 random bits; :func:`normal_pair` is Box-Muller.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, uint64

from . import detmath
from .jit import CACHED, HOT_INLINE

__all__ = ["counter", "normal_pair", "uniform", "uniform_at", "uniforms"]

_GOLDEN = uint64(0x9E3779B97F4A7C15)
_M1 = uint64(0xBF58476D1CE4E5B9)
_M2 = uint64(0x94D049BB133111EB)
_TWO53 = 1.0 / 9007199254740992.0  # 2**-53


@njit(**HOT_INLINE)
def _mix(z):
    z = (z ^ (z >> uint64(30))) * _M1
    z = (z ^ (z >> uint64(27))) * _M2
    return z ^ (z >> uint64(31))


@njit(**HOT_INLINE)
def counter(seed, key, sample):
    """The part of a draw's hash that does not depend on its stream (:func:`uniform_at`): a lane
    drawing several streams at one sample computes it once."""
    z = uint64(seed) + _GOLDEN * (uint64(key) + uint64(1))
    return _mix(z) + _GOLDEN * (uint64(sample) + uint64(1))


@njit(**HOT_INLINE)
def uniform_at(counted, stream):
    """The uniform of stream ``stream`` at the :func:`counter` value ``counted``."""
    z = _mix(counted ^ (uint64(stream) * _M2))
    return float(z >> uint64(11)) * _TWO53


@njit(**HOT_INLINE)
def uniform(seed, key, sample, stream):
    """A uniform number in ``[0, 1)`` for integer ``seed``, ``key`` (e.g. the follower), ``sample``
    and ``stream`` (which quantity is drawn)."""
    return uniform_at(counter(seed, key, sample), stream)


@njit(**HOT_INLINE)
def normal_pair(u1, u2):
    """Two independent standard normals from two uniforms (Box-Muller)."""
    r = math.sqrt(-2.0 * detmath.log(1.0 - u1))  # 1 - u1 in (0, 1]: the logarithm is finite
    s, c = detmath.sincos(2.0 * math.pi * u2)
    return r * c, r * s


@njit(**CACHED)
def _uniforms(seed, key, stream, out):
    for k in range(out.shape[0]):
        out[k] = uniform(seed, key, k, stream)


def uniforms(seed: int, key: int, stream: int, n: int) -> np.ndarray:
    """The first ``n`` uniforms of ``(seed, key, stream)`` over samples ``0..n-1`` (tests, analysis)."""
    out = np.empty(n)
    _uniforms(np.int64(seed), np.int64(key), np.int64(stream), out)
    return out
