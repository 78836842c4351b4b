"""Stage 3, control: the expert's measurement and its command ``w``.

The controller (:mod:`nmr_env.controller`) reads a block of lanes of the measurement rows
(:data:`nmr_env.layout.MEASUREMENT`: ``meas[MEAS.d, j]`` is row ``R.d``, as the stages wrote it).
:func:`measure_fixed` writes the sample period once per call; :func:`control` calls the kernel and
records the command (``w_v``, ``w_omega``) of the lanes whose team runs. Lanes of stopped teams
keep their controller state: it is set aside around the call.
"""

from __future__ import annotations

from numba import njit

from ..controller import MEAS_SIZE, OUT_WOMEGA, OUT_WV
from ..jit import HOT
from ..layout import L, R

__all__ = ["control", "measure_fixed"]

@njit(**HOT)
def measure_fixed(sc, nl, dt):
    """The measurement row that stays fixed over a call: ``dt`` (the barrier bounds are the
    formation's rows; the other rows are written by the stages at every sample)."""
    for r in range(nl):
        sc[R.dt * L + r] = dt


@njit(**HOT)
def control(ctrl, params, sc, ctl, saved, out, nl, any_dead):
    """The expert's command for every running lane: ``ctrl(meas, params, ctl, out, nl)`` with
    ``meas`` the block's measurement rows (:data:`nmr_env.layout.MEASUREMENT`, a view)."""
    me = sc[R.kb_d * L:(R.kb_d + MEAS_SIZE) * L].reshape(MEAS_SIZE, L)
    ns = ctl.shape[0]
    if any_dead:
        saved[:, :nl] = ctl[:, :nl]
    out[:, :nl] = 0.0  # a kernel that leaves a lane alone commands zero there
    ctrl(me, params, ctl, out, nl)
    o = out.reshape(out.size)
    for r in range(nl):
        alive = sc[R.mask * L + r] > 0.0
        sc[R.w_v * L + r] = o[OUT_WV * L + r] if alive else sc[R.w_v * L + r]
        sc[R.w_omega * L + r] = o[OUT_WOMEGA * L + r] if alive else sc[R.w_omega * L + r]
    if any_dead:
        for r in range(nl):
            if sc[R.mask * L + r] == 0.0:
                for c in range(ns):
                    ctl[c, r] = saved[c, r]
