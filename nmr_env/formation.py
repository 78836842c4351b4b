"""Formation geometry, errors, constraints and barrier functions (paper eqs. 4-9, 12-17).

Block header
------------
Inputs      follower pose ``(x_i, y_i, psi_i)``, parent pose ``(x_j, y_j, psi_j)``, follower
            speed ``v_i`` and parent speed ``v_j`` (signed) [m, rad, m/s].
Outputs     distance ``d`` (4) [m], bearing ``phi`` (5)-(6) [rad] -- where the parent sits in
            the follower's own frame, 0 = straight ahead --, ``gamma = phi + psi_i - psi_j``,
            errors ``z_d = d - d_des``, ``z_phi = phi - phi_des`` (9, with psi read as phi),
            their rates (12)-(13), barrier Lyapunov values (14)-(15) and the kinematic
            virtual controls (16)-(17).
Parameters  :class:`FormationSpec`: topology, desired geometry, constraints (7)-(8) and the
            barrier bounds ``kb_d = min(d_con - d_des, d_des - d_col)``,
            ``kb_phi = phi_con - |phi_des|`` (SPEC [fix]).

Robot index 0 is the leader; followers are 1..n and ``parents[i-1]`` is follower i's parent.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from . import detmath
from .checks import reals
from .jit import CACHED, HOT, HOT_INLINE

__all__ = [
    "FORMATION_NPARAM",
    "FormationSpec",
    "barrier_value",
    "bearing_cos_sin",
    "bearing_terms",
    "blf_capped_sum",
    "blf_ratio",
    "closest_pair",
    "constraint_violated",
    "error_rates",
    "geometry",
    "parent_in_frame",
    "place_behind",
    "relative_geometry",
    "relative_heading",
    "relative_pose",
    "virtual_controls",
]

# Per-follower row of the formation parameters the compiled kernels read.
F_DDES, F_PHIDES, F_DCOL, F_DCON, F_PHICON, F_KBD, F_KBPHI = range(7)
FORMATION_NPARAM = 7


# ---------------------------------------------------------------------------
# Compiled scalar kernels.
# ---------------------------------------------------------------------------


@njit(**HOT_INLINE)
def wrap_angle(a):
    """Angle wrapped to ``[-pi, pi)``."""
    return a - 2.0 * math.pi * math.floor((a + math.pi) * (0.5 / math.pi))


@njit(**HOT_INLINE)
def parent_in_frame(xi, yi, cos_i, sin_i, xj, yj):
    """Parent position in follower i's body frame: ``(x~, y~, d)`` of eqs. (4)-(5); the bearing is
    ``phi = atan2(y~, x~)``."""
    dx = xj - xi
    dy = yj - yi
    return cos_i * dx + sin_i * dy, -sin_i * dx + cos_i * dy, math.sqrt(dx * dx + dy * dy)


@njit(**HOT_INLINE)
def bearing_cos_sin(xt, yt, d):
    """``(cos phi, sin phi)`` of the bearing (5) from the parent's position ``(x~, y~)`` in the
    follower's frame (6) and ``d`` (4): ``cos phi = x~ / d``, no trigonometric call."""
    if d > 0.0:
        return xt / d, yt / d
    return 1.0, 0.0  # atan2(0, 0) = 0


@njit(**HOT_INLINE)
def relative_heading(phi, cos_phi, sin_phi, psii, cos_i, sin_i, psij, cos_j, sin_j):
    """``(gamma, cos gamma, sin gamma)`` of ``gamma = phi + psi_i - psi_j`` (wrapped), the cosine and
    sine by the angle-sum identities (no trigonometric call). ``psi_j`` is the parent heading the
    follower knows (:mod:`nmr_env.stages.communicate`)."""
    cr = cos_i * cos_j + sin_i * sin_j
    sr = sin_i * cos_j - cos_i * sin_j
    return wrap_angle(phi + psii - psij), cos_phi * cr - sin_phi * sr, sin_phi * cr + cos_phi * sr


@njit(**HOT_INLINE)
def bearing_terms(phi, xt, yt, d, psii, cos_i, sin_i, psij, cos_j, sin_j):
    """``(gamma, cos phi, sin phi, cos gamma, sin gamma)`` from the bearing ``phi`` (eq. 6):
    :func:`bearing_cos_sin` and :func:`relative_heading`."""
    cp, sp = bearing_cos_sin(xt, yt, d)
    gamma, cg, sg = relative_heading(phi, cp, sp, psii, cos_i, sin_i, psij, cos_j, sin_j)
    return gamma, cp, sp, cg, sg


