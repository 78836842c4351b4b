"""The engine's per-lane quantities, declared once.

The engine keeps every per-follower quantity as one row of a block's scratch array: the
followers of a block are its lanes (:data:`~nmr_env.controller.LANES` of them), and row ``q`` of
lane ``r`` sits at ``sc[q * LANES + r]``. :data:`QUANTITIES` declares every row: its name, width,
the stage that owns (writes) it, its kind and its unit. Everything else is derived from it:

- the row constants stage code uses, :data:`R` (``sc[R.psi * L + r]``; ``R`` is a module object of
  named constants, :func:`named_constants`, so numba reads ``R.psi`` as a compile-time constant and
  the loops over lanes stay vectorised);
- the per-team arrays between calls: the persistent kinds (``input``, ``state``, ``call``) take
  the first rows, in that order, and the same rows are the columns of the engine's
  ``(B, n, N_PERSISTENT)`` array, so copying a block in and out is one loop over column ranges
  (:data:`IN_ROWS`, :data:`OUT_FIRST`);
- named views of those arrays (``Engine.view("held")``) through :data:`GROUPS`;
- the controller's measurement (:mod:`nmr_env.controller`): the rows :data:`MEASUREMENT` are
  consecutive, so the kernel reads them where the stages wrote them (``meas[MEAS.d, j]`` is row
  ``R.d``), without a copy;
- the layout table of ``docs/architecture.md`` (``python -m nmr_env layout docs/architecture.md``).

Kinds:

``input``    set at reset (plant, disturbance, formation) or by the agent (residual); copied
             into the block at every call, never out;
``state``    persists between calls: copied in and out (pose, held torques, the latest
             measurement, episode metrics, trigger state);
``call``     accumulated over one call and read after it (the reward's per-period sums): zeroed
             when the call starts, copied out;
``scratch``  lives within a call only.

A quantity marked ``per="team"`` is indexed by the block's team rather than its lane (the
leader's rows). Adding a per-follower quantity is one line here and its use in the stage that
owns it (see ``docs/architecture.md``).
"""

from __future__ import annotations

import sys
import types
from dataclasses import dataclass

__all__ = [
    "GROUPS",
    "IN_ROWS",
    "KINDS",
    "L",
    "LANES",
    "MEASUREMENT",
    "MEAS_END",
    "MEAS_FIRST",
    "N_PERSISTENT",
    "N_ROWS",
    "ROWS",
    "OUT_FIRST",
    "PARKED",
    "QUANTITIES",
    "copy_rows",
    "group_fields",
    "STAGES",
    "Quantity",
    "R",
    "named_constants",
    "layout_table",
]

LANES = 64
"""Lanes of a block: the followers the engine simulates side by side, and so the most followers one
team can have. A compile-time constant, so the rows of a block sit at known distances and the loops
over lanes vectorise; 64 keeps a block's scratch (about 80 KB) in the core's cache, which made it
the fastest of the widths tried on one thread (32, 64, 128, 256)."""
L = LANES

KINDS = ("input", "state", "call", "scratch")
STAGES = ("engine", "sense", "communicate", "control", "actuate", "account", "integrate")
"""Owners of rows: the per-sample stages in the order they run (``nmr_env.stages``) and ``engine``
for the sample's bookkeeping."""


@dataclass(frozen=True)
class Quantity:
    """One declared row (``width`` consecutive rows) of the engine's block scratch.

    Args:
        name: identifier; ``R.<name>`` is its (first) row.
        stage: the stage that writes it (:data:`STAGES`).
        kind: ``input``, ``state``, ``call`` or ``scratch`` (module docstring).
        unit: physical unit, ``-`` for pure numbers and flags.
        doc: what it is, with the paper's equation where there is one.
        width: consecutive rows (a vector indexed by a loop variable).
        group: name of a multi-row view (consecutive quantities of one kind).
        per: ``lane`` (one follower) or ``team`` (indexed by the block's team: the leader).
    """

    name: str
    stage: str
    kind: str
    unit: str
    doc: str
    width: int = 1
    group: str | None = None
    per: str = "lane"

    def __post_init__(self):
        if not self.name.isidentifier():
            raise ValueError(f"quantity name {self.name!r} is not an identifier")
        if self.stage not in STAGES:
            raise ValueError(f"quantity {self.name!r}: unknown stage {self.stage!r}; known: {STAGES}")
        if self.kind not in KINDS:
            raise ValueError(f"quantity {self.name!r}: unknown kind {self.kind!r}; known: {KINDS}")
        if isinstance(self.width, bool) or not isinstance(self.width, int) or self.width < 1:
            raise ValueError(f"quantity {self.name!r}: width must be an integer >= 1, got {self.width!r}")
        if self.per not in ("lane", "team"):
            raise ValueError(f"quantity {self.name!r}: per must be 'lane' or 'team', got {self.per!r}")
        if self.per == "team" and self.kind != "scratch":
            raise ValueError(f"quantity {self.name!r}: per-team rows are scratch (the leader's, per sample)")


