"""The ``Controller`` protocol: how an expert controller plugs into the compiled engine.

A controller runs at every physics sample, so it runs *inside* the compiled loop. It is given
to the engine as a compiled kernel with one fixed signature::

    kernel(meas: float64[:, ::1], params: float64[::1], state: float64[:, ::1],
           out: float64[:, ::1], n: int64) -> None

called once per sample for a block of up to :data:`LANES` followers (of one or more teams), in
structure-of-arrays layout: ``meas[k, j]`` is measurement ``k`` of lane ``j`` (the fields of
:data:`MEASUREMENT`, indexed by name through :data:`MEAS`: ``meas[MEAS.v, j]``), ``state[k, j]``
entry ``k`` of that follower's own controller state (filters, adaptive weights; zero at reset),
and the kernel writes the command ``(w_v, w_omega)`` [N m] into ``out[OUT_WV, j]``,
``out[OUT_WOMEGA, j]`` for the lanes ``j < n``; ``meas`` and ``params`` are read only. Every
array has :data:`LANES` columns; ``params`` holds the controller's constants (shared by all
followers). Lanes are independent: a kernel written as one loop over ``j`` with no calls to the
C math library (see :mod:`nmr_env.vecmath` for whole-row transcendentals) is vectorised by LLVM
across followers.

A controller can also be written for one follower at a time, as a *lane law*::

    def law(m, params, state):          # m: this follower's measurement (m[MEAS.v], ...)
        return w_v, w_omega             # state: its controller state, updated in place

:func:`compile_kernel` recognises the three-argument form and wraps it in the block kernel (a
loop over lanes), so a controller needs no knowledge of blocks; it is slower than a
hand-vectorised kernel such as the paper controller's.

:func:`compile_kernel` makes a :class:`Kernel`, a ``numba.cfunc`` compiled when an engine first
needs it: the engine receives it as a typed function pointer, so the engine stays cached on disk
for any controller (a dispatcher or closure argument would force a recompile in every process).
With ``NUMBA_DISABLE_JIT=1`` the kernel is a Python function and the whole loop runs as plain
Python (slow, debuggable).

This module also ships :class:`ComputedTorqueController`, a classical non-adaptive
reference: kinematic virtual controls (16)-(17) tracked by computed torque on the nominal
model of eq. 2, registered as ``"computed_torque"`` (:mod:`nmr_env.registry`).
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numba import cfunc, config, njit, types
from numba.core.dispatcher import Dispatcher

from .dynamics import RobotParams, drift
from .formation import virtual_controls
from .jit import HOT, HOT_INLINE, note_compiled
from .layout import LANES, named_constants, quantity
from .layout import MEASUREMENT as _MEASUREMENT
from .registry import register_controller

__all__ = [
    "CONTROLLER_SIGNATURE",
    "Kernel",
    "LANES",
    "MEAS",
    "MEASUREMENT",
    "MEAS_SIZE",
    "OUT_WOMEGA",
    "OUT_WV",
    "ComputedTorqueController",
    "Controller",
    "check_controller",
    "compile_kernel",
    "gain_offsets",
    "initial_state",
    "per_follower_gains",
]

# What a follower knows at a sample, in the order of the rows of ``meas``: (name, unit, meaning).
# These rows are the engine's own (nmr_env.layout.MEASUREMENT, consecutive there), so the kernel
# reads them where the stages wrote them.
MEASUREMENT = tuple((name, quantity(name).unit, quantity(name).doc) for name in _MEASUREMENT)
MEAS = named_constants("nmr_env.controller.MEAS", {name: k for k, name in enumerate(_MEASUREMENT)})
"""Row of each measurement field: ``meas[MEAS.v, j]`` (a module-level constant in compiled code)."""
MEAS_SIZE = len(MEASUREMENT)
OUT_WV, OUT_WOMEGA = 0, 1
OUT_SIZE = 2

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
    if isinstance(kernel, Kernel):
        return kernel.handle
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


def _lane_block(law):
    """The block kernel of a lane law ``law(m, params, state) -> (w_v, w_omega)``."""

    def block(meas, params, state, out, n):
        for j in range(n):
            w_v, w_omega = law(meas[:, j], params, state[:, j])
            out[OUT_WV, j] = w_v
            out[OUT_WOMEGA, j] = w_omega

    return block


class Kernel:
    """A controller kernel, compiled to a ``cfunc`` of :data:`CONTROLLER_SIGNATURE` on first use.

    :func:`compile_kernel` makes it. Nothing compiles when a module that defines a controller is
    imported, only when an engine first runs it (from the disk cache after the first time). It
    pickles as the function it was made from, so envs and controllers holding it pickle too.
    """

    def __init__(self, source, block):
        self.source = source  # what compile_kernel was given (a block kernel or a lane law)
        self._block = block  # the block kernel
        self._cfunc = None

    @property
    def cfunc(self):
        """The compiled ``cfunc`` (compiled, or loaded from the cache, now if not yet)."""
        if self._cfunc is None:
            # the hot loop's compiler options (nmr_env.jit)
            self._cfunc = _cached(lambda opts: cfunc(CONTROLLER_SIGNATURE, **opts)(self._block), HOT)
            if not config.DISABLE_JIT and self._cfunc.cache_hits == 0:  # numba fires no event for a cfunc
                note_compiled(self._block)
        return self._cfunc

    @property
    def address(self) -> int:
        return self.cfunc.address

    @property
    def handle(self):
        """What the engine calls: the address, or the Python function without JIT."""
        return self._block if config.DISABLE_JIT else self.address

    def __call__(self, meas, params, state, out, n):
        """Run the kernel from Python (tests; slow, through ctypes)."""
        if config.DISABLE_JIT:
            return self._block(meas, params, state, out, n)
        return _call_kernel(self.address, meas, params, state, out, n)

    def __reduce__(self):
        return compile_kernel, (self.source,)

    def __repr__(self):
        return f"Kernel({getattr(self.source, '__qualname__', self.source)!r})"


def compile_kernel(fn) -> Kernel:
    """A controller :class:`Kernel` of ``fn`` (compiled on first use, cached on disk).

    ``fn`` is a block kernel ``kernel(meas, params, state, out, n)`` or a lane law
    ``law(m, params, state) -> (w_v, w_omega)`` (module docstring); plain or ``@njit``.
    """
    py = fn.py_func if isinstance(fn, Dispatcher) else fn
    if not callable(py):
        raise TypeError(f"compile_kernel needs a function, got {type(fn).__name__}")
    n_args = len(inspect.signature(py).parameters)
    if n_args == 3:
        law = py if config.DISABLE_JIT else _cached(lambda opts: njit(**opts)(py), HOT_INLINE)
        block = _lane_block(law)
    elif n_args == 5:
        block = py
    else:
        raise TypeError(f"a controller is a block kernel kernel(meas, params, state, out, n) or a lane law "
                        f"law(m, params, state) -> (w_v, w_omega); {getattr(py, '__name__', py)} takes {n_args} "
                        "arguments (see nmr_env.controller)")
    return Kernel(fn, block)


def _cached(decorate, options):
    """``decorate(options)``, without the on-disk cache when the function has no file to key it by
    (defined in a REPL or ``python -c``): numba refuses to cache those."""
    try:
        return decorate(options)
    except RuntimeError as e:
        if "no locator available" not in str(e):
            raise
        return decorate({**options, "cache": False})


@njit(**HOT)
def _call_kernel(handle, meas, params, state, out, n):
    controller_at(handle)(meas, params, state, out, n)


def check_controller(controller: Any) -> None:
    """Raise a clear error unless ``controller`` satisfies :class:`Controller` as the engine needs.

    A kernel that is not a ``cfunc`` of :data:`CONTROLLER_SIGNATURE` would either fail deep in
    numba's typing or force the engine to recompile in every process.
    """
    if not isinstance(controller, Controller):
        missing = [a for a in ("name", "kernel", "params", "state_size") if not hasattr(controller, a)]
        raise TypeError(f"controller {controller!r} lacks the Controller attribute(s) {missing}")
    kernel = controller.kernel
    if isinstance(kernel, Kernel):
        pass
    elif config.DISABLE_JIT:
        if not callable(kernel):
            raise TypeError(f"controller {controller.name!r}: kernel must be callable, got {type(kernel).__name__}")
    else:
        from numba.core.ccallback import CFunc

        if not isinstance(kernel, CFunc) or kernel._sig != CONTROLLER_SIGNATURE:
            raise TypeError(
                f"controller {controller.name!r}: kernel must be built with nmr_env.compile_kernel (a kernel of "
                f"signature {CONTROLLER_SIGNATURE}), got {type(kernel).__name__}"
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
        kernel: a :class:`Kernel` (made by :func:`compile_kernel`).
        params: 1-D float64 constants passed to every kernel call.
        state_size: length of each follower's state vector (>= 1), zero at reset unless the
            controller has ``initial_state``.

    An optional ``trigger`` attribute (a :class:`nmr_env.trigger.TriggerConfig`) is the rule the
    controller is designed for; the env uses it unless its config names another. An optional
    ``initial_state(n_followers)`` method gives the ``(n_followers, state_size)`` state a team
    starts an episode with (default zeros): how a controller carries per-follower constants, such
    as the per-follower gains of :class:`ComputedTorqueController` and the paper's controller.
    """

    name: str
    kernel: Any
    params: np.ndarray
    state_size: int