@njit(**HOT)
def relative_pose(xi, yi, psii, cos_i, sin_i, xj, yj, psij, cos_j, sin_j):
    """Eqs. (4)-(6) given the headings' cosines and sines.

    Returns ``(d, phi, gamma, cos phi, sin phi, cos gamma, sin gamma)``
    (:func:`parent_in_frame`, ``atan2``, :func:`bearing_terms`; the engine runs the same three
    steps with the ``atan2`` of four followers in one call).
    """
    xt, yt, d = parent_in_frame(xi, yi, cos_i, sin_i, xj, yj)
    phi = detmath.atan2(yt, xt)
    gamma, cp, sp, cg, sg = bearing_terms(phi, xt, yt, d, psii, cos_i, sin_i, psij, cos_j, sin_j)
    return d, phi, gamma, cp, sp, cg, sg


@njit(**CACHED)
def relative_geometry(xi, yi, psii, xj, yj, psij):
    """``(d, phi, gamma)`` of follower i with respect to its parent j (eqs. 4-6)."""
    sin_i, cos_i = detmath.sincos(psii)
    sin_j, cos_j = detmath.sincos(psij)
    d, phi, gamma, _, _, _, _ = relative_pose(xi, yi, psii, cos_i, sin_i, xj, yj, psij, cos_j, sin_j)
    return d, phi, gamma


@njit(**CACHED)
def error_rates(d, phi, gamma, v, omega, v_j):
    """``(z_d_dot, z_phi_dot)`` of eqs. (12)-(13)."""
    sp, cp = detmath.sincos(phi)
    sg, cg = detmath.sincos(gamma)
    zd_dot = -v * cp + v_j * cg
    zphi_dot = -omega + (v * sp - v_j * sg) / d
    return zd_dot, zphi_dot


@njit(**HOT)
def barrier_value(z, kb):
    """Log-type BLF ``0.5 log(kb^2 / (kb^2 - z^2))`` of eqs. (14)-(15); ``inf`` outside ``|z| < kb``."""
    gap = kb * kb - z * z
    if gap <= 0.0:
        return math.inf
    return 0.5 * detmath.log(kb * kb / gap)


@njit(**HOT_INLINE)
def blf_ratio(z_d, kb_d, z_phi, kb_phi, limit):
    """``(q, uncapped)`` with ``q = kb_d^2 / (kb_d^2 - z_d^2) * kb_phi^2 / (kb_phi^2 - z_phi^2)``:
    when ``uncapped``, :func:`blf_capped_sum` is ``log(q) / 2`` (one logarithm for both terms).
    ``limit = exp(2 cap)``: a term is capped when its ratio reaches it."""
    gap_d = kb_d * kb_d - z_d * z_d
    gap_phi = kb_phi * kb_phi - z_phi * z_phi
    r_d = kb_d * kb_d / gap_d
    r_phi = kb_phi * kb_phi / gap_phi
    uncapped = gap_d > 0.0 and gap_phi > 0.0 and r_d < limit and r_phi < limit
    return (r_d * r_phi if uncapped else 1.0), uncapped


@njit(**HOT)
def blf_limit(cap):
    """The BLF ratio ``kb^2 / (kb^2 - z^2)`` at which ``V = log(ratio) / 2`` reaches ``cap``."""
    return detmath.exp(2.0 * cap)


@njit(**HOT)
def blf_capped_sum(z_d, kb_d, z_phi, kb_phi, cap):
    """``min(V(z_d), cap) + min(V(z_phi), cap)`` with ``V`` = :func:`barrier_value` (the reward's
    barrier term), with one logarithm instead of two when neither term is capped."""
    q, uncapped = blf_ratio(z_d, kb_d, z_phi, kb_phi, blf_limit(cap))
    if uncapped:
        return 0.5 * detmath.log(q)
    return min(barrier_value(z_d, kb_d), cap) + min(barrier_value(z_phi, kb_phi), cap)


@njit(**HOT_INLINE)
def barrier_gradient(z, kb):
    """``z / (kb^2 - z^2)``: the BLF's derivative, the barrier term of the controls (30)-(31)."""
    return z / (kb * kb - z * z)


