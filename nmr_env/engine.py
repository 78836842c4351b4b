"""The compiled simulation engine: B teams x n followers, advanced K physics steps per call.

Block header
------------
State       per follower: plant state ``(x, y, psi, w1, w2)``, controller state, held torques
            ``(u_v, u_omega)`` of the event-triggered channel, episode metrics.
Inputs      the leader track ``(T, 6)`` at every physics sample of the episode (shared by all
            teams; team ``b`` reads row ``step_count[b]``, so teams may be at different times),
            residual torques ``(B, n, 2)`` [N m] held over the call.
Outputs     observations, rewards, per-step accumulators, the latest measurements and an
            optional per-sample log.
Per sample  (SPEC section 1, sampled-data system at the physics rate ``dt``):

1. every follower measures ``(d, phi, gamma, v, omega, v_j, omega_j)`` of the state at ``t_k``
   (eqs. 4-6); a violation of (7)-(8) or a non-finite state stops the team;
2. the expert kernel gives ``w``; the command ``w + residual`` passes the trigger rule, which
   updates the held torque ``u`` (eqs. 26-29);
3. each plant advances one RK4 step with ``u`` held (eq. 1), wheel disturbances added.

After the K steps the followers measure once more at ``t_K`` for the observation.

The per-team body :func:`advance_team` is shared by the serial loop here and by any batched
(parallel) driver, so every equation exists once.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .controller import (
    M_COSGAMMA,
    M_COSPHI,
    M_D,
    M_DT,
    M_FIRST,
    M_GAMMA,
    M_KBD,
    M_KBPHI,
    M_OMEGA,
    M_OMEGAJ,
    M_PHI,
    M_SINGAMMA,
    M_SINPHI,
    M_T,
    M_V,
    M_VJ,
    M_ZD,
    M_ZPHI,
    MEAS_SIZE,
    OUT_SIZE,
    OUT_WOMEGA,
    OUT_WV,
    ZERO_KERNEL,
    check_controller,
)
from .dynamics import P_B, P_C, P_D11, P_D22, P_M11, P_M12, P_R, rk4, wheel_to_body, wheel_torques
from .formation import (
    F_DCOL,
    F_DCON,
    F_DDES,
    F_KBD,
    F_KBPHI,
    F_PHICON,
    F_PHIDES,
    bearing_terms,
    blf_capped_sum,
    constraint_violated,
    parent_in_frame,
    virtual_controls,
)
from .jit import HOT
from .trigger import is_event, threshold
from .vecmath import atan2_4, cos4, sin4

# Team status codes. BARRIER_EXIT: a follower left the barrier set |z| < kb while still inside
# (7)-(8) -- only possible with asymmetric constraints, where kb = min(...) is the tighter
# bound; the BLF laws are undefined there, so the episode ends (SPEC [choice], see docs).
RUNNING, VIOLATED, DIVERGED, BARRIER_EXIT = 0, 1, 2, 3

# Episode metrics per follower.
(
    MT_NEV_V, MT_NEV_W, MT_SUM_ZD2, MT_SUM_ZPHI2, MT_SUM_ABS_ZD, MT_SUM_ABS_ZPHI, MT_MAX_ZD_RATIO,
    MT_MAX_ZPHI_RATIO, MT_MIN_IET_V, MT_MIN_IET_W, MT_LAST_EV_V, MT_LAST_EV_W, MT_PEAK_TV,
    MT_PEAK_TW, MT_SUM_TV2, MT_SUM_TW2, MT_NSAMP, MT_VIOL, MT_STOP,
) = range(19)
N_METRICS = 19  # MT_VIOL counts (7)-(8) violations; MT_STOP marks the follower that ended the episode

# Per-call accumulators per follower (reset at every call).
CH_ERR, CH_BLF, CH_EVENTS, CH_NSAMP = range(4)
N_CHUNK = 4

# Latest measurement per follower.
(
    R_D, R_PHI, R_GAMMA, R_ZD, R_ZPHI, R_V, R_OMEGA, R_VJ, R_OMEGAJ, R_ALPHA_V, R_ALPHA_W, R_WV,
    R_WW, R_CV, R_CW, R_COSPSI, R_SINPSI, R_COSPHI, R_SINPHI, R_COSGAMMA, R_SINGAMMA,
    R_XT, R_YT, R_PSIJ, R_COSJ, R_SINJ,
) = range(26)
N_RECORD = 26  # R_XT .. R_SINJ: scratch of the measurement (parent in the follower's frame, parent heading)

# Per-sample log per follower (only written when a log array is passed).
(
    L_X, L_Y, L_PSI, L_V, L_OMEGA, L_D, L_PHI, L_ZD, L_ZPHI, L_WV, L_WW, L_UV, L_UW, L_EVV, L_EVW,
) = range(15)
N_LOG = 15
LOG_FIELDS = ("x", "y", "psi", "v", "omega", "d", "phi", "z_d", "z_phi", "w_v", "w_omega",
              "tau_v", "tau_omega", "event_v", "event_omega")

# Disturbance row: tau_d = bias + amp sin(2 pi f t + phase), per wheel.
D_BIAS1, D_BIAS2, D_AMP1, D_AMP2, D_FREQ, D_PHASE1, D_PHASE2 = range(7)
DIST_NPARAM = 7

# Observation scales and reward weights.
S_KD, S_KPHI, S_VSCALE, S_WSCALE, S_TAUSCALE = range(5)
RW_ERR, RW_BARRIER, RW_TRIGGER, RW_EFFORT, RW_VIOLATION, RW_LIMV, RW_LIMW, RW_SMOOTH = range(8)
OBS_DIM = 16
BLF_CAP = 10.0
F32_MAX = 3.0e38  # unbounded observation entries must survive the cast to float32


# The hot loop indexes arrays with scalars only and calls no function that takes an array
# (except the controller): numba pairs every array a function binds with an atomic
# reference-count increment and decrement, which were a tenth of the run time.


@njit(**HOT)
def _stop(b, i, code, status, metrics):
    status[b] = code
    metrics[b, i, MT_STOP] = 1.0
    if code == VIOLATED:
        metrics[b, i, MT_VIOL] += 1.0


@njit(**HOT)
def _record_event(metrics, chunk, b, i, idx_n, idx_last, idx_min, t):
    if metrics[b, i, idx_n] > 0.0:
        gap = t - metrics[b, i, idx_last]
        if gap < metrics[b, i, idx_min]:
            metrics[b, i, idx_min] = gap
    metrics[b, i, idx_n] += 1.0
    metrics[b, i, idx_last] = t
    chunk[b, i, CH_EVENTS] += 1.0


@njit(**HOT)
def advance_team(
    b, ctrl, ctrl_params, ctrl_state, states, plant, dist, tau_max, parents, frows, scales,
    trig, held, residual, leader, t0, dt, n_steps, step_count, status, metrics, chunk, record,
    log, meas, cstate, out,
):
    """Advance team ``b`` by ``n_steps`` physics steps (see the module header for the order).

    ``meas``, ``cstate`` and ``out`` are scratch vectors of the controller call.
    """
    n = states.shape[1]
    last = n - 1
    ns = ctrl_state.shape[2]
    for i in range(n):
        for c in range(chunk.shape[2]):
            chunk[b, i, c] = 0.0
    if status[b] != RUNNING:
        return
    logging = log.shape[0] > 0
    k = 0
    while True:
        final = k == n_steps  # the measurement at t_K, for the observation
        row = step_count[b]
        if not final and row + 1 >= leader.shape[0]:
            return  # the track ends here: nothing to measure the next sample against
        t = t0[b] + row * dt
        first = row == 0

        # 1. measure every follower at t_k (eqs. 4-9); trigonometry four followers at a time.
        for g in range(0, n, 4):
            psi4 = (states[b, g, 2], states[b, min(g + 1, last), 2], states[b, min(g + 2, last), 2],
                    states[b, min(g + 3, last), 2])
            c4 = cos4(psi4)
            s4 = sin4(psi4)
            for q in range(min(4, n - g)):
                i = g + q
                record[b, i, R_COSPSI] = c4[q]
                record[b, i, R_SINPSI] = s4[q]
                v, w = wheel_to_body(states[b, i, 3], states[b, i, 4], plant[b, i, P_R], plant[b, i, P_B])
                record[b, i, R_V] = v
                record[b, i, R_OMEGA] = w
        lpsi = leader[row, 2]
        lcos = math.cos(lpsi)
        lsin = math.sin(lpsi)
        for i in range(n):
            j = parents[i]
            if j == 0:
                xj, yj, psij, cj, sj = leader[row, 0], leader[row, 1], lpsi, lcos, lsin
                vj, wj = leader[row, 3], leader[row, 4]
            else:
                xj, yj, psij = states[b, j - 1, 0], states[b, j - 1, 1], states[b, j - 1, 2]
                cj, sj = record[b, j - 1, R_COSPSI], record[b, j - 1, R_SINPSI]
                vj, wj = record[b, j - 1, R_V], record[b, j - 1, R_OMEGA]
            xt, yt, d = parent_in_frame(states[b, i, 0], states[b, i, 1], record[b, i, R_COSPSI],
                                        record[b, i, R_SINPSI], xj, yj)
            record[b, i, R_XT] = xt
            record[b, i, R_YT] = yt
            record[b, i, R_D] = d
            record[b, i, R_PSIJ] = psij
            record[b, i, R_COSJ] = cj
            record[b, i, R_SINJ] = sj
            record[b, i, R_VJ] = vj
            record[b, i, R_OMEGAJ] = wj
        for g in range(0, n, 4):
            i1, i2, i3 = min(g + 1, last), min(g + 2, last), min(g + 3, last)
            phi4 = atan2_4((record[b, g, R_YT], record[b, i1, R_YT], record[b, i2, R_YT], record[b, i3, R_YT]),
                           (record[b, g, R_XT], record[b, i1, R_XT], record[b, i2, R_XT], record[b, i3, R_XT]))
            for q in range(min(4, n - g)):
                record[b, g + q, R_PHI] = phi4[q]
        for i in range(n):
            d = record[b, i, R_D]
            phi = record[b, i, R_PHI]
            v = record[b, i, R_V]
            w = record[b, i, R_OMEGA]
            gamma, cp, sp, cg, sg = bearing_terms(
                phi, record[b, i, R_XT], record[b, i, R_YT], d, states[b, i, 2], record[b, i, R_COSPSI],
                record[b, i, R_SINPSI], record[b, i, R_PSIJ], record[b, i, R_COSJ], record[b, i, R_SINJ],
            )
            z_d = d - frows[i, F_DDES]
            z_phi = phi - frows[i, F_PHIDES]
            record[b, i, R_GAMMA] = gamma
            record[b, i, R_COSPHI] = cp
            record[b, i, R_SINPHI] = sp
            record[b, i, R_COSGAMMA] = cg
            record[b, i, R_SINGAMMA] = sg
            record[b, i, R_ZD] = z_d
            record[b, i, R_ZPHI] = z_phi
            code = RUNNING
            if not (math.isfinite(d) and math.isfinite(phi) and math.isfinite(v) and math.isfinite(w)):
                code = DIVERGED
            elif constraint_violated(d, phi, frows[i, F_DCOL], frows[i, F_DCON], frows[i, F_PHICON]):
                code = VIOLATED
            elif abs(z_d) >= frows[i, F_KBD] or abs(z_phi) >= frows[i, F_KBPHI]:
                code = BARRIER_EXIT
            if code != RUNNING:
                _stop(b, i, code, status, metrics)
                return
            if final:
                a_v, a_w = virtual_controls(d, cp, sp, cg, sg, v, record[b, i, R_VJ], z_d, z_phi,
                                            scales[S_KD], scales[S_KPHI])
                record[b, i, R_ALPHA_V] = a_v
                record[b, i, R_ALPHA_W] = a_w
        if final:
            return

        # 2. control and trigger every follower.
        for i in range(n):
            kb_d = frows[i, F_KBD]
            kb_phi = frows[i, F_KBPHI]
            z_d = record[b, i, R_ZD]
            z_phi = record[b, i, R_ZPHI]
            meas[M_T] = t
            meas[M_DT] = dt
            meas[M_D] = record[b, i, R_D]
            meas[M_PHI] = record[b, i, R_PHI]
            meas[M_GAMMA] = record[b, i, R_GAMMA]
            meas[M_V] = record[b, i, R_V]
            meas[M_OMEGA] = record[b, i, R_OMEGA]
            meas[M_VJ] = record[b, i, R_VJ]
            meas[M_OMEGAJ] = record[b, i, R_OMEGAJ]
            meas[M_ZD] = z_d
            meas[M_ZPHI] = z_phi
            meas[M_KBD] = kb_d
            meas[M_KBPHI] = kb_phi
            meas[M_FIRST] = 1.0 if first else 0.0
            meas[M_COSPHI] = record[b, i, R_COSPHI]
            meas[M_SINPHI] = record[b, i, R_SINPHI]
            meas[M_COSGAMMA] = record[b, i, R_COSGAMMA]
            meas[M_SINGAMMA] = record[b, i, R_SINGAMMA]
            out[OUT_WV] = 0.0
            out[OUT_WOMEGA] = 0.0
            # through a scratch copy: a row view ctrl_state[b, i] would cost a reference-count pair
            for c in range(ns):
                cstate[c] = ctrl_state[b, i, c]
            ctrl(meas, ctrl_params, cstate, out)
            for c in range(ns):
                ctrl_state[b, i, c] = cstate[c]
            w_v = out[OUT_WV]
            w_w = out[OUT_WOMEGA]
            c_v = w_v + residual[b, i, 0]
            c_w = w_w + residual[b, i, 1]
            record[b, i, R_WV] = w_v
            record[b, i, R_WW] = w_w
            record[b, i, R_CV] = c_v
            record[b, i, R_CW] = c_w
            ev_v = is_event(c_v, held[b, i, 0], first, trig)
            if ev_v:
                held[b, i, 0] = c_v
                _record_event(metrics, chunk, b, i, MT_NEV_V, MT_LAST_EV_V, MT_MIN_IET_V, t)
            ev_w = is_event(c_w, held[b, i, 1], first, trig)
            if ev_w:
                held[b, i, 1] = c_w
                _record_event(metrics, chunk, b, i, MT_NEV_W, MT_LAST_EV_W, MT_MIN_IET_W, t)
            # metrics of the sample (errors at t_k, torque applied over [t_k, t_k+1)).
            zd_n = z_d / kb_d
            zphi_n = z_phi / kb_phi
            chunk[b, i, CH_ERR] += zd_n * zd_n + zphi_n * zphi_n
            # capped: the BLF is infinite on the barrier (asymmetric constraints reach it first)
            chunk[b, i, CH_BLF] += blf_capped_sum(z_d, kb_d, z_phi, kb_phi, BLF_CAP)
            chunk[b, i, CH_NSAMP] += 1.0
            metrics[b, i, MT_SUM_ZD2] += z_d * z_d
            metrics[b, i, MT_SUM_ZPHI2] += z_phi * z_phi
            metrics[b, i, MT_SUM_ABS_ZD] += abs(z_d)
            metrics[b, i, MT_SUM_ABS_ZPHI] += abs(z_phi)
            metrics[b, i, MT_MAX_ZD_RATIO] = max(metrics[b, i, MT_MAX_ZD_RATIO], abs(zd_n))
            metrics[b, i, MT_MAX_ZPHI_RATIO] = max(metrics[b, i, MT_MAX_ZPHI_RATIO], abs(zphi_n))
            u_v = held[b, i, 0]
            u_w = held[b, i, 1]
            metrics[b, i, MT_PEAK_TV] = max(metrics[b, i, MT_PEAK_TV], abs(u_v))
            metrics[b, i, MT_PEAK_TW] = max(metrics[b, i, MT_PEAK_TW], abs(u_w))
            metrics[b, i, MT_SUM_TV2] += u_v * u_v
            metrics[b, i, MT_SUM_TW2] += u_w * u_w
            metrics[b, i, MT_NSAMP] += 1.0
            if logging:
                log[b, k, i, L_X] = states[b, i, 0]
                log[b, k, i, L_Y] = states[b, i, 1]
                log[b, k, i, L_PSI] = states[b, i, 2]
                log[b, k, i, L_V] = record[b, i, R_V]
                log[b, k, i, L_OMEGA] = record[b, i, R_OMEGA]
                log[b, k, i, L_D] = record[b, i, R_D]
                log[b, k, i, L_PHI] = record[b, i, R_PHI]
                log[b, k, i, L_ZD] = z_d
                log[b, k, i, L_ZPHI] = z_phi
                log[b, k, i, L_WV] = w_v
                log[b, k, i, L_WW] = w_w
                log[b, k, i, L_UV] = u_v
                log[b, k, i, L_UW] = u_w
                log[b, k, i, L_EVV] = 1.0 if ev_v else 0.0
                log[b, k, i, L_EVW] = 1.0 if ev_w else 0.0

        # 3. every plant advances one RK4 step with its held torque, from the heading measured above.
        for i in range(n):
            tau1, tau2 = wheel_torques(held[b, i, 0], held[b, i, 1], tau_max)
            tau1 += dist[b, i, D_BIAS1]
            tau2 += dist[b, i, D_BIAS2]
            if dist[b, i, D_AMP1] != 0.0 or dist[b, i, D_AMP2] != 0.0:
                ph = 2.0 * math.pi * dist[b, i, D_FREQ] * t
                tau1 += dist[b, i, D_AMP1] * math.sin(ph + dist[b, i, D_PHASE1])
                tau2 += dist[b, i, D_AMP2] * math.sin(ph + dist[b, i, D_PHASE2])
            x, y, psi, w1, w2 = rk4(
                states[b, i, 0], states[b, i, 1], states[b, i, 2], states[b, i, 3], states[b, i, 4],
                record[b, i, R_COSPSI], record[b, i, R_SINPSI], tau1, tau2, plant[b, i, P_R],
                plant[b, i, P_B], plant[b, i, P_M11], plant[b, i, P_M12], plant[b, i, P_C],
                plant[b, i, P_D11], plant[b, i, P_D22], dt,
            )
            states[b, i, 0] = x
            states[b, i, 1] = y
            states[b, i, 2] = psi
            states[b, i, 3] = w1
            states[b, i, 4] = w2
        step_count[b] += 1
        k += 1


@njit(cache=True)
def _clip_finite(x, lo, hi):
    """``x`` clipped to ``[lo, hi]``; 0 when not finite (a diverged state)."""
    if not math.isfinite(x):
        return 0.0
    return min(hi, max(lo, x))


@njit(cache=True)
def observe_team(b, record, held, frows, scales, trig, obs):
    """Write the observation rows of team ``b`` (layout documented in :mod:`nmr_env.env`)."""
    for i in range(record.shape[1]):
        r = record[b, i]
        f = frows[i]
        o = obs[b, i]
        vs = scales[S_VSCALE]
        ws = scales[S_WSCALE]
        ts = scales[S_TAUSCALE]
        # Inside the barrier set |z| < kb these lie in (-1, 1); the terminal sample of an ended
        # episode lies just outside, and a diverged state is not finite: clip and clean so the
        # observation stays in its documented Box.
        o[0] = _clip_finite(r[R_ZD] / f[F_KBD], -1.0, 1.0)
        o[1] = _clip_finite(r[R_ZPHI] / f[F_KBPHI], -1.0, 1.0)
        o[2] = _clip_finite((r[R_V] - r[R_ALPHA_V]) / vs, -F32_MAX, F32_MAX)
        o[3] = _clip_finite((r[R_OMEGA] - r[R_ALPHA_W]) / ws, -F32_MAX, F32_MAX)
        o[4] = _clip_finite(r[R_V] / vs, -F32_MAX, F32_MAX)
        o[5] = _clip_finite(r[R_OMEGA] / ws, -F32_MAX, F32_MAX)
        o[6] = _clip_finite(r[R_VJ] / vs, -F32_MAX, F32_MAX)
        o[7] = _clip_finite(r[R_OMEGAJ] / ws, -F32_MAX, F32_MAX)
        o[8] = _clip_finite(r[R_SINGAMMA], -1.0, 1.0)
        o[9] = _clip_finite(r[R_COSGAMMA], -1.0, 1.0)
        o[10] = _clip_finite(r[R_WV] / ts, -F32_MAX, F32_MAX)
        o[11] = _clip_finite(r[R_WW] / ts, -F32_MAX, F32_MAX)
        o[12] = _clip_finite(held[b, i, 0] / ts, -F32_MAX, F32_MAX)
        o[13] = _clip_finite(held[b, i, 1] / ts, -F32_MAX, F32_MAX)
        for c in range(2):
            th = threshold(held[b, i, c], trig)
            m = 0.0
            if th > 0.0:
                m = _clip_finite(1.0 - abs(r[R_CV + c] - held[b, i, c]) / th, -1.0, 1.0)
            o[14 + c] = m


@njit(cache=True)
def reward_team(b, chunk, residual, prev_residual, status, metrics, weights, reward):
    """Per-follower reward of the last call (see :mod:`nmr_env.env`, Rewards); remembers the
    residual for the next call's smoothness term."""
    for i in range(chunk.shape[1]):
        ch = chunk[b, i]
        ns = max(ch[CH_NSAMP], 1.0)
        ev = residual[b, i, 0] / weights[RW_LIMV]
        ew = residual[b, i, 1] / weights[RW_LIMW]
        dv = ev - prev_residual[b, i, 0] / weights[RW_LIMV]
        dw = ew - prev_residual[b, i, 1] / weights[RW_LIMW]
        rew = -(weights[RW_ERR] * ch[CH_ERR] / ns + weights[RW_BARRIER] * ch[CH_BLF] / ns
                + weights[RW_TRIGGER] * ch[CH_EVENTS] + weights[RW_EFFORT] * (ev * ev + ew * ew)
                + weights[RW_SMOOTH] * (dv * dv + dw * dw))
        prev_residual[b, i, 0] = residual[b, i, 0]
        prev_residual[b, i, 1] = residual[b, i, 1]
        if metrics[b, i, MT_STOP] > 0.0:
            rew -= weights[RW_VIOLATION]
        reward[b, i] = rew