def _q(name, stage, kind, unit, doc, **kw):
    return Quantity(name, stage, kind, unit, doc, **kw)


# The controller's measurement, in the order of its rows (nmr_env.controller.MEAS).
MEASUREMENT = ("kb_d", "kb_phi", "d", "phi", "gamma", "v", "omega", "v_j", "omega_j", "z_d", "z_phi", "cos_phi",
               "sin_phi", "cos_gamma", "sin_gamma", "time", "first", "dt")

# The measurement rows a sample writes (sense, communicate): a team that stopped, or
# whose track ended, earlier in a call keeps them; the engine parks them around the passes.
_MEASURED = ("cos_psi", "sin_psi", "v", "omega", "d", "phi", "cos_phi", "sin_phi", "z_d", "z_phi",
             "v_j", "omega_j", "psi_j", "cos_j", "sin_j", "msg_sent", "gamma", "cos_gamma", "sin_gamma", "d_true",
             "phi_true", "z_d_true", "z_phi_true", "near")

QUANTITIES: tuple[Quantity, ...] = (
    # -- inputs: the true plant (eq. 1, RobotParams.as_array) and its pre-divided constants
    _q("r", "integrate", "input", "m", "wheel radius", group="plant"),
    _q("b", "integrate", "input", "m", "half of the wheel track", group="plant"),
    _q("m11", "integrate", "input", "kg m^2", "inertia matrix entry m11 (SPEC section 1)", group="plant"),
    _q("m12", "integrate", "input", "kg m^2", "inertia matrix entry m12", group="plant"),
    _q("c", "integrate", "input", "kg m^2", "Coriolis coefficient c = r^2 m_c a / (2 b)", group="plant"),
    _q("d11", "integrate", "input", "N m s", "damping of wheel 1", group="plant"),
    _q("d22", "integrate", "input", "N m s", "damping of wheel 2", group="plant"),
    _q("half_r", "integrate", "input", "m", "r / 2 (dynamics.plant_constants)", group="plant_constants"),
    _q("k_psi", "integrate", "input", "m", "r / (2 b)", group="plant_constants"),
    _q("m11_det", "integrate", "input", "1/(kg m^2)", "m11 / det M", group="plant_constants"),
    _q("m12_det", "integrate", "input", "1/(kg m^2)", "m12 / det M", group="plant_constants"),
    # -- inputs: wheel disturbance tau_d = bias + amp sin(2 pi f t + phase), per wheel
    _q("dist_bias1", "integrate", "input", "N m", "constant disturbance, wheel 1", group="disturbance"),
    _q("dist_bias2", "integrate", "input", "N m", "constant disturbance, wheel 2", group="disturbance"),
    _q("dist_amp1", "integrate", "input", "N m", "sinusoid amplitude, wheel 1", group="disturbance"),
    _q("dist_amp2", "integrate", "input", "N m", "sinusoid amplitude, wheel 2", group="disturbance"),
    _q("dist_freq", "integrate", "input", "Hz", "sinusoid frequency", group="disturbance"),
    _q("dist_phase1", "integrate", "input", "rad", "sinusoid phase, wheel 1", group="disturbance"),
    _q("dist_phase2", "integrate", "input", "rad", "sinusoid phase, wheel 2", group="disturbance"),
    # -- inputs: the agent's residual
    _q("res_v", "actuate", "input", "N m", "residual torque of the agent, tau_v channel", group="residual"),
    _q("res_omega", "actuate", "input", "N m", "residual torque of the agent, tau_omega channel", group="residual"),
    # -- inputs: the agent's trigger thresholds (EnvConfig.trigger_action)
    _q("th_scale_v", "actuate", "input", "-", "factor on the tau_v trigger threshold set by the agent (1: the rule)",
       group="trigger_scale"),
    _q("th_scale_omega", "actuate", "input", "-", "factor on the tau_omega trigger threshold", group="trigger_scale"),
    # -- inputs: the robot's own limits and the team's seed of counter-based draws (nmr_env.rng)
    _q("tau_max", "integrate", "input", "N m", "wheel torque saturation (inf: none)"),
    _q("noise_seed", "engine", "input", "-", "the team's seed of sensor noise and channel draws (< 2^52)"),
    # -- input: the task's safety margin (nmr_env.cost)
    _q("cost_margin", "account", "input", "-", "|z|/kb above which a sample costs (cost_margin)"),
    _q("steady_from", "account", "input", "-", "first sample of the steady state (steady_after / dt)"),
    # -- state: the plant (eq. 1)
    _q("x", "integrate", "state", "m", "position x", group="plant_state"),
    _q("y", "integrate", "state", "m", "position y", group="plant_state"),
    _q("psi", "integrate", "state", "rad", "heading", group="plant_state"),
    _q("w1", "integrate", "state", "rad/s", "wheel 1 angular velocity", group="plant_state"),
    _q("w2", "integrate", "state", "rad/s", "wheel 2 angular velocity", group="plant_state"),
    # -- state: the actuator channel (26)-(29)
    _q("u_v", "actuate", "state", "N m", "held torque of the tau_v channel", group="held"),
    _q("u_omega", "actuate", "state", "N m", "held torque of the tau_omega channel", group="held"),
    _q("eta_v", "actuate", "state", "N m s", "internal variable of a dynamic trigger rule, tau_v",
       group="trigger_state"),
    _q("eta_omega", "actuate", "state", "N m s", "internal variable of a dynamic trigger rule, tau_omega",
       group="trigger_state"),
    # -- state: the follower's formation row (FormationSpec.rows, set at reset), then the latest
    #    measurement (what the controller, the next observation and the metrics read). kb_d to dt
    #    are the controller's measurement, consecutive and in MEASUREMENT order.
    _q("d_des", "sense", "state", "m", "desired distance to the parent", group="formation"),
    _q("phi_des", "sense", "state", "rad", "desired bearing of the parent", group="formation"),
    _q("d_col", "sense", "state", "m", "collision distance of (7)", group="formation"),
    _q("d_con", "sense", "state", "m", "connectivity distance of (7)", group="formation"),
    _q("phi_con", "sense", "state", "rad", "bearing limit of (8)", group="formation"),
    _q("kb_d", "sense", "state", "m", "barrier bound of z_d (SPEC section 3)", group="formation"),
    _q("kb_phi", "sense", "state", "rad", "barrier bound of z_phi", group="formation"),
    _q("d", "sense", "state", "m", "distance to the parent (4)"),
    _q("phi", "sense", "state", "rad", "bearing of the parent in the own frame (5)"),
    _q("gamma", "communicate", "state", "rad", "gamma = phi + psi_i - psi_j, wrapped"),
    _q("v", "sense", "state", "m/s", "own linear velocity r (w1 + w2) / 2"),
    _q("omega", "sense", "state", "rad/s", "own angular velocity r (w1 - w2) / (2 b)"),
    _q("v_j", "communicate", "state", "m/s", "parent's signed linear velocity as known to the follower"),
    _q("omega_j", "communicate", "state", "rad/s", "parent's angular velocity as known to the follower"),
    _q("z_d", "sense", "state", "m", "distance error d - d_des (9)"),
    _q("z_phi", "sense", "state", "rad", "bearing error phi - phi_des (9)"),
    _q("cos_phi", "sense", "state", "-", "cos phi = x~ / d"),
    _q("sin_phi", "sense", "state", "-", "sin phi = y~ / d"),
    _q("cos_gamma", "communicate", "state", "-", "cos gamma"),
    _q("sin_gamma", "communicate", "state", "-", "sin gamma"),
    _q("time", "engine", "state", "s", "sample time t_k"),
    _q("first", "engine", "state", "-", "1.0 at the first sample of an episode, else 0.0"),
    _q("dt", "engine", "state", "s", "sample period"),
    _q("sample", "engine", "state", "-", "sample number k of the episode"),
    # -- state: the true geometry (constraints, metrics, reward) where sensing is noisy
    _q("d_true", "sense", "state", "m", "true distance to the parent"),
    _q("phi_true", "sense", "state", "rad", "true bearing of the parent"),
    _q("z_d_true", "sense", "state", "m", "true distance error"),
    _q("z_phi_true", "sense", "state", "rad", "true bearing error"),
    _q("near", "sense", "state", "m", "distance to the nearest other robot of the team (any pair)"),
    _q("violating", "engine", "state", "-", "1 while outside (7)-(8) (an episode that continues past it)"),
    _q("z0_norm", "account", "state", "-", "|(z_d/kb_d, z_phi/kb_phi)| at the episode's first sample"),
    # -- state: the link from the parent (nmr_env.channel)
    _q("psi_j", "communicate", "state", "rad", "parent heading as known to the follower"),
    _q("cos_j", "communicate", "state", "-", "cos psi_j"),
    _q("sin_j", "communicate", "state", "-", "sin psi_j"),
    _q("msg_sent", "communicate", "state", "-", "sample at which the parent sent what the follower holds"),
    _q("tx_sample", "communicate", "state", "-", "sample of the parent's last broadcast on this link"),
    _q("tx_v", "communicate", "state", "m/s", "v_j of that broadcast (the event trigger's reference)"),
    _q("tx_omega", "communicate", "state", "rad/s", "omega_j of that broadcast"),
    _q("tx_psi", "communicate", "state", "rad", "psi_j of that broadcast"),
    _q("loss_bad", "communicate", "state", "-", "1 in the Gilbert loss chain's bad state"),
    _q("cos_psi", "sense", "state", "-", "cos of the own heading"),
    _q("sin_psi", "sense", "state", "-", "sin of the own heading"),
    _q("w_v", "control", "state", "N m", "expert command, tau_v channel (last sample)"),
    _q("w_omega", "control", "state", "N m", "expert command, tau_omega channel (last sample)"),
    _q("cmd_v", "actuate", "state", "N m", "command w + residual the trigger saw, tau_v"),
    _q("cmd_omega", "actuate", "state", "N m", "command w + residual the trigger saw, tau_omega"),
    # -- state: episode metrics (SPEC section 6; nmr_env.metrics reads them)
    _q("n_ev_v", "account", "state", "-", "trigger events of tau_v", group="metrics"),
    _q("n_ev_omega", "account", "state", "-", "trigger events of tau_omega", group="metrics"),
    _q("sum_zd2", "account", "state", "m^2", "sum of z_d^2 over samples", group="metrics"),
    _q("sum_zphi2", "account", "state", "rad^2", "sum of z_phi^2", group="metrics"),
    _q("sum_abs_zd", "account", "state", "m", "sum of |z_d|", group="metrics"),
    _q("sum_abs_zphi", "account", "state", "rad", "sum of |z_phi|", group="metrics"),
    _q("max_zd_ratio", "account", "state", "-", "max |z_d| / kb_d", group="metrics"),
    _q("max_zphi_ratio", "account", "state", "-", "max |z_phi| / kb_phi", group="metrics"),
    _q("min_iet_v", "account", "state", "s", "shortest time between two tau_v events", group="metrics"),
    _q("min_iet_omega", "account", "state", "s", "shortest time between two tau_omega events", group="metrics"),
    _q("last_ev_v", "account", "state", "s", "time of the last tau_v event", group="metrics"),
    _q("last_ev_omega", "account", "state", "s", "time of the last tau_omega event", group="metrics"),
    _q("peak_tau_v", "account", "state", "N m", "max |u_v|", group="metrics"),
    _q("peak_tau_omega", "account", "state", "N m", "max |u_omega|", group="metrics"),
    _q("sum_tau_v2", "account", "state", "N^2 m^2", "sum of u_v^2", group="metrics"),
    _q("sum_tau_omega2", "account", "state", "N^2 m^2", "sum of u_omega^2", group="metrics"),
    _q("n_samples", "account", "state", "-", "samples accounted", group="metrics"),
    _q("violations", "engine", "state", "-", "violations of (7)-(8)", group="metrics"),
    _q("stopped", "engine", "state", "-", "1 for the follower that ended the episode", group="metrics"),
    _q("n_comm", "communicate", "state", "-", "messages the parent sent on this link", group="metrics"),
    _q("min_near", "sense", "state", "m", "smallest distance to another robot of the team", group="metrics"),
    _q("n_contact", "engine", "state", "-", "samples in contact with another robot (near < 2 radius)",
       group="metrics"),
    _q("sum_cost", "engine", "state", "-", "the episode's safety cost (nmr_env.cost)", group="metrics"),
    _q("sum_zd2_ss", "account", "state", "m^2", "sum of z_d^2 over the steady state", group="metrics"),
    _q("sum_zphi2_ss", "account", "state", "rad^2", "sum of z_phi^2 over the steady state", group="metrics"),
    _q("n_ss", "account", "state", "-", "samples of the steady state", group="metrics"),
    _q("n_ev_ss", "account", "state", "-", "trigger events of the steady state, both channels", group="metrics"),
    _q("t_unsettled", "account", "state", "s", "last time the normalised error was >= 10% of its start",
       group="metrics"),
    # -- call: the reward's sums over one call (one control period)
    _q("call_err", "account", "call", "-", "sum of (z_d/kb_d)^2 + (z_phi/kb_phi)^2", group="period"),
    _q("call_blf", "account", "call", "-", "sum of the BLFs (14)-(15), each capped", group="period"),
    _q("call_events", "account", "call", "-", "trigger events, both channels", group="period"),
    _q("call_samples", "account", "call", "-", "samples accounted", group="period"),
    _q("call_comm", "communicate", "call", "-", "messages sent on the link", group="period"),
    _q("call_over", "account", "call", "-", "samples with max(|z_d|/kb_d, |z_phi|/kb_phi) > cost_margin",
       group="period"),
    _q("call_contact", "engine", "call", "-", "samples in contact with another robot", group="period"),
    _q("call_violated", "engine", "call", "-", "1 when the follower left (7)-(8) or diverged in the period",
       group="period"),
    # -- scratch: the sample's bookkeeping
    _q("mask", "engine", "scratch", "-", "1 while the lane's team runs this sample"),
    _q("stop_code", "sense", "scratch", "-", "RUNNING, VIOLATED, DIVERGED, BARRIER_EXIT or COLLIDED of the sample"),
    _q("contact", "sense", "scratch", "-", "1 when another robot is closer than two body radii"),
    _q("lead_x", "engine", "scratch", "m", "leader position x", per="team"),
    _q("lead_y", "engine", "scratch", "m", "leader position y", per="team"),
    _q("lead_psi", "engine", "scratch", "rad", "leader heading", per="team"),
    _q("lead_cos", "engine", "scratch", "-", "cos of the leader heading", per="team"),
    _q("lead_sin", "engine", "scratch", "-", "sin of the leader heading", per="team"),
    _q("lead_v", "engine", "scratch", "m/s", "leader signed linear velocity", per="team"),
    _q("lead_omega", "engine", "scratch", "rad/s", "leader angular velocity", per="team"),
    _q("x_rel", "sense", "scratch", "m", "parent position x~ in the own frame (6)"),
    _q("y_rel", "sense", "scratch", "m", "parent position y~ in the own frame (6)"),
    _q("noise_u1", "sense", "scratch", "-", "sensor noise: 1 - uniform, then its logarithm (Box-Muller pair 1)"),
    _q("noise_t1", "sense", "scratch", "rad", "sensor noise: 2 pi uniform (pair 1)"),
    _q("noise_u2", "sense", "scratch", "-", "sensor noise: as noise_u1, pair 2"),
    _q("noise_t2", "sense", "scratch", "rad", "sensor noise: as noise_t1, pair 2"),
    _q("noise_c1", "sense", "scratch", "-", "cos of noise_t1"),
    _q("noise_s1", "sense", "scratch", "-", "sin of noise_t1"),
    _q("noise_c2", "sense", "scratch", "-", "cos of noise_t2"),
    _q("noise_s2", "sense", "scratch", "-", "sin of noise_t2"),
    _q("event_v", "actuate", "scratch", "-", "1 when tau_v sent a new value this sample"),
    _q("event_omega", "actuate", "scratch", "-", "1 when tau_omega sent a new value this sample"),
    _q("blf_q", "account", "scratch", "-", "product of the BLF ratios (formation.blf_ratio)"),
    _q("blf_ok", "account", "scratch", "-", "1 when neither BLF term is capped"),
    _q("blf", "account", "scratch", "-", "log of blf_q"),
    _q("dist_arg1", "integrate", "scratch", "rad", "2 pi f t + phase1"),
    _q("dist_arg2", "integrate", "scratch", "rad", "2 pi f t + phase2"),
    _q("dist_sin1", "integrate", "scratch", "-", "sin of dist_arg1"),
    _q("dist_sin2", "integrate", "scratch", "-", "sin of dist_arg2"),
    _q("rk4_fix", "integrate", "scratch", "-", "1 when the lane turns too fast for the series RK4"),
    _q("parked", "engine", "scratch", "-", "the measured rows of stopped lanes, set aside", width=len(_MEASURED)),
)


