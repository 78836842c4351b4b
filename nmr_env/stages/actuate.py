"""Stage 4, actuate: the event-triggered actuator channel (26)-(29).

Per lane and channel, the command ``cmd = w + residual`` (``w`` from :mod:`~nmr_env.stages.control`)
passes the trigger rule (:mod:`nmr_env.trigger`); on an event the held torque ``u`` becomes ``cmd``.
Rows written: ``cmd_v``, ``cmd_omega`` (of running lanes), ``u_v``, ``u_omega``, the rule's state
``eta_v``, ``eta_omega`` and the sample's ``event_v``, ``event_omega``.

With ``scaled`` (an agent that chooses its trigger, ``EnvConfig.trigger_action``) each channel's
threshold is multiplied by the lane's ``th_scale_*``: the rule sees the gap ``|cmd - u|`` divided
by it. Without, the rule runs on the gap itself (a division by 1 could move its last bit).
"""

from __future__ import annotations

from numba import njit

from ..jit import HOT
from ..layout import L, R
from ..trigger import dynamic_event, is_stateful, static_event

__all__ = ["actuate"]


@njit(**HOT)
def actuate(sc, code, tp, nl, scaled=False):
    """Trigger rule ``code`` with parameters ``tp`` (:meth:`nmr_env.trigger.TriggerConfig.params`);
    ``scaled``: the thresholds scaled per lane (module docstring).

    A stateless rule and a stateful one run separate loops: the rule is the same for every lane,
    and the stateless loop (the paper's) then neither reads nor writes ``eta``."""
    stateful = is_stateful(code)
    for r in range(nl):
        alive = sc[R.mask * L + r] > 0.0
        first = sc[R.first * L + r] > 0.0
        c_v = sc[R.w_v * L + r] + sc[R.res_v * L + r]
        c_w = sc[R.w_omega * L + r] + sc[R.res_omega * L + r]
        u_v = sc[R.u_v * L + r]
        u_w = sc[R.u_omega * L + r]
        # what the rule compares: the command, or a point whose gap to u is the gap over the scale
        t_v = u_v + (c_v - u_v) / sc[R.th_scale_v * L + r] if scaled else c_v
        t_w = u_w + (c_w - u_w) / sc[R.th_scale_omega * L + r] if scaled else c_w
        if stateful:
            ev_v, eta_v = dynamic_event(t_v, u_v, sc[R.eta_v * L + r], first, tp, c_v)
            ev_w, eta_w = dynamic_event(t_w, u_w, sc[R.eta_omega * L + r], first, tp, c_w)
            sc[R.eta_v * L + r] = eta_v if alive else sc[R.eta_v * L + r]
            sc[R.eta_omega * L + r] = eta_w if alive else sc[R.eta_omega * L + r]
        else:
            ev_v = static_event(code, t_v, u_v, first, tp)
            ev_w = static_event(code, t_w, u_w, first, tp)
        ev_v = alive and ev_v
        ev_w = alive and ev_w
        sc[R.u_v * L + r] = c_v if ev_v else u_v
        sc[R.u_omega * L + r] = c_w if ev_w else u_w
        sc[R.cmd_v * L + r] = c_v if alive else sc[R.cmd_v * L + r]
        sc[R.cmd_omega * L + r] = c_w if alive else sc[R.cmd_omega * L + r]
        sc[R.event_v * L + r] = 1.0 if ev_v else 0.0
        sc[R.event_omega * L + r] = 1.0 if ev_w else 0.0