@njit(cache=True)
def _advance_one(
    b, ctrl, ctrl_params, ctrl_state, states, plant, dist, tau_max, parents, frows, scales, trig,
    held, residual, prev_residual, leader, t0, dt, n_steps, step_count, status, metrics, chunk, record,
    log, weights, obs, reward,
):
    meas = np.zeros(MEAS_SIZE)
    out = np.zeros(OUT_SIZE)
    cstate = np.zeros(ctrl_state.shape[2])
    advance_team(
        b, ctrl, ctrl_params, ctrl_state, states, plant, dist, tau_max, parents, frows, scales,
        trig, held, residual, leader, t0, dt, n_steps, step_count, status, metrics, chunk,
        record, log, meas, cstate, out,
    )
    observe_team(b, record, held, frows, scales, trig, obs)
    reward_team(b, chunk, residual, prev_residual, status, metrics, weights, reward)


@njit(cache=True)
def advance(
    ctrl, ctrl_params, ctrl_state, states, plant, dist, tau_max, parents, frows, scales, trig,
    held, residual, prev_residual, leader, t0, dt, n_steps, step_count, status, metrics, chunk, record,
    log, weights, obs, reward, active,
):
    """Advance the active teams one after another and write their observations and rewards."""
    for b in range(states.shape[0]):
        if active[b]:
            _advance_one(
                b, ctrl, ctrl_params, ctrl_state, states, plant, dist, tau_max, parents, frows,
                scales, trig, held, residual, prev_residual, leader, t0, dt, n_steps, step_count,
                status, metrics, chunk, record, log, weights, obs, reward,
            )