def _build(quantities):
    names = [q.name for q in quantities]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"quantities declared twice: {dup}")
    ordered = sorted(quantities, key=lambda q: KINDS.index(q.kind))  # stable: declaration order within a kind
    rows, at = {}, 0
    for q in ordered:
        rows[q.name] = at
        at += q.width
    groups: dict[str, tuple[int, int]] = {}
    for q in ordered:
        if q.group is None:
            continue
        start, width = groups.get(q.group, (rows[q.name], 0))
        if start + width != rows[q.name]:
            raise ValueError(f"group {q.group!r} is not contiguous at {q.name!r}")
        groups[q.group] = (start, width + q.width)
    return ordered, rows, groups, at


ORDERED, _ROWS, GROUPS, N_ROWS = _build(QUANTITIES)
"""Quantities in row order; group name -> ``(first row, width)``; total rows of a block."""

if [_ROWS[m] - _ROWS[MEASUREMENT[0]] for m in MEASUREMENT] != list(range(len(MEASUREMENT))):
    raise ValueError(f"the measurement rows {MEASUREMENT} must be declared consecutively, in that order")

def named_constants(qualname: str, values: dict[str, int]) -> types.ModuleType:
    """A module object whose attributes are the integer ``values``, with ``_fields`` (their names).

    numba resolves an attribute of a module at compile time, as cheaply as a global int: a
    namedtuple's attribute costs it several times more (a stage with a few hundred row accesses
    compiled in 4.5 s instead of 1.4 s, measured). The module is registered as ``qualname``.
    """
    module = types.ModuleType(qualname, f"named constants: {', '.join(values)}")
    for name, value in values.items():
        setattr(module, name, value)
    module._fields = tuple(values)
    sys.modules[qualname] = module
    return module


