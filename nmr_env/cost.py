"""The safety cost beside the reward (Safety-Gymnasium's convention): per agent and control period.

From the ``call_*`` rows of :mod:`nmr_env.layout`, with ``N`` the period's accounted samples::

    cost = over / N + contact / N + violated

- ``over``: samples at which the follower's ``max(|z_d|/kb_d, |z_phi|/kb_phi)`` (true errors)
  exceeds ``cost_margin`` (:class:`nmr_env.env.EnvConfig`, default 0.8);
- ``contact``: samples at which another robot of the team is closer than two body radii;
- ``violated``: 1.0 when the follower was outside (7)-(8) at a sample of the period, or ended the
  episode by diverging (its children, whose measurement of it is then not finite, do not pay).

A follower beyond the margin for the whole period costs 1.0, one that also leaves (7)-(8) 2.0; a
period in which it stays inside the margin, apart from every other robot, costs 0. The env reports
it as ``info[agent]["cost"]`` every step and its sum over the episode as the metric ``cost``
(row ``sum_cost``).
"""

from __future__ import annotations

from numba import njit

from .jit import HOT
from .layout import R

__all__ = ["cost_team"]


@njit(**HOT)
def cost_team(lanes, cost):
    """One team's cost of the last call: writes ``cost`` ``(n,)`` and adds it to each follower's
    ``sum_cost`` (``lanes`` ``(n, W)`` its rows)."""
    for i in range(lanes.shape[0]):
        q = lanes[i]
        n_samples = max(q[R.call_samples], 1.0)
        c = (q[R.call_over] + q[R.call_contact]) / n_samples + q[R.call_violated]
        cost[i] = c
        q[R.sum_cost] += c
