"""Stage 3, control: the expert's measurement and its command ``w``.

The controller (:mod:`nmr_env.controller`) reads a block of lanes of the measurement rows
(:data:`nmr_env.layout.MEASUREMENT`: ``meas[MEAS.d, j]`` is row ``R.d``, as the stages wrote it).
:func:`measure_fixed` writes the sample period once per call; :func:`control` calls the kernel and
records its command (``w_v``, ``w_omega``) for the lanes whose team runs. Lanes of stopped teams keep
their controller state: it is set aside around the call.
"""

from __future__ import annotations

from numba import njit

from ..controller import MEAS_SIZE, OUT_WOMEGA, OUT_WV, controller_at
from ..jit import HOT
from ..layout import MEAS_END, MEAS_FIRST, L, R

__all__ = ["control", "measure_fixed", "measurement"]

@njit(**HOT)
def measure_fixed(sc, nl, dt):
    """The measurement row that stays fixed over a call: ``dt`` (the barrier bounds are the
    formation's rows; the other rows are written by the stages at every sample)."""
    for r in range(nl):
        sc[R.dt * L + r] = dt


@njit(**HOT)
def measurement(sc):
    """The block's measurement rows as the controller's ``(MEAS_SIZE, LANES)`` array (a view)."""
    return sc[MEAS_FIRST * L:MEAS_END * L].reshape(MEAS_SIZE, L)


@njit(**HOT)
def control(ctrl, params, sc, me, ctl, saved, out, nl, any_dead):
    """The expert's command for every running lane: the kernel at address ``ctrl``
    (:func:`nmr_env.controller.kernel_handle`) called as ``kernel(me, params, ctl, out, nl)``, ``me``
    the block's :func:`measurement`.

    The kernel is made from its address here, where it is called: a first-class function value
    passed on as an argument costs about 50 ns more per call."""
    ns = ctl.shape[0]
    # element loops, not slice assignments: those compile numba's shape-mismatch error message,
    # which took 2.7 s of a cold start
    if any_dead:
        for c in range(ns):
            for r in range(nl):
                saved[c, r] = ctl[c, r]
    for r in range(nl):  # a kernel that leaves a lane alone commands zero there
        out[0, r] = 0.0
        out[1, r] = 0.0
    controller_at(ctrl)(me, params, ctl, out, nl)
    for r in range(nl):
        alive = sc[R.mask * L + r] > 0.0
        sc[R.w_v * L + r] = out[OUT_WV, r] if alive else sc[R.w_v * L + r]
        sc[R.w_omega * L + r] = out[OUT_WOMEGA, r] if alive else sc[R.w_omega * L + r]
    if any_dead:
        for r in range(nl):
            if sc[R.mask * L + r] == 0.0:
                for c in range(ns):
                    ctl[c, r] = saved[c, r]