ROWS = {q.name: _ROWS[q.name] for q in ORDERED}
"""Row of every quantity (and column of the persistent ones), as a dict."""
R = named_constants("nmr_env.layout.R", ROWS)
"""The rows as named constants for compiled code: ``R.psi``."""


def _kind_end(kind: str) -> int:
    last = [q for q in ORDERED if KINDS.index(q.kind) <= KINDS.index(kind)]
    return _ROWS[last[-1].name] + last[-1].width if last else 0


IN_ROWS = _kind_end("state")
"""Rows ``[0, IN_ROWS)`` are copied into a block at every call (inputs and state)."""
OUT_FIRST = _kind_end("input")
"""Rows ``[OUT_FIRST, N_PERSISTENT)`` are copied out (state and call)."""
N_PERSISTENT = _kind_end("call")
"""Columns of the engine's per-team array (every row that is not scratch)."""
PARKED = tuple(_ROWS[name] for name in _MEASURED)
"""The rows set aside for lanes that do not measure (``R.parked + k`` holds ``PARKED[k]``)."""
_LINK = ("v_j", "omega_j", "psi_j", "cos_j", "sin_j", "msg_sent")
_FRESH = (*(name for name in _MEASURED if name not in _LINK), "time", "first", "sample", "dt")
# Written at every sample, for every lane, before any stage reads them (a lane whose team stops
# keeps them by parking, within the call), whatever the variants: what a call would copy into a
# block for them is never read. The link rows are the communicate variant's to declare.
_FIXED_GROUPS = ("formation",)
# Set at reset and only read by the stages: copying them out of a block writes what is there.


