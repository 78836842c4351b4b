"""The ``Controller`` protocol: how an expert controller plugs into the compiled engine.

A controller runs at every physics sample, so it runs *inside* the compiled loop. It is given
to the engine as a compiled kernel with one fixed signature::

    kernel(meas: float64[:, ::1], params: float64[::1], state: float64[:, ::1],
           out: float64[:, ::1], n: int64) -> None

called once per sample for a block of up to :data:`LANES` followers (of one or more teams), in
structure-of-arrays layout: ``meas[k, j]`` is measurement ``k`` (layout ``M_*`` below) of lane
``j``, ``state[k, j]`` entry ``k`` of that follower's own controller state (filters, adaptive
weights; zero at reset), and the kernel writes the command ``(w_v, w_omega)`` [N m] into
``out[0, j]``, ``out[1, j]`` for the lanes ``j < n``; ``meas`` and ``params`` are read only. Every array has :data:`LANES` columns;
``params`` holds the controller's constants (shared by all followers). Lanes are independent:
a kernel written as one loop over ``j`` with no calls to the C math library (see
:mod:`nmr_env.vecmath` for whole-row transcendentals) is vectorised by LLVM across followers.

Build the kernel with :func:`compile_kernel`, which makes a ``numba.cfunc``: the engine receives
it as a typed function pointer, so the engine stays cached on disk for any controller (a
dispatcher or closure argument would force a recompile in every process).

With ``NUMBA_DISABLE_JIT=1`` :func:`compile_kernel` returns the Python function and the
whole loop runs as plain Python (slow, debuggable).

This module also ships :class:`ComputedTorqueController`, a classical non-adaptive
reference: kinematic virtual controls (16)-(17) tracked by computed torque on the nominal
model of eq. 2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numba import cfunc, config, types

from .dynamics import RobotParams, drift
from .formation import virtual_controls
from .jit import HOT

__all__ = [
    "CONTROLLER_SIGNATURE",
    "LANES",
    "MEAS_SIZE",
    "ComputedTorqueController",
    "Controller",
    "check_controller",
    "compile_kernel",
]

# Measurement vector layout (what follower i knows at a sample).
(
    M_T,  # time [s]
    M_DT,  # sample period [s]
    M_D,  # distance to parent d (4) [m]
    M_PHI,  # bearing of parent phi (5) [rad]
    M_GAMMA,  # gamma = phi + psi_i - psi_j [rad]
    M_V,  # own linear velocity v [m/s]
    M_OMEGA,  # own angular velocity omega [rad/s]
    M_VJ,  # parent's signed linear velocity [m/s]
    M_OMEGAJ,  # parent's angular velocity [rad/s]
    M_ZD,  # z_d = d - d_des [m]
    M_ZPHI,  # z_phi = phi - phi_des [rad]
    M_KBD,  # barrier bound kb_d [m]
    M_KBPHI,  # barrier bound kb_phi [rad]
    M_FIRST,  # 1.0 at the first sample of an episode, else 0.0
    M_COSPHI,  # cos phi
    M_SINPHI,  # sin phi
    M_COSGAMMA,  # cos gamma
    M_SINGAMMA,  # sin gamma
) = range(18)
MEAS_SIZE = 18
OUT_WV, OUT_WOMEGA = 0, 1
OUT_SIZE = 2

LANES = 64
"""Columns of the controller's arrays: the engine's block of followers, and so the most followers
one team can have. A compile-time constant, so the rows of a block sit at known distances and
the robot loops vectorise; 64 keeps a block's scratch (about 80 KB) in the core's cache, which
made it the fastest of the widths tried on one thread (32, 64, 128, 256)."""

_vec = types.float64[::1]
_rows = types.float64[:, ::1]
CONTROLLER_SIGNATURE = types.void(_rows, _vec, _rows, _rows, types.int64)
CONTROLLER_TYPE = types.FunctionType(CONTROLLER_SIGNATURE)


def kernel_handle(kernel):
    """What the engine passes for a compiled kernel: its address (an ``int``; the kernel object
    must stay alive), or the Python function itself when JIT is disabled.

    Handing numba the ``cfunc`` object instead costs about 12 us per engine call just to type
    it, more than a single env's whole physics step.
    """
    return kernel if config.DISABLE_JIT else int(kernel.address)


if config.DISABLE_JIT:
    def controller_at(handle):
        """The kernel a :func:`kernel_handle` stands for (inside the engine)."""
        return handle
else:
    from llvmlite import ir as _ir
    from numba.core import cgutils as _cgutils
    from numba.extending import intrinsic as _intrinsic

    @_intrinsic
    def controller_at(typingctx, handle):
        """The kernel a :func:`kernel_handle` stands for (inside the engine): a first-class
        function value whose C address is ``handle``."""
        if not isinstance(handle, types.Integer):
            return None

        def codegen(context, builder, signature, args):
            fn = _cgutils.create_struct_proxy(CONTROLLER_TYPE)(context, builder)
            null = _ir.Constant(_ir.IntType(8).as_pointer(), None)
            fn.c_addr = builder.inttoptr(args[0], _ir.IntType(8).as_pointer())
            fn.py_addr = null
            fn.jit_addr = null
            return fn._getvalue()

        return CONTROLLER_TYPE(handle), codegen


def compile_kernel(fn):
    """Compile a controller kernel to a ``cfunc`` of :data:`CONTROLLER_SIGNATURE` (cached)."""
    import inspect

    n_args = len(inspect.signature(fn).parameters)
    if n_args != 5:
        raise TypeError(f"a controller kernel is kernel(meas, params, state, out, n) over a block of lanes; "
                        f"{fn.__name__} takes {n_args} arguments (see nmr_env.controller)")
    if config.DISABLE_JIT:
        return fn
    # the hot loop's compiler options (nmr_env.jit)
    return cfunc(CONTROLLER_SIGNATURE, **HOT)(fn)


def check_controller(controller: Any) -> None:
    """Raise a clear error unless ``controller`` satisfies :class:`Controller` as the engine needs.

    A kernel that is not a ``cfunc`` of :data:`CONTROLLER_SIGNATURE` would either fail deep in
    numba's typing or force the engine to recompile in every process.
    """
    if not isinstance(controller, Controller):
        missing = [a for a in ("name", "kernel", "params", "state_size") if not hasattr(controller, a)]
        raise TypeError(f"controller {controller!r} lacks the Controller attribute(s) {missing}")
    kernel = controller.kernel
    if config.DISABLE_JIT:
        if not callable(kernel):
            raise TypeError(f"controller {controller.name!r}: kernel must be callable, got {type(kernel).__name__}")
    else:
        from numba.core.ccallback import CFunc

        if not isinstance(kernel, CFunc) or kernel._sig != CONTROLLER_SIGNATURE:
            raise TypeError(
                f"controller {controller.name!r}: kernel must be built with nmr_env.compile_kernel (a numba "
                f"cfunc of signature {CONTROLLER_SIGNATURE}), got {type(kernel).__name__}"
            )
    params = np.asarray(controller.params)
    if params.ndim != 1 or params.size == 0 or not np.issubdtype(params.dtype, np.number) \
            or not np.isfinite(params).all():
        raise ValueError(f"controller {controller.name!r}: params must be a non-empty finite 1-D numeric array, "
                         f"got {params!r}")
    size = controller.state_size
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 1:
        raise ValueError(f"controller {controller.name!r}: state_size must be an integer >= 1, got {size!r}")


@runtime_checkable
class Controller(Protocol):
    """What the engine needs of an expert controller.

    Attributes:
        name: short identifier used in reports.
        kernel: compiled with :func:`compile_kernel`.
        params: 1-D float64 constants passed to every kernel call.
        state_size: length of each follower's state vector (>= 1), zero at reset.
    """

    name: str
    kernel: Any
    params: np.ndarray
    state_size: int


# ---------------------------------------------------------------------------
# Reference controller: kinematic backstepping + computed torque (nominal model).
# ---------------------------------------------------------------------------

(
    CT_KD, CT_KPHI, CT_KV, CT_KOMEGA, CT_B, CT_M11, CT_M12, CT_C, CT_D11, CT_D22, CT_M1BAR, CT_M2BAR,
) = range(12)


def _computed_torque(meas, params, state, out, n):
    for j in range(n):
        alpha_v, alpha_omega = virtual_controls(
            meas[M_D, j], meas[M_COSPHI, j], meas[M_SINPHI, j], meas[M_COSGAMMA, j], meas[M_SINGAMMA, j],
            meas[M_V, j], meas[M_VJ, j], meas[M_ZD, j], meas[M_ZPHI, j], params[CT_KD], params[CT_KPHI],
        )
        f_v, f_omega = drift(
            meas[M_V, j], meas[M_OMEGA, j], params[CT_B], params[CT_M11], params[CT_M12], params[CT_C],
            params[CT_D11], params[CT_D22],
        )
        out[OUT_WV, j] = (params[CT_KV] * (alpha_v - meas[M_V, j]) - f_v) / params[CT_M1BAR]
        out[OUT_WOMEGA, j] = (params[CT_KOMEGA] * (alpha_omega - meas[M_OMEGA, j]) - f_omega) / params[CT_M2BAR]


_computed_torque_kernel = compile_kernel(_computed_torque)


@dataclass(frozen=True, eq=False)
class ComputedTorqueController:
    """Classical, non-adaptive reference controller on the nominal model.

    ``tau_v = (k_v (alpha_v - v) - f_v) / m1bar``, ``tau_omega = (k_omega (alpha_omega - omega)
    - f_omega) / m2bar`` with the virtual controls (16)-(17) and the drift of eq. 2 computed
    from the nominal parameters. No barrier term, no adaptation, no filter.
    """

    k_d: float = 9.0
    k_phi: float = 9.0
    k_v: float = 20.0
    k_omega: float = 20.0
    nominal: RobotParams = RobotParams()
    name: str = "computed_torque"
    state_size: int = 1

    def __post_init__(self):
        for name in ("k_d", "k_phi", "k_v", "k_omega"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"ComputedTorqueController.{name} must be > 0, got {value}")

    @property
    def kernel(self):
        return _computed_torque_kernel

    @property
    def params(self) -> np.ndarray:
        p = self.nominal
        return np.array([
            self.k_d, self.k_phi, self.k_v, self.k_omega, p.b, p.m11, p.m12, p.c, p.d11, p.d22,
            p.m1bar, p.m2bar,
        ])



def _zero(meas, params, state, out, n):
    for j in range(n):
        out[OUT_WV, j] = 0.0
        out[OUT_WOMEGA, j] = 0.0


# The engine's kernel when there is no expert: the action is then the full torque.
ZERO_KERNEL = compile_kernel(_zero)
