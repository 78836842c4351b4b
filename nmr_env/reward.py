"""The agents' reward: named terms, each a small function, weighted by :class:`RewardWeights`.

Per agent and control period (means over its physics samples, from the ``call_*`` rows of
:mod:`nmr_env.layout`)::

    r = -( error      * mean((z_d/kb_d)^2 + (z_phi/kb_phi)^2)
         + barrier    * mean(V_11 + V_12)          # BLFs (14)-(15), each capped at 10
         + trigger    * (events in the period)     # both channels
         + effort     * |a|^2                      # a = residual / residual_limit
         + smoothness * |a - a_prev|^2             # a_prev = 0 at the first step
         + comm       * (messages on the link in the period) )
        - violation  * [this follower ended the episode]

(:data:`REWARD_TERMS` lists them in the field order of :class:`RewardWeights`: ``violation``
before ``smoothness``.)

:class:`RewardWeights` has one field per term.
Every step the engine writes each weighted term's contribution ``-w_k c_k`` (``Engine.reward_terms``)
and their sum over the episode (``Engine.episode_reward_terms``), which the env reports at the end
of an episode as ``info[agent]["reward_terms"]`` and training logs as ``reward/<term>``. Adding a
term is a field here, its function and its line in :func:`reward_team` (``docs/architecture.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numba import njit

from .jit import HOT
from .layout import R, named_constants

__all__ = ["REWARD_TERMS", "RT", "RewardWeights", "reward_team"]


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the per-agent reward, one per term (module docstring).

    The defaults are those the shipped policy was trained with (``configs/ppo_residual.yaml``):
    with ``error = 1`` most of the expert's return was trigger cost, and a violation penalty of
    10 cost less than the rest of an episode, so a policy could learn to end episodes early.
    """

    error: float = 20.0
    """On the mean of ``(z_d/kb_d)^2 + (z_phi/kb_phi)^2`` over the control period."""
    barrier: float = 0.1
    """On the mean BLF value ``V_11 + V_12`` (14)-(15), capped at 10 each."""
    trigger: float = 0.01
    """Per trigger event (either channel) during the control period."""
    effort: float = 0.001
    """On ``|a|^2`` of the normalised residual action."""
    violation: float = 200.0
    """Subtracted once from the follower that ends the episode (see Episode End); larger than what
    the rest of an episode costs, so ending early never pays."""
    smoothness: float = 0.0
    """On ``|a - a_prev|^2``, the change of the normalised residual since the last agent step: a
    residual that moves every period moves the command, and so triggers events."""
    comm: float = 0.0
    """Per message the parent sent to the follower in the period (:mod:`nmr_env.channel`): the
    communication budget."""

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"reward weight {f.name} must be a finite number >= 0, got {v!r}")

    def as_array(self) -> np.ndarray:
        """The weights in :data:`REWARD_TERMS` order."""
        return np.array([float(getattr(self, name)) for name in REWARD_TERMS])


REWARD_TERMS = tuple(f.name for f in fields(RewardWeights))
RT = named_constants("nmr_env.reward.RT", {name: k for k, name in enumerate(REWARD_TERMS)})
"""Index of every term (a module-level constant in compiled code)."""
N_TERMS = len(REWARD_TERMS)


# Each term's weighted cost w_k c_k of one follower and control period. The products keep the
# order of operations of the reward as it was first written (w * sum / n, not w * mean), so
# returns are reproduced to the bit.
@njit(**HOT)
def _cost_error(w, q, n_samples):
    return w * q[R.call_err] / n_samples


@njit(**HOT)
def _cost_barrier(w, q, n_samples):
    return w * q[R.call_blf] / n_samples


@njit(**HOT)
def _cost_trigger(w, q):
    return w * q[R.call_events]


@njit(**HOT)
def _cost_effort(w, a_v, a_w):
    return w * (a_v * a_v + a_w * a_w)


@njit(**HOT)
def _cost_smoothness(w, d_v, d_w):
    return w * (d_v * d_v + d_w * d_w)


@njit(**HOT)
def _cost_violation(w, q):
    return w if q[R.stopped] > 0.0 else 0.0


@njit(**HOT)
def _cost_comm(w, q):
    return w * q[R.call_comm]


@njit(**HOT)
def reward_team(lanes, weights, scale, prev_residual, terms, episode_terms, reward):
    """One team's reward of the last call: ``lanes`` ``(n, W)`` its rows, ``weights`` in
    :data:`REWARD_TERMS` order, ``scale`` the residual limits (``a = residual / scale``).

    Writes ``terms`` ``(n, N_TERMS)`` (each term's contribution ``-w_k c_k``), adds them to
    ``episode_terms``, writes ``reward`` ``(n,)`` and remembers the residual in ``prev_residual``
    for the next call's smoothness term.
    """
    for i in range(lanes.shape[0]):
        q = lanes[i]
        ns = max(q[R.call_samples], 1.0)
        a_v = q[R.res_v] / scale[0]
        a_w = q[R.res_omega] / scale[1]
        d_v = a_v - prev_residual[i, 0] / scale[0]
        d_w = a_w - prev_residual[i, 1] / scale[1]
        t = terms[i]
        t[RT.error] = _cost_error(weights[RT.error], q, ns)
        t[RT.barrier] = _cost_barrier(weights[RT.barrier], q, ns)
        t[RT.trigger] = _cost_trigger(weights[RT.trigger], q)
        t[RT.effort] = _cost_effort(weights[RT.effort], a_v, a_w)
        t[RT.smoothness] = _cost_smoothness(weights[RT.smoothness], d_v, d_w)
        t[RT.violation] = _cost_violation(weights[RT.violation], q)
        t[RT.comm] = _cost_comm(weights[RT.comm], q)
        rew = -(t[RT.error] + t[RT.barrier] + t[RT.trigger] + t[RT.effort] + t[RT.smoothness] + t[RT.comm])
        rew -= t[RT.violation]
        reward[i] = rew
        for k in range(t.shape[0]):
            t[k] = -t[k]
            episode_terms[i, k] += t[k]
        prev_residual[i, 0] = q[R.res_v]
        prev_residual[i, 1] = q[R.res_omega]