def copy_rows(fresh: tuple[str, ...] = (), untouched: tuple[str, ...] = ()):
    """``(rows_in, rows_out)``: the persistent rows a call copies into a block and back out (int tuples).

    In: the inputs and the state, but not the rows every sample writes before reading them (the
    measured rows of :data:`PARKED` but the link's, and the sample's time, flag, number and
    period), nor ``fresh`` (rows the engine's variants also write at every sample before reading
    them: the ideal link's). Out: the state and the call sums, but not the formation rows (only
    read). ``untouched``: rows the engine's variants neither read nor write (another variant's
    state), copied neither way. Copying a block in and out is a transpose of every copied row, a
    cost per lane and call whatever the call's length: the fewer rows the better."""
    for name in (*fresh, *untouched):
        if name not in _ROWS or _ROWS[name] >= N_PERSISTENT:
            raise KeyError(f"{name!r} is not a persistent quantity of nmr_env.layout")
    skip_in = {_ROWS[name] for name in (*_FRESH, *fresh, *untouched)}
    fixed = {r for g in _FIXED_GROUPS for r in range(GROUPS[g][0], GROUPS[g][0] + GROUPS[g][1])}
    skip_out = fixed | {_ROWS[name] for name in untouched}
    rows_in = tuple(r for r in range(IN_ROWS) if r not in skip_in)
    rows_out = tuple(r for r in range(OUT_FIRST, N_PERSISTENT) if r not in skip_out)
    return rows_in, rows_out
