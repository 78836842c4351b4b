"""The compiled simulation engine: B teams x n followers, advanced K physics steps per call.

Block header
------------
State       per follower: the persistent rows of :mod:`nmr_env.layout` (plant state, held
            torques, trigger state, the latest measurement, episode metrics) in one
            ``(B, n, N_PERSISTENT)`` array, and the controller's own state.
Inputs      the leader track ``(T, 6)`` at every physics sample of the episode (shared by all
            teams; team ``b`` reads row ``step[b]``, so teams may be at different times), the
            per-follower input rows (true plant, disturbance, formation) set at reset, and the
            residual torques [N m] held over the call.
Outputs     observations and rewards (:mod:`nmr_env.observation`, :mod:`nmr_env.reward`), the
            metrics and an optional per-sample log.
Per sample  the stages of :mod:`nmr_env.stages`, in order: sense, communicate, control, actuate,
            account, integrate (SPEC section 1, a sampled-data system at the physics rate
            ``dt``). A follower outside (7)-(8), outside the barrier set or not finite stops its
            team, and so does contact between two robots when the task says so (:func:`_stop`).
            After the K samples the followers sense and communicate once more, at ``t_K``, for
            the observation.

Teams are simulated a block at a time (:func:`advance_block`; blocks of whole teams, at most
``LANES`` followers, fixed by B and n by :func:`team_blocks`): the followers of a block are the
lanes of one scratch array, row ``q`` of lane ``r`` at ``sc[q * LANES + r]`` (the rows are
declared in :mod:`nmr_env.layout`). ``LANES`` is a compile-time constant, so LLVM proves that rows
never overlap and vectorises each stage's loops over lanes; lanes are independent, so a team's
trajectory does not depend on its block or lane (tested against the single env). The serial
driver and the ``prange`` driver run the same block kernel.

The arrays travel as four bundles (named tuples): :class:`World` (fixed at construction),
:class:`Teams` (the per-team state), :class:`Task` (observation and reward) and :class:`Scratch`
(one set of block buffers per block).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np
from numba import config, njit, prange

from .channel import MSG_FIELDS, ChannelConfig, check_ring
from .controller import OUT_SIZE, ZERO_KERNEL, check_controller, initial_state, kernel_handle
from .cost import cost_team
from .dynamics import plant_constants
from .jit import CACHED, HOT, HOT_INLINE
from .layout import GROUPS, IN_ROWS, LANES, N_PERSISTENT, N_ROWS, PARKED, L, R, copy_rows
from .observation import N_PARAMS as N_OBS_PARAMS
from .observation import OBS_DIM, OBS_DIM_CHANNEL, observe
from .reward import N_TERMS, RewardWeights, reward_team
from .sensing import SensingConfig
from .stages import communicate as _communicate
from .stages import sense as _sense
from .stages.account import account
from .stages.actuate import actuate
from .stages.communicate import communicate
from .stages.control import control, measure_fixed, measurement
from .stages.integrate import integrate, shaking
from .stages.sense import BARRIER_EXIT, COLLIDED, DIVERGED, RUNNING, VIOLATED, proximity, sense
from .vecmath import map_sincos

__all__ = ["BARRIER_EXIT", "COLLIDED", "DIVERGED", "LOG_FIELDS", "RUNNING", "VIOLATED", "Engine", "TaskOptions",
           "team_blocks"]

# The per-sample log (only written when a log array is passed): field name -> layout row.
_LOG = (("x", "x"), ("y", "y"), ("psi", "psi"), ("v", "v"), ("omega", "omega"), ("d", "d"), ("phi", "phi"),
        ("z_d", "z_d"), ("z_phi", "z_phi"), ("w_v", "w_v"), ("w_omega", "w_omega"), ("tau_v", "u_v"),
        ("tau_omega", "u_omega"), ("event_v", "event_v"), ("event_omega", "event_omega"), ("eta_v", "eta_v"),
        ("eta_omega", "eta_omega"))
LOG_FIELDS = tuple(name for name, _ in _LOG)
LOG_ROWS = tuple(getattr(R, row) for _, row in _LOG)
N_LOG = len(LOG_FIELDS)


class World(NamedTuple):
    """What is fixed when the engine is built."""

    blocks: np.ndarray  # (n_blocks, 2) int64: first team, team count (team_blocks)
    parents: np.ndarray  # (n,) int64: parent of each follower, 0 = the leader
    ctrl_params: np.ndarray  # the controller's params
    trigger_code: int  # rule of nmr_env.trigger
    trigger_params: np.ndarray  # TriggerConfig.params(dt)
    sense: int  # variant of nmr_env.stages.sense
    sense_params: np.ndarray  # SensingConfig.params()
    communicate: int  # variant of nmr_env.stages.communicate
    channel_params: np.ndarray  # ChannelConfig.params(dt)
    dt: float  # physics step [s]
    contact: float  # two robots closer than this are in contact [m] (two body radii; 0: never)
    stop_violation: bool  # a violation of (7)-(8) or a barrier exit ends the episode
    stop_contact: bool  # contact ends the episode
    scaled_trigger: bool  # the agent scales each channel's trigger threshold (th_scale_* rows)
    rows_in: np.ndarray  # (k,) int64: the persistent rows a call copies into a block (nmr_env.layout.copy_rows)
    rows_out: np.ndarray  # (m,) int64: those it copies back out


class Teams(NamedTuple):
    """The per-team state between calls."""

    lanes: np.ndarray  # (B, n, N_PERSISTENT): the persistent rows of nmr_env.layout
    ctrl_state: np.ndarray  # (B, n, state_size): the controller's state
    step: np.ndarray  # (B,) int64: samples done in the episode (the leader track's row)
    status: np.ndarray  # (B,) int64: RUNNING or why the team stopped
    t0: np.ndarray  # (B,) float64: time of the episode's first sample [s]
    channel: np.ndarray  # (slots, B, n, MSG_FIELDS): each link's messages in flight (nmr_env.channel)


class Task(NamedTuple):
    """The RL task around the physics: what the agents observe and are rewarded."""

    obs_params: np.ndarray  # nmr_env.observation P_*: the virtual controls' gains and the scales
    obs: np.ndarray  # (B, n, OBS_DIM or OBS_DIM_CHANNEL) float32
    weights: np.ndarray  # (N_TERMS,) reward weights in REWARD_TERMS order
    action_scale: np.ndarray  # (2,) the residual limits [N m]
    prev_residual: np.ndarray  # (B, n, 2) the residual of the previous call [N m]
    terms: np.ndarray  # (B, n, N_TERMS) each term's contribution to the last reward
    episode_terms: np.ndarray  # (B, n, N_TERMS) their sums over the episode
    reward: np.ndarray  # (B, n)
    cost: np.ndarray  # (B, n): the safety cost of the last call (nmr_env.cost)


class Scratch(NamedTuple):
    """One set of buffers per block (every lane of a call is written before it is read)."""

    rows: np.ndarray  # (n_blocks, N_ROWS * LANES): the layout's rows (the controller's measurement among them)
    ctl: np.ndarray  # (n_blocks, state_size, LANES): the controller's state
    saved: np.ndarray  # (n_blocks, state_size, LANES): the state of stopped lanes, set aside
    out: np.ndarray  # (n_blocks, OUT_SIZE, LANES): the controller's command


# ---------------------------------------------------------------------------
# The block kernel and its bookkeeping.
# ---------------------------------------------------------------------------


@njit(**HOT)
def _copy_in(b0, nb, teams, sc, ctl, rows):
    """The block's persistent rows ``rows`` from the teams' arrays (inputs and state; call sums zeroed).

    A transpose, row after row: each row of the block is written in lane order while the few
    teams' cache lines it reads from stay in L1 for the next row (lane after lane, every row of a
    lane, writes a different cache line of the block at each row, measured 20% slower)."""
    lanes, cs = teams.lanes, teams.ctrl_state
    n = lanes.shape[1]
    nl = n * nb
    for k in range(rows.shape[0]):
        c = rows[k]
        for i in range(n):
            for t in range(nb):
                sc[c * L + i * nb + t] = lanes[b0 + t, i, c]
    for c in range(cs.shape[2]):
        for i in range(n):
            for t in range(nb):
                ctl[c, i * nb + t] = cs[b0 + t, i, c]
    for c in range(IN_ROWS, N_PERSISTENT):
        for r in range(nl):
            sc[c * L + r] = 0.0
    for r in range(nl):
        sc[R.dist_sin1 * L + r] = 0.0
        sc[R.dist_sin2 * L + r] = 0.0
        sc[R.mask * L + r] = 0.0


@njit(**HOT)
def _copy_out(b0, nb, ran, teams, sc, ctl, rows):
    """State and call sums (``rows``) back to the teams that ran (row after row, as :func:`_copy_in`)."""
    lanes, cs = teams.lanes, teams.ctrl_state
    n = lanes.shape[1]
    for k in range(rows.shape[0]):
        c = rows[k]
        for i in range(n):
            for t in range(nb):
                if ran[t]:
                    lanes[b0 + t, i, c] = sc[c * L + i * nb + t]
    for c in range(cs.shape[2]):
        for i in range(n):
            for t in range(nb):
                if ran[t]:
                    cs[b0 + t, i, c] = ctl[c, i * nb + t]


@njit(**HOT)
def _start_sample(b0, nb, n, done, final, step, t0, track, dt, sc):
    """The sample's per-team rows (the leader; mask, time, first flag of every lane). A team whose
    track ends here is done. Returns ``(any team runs, any team does not)``."""
    any_alive = False
    any_dead = False
    for t in range(nb):
        b = b0 + t
        if not done[t] and not final and step[b] + 1 >= track.shape[0]:
            done[t] = True  # the track ends here: nothing to measure the next sample against
        any_alive = any_alive or not done[t]
        any_dead = any_dead or done[t]
        row = min(step[b], track.shape[0] - 1)  # parked teams may sit past a shorter track
        sc[R.lead_x * L + t] = track[row, 0]
        sc[R.lead_y * L + t] = track[row, 1]
        sc[R.lead_psi * L + t] = track[row, 2]
        sc[R.lead_v * L + t] = track[row, 3]
        sc[R.lead_omega * L + t] = track[row, 4]
    map_sincos(sc, R.lead_psi * L, R.lead_sin * L, R.lead_cos * L, nb)
    for t in range(nb):
        b = b0 + t
        alive = not done[t]
        for i in range(n):
            r = i * nb + t
            sc[R.mask * L + r] = 1.0 if alive else 0.0
            sc[R.time * L + r] = t0[b] + step[b] * dt
            sc[R.sample * L + r] = step[b]
            sc[R.first * L + r] = 1.0 if step[b] == 0 else 0.0
    return any_alive, any_dead


@njit(**HOT)
def _park(sc, nl, restore):
    """Set aside (``restore=False``) or put back the measured rows of the lanes that do not run:
    a team that stopped, or whose track ended, earlier in the call keeps its last measurement."""
    for r in range(nl):
        if sc[R.mask * L + r] == 0.0:
            for k in range(len(PARKED)):
                if restore:
                    sc[PARKED[k] * L + r] = sc[(R.parked + k) * L + r]
                else:
                    sc[(R.parked + k) * L + r] = sc[PARKED[k] * L + r]


@njit(**HOT_INLINE)
def _quiet(sc, nl):
    """Whether no lane of the block has anything for :func:`_stop` to do: every stop code
    ``RUNNING``, no contact, none still marked as violating (whose flag :func:`_stop` would clear)."""
    busy = 0  # an integer count: a floating-point flag would keep the loop from vectorising
    for r in range(nl):
        calm = sc[R.stop_code * L + r] == RUNNING and sc[R.contact * L + r] == 0.0 and sc[R.violating * L + r] == 0.0
        busy += 0 if calm else 1
    return busy == 0


@njit(**HOT)
def _stop(b0, nb, n, done, status, sc, final, world):
    """Count what the sample costs and stop the teams that end here. Returns whether one did.

    A team ends when a follower is not finite, or is outside (7)-(8) or the barrier set (unless
    ``world.stop_violation`` is off), or touches another robot (when ``world.stop_contact``, whether
    or not it is inside (7)-(8): status ``COLLIDED`` over ``VIOLATED`` and ``BARRIER_EXIT``); the
    first such follower is the one that ended it, and the record of all its followers then holds
    this sample's measurement. Contact and violations of (7)-(8) are counted (``n_contact``,
    ``violations``: each entry into violation once) for every follower, but not at the
    observation's sample ``final`` of a team that goes on: the next call's first sample repeats it.

    Almost every sample has nothing to count or stop: the caller skips this call when
    :func:`_quiet` says so (one vectorised pass instead of these per-team loops).
    """
    stopped = False
    for t in range(nb):
        if done[t]:
            continue
        ender = -1
        end_code = RUNNING
        for i in range(n):
            r = i * nb + t
            code = int(sc[R.stop_code * L + r])
            # contact outranks a violation: a follower already outside (7)-(8) with stop_violation
            # off is where a collision is likeliest; only a diverged state (no position) stays DIVERGED
            if world.stop_contact and sc[R.contact * L + r] > 0.0 and code != DIVERGED:
                code = COLLIDED
            ends = code in (DIVERGED, COLLIDED) or (world.stop_violation and code != RUNNING)
            if ends and ender < 0:
                ender = i
                end_code = code
        if final and ender < 0:
            continue
        for i in range(n):
            r = i * nb + t
            if sc[R.contact * L + r] > 0.0:
                sc[R.n_contact * L + r] += 1.0
                sc[R.call_contact * L + r] += 1.0
            violated = int(sc[R.stop_code * L + r]) == VIOLATED
            if violated:
                sc[R.call_violated * L + r] = 1.0
                if sc[R.violating * L + r] == 0.0:
                    sc[R.violations * L + r] += 1.0
            sc[R.violating * L + r] = 1.0 if violated else 0.0
        if ender >= 0:
            status[b0 + t] = end_code
            sc[R.stopped * L + ender * nb + t] = 1.0
            if end_code == DIVERGED:  # a state that blew up is no safer than one outside (7)-(8)
                sc[R.call_violated * L + ender * nb + t] = 1.0
            done[t] = True
            stopped = True
            for q in range(n):
                sc[R.mask * L + q * nb + t] = 0.0
    return stopped


@njit(**HOT)
def _write_log(sc, log, b0, nb, n, k):
    for t in range(nb):
        for i in range(n):
            r = i * nb + t
            if sc[R.mask * L + r] == 0.0:
                continue
            for c in range(len(LOG_ROWS)):
                log[b0 + t, k, i, c] = sc[LOG_ROWS[c] * L + r]


@njit(**HOT)
def advance_block(b0, nb, world, teams, buf, ctrl, track, n_steps, active, log):
    """Advance teams ``b0 .. b0 + nb - 1`` (one block, ``nb * n <= LANES`` lanes, buffers ``buf``
    of :class:`Scratch`, the controller kernel at address ``ctrl``) by ``n_steps`` physics steps;
    returns which teams ran."""
    sc, ctl, saved, out = buf
    n = teams.lanes.shape[1]
    nl = nb * n
    _copy_in(b0, nb, teams, sc, ctl, world.rows_in)
    ran = np.zeros(nb, dtype=np.bool_)
    done = np.ones(nb, dtype=np.bool_)
    for t in range(nb):
        # a team whose track ends before its first sample does not run: it measures nothing, and the
        # measured rows, which a call does not copy in, must not be copied out
        ended = n_steps > 0 and teams.step[b0 + t] + 1 >= track.shape[0]
        ran[t] = active[b0 + t] and teams.status[b0 + t] == RUNNING and not ended
        done[t] = not ran[t]
    shake = shaking(sc, nl)
    logging = log.shape[0] > 0
    measure_fixed(sc, nl, world.dt)
    me = measurement(sc)
    for k in range(n_steps + 1):
        final = k == n_steps  # the measurement at t_K, for the observation
        any_alive, any_dead = _start_sample(b0, nb, n, done, final, teams.step, teams.t0, track, world.dt, sc)
        if not any_alive:
            break
        if any_dead:
            _park(sc, nl, False)
        sense(world.sense, sc, world.parents, nb, n, world.sense_params)
        proximity(sc, nb, n, world.contact)
        communicate(world.communicate, sc, world.parents, nb, n, final, teams.channel, b0, world.channel_params)
        if any_dead:
            _park(sc, nl, True)
        if not _quiet(sc, nl) and _stop(b0, nb, n, done, teams.status, sc, final, world):
            any_dead = True
        if final:
            break
        control(ctrl, world.ctrl_params, sc, me, ctl, saved, out, nl, any_dead)
        actuate(sc, world.trigger_code, world.trigger_params, nl, world.scaled_trigger)
        account(sc, nl)
        if logging:
            _write_log(sc, log, b0, nb, n, k)
        integrate(sc, nl, world.dt, shake)
        for t in range(nb):
            if not done[t]:
                teams.step[b0 + t] += 1
    _copy_out(b0, nb, ran, teams, sc, ctl, world.rows_out)
    return ran


@njit(**HOT_INLINE)
def _advance_one(blk, world, teams, task, scratch, ctrl, track, n_steps, active, log):
    """Block ``blk``, then the observation and reward of its active teams."""
    b0, nb = world.blocks[blk, 0], world.blocks[blk, 1]
    buf = (scratch.rows[blk], scratch.ctl[blk], scratch.saved[blk], scratch.out[blk])
    ran = advance_block(b0, nb, world, teams, buf, ctrl, track, n_steps, active, log)
    lanes = teams.lanes
    for t in range(nb):
        b = b0 + t
        if not active[b]:
            continue
        if not ran[t]:  # a stopped team: nothing accumulated this call
            for i in range(lanes.shape[1]):
                for c in range(IN_ROWS, N_PERSISTENT):
                    lanes[b, i, c] = 0.0
        observe(lanes[b], task.obs_params, world.trigger_code, world.trigger_params, task.obs[b])
        reward_team(lanes[b], task.weights, task.action_scale, task.prev_residual[b], task.terms[b],
                    task.episode_terms[b], task.reward[b])
        cost_team(lanes[b], task.cost[b])


@njit(**CACHED)
def advance(world, teams, task, scratch, ctrl, track, n_steps, active, log):
    """Advance the active teams block after block and write their observations and rewards."""
    for blk in range(world.blocks.shape[0]):
        _advance_one(blk, world, teams, task, scratch, ctrl, track, n_steps, active, log)


@njit(**CACHED, parallel=True)
def advance_parallel(world, teams, task, scratch, ctrl, track, n_steps, active, log):
    """:func:`advance` with the blocks spread over numba's threads (blocks are independent and
    fixed by B and n alone, so the result does not depend on the thread count)."""
    for blk in prange(world.blocks.shape[0]):
        _advance_one(blk, world, teams, task, scratch, ctrl, track, n_steps, active, log)


def _copy_plan(communicate: int) -> tuple[np.ndarray, np.ndarray]:
    """The rows a call copies in and out with communicate variant ``communicate`` (a code)."""
    rows_in, rows_out = copy_rows(_communicate.FRESH.get(communicate, ()), _communicate.UNTOUCHED.get(communicate, ()))
    return np.array(rows_in, dtype=np.int64), np.array(rows_out, dtype=np.int64)


def team_blocks(n_teams: int, n_followers: int) -> np.ndarray:
    """``(n_blocks, 2)`` rows ``(first team, team count)``: whole teams, at most LANES lanes a
    block, and at least eight blocks when there are enough teams (work for every thread). A
    function of B and n only, so results never depend on the thread count."""
    if n_followers > LANES:
        raise ValueError(f"the engine simulates at most {LANES} followers per team, got {n_followers}")
    per = max(1, min(LANES // n_followers, -(-n_teams // 8)))
    starts = np.arange(0, n_teams, per)
    return np.stack([starts, np.minimum(per, n_teams - starts)], axis=1).astype(np.int64)


@dataclass(frozen=True)
class TaskOptions:
    """The task layer's settings of an :class:`Engine` (observation and reward)."""

    scales: tuple = (9.0, 9.0, 1.0, 1.0, 10.0)
    """Observation gains and scales ``(k_d, k_phi, v_scale, omega_scale, tau_scale)``."""
    reward: RewardWeights = RewardWeights()
    """The reward's weights."""
    action_scale: tuple = (1.0, 1.0)
    """The residual limits ``(lim_v, lim_omega)`` [N m] that normalise the action in the reward."""
    observe_channel: bool = False
    """Append the channel entries to the observation (:mod:`nmr_env.observation`)."""
    cost_margin: float = 0.8
    """``|z|/kb`` above which a sample costs (:mod:`nmr_env.cost`)."""
    terminate_on_violation: bool = True
    """A violation of (7)-(8) or a barrier exit ends the episode (off: it goes on, and costs)."""
    terminate_on_collision: bool = False
    """Contact between two robots ends the episode (status ``COLLIDED``)."""
    trigger_action: bool = False
    """The agent also scales each channel's trigger threshold (rows ``th_scale_*``)."""


