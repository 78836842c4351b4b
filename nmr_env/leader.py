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

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .checks import real
from .detmath import atan2, atan2_array, cos_array, hypot_array, sin_array, sincos

__all__ = [
    "LEADER_COLUMNS",
    "CallableLeader",
    "CircleLeader",
    "FigureEightLeader",
    "HarmonicLeader",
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
        s, c = sin_array(t), cos_array(t)
        return np.stack(
            [a * s, a * s, z + math.pi / 4, math.sqrt(2) * a * c, z, -math.sqrt(2) * a * s],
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
            [self.radius * cos_array(th), self.radius * sin_array(th), th + math.pi / 2,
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
        sx, cx = sin_array(self.wx * t), cos_array(self.wx * t)
        sy, cy = sin_array(self.wy * t), cos_array(self.wy * t)
        xd = self.ax * self.wx * cx
        yd = self.ay * self.wy * cy
        xdd = -self.ax * self.wx**2 * sx
        ydd = -self.ay * self.wy**2 * sy
        v = hypot_array(xd, yd)
        if np.any(v < 1e-9):
            raise ValueError("figure-eight parameters give a zero-speed point (heading undefined)")
        psi = self._continuous_heading(t, atan2_array(yd, xd))
        omega = (xd * ydd - yd * xdd) / v**2
        v_dot = (xd * xdd + yd * ydd) / v
        return np.stack(
            [self.ax * sx, self.ay * sy, psi, v, omega, v_dot],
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
        ref = np.unwrap(atan2_array(self.ay * self.wy * cos_array(self.wy * grid),
                                    self.ax * self.wx * cos_array(self.wx * grid)))
        ref -= ref[np.searchsorted(grid, 0.0)]  # heading at t = 0 is its principal value
        ref += atan2(self.ay * self.wy, self.ax * self.wx)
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
        s, c = sincos(self.heading)
        return np.stack(
            [self.start[0] + self.speed * c * t,
             self.start[1] + self.speed * s * t,
             z + self.heading, z + self.speed, z, z],
            axis=1,
        )


def _harmonics(owner: str, group: str, amplitudes, frequencies, phases) -> tuple[tuple[float, ...], ...]:
    """The ``group`` sinusoids of ``owner`` as three equal tuples of floats, checked: amplitudes
    and phases finite, frequencies finite and > 0 [rad/s]."""
    names = (f"{group}_amplitudes", f"{group}_frequencies", f"{group}_phases")
    out = []
    for name, values in zip(names, (amplitudes, frequencies, phases), strict=True):
        if not isinstance(values, (tuple, list)):
            raise ValueError(f"{owner}.{name} must be a list of numbers, got {values!r}")
        if name.endswith("frequencies"):
            out.append(tuple(real(f"{owner}.{name}[{k}]", v, lambda x: x > 0, "a finite frequency > 0 [rad/s]")
                             for k, v in enumerate(values)))
        else:
            out.append(tuple(real(f"{owner}.{name}[{k}]", v) for k, v in enumerate(values)))
    if len({len(v) for v in out}) != 1:
        raise ValueError(f"{owner}: {', '.join(names)} must have equal lengths, got {[len(v) for v in out]}")
    return tuple(out)


@dataclass(frozen=True)
class HarmonicLeader(Leader):
    """Speed and turn rate as sums of sinusoids: a smooth trajectory whose bounds are known in
    closed form (:mod:`nmr_env.worlds` draws its coefficients).

    With amplitudes ``a_k``, frequencies ``w_k`` [rad/s] and phases ``p_k`` of the speed and
    ``c_k``, ``u_k``, ``q_k`` of the turn rate::

        v0(t)     = speed + sum_k a_k sin(w_k t + p_k)                           [m/s]
        omega0(t) = turn_rate + sum_k c_k sin(u_k t + q_k)                       [rad/s]
        psi0(t)   = heading + turn_rate t + sum_k c_k (cos q_k - cos(u_k t + q_k)) / u_k
        (x0, y0)  = start + int_0^t v0 (cos psi0, sin psi0) ds

    so ``|v0 - speed| <= sum |a_k|``, ``|v0_dot| <= sum |a_k| w_k`` and
    ``|omega0| <= |turn_rate| + sum |c_k|`` (:meth:`speed_range`, :meth:`max_speed_rate`,
    :meth:`max_turn_rate`). The position has no closed form: it is integrated by Gauss-Legendre
    quadrature over panels of :data:`PANEL` seconds anchored at ``t = 0`` (:data:`PANEL_NODES`
    nodes), then from the panel's start to each time (:data:`PARTIAL_NODES` nodes), so a time's
    position does not depend on which other times are sampled with it.
    """

    speed: float = 1.0
    speed_amplitudes: tuple[float, ...] = ()
    speed_frequencies: tuple[float, ...] = ()
    speed_phases: tuple[float, ...] = ()
    turn_rate: float = 0.0
    turn_amplitudes: tuple[float, ...] = ()
    turn_frequencies: tuple[float, ...] = ()
    turn_phases: tuple[float, ...] = ()
    heading: float = 0.0
    start: tuple[float, float] = (0.0, 0.0)

    PANEL = 0.05
    """Quadrature panel [s]. The error of an ``n``-node rule over ``l`` seconds scales as
    ``(l W)^(2n)`` with ``W`` the fastest rate in ``v0 cos psi0``: at ``l W < 0.25`` (``W`` up to
    5 rad/s) it is below 1e-15 m for both rules, so the positions are exact to rounding."""
    PANEL_NODES = 8
    PARTIAL_NODES = 4
    """Fewer than a panel's: there is one partial interval per sampled time (the cost of sampling)."""

    def __post_init__(self):
        for name in ("speed", "turn_rate", "heading"):
            object.__setattr__(self, name, real(f"HarmonicLeader.{name}", getattr(self, name)))
        for group in ("speed", "turn"):
            values = _harmonics("HarmonicLeader", group, *(getattr(self, f"{group}_{part}")
                                                             for part in ("amplitudes", "frequencies", "phases")))
            for part, v in zip(("amplitudes", "frequencies", "phases"), values, strict=True):
                object.__setattr__(self, f"{group}_{part}", v)
        if not isinstance(self.start, (tuple, list)) or len(self.start) != 2:
            raise ValueError(f"HarmonicLeader.start must be two numbers (x, y) [m], got {self.start!r}")
        object.__setattr__(self, "start", tuple(real(f"HarmonicLeader.start[{k}]", v)
                                                for k, v in enumerate(self.start)))

    def speed_range(self) -> tuple[float, float]:
        """``(min, max)`` that ``v0`` can take [m/s] (the bound ``speed -+ sum |a_k|``)."""
        swing = float(np.sum(np.abs(self.speed_amplitudes)))
        return self.speed - swing, self.speed + swing

    def max_speed_rate(self) -> float:
        """Bound on ``|v0_dot|`` [m/s^2]: ``sum |a_k| w_k``."""
        return float(np.sum(np.abs(self.speed_amplitudes) * np.asarray(self.speed_frequencies)))

    def max_turn_rate(self) -> float:
        """Bound on ``|omega0|`` [rad/s]: ``|turn_rate| + sum |c_k|``."""
        return abs(self.turn_rate) + float(np.sum(np.abs(self.turn_amplitudes)))

    def _speed(self, t):
        return _sinusoids(t, self.speed, self.speed_amplitudes, self.speed_frequencies, self.speed_phases, sin_array)

    def _heading(self, t):
        out = self.heading + self.turn_rate * t
        term = np.empty(t.shape)
        for c, u, q in zip(self.turn_amplitudes, self.turn_frequencies, self.turn_phases, strict=True):
            np.multiply(t, u, out=term)
            term += q
            term[:] = cos_array(term)
            np.subtract(sincos(q)[1], term, out=term)  # exactly 0 at t = 0: psi0(0) is heading to the bit
            term *= c / u
            out += term
        return out

    def _displacement(self, a, b, n_nodes):
        """``int_a^b v0 (cos psi0, sin psi0) ds`` for arrays of interval ends, by ``n_nodes``-point
        Gauss-Legendre: ``(len(a), 2)`` [m]."""
        nodes, weights = _gauss_legendre(n_nodes)
        half = 0.5 * (b - a)
        s = (0.5 * (a + b))[:, None] + half[:, None] * nodes
        v, psi = self._speed(s), self._heading(s)
        return half[:, None] * np.stack([_weighted(v * cos_array(psi), weights),
                                         _weighted(v * sin_array(psi), weights)], axis=1)

    def _position(self, t):
        h = self.PANEL
        k = np.floor(t / h).astype(np.int64)
        # Knot positions summed outward from t = 0, in order, on each side: the sum to knot k is the
        # same whatever range of knots is computed.
        ahead = np.arange(max(int(k.max()), 0))
        behind = np.arange(-1, min(int(k.min()), 0) - 1, -1)
        up = np.cumsum(self._displacement(ahead * h, (ahead + 1) * h, self.PANEL_NODES), axis=0)
        down = -np.cumsum(self._displacement(behind * h, (behind + 1) * h, self.PANEL_NODES), axis=0)
        knots = np.concatenate([down[::-1], np.zeros((1, 2)), up])  # knot j at row j - min(k, 0)
        base = knots[k - min(int(k.min()), 0)]
        return np.asarray(self.start) + base + self._displacement(k * h, t, self.PARTIAL_NODES)

    def _sample(self, t):
        a, w = np.asarray(self.speed_amplitudes), np.asarray(self.speed_frequencies)
        xy = self._position(t)
        omega = _sinusoids(t, self.turn_rate, self.turn_amplitudes, self.turn_frequencies, self.turn_phases, sin_array)
        v_dot = _sinusoids(t, 0.0, a * w, w, self.speed_phases, cos_array)
        return np.stack([xy[:, 0], xy[:, 1], self._heading(t), self._speed(t), omega, v_dot], axis=1)


def _sinusoids(t: np.ndarray, base: float, amplitudes, frequencies, phases, wave) -> np.ndarray:
    """``base + sum_k amplitudes[k] wave(frequencies[k] t + phases[k])`` over an array of times ``t`` [s]
    (``wave``: :func:`~nmr_env.detmath.sin_array` or ``cos_array``), one harmonic at a time: a leader
    has few harmonics and many times."""
    out = np.full(t.shape, float(base))
    term = np.empty(t.shape)
    for amp, freq, phase in zip(amplitudes, frequencies, phases, strict=True):
        np.multiply(t, freq, out=term)
        term += phase
        term[:] = wave(term)
        term *= amp
        out += term
    return out


def _weighted(values: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``values @ weights`` summed column after column in order: a BLAS product's order and
    fused multiply-adds depend on the CPU."""
    out = values[:, 0] * weights[0]
    for k in range(1, weights.size):
        out = out + values[:, k] * weights[k]
    return out


@functools.cache
def _gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes (ascending) and weights of the ``n``-point Gauss-Legendre rule on ``[-1, 1]``.

    Newton's iteration on the three-term recurrence of ``P_n``, in plain IEEE arithmetic from
    the classical starting points ``cos(pi (k - 1/4) / (n + 1/2))``: numpy's ``leggauss`` takes
    an eigensolver's result, whose last bits depend on the LAPACK build and the CPU."""
    nodes, weights = np.empty(n), np.empty(n)
    for k in range(n):
        x = sincos(math.pi * (k + 0.75) / (n + 0.5))[1]
        for _ in range(100):
            p0, p1 = 1.0, x
            for j in range(2, n + 1):
                p0, p1 = p1, ((2 * j - 1) * x * p1 - (j - 1) * p0) / j
            dp = n * (x * p1 - p0) / (x * x - 1.0)
            step = p1 / dp
            x -= step
            if abs(step) <= 1e-17:
                break
        p0, p1 = 1.0, x
        for j in range(2, n + 1):
            p0, p1 = p1, ((2 * j - 1) * x * p1 - (j - 1) * p0) / j
        dp = n * (x * p1 - p0) / (x * x - 1.0)
        nodes[k] = x
        weights[k] = 2.0 / ((1.0 - x * x) * dp * dp)
    order = np.argsort(nodes)
    return nodes[order], weights[order]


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
        v = hypot_array(xd, yd)
        psi = np.unwrap(atan2_array(yd, xd))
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
    "harmonic": HarmonicLeader,
}


def make_leader(spec: str | Leader | Callable, **kwargs) -> Leader:
    """A leader from a name (``paper``, ``circle``, ``figure_eight``, ``straight``, ``harmonic``), an
    instance, or a callable (wrapped in :class:`CallableLeader`)."""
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