def initial_state(controller: Any, n_followers: int) -> np.ndarray:
    """The ``(n_followers, state_size)`` state a team of ``controller`` starts an episode with:
    its ``initial_state(n_followers)``, checked, or zeros."""
    size = max(int(controller.state_size), 1)
    make = getattr(controller, "initial_state", None)
    if make is None:
        return np.zeros((n_followers, size))
    state = np.asarray(make(n_followers), dtype=np.float64)
    if state.shape != (n_followers, size) or not np.isfinite(state).all():
        raise ValueError(f"controller {controller.name!r}: initial_state({n_followers}) must be a finite array of "
                         f"shape {(n_followers, size)}, got shape {state.shape}")
    return state


def per_follower_gains(values: Any, shared: dict[str, float], owner: str) -> tuple[dict[str, float], ...]:
    """``values`` (one mapping per follower of gain name -> value) checked against the gains
    ``shared`` names: known names, finite values > 0. Returns them as a tuple of dicts."""
    if isinstance(values, (str, bytes)) or not isinstance(values, (list, tuple)):
        raise ValueError(f"{owner}.per_follower must be a list of one mapping of gains per follower, got {values!r}")
    out = []
    for i, gains in enumerate(values):
        if not isinstance(gains, dict):
            raise ValueError(f"{owner}.per_follower[{i}] must be a mapping of gain names to values, got {gains!r}")
        unknown = sorted(set(gains) - set(shared))
        if unknown:
            raise ValueError(f"{owner}.per_follower[{i}]: unknown gain(s) {unknown}; per-follower gains: "
                             f"{sorted(shared)}")
        for name, value in gains.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value)
                                                                                    and value > 0):
                raise ValueError(f"{owner}.per_follower[{i}][{name!r}] must be a finite number > 0, got {value!r}")
        out.append({k: float(v) for k, v in gains.items()})
    return tuple(out)