class _Driver:
    """A compiled driver called with arguments of fixed types.

    numba's dispatcher resolves the types of every argument at every call; for the engine's
    bundles of arrays that costs several microseconds, a tenth of a single env's step. After
    the first call this calls the compiled entry point of that signature directly. The engine
    only ever passes the same bundles, an ``int`` handle, a C-contiguous float64 track, an int,
    a bool mask and a 4-D float64 log (:meth:`Engine.advance` makes sure).
    """

    def __init__(self, dispatcher):
        self.dispatcher = dispatcher
        self._entry = None

    def __call__(self, *args):
        if self._entry is not None:
            return self._entry(*args)
        result = self.dispatcher(*args)
        if not config.DISABLE_JIT:
            cres = self.dispatcher.overloads.get(tuple(numba.typeof(a) for a in args))
            self._entry = None if cres is None else cres.entry_point
        return result


class Engine:
    """Arrays and the compiled kernel for B teams of n followers sharing one formation.

    The engine knows nothing of Gymnasium or PettingZoo; :mod:`nmr_env.env`, the vector env and
    :func:`nmr_env.scenario.simulate` all drive it.

    Args:
        spec: formation (topology, desired geometry, constraints).
        controller: expert satisfying :class:`nmr_env.controller.Controller`, or ``None``
            (command = residual only).
        trigger: :class:`nmr_env.trigger.TriggerConfig`.
        n_teams: B.
        dt: physics step [s].
        tau_max: wheel torque saturation [N m] (``inf`` = none), or one per follower.
        robot_radius: body radius [m]: two robots closer than twice this are in contact (0: never).
        steady_after: where the steady state starts [s] (its metrics: :mod:`nmr_env.metrics`).
        sensing: :class:`nmr_env.sensing.SensingConfig` (``None``: exact).
        channel: :class:`nmr_env.channel.ChannelConfig` (``None``: ideal).
        communicate: variant of :mod:`nmr_env.stages.communicate` (default: ``channel`` for a
            non-ideal ``channel``, else ``ideal``).
        task: :class:`TaskOptions` (observation and reward; ``None``: the defaults).
    """

    def __init__(self, spec, controller, trigger, n_teams=1, dt=1e-3, tau_max=math.inf, sensing=None, channel=None,
                 communicate=None, task=None, robot_radius=0.0, steady_after=2.0):
        task = task or TaskOptions()
        if controller is not None and not task.terminate_on_violation:
            raise ValueError("terminate_on_violation=False needs base_controller=None: the expert's barrier laws "
                             "(14)-(25) are undefined outside the barrier set, so with an expert a violation ends "
                             "the episode")
        self.cost_margin = float(task.cost_margin)
        self.steady_from = float(round(steady_after / dt))
        self.spec = spec
        self.controller = controller
        self.trigger = trigger
        self.dt = float(dt)
        B, n = int(n_teams), spec.n_followers
        self.tau_max = np.broadcast_to(np.asarray(tau_max, dtype=np.float64), (n,)).copy()
        self.sensing = sensing or SensingConfig()
        self.channel = channel or ChannelConfig()
        if communicate is None:
            communicate = "ideal" if self.channel.ideal else "channel"
        self.n_teams, self.n = B, n
        if controller is None:
            self._kernel, cparams, ns = ZERO_KERNEL, np.zeros(1), 1
        else:
            check_controller(controller)
            self._kernel, ns = controller.kernel, max(int(controller.state_size), 1)
            cparams = np.ascontiguousarray(controller.params, dtype=np.float64)
        # what every team's controller starts an episode with (per-follower constants)
        self._ctrl_start = np.zeros((n, ns)) if controller is None else initial_state(controller, n)
        if communicate not in _communicate.VARIANTS:
            raise ValueError(f"unknown communicate variant {communicate!r}; known: {_communicate.VARIANTS}")
        # before any parameter row: a delay of absurd length would not even convert to a float
        slots = check_ring(self.channel, self.dt, B * n) if communicate == "channel" else 1
        blocks = team_blocks(B, n)
        sense_variant = _sense.EXACT if self.sensing.exact else _sense.NOISY
        self.world = World(blocks, np.asarray(spec.parents, dtype=np.int64), cparams, trigger.code,
                           trigger.params(self.dt), sense_variant, self.sensing.params(),
                           _communicate.VARIANTS.index(communicate), self.channel.params(self.dt), self.dt,
                           2.0 * float(robot_radius), bool(task.terminate_on_violation),
                           bool(task.terminate_on_collision), bool(task.trigger_action),
                           *_copy_plan(_communicate.VARIANTS.index(communicate)))
        self.teams = Teams(np.zeros((B, n, N_PERSISTENT)), np.zeros((B, n, ns)), np.zeros(B, dtype=np.int64),
                           np.zeros(B, dtype=np.int64), np.zeros(B), np.zeros((slots, B, n, MSG_FIELDS)))
        obs_params = np.asarray(task.scales, dtype=np.float64)
        if obs_params.shape != (N_OBS_PARAMS,):
            raise ValueError(f"scales must be {N_OBS_PARAMS} numbers (k_d, k_phi, v_scale, omega_scale, tau_scale), "
                             f"got {task.scales!r}")
        obs_dim = OBS_DIM_CHANNEL if task.observe_channel else OBS_DIM
        self.task = Task(obs_params, np.zeros((B, n, obs_dim), dtype=np.float32), task.reward.as_array(),
                         np.asarray(task.action_scale, dtype=np.float64).reshape(2), np.zeros((B, n, 2)),
                         np.zeros((B, n, N_TERMS)), np.zeros((B, n, N_TERMS)), np.zeros((B, n)), np.zeros((B, n)))
        nblk = blocks.shape[0]
        self.scratch = Scratch(np.zeros((nblk, N_ROWS * LANES)), np.zeros((nblk, ns, LANES)),
                               np.zeros((nblk, ns, LANES)), np.zeros((nblk, OUT_SIZE, LANES)))
        self.formation = np.array(spec.rows, dtype=np.float64)  # (n, 7): what reset_team writes
        self._views()

    def _views(self) -> None:
        """Named views of the bundles' arrays and the drivers (rebuilt after unpickling)."""
        self.lanes = self.teams.lanes
        self.states = self.view("plant_state")
        self.plant = self.view("plant")
        self.dist = self.view("disturbance")
        self.held = self.view("held")
        self.residual = self.view("residual")
        self.ctrl_state = self.teams.ctrl_state
        self.step_count = self.teams.step
        self.status = self.teams.status
        self.t0 = self.teams.t0
        self.obs = self.task.obs
        self.reward = self.task.reward
        self.reward_terms = self.task.terms
        self.episode_reward_terms = self.task.episode_terms
        self.cost = self.task.cost
        self._no_log = np.zeros((0, 0, self.n, N_LOG))
        self._all = np.ones(self.n_teams, dtype=np.bool_)
        self._serial = _Driver(advance)
        self._parallel = _Driver(advance_parallel)

    # Pickling keeps the bundles (the whole state), not the views into them nor the drivers.
    _DERIVED = ("lanes", "states", "plant", "dist", "held", "residual", "ctrl_state", "step_count", "status", "t0",
                "obs", "reward", "reward_terms", "episode_reward_terms", "cost", "_no_log", "_all", "_serial",
                "_parallel")

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k not in self._DERIVED}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._views()

    def view(self, name: str) -> np.ndarray:
        """The teams' rows of quantity or group ``name`` of :mod:`nmr_env.layout`: ``(B, n)`` for a
        single row, ``(B, n, width)`` for a group (views: writing them writes the engine's state)."""
        if name in GROUPS:
            start, width = GROUPS[name]
            return self.lanes[:, :, start:start + width]
        row = getattr(R, name, None)
        if row is None or row >= N_PERSISTENT:
            raise KeyError(f"{name!r} is not a persistent quantity or group of nmr_env.layout")
        return self.lanes[:, :, row]

    def reset_team(self, b, follower_states, plant_rows, dist_rows, t0=0.0, noise_seed=0):
        """Reset team ``b``: follower states ``(n, 5)``, plant rows ``(n, 7)`` (``RobotParams.as_array``),
        disturbance rows ``(n, 7)``, the seed of its sensor noise and channel draws (an integer
        below 2^52); everything else starts at zero."""
        q = self.lanes[b]
        q[:] = 0.0
        q[:, R.tau_max] = self.tau_max
        q[:, R.noise_seed] = float(noise_seed)
        q[:, R.cost_margin] = self.cost_margin
        q[:, R.steady_from] = self.steady_from
        q[:, R.th_scale_v] = 1.0  # the rule's own thresholds until an agent scales them
        q[:, R.th_scale_omega] = 1.0
        q[:, R.t_unsettled] = -1.0  # settled from the start until a sample says otherwise
        self.states[b] = follower_states
        self.plant[b] = plant_rows
        self.dist[b] = dist_rows
        self.view("formation")[b] = self.formation
        start, width = GROUPS["plant_constants"]
        for i, p in enumerate(np.asarray(plant_rows, dtype=np.float64)):
            q[i, start:start + width] = plant_constants(p[0], p[1], p[2], p[3])
        q[:, R.min_iet_v] = np.inf
        q[:, R.min_iet_omega] = np.inf
        q[:, R.min_near] = np.inf
        self.ctrl_state[b] = self._ctrl_start
        self.task.prev_residual[b] = 0.0
        self.task.episode_terms[b] = 0.0
        self.task.cost[b] = 0.0
        self.t0[b] = t0
        self.step_count[b] = 0
        self.status[b] = RUNNING

    def measure(self, track, active=None, parallel=False):
        """Fill the measurement rows and observations from the current states (no time passes);
        ``parallel`` as in :meth:`advance` (a caller that steps on the threads measures there too,
        so only one driver is compiled)."""
        self.advance(track, 0, active=active, parallel=parallel)

    def advance(self, track, n_steps, log=None, active=None, parallel=False):
        """Run ``n_steps`` physics steps against the leader ``track`` ``(T, 6)``.

        A team stops early when its step count reaches ``T - 1``. ``log`` (optional) is
        ``(B, n_steps, n, N_LOG)`` (fields :data:`LOG_FIELDS`); ``active`` (optional, ``(B,)``
        bool) selects the teams to advance; ``parallel`` spreads the teams over numba's threads.
        """
        track = _c_array(track, np.float64, 2, "track")
        if track.shape[1] != 6:
            raise ValueError(f"track must have 6 columns (x, y, psi, v, omega, v_dot), got shape {track.shape}")
        if log is None:
            log = self._no_log
        elif not (isinstance(log, np.ndarray) and log.dtype == np.float64 and log.ndim == 4
                  and log.flags.c_contiguous and log.flags.writeable):
            raise ValueError("log must be a writable C-contiguous float64 array (B, n_steps, n, N_LOG)")
        active = self._all if active is None else _c_array(active, np.bool_, 1, "active")
        driver = self._parallel if parallel else self._serial
        driver(self.world, self.teams, self.task, self.scratch, kernel_handle(self._kernel), track, int(n_steps),
               active, log)

    @property
    def time(self) -> np.ndarray:
        return self.t0 + self.step_count * self.dt


def _c_array(a, dtype, ndim: int, name: str) -> np.ndarray:
    """``a`` as a writable C-contiguous array of ``dtype`` (the driver's fixed argument types)."""
    if not (isinstance(a, np.ndarray) and a.dtype == dtype and a.flags.c_contiguous and a.flags.writeable):
        a = np.array(a, dtype=dtype, order="C")
    if a.ndim != ndim:
        raise ValueError(f"{name} must be a {ndim}-D array, got shape {a.shape}")
    return a
