"""Leader trajectories (paper Section 2, SPEC section 2).

The leader is a kinematic unicycle ``x0_dot = v0 cos psi0, y0_dot = v0 sin psi0,
psi0_dot = omega0`` given as a function of time. Every trajectory answers
:meth:`Leader.sample` for an array of times with rows
``(x0, y0, psi0, v0, omega0, v0_dot)`` (m, m, rad, m/s, rad/s, m/s^2); ``v0`` is signed, so a
leader may reverse without its heading jumping.

Sampling is vectorised over time: an environment samples a whole episode (or a chunk of
physics steps) with one call, so a user callable is never called inside the physics loop.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = [
    "LEADER_COLUMNS",
    "CallableLeader",
    "CircleLeader",
    "FigureEightLeader",
    "Leader",
    "PaperLeader",
    "SampledLeader",
    "StraightLeader",
    "make_leader",
]

LEADER_COLUMNS = ("x", "y", "psi", "v", "omega", "v_dot")


class Leader:
    """Base class: subclasses implement :meth:`_sample` on a 1-D float array of times."""

    def sample(self, t: np.ndarray | float) -> np.ndarray:
        """``(T, 6)`` rows ``(x, y, psi, v, omega, v_dot)`` at the times ``t`` [s]."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        if t.ndim != 1:
            raise ValueError(f"times must be a scalar or 1-D array, got shape {t.shape}")
        out = np.ascontiguousarray(self._sample(t), dtype=np.float64)
        if out.shape != (t.size, 6):
            raise ValueError(f"{type(self).__name__} returned shape {out.shape}, expected {(t.size, 6)}")
        if not np.all(np.isfinite(out)):
            bad = int(np.argmax(~np.all(np.isfinite(out), axis=1)))
            raise ValueError(f"{type(self).__name__} gave a non-finite state at t={t[bad]:.6g} s")
        return out

    def _sample(self, t: np.ndarray) -> np.ndarray:
        raise NotImplementedError


@dataclass(frozen=True)
class PaperLeader(Leader):
    """``x0 = y0 = amplitude sin t``: a straight back-and-forth along the diagonal.

    SPEC [choice]: ``v0 = sqrt(2) A cos t`` (signed), ``psi0 = pi/4``, ``omega0 = 0``.
    """

    amplitude: float = 1.0

    def _sample(self, t):
        a = self.amplitude
        z = np.zeros_like(t)
        return np.stack(
            [a * np.sin(t), a * np.sin(t), z + math.pi / 4, math.sqrt(2) * a * np.cos(t), z,
             -math.sqrt(2) * a * np.sin(t)],
            axis=1,
        )


@dataclass(frozen=True)
class CircleLeader(Leader):
    """Counter-clockwise circle of ``radius`` [m] about the origin at ``speed`` [m/s], from (R, 0)."""

    radius: float = 10.0
    speed: float = 1.0

    def __post_init__(self):
        if not self.radius > 0:
            raise ValueError(f"circle radius must be > 0, got {self.radius}")

    def _sample(self, t):
        w = self.speed / self.radius
        th = w * t
        z = np.zeros_like(t)
        return np.stack(
            [self.radius * np.cos(th), self.radius * np.sin(th), th + math.pi / 2,
             z + self.speed, z + w, z],
            axis=1,
        )


@dataclass(frozen=True)
class FigureEightLeader(Leader):
    """Lissajous figure eight ``x = ax sin(wx t)``, ``y = ay sin(wy t)`` (SPEC: 12, 6, 0.1, 0.2)."""

    ax: float = 12.0
    ay: float = 6.0
    wx: float = 0.1
    wy: float = 0.2

    def _sample(self, t):
        xd = self.ax * self.wx * np.cos(self.wx * t)
        yd = self.ay * self.wy * np.cos(self.wy * t)
        xdd = -self.ax * self.wx**2 * np.sin(self.wx * t)
        ydd = -self.ay * self.wy**2 * np.sin(self.wy * t)
        v = np.hypot(xd, yd)
        if np.any(v < 1e-9):
            raise ValueError("figure-eight parameters give a zero-speed point (heading undefined)")
        psi = self._continuous_heading(t, np.arctan2(yd, xd))
        omega = (xd * ydd - yd * xdd) / v**2
        v_dot = (xd * xdd + yd * ydd) / v
        return np.stack(
            [self.ax * np.sin(self.wx * t), self.ay * np.sin(self.wy * t), psi, v, omega, v_dot],
            axis=1,
        )

    def _continuous_heading(self, t: np.ndarray, psi: np.ndarray) -> np.ndarray:
        """Heading continuous in time from ``t = 0`` whatever times are sampled together: the
        number of turns comes from a reference unwrapped on a grid anchored at 0, fine enough
        (200 points per period of the faster component) that it turns far less than pi between
        grid points."""
        step = 2.0 * math.pi / max(abs(self.wx), abs(self.wy)) / 200.0
        lo, hi = min(float(t.min()), 0.0), max(float(t.max()), 0.0)
        grid = np.concatenate([-np.arange(0.0, -lo + step, step)[::-1], np.arange(step, hi + step, step)])
        ref = np.unwrap(np.arctan2(self.ay * self.wy * np.cos(self.wy * grid),
                                   self.ax * self.wx * np.cos(self.wx * grid)))
        ref -= ref[np.searchsorted(grid, 0.0)]  # heading at t = 0 is its principal value
        ref += math.atan2(self.ay * self.wy, self.ax * self.wx)
        turns = np.round((np.interp(t, grid, ref) - psi) / (2.0 * math.pi))
        return psi + 2.0 * math.pi * turns