def gain_offsets(values: tuple[dict[str, float], ...] | None, n_followers: int, names: tuple[str, ...],
                 shared: dict[str, float], owner: str) -> np.ndarray:
    """``(n_followers, len(names))``: each follower's gain minus the shared one (0 without ``values``),
    the state a kernel adds to its shared parameter (so a zero state is the shared gains exactly)."""
    out = np.zeros((n_followers, len(names)))
    if values is None:
        return out
    if len(values) != n_followers:
        raise ValueError(f"{owner}.per_follower has {len(values)} entries; the team has {n_followers} followers")
    for i, gains in enumerate(values):
        for k, name in enumerate(names):
            out[i, k] = gains.get(name, shared[name]) - shared[name]
    return out


# ---------------------------------------------------------------------------
# Reference controller: kinematic backstepping + computed torque (nominal model).
# ---------------------------------------------------------------------------

(
    CT_KD, CT_KPHI, CT_KV, CT_KOMEGA, CT_B, CT_M11, CT_M12, CT_C, CT_D11, CT_D22, CT_M1BAR, CT_M2BAR,
) = range(12)


CT_GAINS = ("k_d", "k_phi", "k_v", "k_omega")
"""Gains a follower may have of its own; its state holds them minus the shared ones, in this order."""


def _computed_torque(meas, params, state, out, n):
    for j in range(n):
        alpha_v, alpha_omega = virtual_controls(
            meas[MEAS.d, j], meas[MEAS.cos_phi, j], meas[MEAS.sin_phi, j], meas[MEAS.cos_gamma, j],
            meas[MEAS.sin_gamma, j], meas[MEAS.v, j], meas[MEAS.v_j, j], meas[MEAS.z_d, j], meas[MEAS.z_phi, j],
            params[CT_KD] + state[0, j], params[CT_KPHI] + state[1, j],
        )
        f_v, f_omega = drift(
            meas[MEAS.v, j], meas[MEAS.omega, j], params[CT_B], params[CT_M11], params[CT_M12], params[CT_C],
            params[CT_D11], params[CT_D22],
        )
        k_v = params[CT_KV] + state[2, j]
        k_omega = params[CT_KOMEGA] + state[3, j]
        out[OUT_WV, j] = (k_v * (alpha_v - meas[MEAS.v, j]) - f_v) / params[CT_M1BAR]
        out[OUT_WOMEGA, j] = (k_omega * (alpha_omega - meas[MEAS.omega, j]) - f_omega) / params[CT_M2BAR]