@njit(**HOT_INLINE)
def virtual_controls(d, cos_phi, sin_phi, cos_gamma, sin_gamma, v, v_j, z_d, z_phi, k_d, k_phi):
    """Kinematic virtual controls ``(alpha_v, alpha_omega)`` of eqs. (16)-(17).

    They make (12)-(13) read ``z_d_dot = -k_d z_d``, ``z_phi_dot = -k_phi z_phi`` when
    ``v = alpha_v`` and ``omega = alpha_omega``; ``cos phi > 0`` inside the constraint set.
    The angles enter through their cosines and sines (:func:`relative_pose` gives them).
    """
    alpha_v = (v_j * cos_gamma + k_d * z_d) / cos_phi
    alpha_omega = (v * sin_phi - v_j * sin_gamma) / d + k_phi * z_phi
    return alpha_v, alpha_omega


@njit(**HOT_INLINE)
def constraint_violated(d, phi, d_col, d_con, phi_con):
    """Whether (7)-(8) fail: ``d_col < d < d_con``, ``|phi| < phi_con`` (``F_DCOL``, ``F_DCON``,
    ``F_PHICON`` of a follower row)."""
    return not (d_col < d < d_con and abs(phi) < phi_con)


# ---------------------------------------------------------------------------
# Batch API.
# ---------------------------------------------------------------------------


@njit(**CACHED)
def _geometry_batch(f, p, out):
    for k in range(f.shape[0]):
        out[k, 0], out[k, 1], out[k, 2] = relative_geometry(f[k, 0], f[k, 1], f[k, 2], p[k, 0], p[k, 1], p[k, 2])


