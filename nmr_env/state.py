"""The global state of a team, for centralised critics (PettingZoo's ``state()``): one table.

The state is the leader's entries (:data:`LEADER_STATE`) and then, follower by follower in agent
order, the entries of :data:`FOLLOWER_STATE`: ``5 + 10 n`` float32 numbers. Positions are
relative to the leader (the formation's frame of reference moves with it); headings are cosines
and sines; errors are normalised by the barrier bounds like the agents' observation; the held
torques are scaled by ``tau_scale``; ``time`` is the elapsed fraction of the episode.
:func:`team_state` computes it from the engine's rows for a batch of teams, so the env and the
vector env share it.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from .detmath import cos_array, sin_array
from .layout import R

__all__ = ["FOLLOWER_STATE", "LEADER_STATE", "state_size", "state_space", "state_table", "team_state"]

_INF = math.inf
# (name, low, high, unit, meaning)
LEADER_STATE = (
    ("time", 0.0, _INF, "-", "elapsed time / episode_seconds"),
    ("leader_v", -_INF, _INF, "-", "leader's signed speed / v_scale"),
    ("leader_omega", -_INF, _INF, "-", "leader's angular velocity / omega_scale"),
    ("leader_cos", -1.0, 1.0, "-", "cos of the leader's heading"),
    ("leader_sin", -1.0, 1.0, "-", "sin of the leader's heading"),
)
FOLLOWER_STATE = (
    ("dx", -_INF, _INF, "m", "x - x_leader"),
    ("dy", -_INF, _INF, "m", "y - y_leader"),
    ("cos_psi", -1.0, 1.0, "-", "cos of the heading"),
    ("sin_psi", -1.0, 1.0, "-", "sin of the heading"),
    ("v", -_INF, _INF, "-", "v / v_scale"),
    ("omega", -_INF, _INF, "-", "omega / omega_scale"),
    ("z_d", -1.0, 1.0, "-", "z_d / kb_d (clipped)"),
    ("z_phi", -1.0, 1.0, "-", "z_phi / kb_phi (clipped)"),
    ("u_v", -_INF, _INF, "-", "held torque u_v / tau_scale"),
    ("u_omega", -_INF, _INF, "-", "held torque u_omega / tau_scale"),
)
F32_MAX = 3.0e38


def state_size(n_followers: int) -> int:
    return len(LEADER_STATE) + len(FOLLOWER_STATE) * n_followers


def state_space(n_followers: int) -> spaces.Box:
    """The ``Box`` of one team's state."""
    low = [e[1] for e in LEADER_STATE] + [e[1] for e in FOLLOWER_STATE] * n_followers
    high = [e[2] for e in LEADER_STATE] + [e[2] for e in FOLLOWER_STATE] * n_followers
    return spaces.Box(np.array(low, np.float32), np.array(high, np.float32), dtype=np.float32)


def state_table() -> str:
    """The markdown table of the state (the env docstring's)."""
    lines = ["| Num | State | Unit |", "|-----|-------|------|"]
    k = len(LEADER_STATE)
    for i, e in enumerate(LEADER_STATE):
        lines.append(f"| {i} | {e[4]} | {e[3]} |")
    for j, e in enumerate(FOLLOWER_STATE):
        lines.append(f"| {k} + 10 i + {j} | follower i (0-based): {e[4]} | {e[3]} |")
    return "\n".join(lines)


def team_state(lanes: np.ndarray, leader: np.ndarray, time_fraction: np.ndarray, scales) -> np.ndarray:
    """``(B, state_size)`` float32 states of ``B`` teams.

    Args:
        lanes: ``(B, n, N_PERSISTENT)`` engine rows.
        leader: ``(B, 6)`` each team's leader row now (``x, y, psi, v, omega, v_dot``).
        time_fraction: ``(B,)`` elapsed time over the episode length.
        scales: ``(v_scale, omega_scale, tau_scale)``.
    """
    v_scale, omega_scale, tau_scale = scales
    B, n = lanes.shape[:2]
    out = np.empty((B, state_size(n)))
    out[:, 0] = time_fraction
    out[:, 1] = leader[:, 3] / v_scale
    out[:, 2] = leader[:, 4] / omega_scale
    out[:, 3] = cos_array(leader[:, 2])
    out[:, 4] = sin_array(leader[:, 2])
    f = out[:, len(LEADER_STATE):].reshape(B, n, len(FOLLOWER_STATE))
    f[..., 0] = lanes[..., R.x] - leader[:, None, 0]
    f[..., 1] = lanes[..., R.y] - leader[:, None, 1]
    f[..., 2] = cos_array(lanes[..., R.psi])
    f[..., 3] = sin_array(lanes[..., R.psi])
    f[..., 4] = lanes[..., R.v] / v_scale
    f[..., 5] = lanes[..., R.omega] / omega_scale
    with np.errstate(invalid="ignore", divide="ignore"):
        f[..., 6] = np.clip(lanes[..., R.z_d] / lanes[..., R.kb_d], -1.0, 1.0)
        f[..., 7] = np.clip(lanes[..., R.z_phi] / lanes[..., R.kb_phi], -1.0, 1.0)
    f[..., 8] = lanes[..., R.u_v] / tau_scale
    f[..., 9] = lanes[..., R.u_omega] / tau_scale
    # a diverged team's state stays finite and inside the Box (as its observation does)
    np.nan_to_num(out, copy=False, nan=0.0, posinf=F32_MAX, neginf=-F32_MAX)
    np.clip(out, -F32_MAX, F32_MAX, out=out)
    return out.astype(np.float32)