_computed_torque_kernel = compile_kernel(_computed_torque)


@dataclass(frozen=True, eq=False)
class ComputedTorqueController:
    """Classical, non-adaptive reference controller on the nominal model.

    ``tau_v = (k_v (alpha_v - v) - f_v) / m1bar``, ``tau_omega = (k_omega (alpha_omega - omega)
    - f_omega) / m2bar`` with the virtual controls (16)-(17) and the drift of eq. 2 computed
    from the nominal parameters. No barrier term, no adaptation, no filter. ``per_follower``
    (one mapping per follower of :data:`CT_GAINS`) gives followers gains of their own.
    """

    k_d: float = 9.0
    k_phi: float = 9.0
    k_v: float = 20.0
    k_omega: float = 20.0
    nominal: RobotParams = RobotParams()
    name: str = "computed_torque"
    per_follower: Any = None
    state_size: int = 4

    def __post_init__(self):
        for name in ("k_d", "k_phi", "k_v", "k_omega"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value)
                                                                                    and value > 0):
                raise ValueError(f"ComputedTorqueController.{name} must be > 0, got {value!r}")
        if not isinstance(self.nominal, RobotParams):
            raise TypeError(f"ComputedTorqueController.nominal must be a RobotParams, got {self.nominal!r}")
        if self.per_follower is not None:
            object.__setattr__(self, "per_follower", per_follower_gains(self.per_follower, self._shared(),
                                                                        "ComputedTorqueController"))

    def _shared(self) -> dict[str, float]:
        return {g: float(getattr(self, g)) for g in CT_GAINS}

    def initial_state(self, n_followers: int) -> np.ndarray:
        """Each follower's gain offsets (``per_follower``), zeros without."""
        return gain_offsets(self.per_follower, n_followers, CT_GAINS, self._shared(), "ComputedTorqueController")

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


register_controller("computed_torque", ComputedTorqueController)


def _zero(meas, params, state, out, n):
    for j in range(n):
        out[OUT_WV, j] = 0.0
        out[OUT_WOMEGA, j] = 0.0


# The engine's kernel when there is no expert: the action is then the full torque.
ZERO_KERNEL = compile_kernel(_zero)