@dataclass(frozen=True)
class StraightLeader(Leader):
    """Straight line from ``start`` with constant ``heading`` [rad] and ``speed`` [m/s]."""

    speed: float = 1.0
    heading: float = 0.0
    start: tuple[float, float] = (0.0, 0.0)

    def _sample(self, t):
        z = np.zeros_like(t)
        return np.stack(
            [self.start[0] + self.speed * math.cos(self.heading) * t,
             self.start[1] + self.speed * math.sin(self.heading) * t,
             z + self.heading, z + self.speed, z, z],
            axis=1,
        )


class CallableLeader(Leader):
    """A user trajectory: ``fn(t) -> (x, y, psi, v, omega)`` or with ``v_dot`` as a sixth entry.

    ``fn`` receives a 1-D array of times and returns arrays (or scalars) broadcastable to it.
    ``v_dot`` is differentiated numerically when not given.
    """

    def __init__(self, fn: Callable[[np.ndarray], tuple], name: str = "callable"):
        if not callable(fn):
            raise TypeError(f"CallableLeader needs a callable, got {type(fn).__name__}")
        self.fn = fn
        self.name = name

    _FIELDS = ("x", "y", "psi", "v", "omega", "v_dot")

    def _columns(self, t):
        """The callable's output at ``t`` as ``(T,)`` float columns, checked."""
        out = self.fn(t)
        if not isinstance(out, (tuple, list)) or len(out) not in (5, 6):
            got = f"{len(out)} values" if isinstance(out, (tuple, list)) else f"{type(out).__name__} {out!r}"[:120]
            raise ValueError(f"leader callable {self.name!r} must return 5 or 6 values (x, y, psi, v, omega[, v_dot]) "
                             f"for an array of times, got {got}")
        cols = []
        for name, c in zip(self._FIELDS, out, strict=False):
            arr = np.asarray(c)
            if arr.dtype.kind not in "iuf":
                raise ValueError(f"leader callable {self.name!r}: {name} must be real numbers, got {c!r}"[:200])
            try:
                cols.append(np.broadcast_to(arr.astype(np.float64), t.shape))
            except ValueError:
                raise ValueError(f"leader callable {self.name!r}: {name} has shape {arr.shape}, which does not fit "
                                 f"{t.shape[0]} times (return one value per time, or a scalar)") from None
        return cols

    def _sample(self, t):
        cols = self._columns(t)
        if len(cols) == 5:
            h = 1e-5
            v_plus, v_minus = self._columns(t + h)[3], self._columns(t - h)[3]
            cols.append((v_plus - v_minus) / (2 * h))
        return np.stack(cols, axis=1)

    def __repr__(self):
        return f"CallableLeader({self.name})"


class SampledLeader(Leader):
    """Waypoints ``(t_k, x_k, y_k)`` interpolated linearly; velocity from finite differences.

    The heading follows the path tangent (unwrapped); ``v`` is the path speed (>= 0). Times
    outside ``[t_0, t_end]`` are held at the end points with zero speed.
    """

    def __init__(self, t: np.ndarray, x: np.ndarray, y: np.ndarray):
        t, x, y = (np.asarray(a, np.float64) for a in (t, x, y))
        if t.ndim != 1 or t.shape != x.shape or t.shape != y.shape or t.size < 3:
            raise ValueError(
                f"SampledLeader needs three equal 1-D arrays of >= 3 samples, got {t.shape}, {x.shape}, {y.shape}"
            )
        if not np.all(np.diff(t) > 0):
            raise ValueError("SampledLeader times must be strictly increasing")
        xd, yd = np.gradient(x, t), np.gradient(y, t)
        v = np.hypot(xd, yd)
        psi = np.unwrap(np.arctan2(yd, xd))
        self._t = t
        self._table = np.stack([x, y, psi, v, np.gradient(psi, t), np.gradient(v, t)], axis=1)

    def _sample(self, t):
        out = np.stack([np.interp(t, self._t, col) for col in self._table.T], axis=1)
        outside = (t < self._t[0]) | (t > self._t[-1])
        out[outside, 3:] = 0.0
        return out


_BY_NAME: dict[str, type[Leader]] = {
    "paper": PaperLeader,
    "circle": CircleLeader,
    "figure_eight": FigureEightLeader,
    "straight": StraightLeader,
}


def make_leader(spec: str | Leader | Callable, **kwargs) -> Leader:
    """A leader from a name (``paper``, ``circle``, ``figure_eight``, ``straight``), an instance,
    or a callable (wrapped in :class:`CallableLeader`)."""
    if isinstance(spec, Leader):
        if kwargs:
            raise ValueError(f"keyword arguments {sorted(kwargs)} given with a Leader instance")
        return spec
    if isinstance(spec, str):
        if spec not in _BY_NAME:
            raise ValueError(f"unknown leader {spec!r}; known: {sorted(_BY_NAME)}")
        try:
            return _BY_NAME[spec](**kwargs)
        except TypeError as e:
            raise ValueError(f"bad arguments for leader {spec!r}: {e}") from None
    if callable(spec):
        return CallableLeader(spec, **kwargs)
    raise TypeError(f"leader must be a name, a Leader or a callable, got {type(spec).__name__} {spec!r}")