@njit(cache=True, parallel=True)
def advance_parallel(
    ctrl, ctrl_params, ctrl_state, states, plant, dist, tau_max, parents, frows, scales, trig,
    held, residual, prev_residual, leader, t0, dt, n_steps, step_count, status, metrics, chunk, record,
    log, weights, obs, reward, active,
):
    """:func:`advance` with teams spread over numba's threads (teams are independent, so the
    result does not depend on the thread count)."""
    for b in prange(states.shape[0]):
        if active[b]:
            _advance_one(
                b, ctrl, ctrl_params, ctrl_state, states, plant, dist, tau_max, parents, frows,
                scales, trig, held, residual, prev_residual, leader, t0, dt, n_steps, step_count,
                status, metrics, chunk, record, log, weights, obs, reward,
            )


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
        tau_max: wheel torque saturation [N m] (``inf`` = none).
        scales: observation gains and scales ``(k_d, k_phi, v_scale, omega_scale, tau_scale)``.
        weights: reward weights ``(err, barrier, trigger, effort, violation, lim_v, lim_omega,
            smoothness)``.
    """

    def __init__(self, spec, controller, trigger, n_teams=1, dt=1e-3, tau_max=math.inf,
                 scales=(9.0, 9.0, 1.0, 1.0, 10.0), weights=(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0)):
        self.spec = spec
        self.controller = controller
        self.trigger = trigger
        self.dt = float(dt)
        self.tau_max = float(tau_max)
        B, n = int(n_teams), spec.n_followers
        self.n_teams, self.n = B, n
        if controller is None:
            self._kernel, self._cparams, ns = ZERO_KERNEL, np.zeros(1), 1
        else:
            check_controller(controller)
            self._kernel, ns = controller.kernel, max(int(controller.state_size), 1)
            self._cparams = np.ascontiguousarray(controller.params, dtype=np.float64)
        self.parents = np.asarray(spec.parents, dtype=np.int64)
        self.frows = np.ascontiguousarray(spec.rows, dtype=np.float64)
        self.trig = trigger.as_array()
        self.scales = np.asarray(scales, dtype=np.float64)
        self.weights = np.asarray(weights, dtype=np.float64)
        self.ctrl_state = np.zeros((B, n, ns))
        self.states = np.zeros((B, n, 5))
        self.plant = np.zeros((B, n, 7))
        self.dist = np.zeros((B, n, DIST_NPARAM))
        self.held = np.zeros((B, n, 2))
        self.residual = np.zeros((B, n, 2))
        self.prev_residual = np.zeros((B, n, 2))
        self.t0 = np.zeros(B)
        self.step_count = np.zeros(B, dtype=np.int64)
        self.status = np.zeros(B, dtype=np.int64)
        self.metrics = np.zeros((B, n, N_METRICS))
        self.chunk = np.zeros((B, n, N_CHUNK))
        self.record = np.zeros((B, n, N_RECORD))
        self.obs = np.zeros((B, n, OBS_DIM), dtype=np.float32)
        self.reward = np.zeros((B, n))
        self._no_log = np.zeros((0, 0, n, N_LOG))
        self._all = np.ones(B, dtype=np.bool_)

    def reset_team(self, b, follower_states, plant_rows, dist_rows, t0=0.0):
        """Reset team ``b``: follower states ``(n, 5)``, plant rows ``(n, 7)``, disturbance rows."""
        self.states[b] = follower_states
        self.plant[b] = plant_rows
        self.dist[b] = dist_rows
        self.ctrl_state[b] = 0.0
        self.held[b] = 0.0
        self.residual[b] = 0.0
        self.prev_residual[b] = 0.0
        self.t0[b] = t0
        self.step_count[b] = 0
        self.status[b] = RUNNING
        self.metrics[b] = 0.0
        self.metrics[b, :, MT_MIN_IET_V] = np.inf
        self.metrics[b, :, MT_MIN_IET_W] = np.inf
        self.chunk[b] = 0.0
        self.record[b] = 0.0

    def measure(self, track, active=None):
        """Fill the records and observations from the current states (no time passes)."""
        self.advance(track, 0, active=active)

    def advance(self, track, n_steps, log=None, active=None, parallel=False):
        """Run ``n_steps`` physics steps against the leader ``track`` ``(T, 6)``.

        A team stops early when its step count reaches ``T - 1``. ``log`` (optional) is
        ``(B, n_steps, n, N_LOG)``; ``active`` (optional, ``(B,)`` bool) selects the teams to
        advance; ``parallel`` spreads the teams over numba's threads.
        """
        kernel = advance_parallel if parallel else advance
        kernel(
            self._kernel, self._cparams, self.ctrl_state, self.states, self.plant, self.dist,
            self.tau_max, self.parents, self.frows, self.scales, self.trig, self.held,
            self.residual, self.prev_residual, track, self.t0, self.dt, int(n_steps), self.step_count, self.status,
            self.metrics, self.chunk, self.record, self._no_log if log is None else log,
            self.weights, self.obs, self.reward, self._all if active is None else active,
        )

    @property
    def time(self) -> np.ndarray:
        return self.t0 + self.step_count * self.dt