def geometry(follower: np.ndarray, parent: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(d, phi, gamma)`` for poses with a leading batch axis: ``(..., 3)`` rows ``(x, y, psi)``.

    A batch loop over :func:`relative_geometry`, the kernel the engine measures with.
    """
    f, p = np.broadcast_arrays(np.asarray(follower, np.float64), np.asarray(parent, np.float64))
    shape = f.shape[:-1]
    out = np.empty((int(np.prod(shape)), 3))
    _geometry_batch(np.ascontiguousarray(f.reshape(-1, 3)), np.ascontiguousarray(p.reshape(-1, 3)), out)
    return out[:, 0].reshape(shape), out[:, 1].reshape(shape), out[:, 2].reshape(shape)


@njit(**CACHED)
def _violations_batch(d, phi, rows, out):
    for i in range(d.shape[0]):
        out[i] = constraint_violated(d[i], phi[i], rows[i, F_DCOL], rows[i, F_DCON], rows[i, F_PHICON])


def _per_follower(name: str, value, n: int) -> np.ndarray:
    arr = reals(name, value)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have one entry per follower ({n}), got shape {arr.shape}")
    return arr


@dataclass(frozen=True)
class FormationSpec:
    """Topology, desired formation and constraints (7)-(8) for ``n`` followers.

    Args:
        n_followers: number of followers (robots 1..n; robot 0 is the leader).
        parents: parent of each follower, ``parents[i-1]`` in ``0..n``; default chain
            ``parent(i) = i - 1``. Any tree rooted at the leader is allowed.
        d_des, phi_des: desired distance [m] and bearing [rad], scalar or per follower.
        d_col, d_con: collision and connectivity distances [m] of (7).
        phi_con: bearing limit [rad] of (8), ``< pi/2``.
    """

    n_followers: int = 4
    parents: tuple[int, ...] | None = None
    d_des: float | Sequence[float] = 4.0
    phi_des: float | Sequence[float] = 0.0
    d_col: float | Sequence[float] = 3.0
    d_con: float | Sequence[float] = 5.0
    phi_con: float | Sequence[float] = 1.0
    _rows: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        n = self.n_followers
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n_followers must be a positive integer, got {n!r}")
        if self.parents is None:
            parents = tuple(range(n))
        else:
            raw = tuple(self.parents)
            bad = [p for p in raw if isinstance(p, bool) or not float(p).is_integer()]
            if bad:
                raise ValueError(f"parents must be integers, got {bad} in {raw}")
            parents = tuple(int(p) for p in raw)
        object.__setattr__(self, "parents", parents)
        _check_tree(parents, n)
        d_des = _per_follower("d_des", self.d_des, n)
        phi_des = _per_follower("phi_des", self.phi_des, n)
        d_col = _per_follower("d_col", self.d_col, n)
        d_con = _per_follower("d_con", self.d_con, n)
        phi_con = _per_follower("phi_con", self.phi_con, n)
        for i in range(n):
            if not 0.0 <= d_col[i] < d_des[i] < d_con[i]:
                raise ValueError(
                    f"follower {i + 1}: infeasible distance constraint, need 0 <= d_col < d_des < d_con, "
                    f"got d_col={d_col[i]}, d_des={d_des[i]}, d_con={d_con[i]}"
                )
            if not 0.0 < phi_con[i] < math.pi / 2:
                raise ValueError(
                    f"follower {i + 1}: phi_con must lie in (0, pi/2), got {phi_con[i]} "
                    "(cos phi must stay positive for eq. 16)"
                )
            if not abs(phi_des[i]) < phi_con[i]:
                raise ValueError(
                    f"follower {i + 1}: infeasible bearing, need |phi_des| < phi_con, "
                    f"got phi_des={phi_des[i]}, phi_con={phi_con[i]}"
                )
        kb_d = np.minimum(d_con - d_des, d_des - d_col)
        kb_phi = phi_con - np.abs(phi_des)
        rows = np.stack([d_des, phi_des, d_col, d_con, phi_con, kb_d, kb_phi], axis=1)
        rows.setflags(write=False)
        object.__setattr__(self, "_rows", rows)

    @property
    def rows(self) -> np.ndarray:
        """``(n, 7)`` kernel rows ``(d_des, phi_des, d_col, d_con, phi_con, kb_d, kb_phi)``."""
        return self._rows

    @property
    def kb_d(self) -> np.ndarray:
        return self._rows[:, F_KBD]

    @property
    def kb_phi(self) -> np.ndarray:
        return self._rows[:, F_KBPHI]

    def errors(self, d: np.ndarray, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(z_d, z_phi)`` for per-follower ``d``, ``phi`` (last axis = follower)."""
        return np.asarray(d) - self._rows[:, F_DDES], np.asarray(phi) - self._rows[:, F_PHIDES]

    def violations(self, d: np.ndarray, phi: np.ndarray) -> np.ndarray:
        """Boolean mask of followers outside (7)-(8) (the engine's :func:`constraint_violated`)."""
        d = np.ascontiguousarray(np.broadcast_to(np.asarray(d, np.float64), (self.n_followers,)))
        phi = np.ascontiguousarray(np.broadcast_to(np.asarray(phi, np.float64), (self.n_followers,)))
        out = np.empty(self.n_followers, dtype=np.bool_)
        _violations_batch(d, phi, np.ascontiguousarray(self._rows), out)
        return out

    def topological_order(self) -> list[int]:
        """Followers (1-based) ordered so that every parent comes before its children."""
        order, placed = [], {0}
        while len(order) < self.n_followers:
            for i, p in enumerate(self.parents, start=1):
                if i not in placed and p in placed:
                    order.append(i)
                    placed.add(i)
        return order

    def infeasibility(self, poses: np.ndarray, contact: float = 0.0) -> str | None:
        """Why ``poses`` (``(n + 1, 3)``, leader first) cannot start an episode, or ``None``.

        A start must satisfy (7)-(8), lie inside the barrier set ``|z| < kb`` (the tighter of
        the two for asymmetric constraints, where the BLF laws stop being defined) and keep every
        two robots at least ``contact`` [m] apart (two body radii).
        """
        poses = np.asarray(poses, np.float64)
        if poses.shape != (self.n_followers + 1, 3):
            raise ValueError(f"poses must have shape {(self.n_followers + 1, 3)}, got {poses.shape}")
        d, phi, _ = geometry(poses[1:], poses[list(self.parents)])
        bad = np.flatnonzero(self.violations(d, phi))
        if bad.size:
            i = int(bad[0])
            r = self._rows[i]
            return (f"initial pose of follower {i + 1} violates the constraints: d={d[i]:.4g} m "
                    f"(need {r[F_DCOL]:g} < d < {r[F_DCON]:g}), phi={phi[i]:.4g} rad "
                    f"(need |phi| < {r[F_PHICON]:g}) relative to robot {self.parents[i]}")
        z_d, z_phi = self.errors(d, phi)
        outside = np.flatnonzero((np.abs(z_d) >= self.kb_d) | (np.abs(z_phi) >= self.kb_phi))
        if outside.size:
            i = int(outside[0])
            return (f"initial pose of follower {i + 1} is outside the barrier set: |z_d|={abs(z_d[i]):.4g} "
                    f"(need < kb_d={self.kb_d[i]:g}), |z_phi|={abs(z_phi[i]):.4g} (need < kb_phi={self.kb_phi[i]:g})")
        pair = closest_pair(poses[:, :2])
        if pair[2] < contact:
            return (f"initial poses of robots {pair[0]} and {pair[1]} are {pair[2]:.4g} m apart, closer than two body "
                    f"radii ({contact:g} m)")
        return None

    def desired_positions(self) -> np.ndarray:
        """``(n + 1, 2)`` positions [m] of the formation at rest in the leader's frame (leader
        first, at the origin, heading 0): follower ``i`` sits where its parent appears at
        ``(d_des, phi_des)`` (4)-(5), every robot with the leader's heading (a straight leader)."""
        pos = np.zeros((self.n_followers + 1, 2))
        for i in self.topological_order():
            r = self._rows[i - 1]
            pos[i] = pos[self.parents[i - 1]] - r[F_DDES] * np.array(detmath.sincos(r[F_PHIDES])[::-1])
        return pos

    def check_spacing(self, contact: float) -> None:
        """Raise ``ValueError`` when two robots' desired positions (:meth:`desired_positions`) lie
        closer than ``contact`` [m] (two body radii): the formation asks them to collide."""
        i, j, dist = closest_pair(self.desired_positions())
        if dist < contact:
            who = "the leader" if i == 0 else f"follower {i}"
            raise ValueError(
                f"the desired positions of {who} and follower {j} are {dist:.4g} m apart, closer than two body radii "
                f"({contact:g} m; robot_radius): give them distinct phi_des or d_des (parents {self.parents})")

    def check_poses(self, poses: np.ndarray, contact: float = 0.0) -> None:
        """Raise ``ValueError`` saying why ``poses`` cannot start an episode (see :meth:`infeasibility`)."""
        reason = self.infeasibility(poses, contact)
        if reason is not None:
            raise ValueError(reason)


def _check_tree(parents: tuple[int, ...], n: int) -> None:
    if len(parents) != n:
        raise ValueError(f"parents must have one entry per follower ({n}), got {len(parents)}: {parents}")
    for i, p in enumerate(parents, start=1):
        if not 0 <= p <= n or p == i:
            raise ValueError(f"follower {i} has invalid parent {p}; parents must be in 0..{n} and not itself")
    for i in range(1, n + 1):
        seen, j = set(), i
        while j != 0:
            if j in seen:
                raise ValueError(f"parents {parents} contain a cycle through follower {i}; need a tree rooted at 0")
            seen.add(j)
            j = parents[j - 1]


def closest_pair(points: np.ndarray) -> tuple[int, int, float]:
    """``(i, j, distance)`` of the two closest of ``points`` ``(m, 2)`` [m], ``i < j`` (``inf`` for
    fewer than two)."""
    points = np.asarray(points, np.float64)
    if len(points) < 2:
        return 0, 0, math.inf
    dist = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=-1)
    dist[np.tril_indices(len(points))] = np.inf
    i, j = np.unravel_index(int(np.argmin(dist)), dist.shape)
    return int(i), int(j), float(dist[i, j])


def place_behind(
    spec: FormationSpec,
    leader_pose: Sequence[float],
    spacing: Sequence[float],
    headings: Sequence[float],
) -> np.ndarray:
    """Initial poses with follower i ``spacing[i]`` behind its parent along ``-(psi0 + phi_des[i])``
    (SPEC section 5; the paper's followers have ``phi_des = 0``: straight behind), so that siblings
    with distinct bearings start apart.

    Returns ``(n + 1, 3)`` poses, leader first. Parents are placed before their children.
    """
    n = spec.n_followers
    spacing = _per_follower("spacing", spacing, n)
    headings = _per_follower("headings", headings, n)
    poses = np.zeros((n + 1, 3))
    poses[0] = leader_pose
    for i in spec.topological_order():
        # psi0 + 0.0 is psi0 exactly: the paper's poses are unchanged
        along = leader_pose[2] + spec.rows[i - 1, F_PHIDES]
        back = -np.array(detmath.sincos(along)[::-1])
        poses[i, :2] = poses[spec.parents[i - 1], :2] + spacing[i - 1] * back
        poses[i, 2] = headings[i - 1]
    return poses