MEAS_FIRST = _ROWS[MEASUREMENT[0]]
MEAS_END = MEAS_FIRST + len(MEASUREMENT)
"""The controller's measurement is rows ``[MEAS_FIRST, MEAS_END)``."""


def quantity(name: str) -> Quantity:
    """The declaration of ``name``."""
    for q in ORDERED:
        if q.name == name:
            return q
    raise KeyError(f"no quantity {name!r}; declared: {[q.name for q in ORDERED]}")


def group_fields(group: str) -> tuple[str, ...]:
    """The quantities of ``group`` in column order (``Engine.view(group)[..., k]`` is the k-th)."""
    if group not in GROUPS:
        raise KeyError(f"no group {group!r}; groups: {sorted(GROUPS)}")
    return tuple(q.name for q in ORDERED if q.group == group)


def layout_table() -> str:
    """The layout as a markdown table (``docs/architecture.md`` embeds it)."""
    lines = ["| rows | name | kind | stage | unit | meaning |", "|---|---|---|---|---|---|"]
    for q in ORDERED:
        r = _ROWS[q.name]
        span = f"{r}" if q.width == 1 else f"{r}-{r + q.width - 1}"
        per = " (per team)" if q.per == "team" else ""
        group = f" [{q.group}]" if q.group else ""
        lines.append(f"| {span} | `{q.name}`{group} | {q.kind} | {q.stage} | {q.unit} | {q.doc}{per} |")
    return "\n".join(lines)


def write_layout_table(path: str) -> None:
    """Replace the table between the ``<!-- layout-table -->`` markers of the file ``path``."""
    from pathlib import Path

    text = Path(path).read_text()
    start, end = "<!-- layout-table -->\n", "<!-- /layout-table -->"
    if start not in text or end not in text:
        raise ValueError(f"{path} has no {start.strip()} ... {end} markers")
    head, rest = text.split(start, 1)
    if end not in rest:  # only before the start marker: the table's place is ambiguous, write nothing
        end_line = text[:text.index(end)].count("\n") + 1
        start_line = head.count("\n") + 1
        raise ValueError(f"{path}: {end} (line {end_line}) must come after {start.strip()} (line {start_line})")
    Path(path).write_text(head + start + layout_table() + "\n" + end + rest.split(end, 1)[1])
