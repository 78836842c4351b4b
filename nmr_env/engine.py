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

Teams are simulated a block at a time (:func:`advance_block`; blocks of whole teams, at most
``LANES`` followers, fixed by B and n by :func:`team_blocks`). The serial driver and the
``prange`` driver run the same block kernel, and every equation lives once, in the scalar
kernels of :mod:`nmr_env.dynamics`, :mod:`nmr_env.formation`, :mod:`nmr_env.trigger` and the
controller, which the block kernel's loops call inlined.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .controller import (
    LANES,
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
    controller_at,
    kernel_handle,
)
from .dynamics import (
    P_B,
    P_C,
    P_D11,
    P_D22,
    P_M11,
    P_M12,
    P_R,
    SERIES_MAX,
    plant_constants,
    rk4_stages,
    wheel_to_body,
    wheel_torques,
)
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
    blf_limit,
    blf_ratio,
    constraint_violated,
    parent_in_frame,
    virtual_controls,
)
from .jit import HOT, HOT_INLINE
from .trigger import T_LAMBDA, T_LAMBDA2, T_MODE, event_of, threshold
from .vecmath import COS, LOG, SIN, map_atan2, map_unary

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
) = range(21)
N_RECORD = 21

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


# ---------------------------------------------------------------------------
# The block kernel. Followers of consecutive teams are laid side by side as the lanes of a
# block (at most LANES of them) and every quantity is a row of LANES lanes in one flat scratch
# array, addressed row * LANES + lane. LANES is a compile-time constant, so LLVM can prove that
# rows never overlap and vectorises each loop over lanes; the helpers called in those loops are
# inlined (nmr_env.jit.HOT_INLINE) and branch-free, and the transcendentals of a whole row go
# through nmr_env.vecmath between loops. Lanes are independent, so a team's trajectory does not
# depend on its block or lane (tested against the single env).
# ---------------------------------------------------------------------------

L = LANES
# Scratch rows (each LANES long).
Q_X, Q_Y, Q_PSI, Q_W1, Q_W2 = range(5)  # plant state
Q_R, Q_B, Q_HR, Q_KPSI, Q_M1D, Q_M2D, Q_C, Q_D11, Q_D22 = range(5, 14)  # plant constants
Q_DIST = 14  # + D_*: wheel disturbance rows
Q_FORM = Q_DIST + DIST_NPARAM  # + F_*: formation rows
Q_RES = Q_FORM + 7  # + 0, 1: residual
Q_HELD = Q_RES + 2  # + 0, 1: held torques
Q_MT = Q_HELD + 2  # + MT_*: episode metrics
Q_CH = Q_MT + N_METRICS  # + CH_*: per-call accumulators
Q_REC = Q_CH + N_CHUNK  # + R_*: latest measurement
(
    Q_MASK, Q_TIME, Q_FIRST, Q_LX, Q_LY, Q_LPSI, Q_LCOS, Q_LSIN, Q_LV, Q_LW, Q_XT, Q_YT, Q_PSIJ, Q_COSJ,
    Q_SINJ, Q_CODE, Q_BLFQ, Q_BLFOK, Q_BLF, Q_FIX, Q_DARG1, Q_DARG2, Q_DSIN1, Q_DSIN2, Q_EVV, Q_EVW,
) = range(Q_REC + N_RECORD, Q_REC + N_RECORD + 26)
Q_MREC = Q_REC + N_RECORD + 26  # + R_*: records set aside while the measurement passes run
N_Q = Q_MREC + N_RECORD
BLF_LIMIT = blf_limit(BLF_CAP)


@njit(**HOT)
def _copy_in(b0, nb, sc, ctl, states, plant, dist, frows, residual, held, metrics, record, ctrl_state):
    n = states.shape[1]
    for t in range(nb):
        b = b0 + t
        for i in range(n):
            r = i * nb + t
            for c in range(5):
                sc[(Q_X + c) * L + r] = states[b, i, c]
            p = plant[b, i]
            sc[Q_R * L + r] = p[P_R]
            sc[Q_B * L + r] = p[P_B]
            hr, kp, m1d, m2d = plant_constants(p[P_R], p[P_B], p[P_M11], p[P_M12])
            sc[Q_HR * L + r] = hr
            sc[Q_KPSI * L + r] = kp
            sc[Q_M1D * L + r] = m1d
            sc[Q_M2D * L + r] = m2d
            sc[Q_C * L + r] = p[P_C]
            sc[Q_D11 * L + r] = p[P_D11]
            sc[Q_D22 * L + r] = p[P_D22]
            for c in range(DIST_NPARAM):
                sc[(Q_DIST + c) * L + r] = dist[b, i, c]
            for c in range(7):
                sc[(Q_FORM + c) * L + r] = frows[i, c]
            for c in range(2):
                sc[(Q_RES + c) * L + r] = residual[b, i, c]
                sc[(Q_HELD + c) * L + r] = held[b, i, c]
            for c in range(N_METRICS):
                sc[(Q_MT + c) * L + r] = metrics[b, i, c]
            for c in range(N_CHUNK):
                sc[(Q_CH + c) * L + r] = 0.0
            for c in range(N_RECORD):
                sc[(Q_REC + c) * L + r] = record[b, i, c]
            for c in range(ctrl_state.shape[2]):
                ctl[c, r] = ctrl_state[b, i, c]
            sc[Q_DSIN1 * L + r] = 0.0
            sc[Q_DSIN2 * L + r] = 0.0
            sc[Q_MASK * L + r] = 0.0


@njit(**HOT)
def _copy_out(b0, nb, ran, sc, ctl, states, held, metrics, chunk, record, ctrl_state):
    n = states.shape[1]
    for t in range(nb):
        if not ran[t]:
            continue
        b = b0 + t
        for i in range(n):
            r = i * nb + t
            for c in range(5):
                states[b, i, c] = sc[(Q_X + c) * L + r]
            for c in range(2):
                held[b, i, c] = sc[(Q_HELD + c) * L + r]
            for c in range(N_METRICS):
                metrics[b, i, c] = sc[(Q_MT + c) * L + r]
            for c in range(N_CHUNK):
                chunk[b, i, c] = sc[(Q_CH + c) * L + r]
            for c in range(N_RECORD):
                record[b, i, c] = sc[(Q_REC + c) * L + r]
            for c in range(ctrl_state.shape[2]):
                ctrl_state[b, i, c] = ctl[c, r]


@njit(**HOT)
def _pass_frame(sc, parents, nb, n):
    """Own speeds; parent pose (leader or follower); parent in the follower's frame (4)-(5).

    Lanes are follower-major (lane ``i * nb + t`` is follower ``i`` of the block's team ``t``),
    so a follower's parent sits a fixed number of lanes away and every load is a plain row
    access; the leaders' rows are indexed by team.
    """
    for r in range(n * nb):
        v, w = wheel_to_body(sc[Q_W1 * L + r], sc[Q_W2 * L + r], sc[Q_R * L + r], sc[Q_B * L + r])
        sc[(Q_REC + R_V) * L + r] = v
        sc[(Q_REC + R_OMEGA) * L + r] = w
    for i in range(n):
        j = parents[i]
        base = i * nb
        if j == 0:
            for t in range(nb):
                r = base + t
                xt, yt, d = parent_in_frame(sc[Q_X * L + r], sc[Q_Y * L + r], sc[(Q_REC + R_COSPSI) * L + r],
                                            sc[(Q_REC + R_SINPSI) * L + r], sc[Q_LX * L + t], sc[Q_LY * L + t])
                sc[Q_XT * L + r] = xt
                sc[Q_YT * L + r] = yt
                sc[(Q_REC + R_D) * L + r] = d
                sc[Q_PSIJ * L + r] = sc[Q_LPSI * L + t]
                sc[Q_COSJ * L + r] = sc[Q_LCOS * L + t]
                sc[Q_SINJ * L + r] = sc[Q_LSIN * L + t]
                sc[(Q_REC + R_VJ) * L + r] = sc[Q_LV * L + t]
                sc[(Q_REC + R_OMEGAJ) * L + r] = sc[Q_LW * L + t]
        else:
            pbase = (j - 1) * nb
            for t in range(nb):
                r = base + t
                q = pbase + t
                xt, yt, d = parent_in_frame(sc[Q_X * L + r], sc[Q_Y * L + r], sc[(Q_REC + R_COSPSI) * L + r],
                                            sc[(Q_REC + R_SINPSI) * L + r], sc[Q_X * L + q], sc[Q_Y * L + q])
                sc[Q_XT * L + r] = xt
                sc[Q_YT * L + r] = yt
                sc[(Q_REC + R_D) * L + r] = d
                sc[Q_PSIJ * L + r] = sc[Q_PSI * L + q]
                sc[Q_COSJ * L + r] = sc[(Q_REC + R_COSPSI) * L + q]
                sc[Q_SINJ * L + r] = sc[(Q_REC + R_SINPSI) * L + q]
                sc[(Q_REC + R_VJ) * L + r] = sc[(Q_REC + R_V) * L + q]
                sc[(Q_REC + R_OMEGAJ) * L + r] = sc[(Q_REC + R_OMEGA) * L + q]


@njit(**HOT)
def _pass_bearing(sc, me, nl):
    """Bearing terms (6), errors (9), the stop code, the controller's measurement rows (those that
    change from sample to sample) and the reward's BLF ratio. Returns whether some lane's BLF term
    is capped."""
    n_capped = 0
    for r in range(nl):
        d = sc[(Q_REC + R_D) * L + r]
        phi = sc[(Q_REC + R_PHI) * L + r]
        v = sc[(Q_REC + R_V) * L + r]
        w = sc[(Q_REC + R_OMEGA) * L + r]
        gamma, cp, sp, cg, sg = bearing_terms(
            phi, sc[Q_XT * L + r], sc[Q_YT * L + r], d, sc[Q_PSI * L + r], sc[(Q_REC + R_COSPSI) * L + r],
            sc[(Q_REC + R_SINPSI) * L + r], sc[Q_PSIJ * L + r], sc[Q_COSJ * L + r], sc[Q_SINJ * L + r],
        )
        kb_d = sc[(Q_FORM + F_KBD) * L + r]
        kb_phi = sc[(Q_FORM + F_KBPHI) * L + r]
        z_d = d - sc[(Q_FORM + F_DDES) * L + r]
        z_phi = phi - sc[(Q_FORM + F_PHIDES) * L + r]
        sc[(Q_REC + R_GAMMA) * L + r] = gamma
        sc[(Q_REC + R_COSPHI) * L + r] = cp
        sc[(Q_REC + R_SINPHI) * L + r] = sp
        sc[(Q_REC + R_COSGAMMA) * L + r] = cg
        sc[(Q_REC + R_SINGAMMA) * L + r] = sg
        sc[(Q_REC + R_ZD) * L + r] = z_d
        sc[(Q_REC + R_ZPHI) * L + r] = z_phi
        finite = math.isfinite(d) and math.isfinite(phi) and math.isfinite(v) and math.isfinite(w)
        violated = constraint_violated(d, phi, sc[(Q_FORM + F_DCOL) * L + r], sc[(Q_FORM + F_DCON) * L + r],
                                       sc[(Q_FORM + F_PHICON) * L + r])
        outside = abs(z_d) >= kb_d or abs(z_phi) >= kb_phi
        code = RUNNING
        code = BARRIER_EXIT if outside else code
        code = VIOLATED if violated else code
        code = DIVERGED if not finite else code
        sc[Q_CODE * L + r] = code
        me[M_T * L + r] = sc[Q_TIME * L + r]
        me[M_D * L + r] = d
        me[M_PHI * L + r] = phi
        me[M_GAMMA * L + r] = gamma
        me[M_V * L + r] = v
        me[M_OMEGA * L + r] = w
        me[M_VJ * L + r] = sc[(Q_REC + R_VJ) * L + r]
        me[M_OMEGAJ * L + r] = sc[(Q_REC + R_OMEGAJ) * L + r]
        me[M_ZD * L + r] = z_d
        me[M_ZPHI * L + r] = z_phi
        me[M_FIRST * L + r] = sc[Q_FIRST * L + r]
        me[M_COSPHI * L + r] = cp
        me[M_SINPHI * L + r] = sp
        me[M_COSGAMMA * L + r] = cg
        me[M_SINGAMMA * L + r] = sg
        q, uncapped = blf_ratio(z_d, kb_d, z_phi, kb_phi, BLF_LIMIT)
        sc[Q_BLFQ * L + r] = q
        sc[Q_BLFOK * L + r] = 1.0 if uncapped else 0.0
        n_capped += 0 if uncapped else 1
    return n_capped > 0


@njit(**HOT)
def _pass_alpha(sc, nl, k_d, k_phi):
    """The virtual controls (16)-(17) the observation reports (last sample of a call)."""
    for r in range(nl):
        a_v, a_w = virtual_controls(
            sc[(Q_REC + R_D) * L + r], sc[(Q_REC + R_COSPHI) * L + r], sc[(Q_REC + R_SINPHI) * L + r],
            sc[(Q_REC + R_COSGAMMA) * L + r], sc[(Q_REC + R_SINGAMMA) * L + r], sc[(Q_REC + R_V) * L + r],
            sc[(Q_REC + R_VJ) * L + r], sc[(Q_REC + R_ZD) * L + r], sc[(Q_REC + R_ZPHI) * L + r], k_d, k_phi,
        )
        sc[(Q_REC + R_ALPHA_V) * L + r] = a_v
        sc[(Q_REC + R_ALPHA_W) * L + r] = a_w


# The record rows a measurement writes. A team that stopped, or whose track ended, earlier in
# the call keeps its record: its lanes' rows are set aside before the measurement passes (which
# run on every lane) and put back after them.
MEASURED_ROWS = (R_COSPSI, R_SINPSI, R_V, R_OMEGA, R_D, R_VJ, R_OMEGAJ, R_PHI, R_GAMMA, R_COSPHI, R_SINPHI,
                 R_COSGAMMA, R_SINGAMMA, R_ZD, R_ZPHI, R_ALPHA_V, R_ALPHA_W)


@njit(**HOT)
def _park_records(sc, nl, restore):
    """Save (``restore=False``) or restore the record rows of the lanes masked off (``Q_MASK``)."""
    for r in range(nl):
        if sc[Q_MASK * L + r] == 0.0:
            for row in MEASURED_ROWS:
                if restore:
                    sc[(Q_REC + row) * L + r] = sc[(Q_MREC + row) * L + r]
                else:
                    sc[(Q_MREC + row) * L + r] = sc[(Q_REC + row) * L + r]


@njit(**HOT)
def _pass_trigger(sc, out, trig, nl):
    """Command = expert + residual; the trigger rule (26)-(29) updates the held torque; the
    metrics and reward accumulators of the sample (errors at t_k, torque over [t_k, t_k+1))."""
    o = out.reshape(out.size)
    mode, lam, lam2 = int(trig[T_MODE]), trig[T_LAMBDA], trig[T_LAMBDA2]
    for r in range(nl):
        alive = sc[Q_MASK * L + r] > 0.0
        first = sc[Q_FIRST * L + r] > 0.0
        t = sc[Q_TIME * L + r]
        w_v = o[OUT_WV * L + r]
        w_w = o[OUT_WOMEGA * L + r]
        c_v = w_v + sc[Q_RES * L + r]
        c_w = w_w + sc[(Q_RES + 1) * L + r]
        u_v = sc[Q_HELD * L + r]
        u_w = sc[(Q_HELD + 1) * L + r]
        ev_v = alive and event_of(c_v, u_v, first, mode, lam, lam2)
        ev_w = alive and event_of(c_w, u_w, first, mode, lam, lam2)
        u_v = c_v if ev_v else u_v
        u_w = c_w if ev_w else u_w
        sc[Q_HELD * L + r] = u_v
        sc[(Q_HELD + 1) * L + r] = u_w
        rec = (Q_REC + R_WV) * L + r
        sc[rec] = w_v if alive else sc[rec]
        rec = (Q_REC + R_WW) * L + r
        sc[rec] = w_w if alive else sc[rec]
        rec = (Q_REC + R_CV) * L + r
        sc[rec] = c_v if alive else sc[rec]
        rec = (Q_REC + R_CW) * L + r
        sc[rec] = c_w if alive else sc[rec]
        k_n, k_last, k_min = (Q_MT + MT_NEV_V) * L + r, (Q_MT + MT_LAST_EV_V) * L + r, (Q_MT + MT_MIN_IET_V) * L + r
        sc[k_n], sc[k_last], sc[k_min] = _count_event(ev_v, sc[k_n], sc[k_last], sc[k_min], t)
        k_n, k_last, k_min = (Q_MT + MT_NEV_W) * L + r, (Q_MT + MT_LAST_EV_W) * L + r, (Q_MT + MT_MIN_IET_W) * L + r
        sc[k_n], sc[k_last], sc[k_min] = _count_event(ev_w, sc[k_n], sc[k_last], sc[k_min], t)
        sc[Q_EVV * L + r] = 1.0 if ev_v else 0.0
        sc[Q_EVW * L + r] = 1.0 if ev_w else 0.0
        n_ev = (1.0 if ev_v else 0.0) + (1.0 if ev_w else 0.0)
        sc[(Q_CH + CH_EVENTS) * L + r] += n_ev
        z_d = sc[(Q_REC + R_ZD) * L + r]
        z_phi = sc[(Q_REC + R_ZPHI) * L + r]
        zd_n = z_d / sc[(Q_FORM + F_KBD) * L + r]
        zphi_n = z_phi / sc[(Q_FORM + F_KBPHI) * L + r]
        # capped: the BLF is infinite on the barrier (asymmetric constraints reach it first)
        blf = 0.5 * sc[Q_BLF * L + r] if sc[Q_BLFOK * L + r] > 0.0 else sc[Q_BLFQ * L + r]
        one = 1.0 if alive else 0.0
        # a stopped lane adds nothing (selected, so a NaN there cannot leak in); written out, as
        # a loop over a tuple of rows would keep this loop from vectorising
        k = (Q_CH + CH_ERR) * L + r
        sc[k] = _plus(sc[k], zd_n * zd_n + zphi_n * zphi_n, alive)
        k = (Q_CH + CH_BLF) * L + r
        sc[k] = _plus(sc[k], blf, alive)
        k = (Q_MT + MT_SUM_ZD2) * L + r
        sc[k] = _plus(sc[k], z_d * z_d, alive)
        k = (Q_MT + MT_SUM_ZPHI2) * L + r
        sc[k] = _plus(sc[k], z_phi * z_phi, alive)
        k = (Q_MT + MT_SUM_ABS_ZD) * L + r
        sc[k] = _plus(sc[k], abs(z_d), alive)
        k = (Q_MT + MT_SUM_ABS_ZPHI) * L + r
        sc[k] = _plus(sc[k], abs(z_phi), alive)
        k = (Q_MT + MT_SUM_TV2) * L + r
        sc[k] = _plus(sc[k], u_v * u_v, alive)
        k = (Q_MT + MT_SUM_TW2) * L + r
        sc[k] = _plus(sc[k], u_w * u_w, alive)
        k = (Q_MT + MT_MAX_ZD_RATIO) * L + r
        sc[k] = _peak(sc[k], abs(zd_n), alive)
        k = (Q_MT + MT_MAX_ZPHI_RATIO) * L + r
        sc[k] = _peak(sc[k], abs(zphi_n), alive)
        k = (Q_MT + MT_PEAK_TV) * L + r
        sc[k] = _peak(sc[k], abs(u_v), alive)
        k = (Q_MT + MT_PEAK_TW) * L + r
        sc[k] = _peak(sc[k], abs(u_w), alive)
        sc[(Q_CH + CH_NSAMP) * L + r] += one
        sc[(Q_MT + MT_NSAMP) * L + r] += one


@njit(**HOT_INLINE)
def _plus(acc, x, on):
    return acc + x if on else acc


@njit(**HOT_INLINE)
def _peak(acc, x, on):
    return max(acc, x) if on else acc


@njit(**HOT_INLINE)
def _count_event(ev, cnt, last, shortest, t):
    """An event's new ``(count, last time, shortest gap)`` (metrics)."""
    gap = t - last
    return (cnt + 1.0 if ev else cnt), (t if ev else last), (gap if (ev and cnt > 0.0 and gap < shortest) else shortest)


@njit(**HOT)
def _pass_rk4(sc, nl, dt, tau_max):
    """Every live plant advances one RK4 step (eq. 1) with its held torque and disturbance.

    Stages turn the heading by the series of :func:`~nmr_env.dynamics.rotate_series`; a lane
    that turns by more than SERIES_MAX in a stage is left for :func:`_fix_rk4`; returns whether
    there is one (the fix-up loop must not run otherwise: LLVM would vectorise it and evaluate
    its trigonometry for every lane).
    """
    n_fix = 0  # an integer count: a floating-point max would keep the loop from vectorising
    for r in range(nl):
        alive = sc[Q_MASK * L + r] > 0.0
        tau1, tau2 = wheel_torques(sc[Q_HELD * L + r], sc[(Q_HELD + 1) * L + r], tau_max)
        tau1 += sc[(Q_DIST + D_BIAS1) * L + r] + sc[(Q_DIST + D_AMP1) * L + r] * sc[Q_DSIN1 * L + r]
        tau2 += sc[(Q_DIST + D_BIAS2) * L + r] + sc[(Q_DIST + D_AMP2) * L + r] * sc[Q_DSIN2 * L + r]
        x, y, psi, w1, w2, turn = rk4_stages(
            sc[Q_X * L + r], sc[Q_Y * L + r], sc[Q_PSI * L + r], sc[Q_W1 * L + r], sc[Q_W2 * L + r],
            sc[(Q_REC + R_COSPSI) * L + r], sc[(Q_REC + R_SINPSI) * L + r], tau1, tau2, sc[Q_HR * L + r],
            sc[Q_KPSI * L + r], sc[Q_M1D * L + r], sc[Q_M2D * L + r], sc[Q_C * L + r], sc[Q_D11 * L + r],
            sc[Q_D22 * L + r], dt, True,
        )
        ok = alive and turn <= SERIES_MAX
        bad = alive and not ok
        sc[Q_FIX * L + r] = 1.0 if bad else 0.0
        n_fix += 1 if bad else 0
        sc[Q_X * L + r] = x if ok else sc[Q_X * L + r]
        sc[Q_Y * L + r] = y if ok else sc[Q_Y * L + r]
        sc[Q_PSI * L + r] = psi if ok else sc[Q_PSI * L + r]
        sc[Q_W1 * L + r] = w1 if ok else sc[Q_W1 * L + r]
        sc[Q_W2 * L + r] = w2 if ok else sc[Q_W2 * L + r]
    return n_fix > 0


@njit(**HOT)
def _fix_rk4(sc, nl, dt, tau_max):
    """The RK4 step of the lanes :func:`_pass_rk4` left (fast turns), with exact rotations."""
    for r in range(nl):
        if sc[Q_FIX * L + r] == 0.0:
            continue
        tau1, tau2 = wheel_torques(sc[Q_HELD * L + r], sc[(Q_HELD + 1) * L + r], tau_max)
        tau1 += sc[(Q_DIST + D_BIAS1) * L + r] + sc[(Q_DIST + D_AMP1) * L + r] * sc[Q_DSIN1 * L + r]
        tau2 += sc[(Q_DIST + D_BIAS2) * L + r] + sc[(Q_DIST + D_AMP2) * L + r] * sc[Q_DSIN2 * L + r]
        x, y, psi, w1, w2, _ = rk4_stages(
            sc[Q_X * L + r], sc[Q_Y * L + r], sc[Q_PSI * L + r], sc[Q_W1 * L + r], sc[Q_W2 * L + r],
            sc[(Q_REC + R_COSPSI) * L + r], sc[(Q_REC + R_SINPSI) * L + r], tau1, tau2, sc[Q_HR * L + r],
            sc[Q_KPSI * L + r], sc[Q_M1D * L + r], sc[Q_M2D * L + r], sc[Q_C * L + r], sc[Q_D11 * L + r],
            sc[Q_D22 * L + r], dt, False,
        )
        sc[Q_X * L + r] = x
        sc[Q_Y * L + r] = y
        sc[Q_PSI * L + r] = psi
        sc[Q_W1 * L + r] = w1
        sc[Q_W2 * L + r] = w2


@njit(**HOT)
def _write_log(sc, log, b0, nb, n, k):
    for t in range(nb):
        for i in range(n):
            r = i * nb + t
            if sc[Q_MASK * L + r] == 0.0:
                continue
            b = b0 + t
            log[b, k, i, L_X] = sc[Q_X * L + r]
            log[b, k, i, L_Y] = sc[Q_Y * L + r]
            log[b, k, i, L_PSI] = sc[Q_PSI * L + r]
            log[b, k, i, L_V] = sc[(Q_REC + R_V) * L + r]
            log[b, k, i, L_OMEGA] = sc[(Q_REC + R_OMEGA) * L + r]
            log[b, k, i, L_D] = sc[(Q_REC + R_D) * L + r]
            log[b, k, i, L_PHI] = sc[(Q_REC + R_PHI) * L + r]
            log[b, k, i, L_ZD] = sc[(Q_REC + R_ZD) * L + r]
            log[b, k, i, L_ZPHI] = sc[(Q_REC + R_ZPHI) * L + r]
            log[b, k, i, L_WV] = sc[(Q_REC + R_WV) * L + r]
            log[b, k, i, L_WW] = sc[(Q_REC + R_WW) * L + r]
            log[b, k, i, L_UV] = sc[Q_HELD * L + r]
            log[b, k, i, L_UW] = sc[(Q_HELD + 1) * L + r]
            log[b, k, i, L_EVV] = sc[Q_EVV * L + r]
            log[b, k, i, L_EVW] = sc[Q_EVW * L + r]


@njit(**HOT)
def advance_block(
    b0, nb, ctrl, ctrl_params, ctrl_state, states, plant, dist, tau_max, parents, frows, scales, trig,
    held, residual, leader, t0, dt, n_steps, step_count, status, metrics, chunk, record, log, active,
    sc, me, ctl, saved, out,
):
    """Advance teams ``b0 .. b0 + nb - 1`` (one block, ``nb * n <= LANES`` lanes) by ``n_steps``
    physics steps (see the module header for the order of a sample).

    ``sc`` (``N_Q * LANES``), ``me`` (``MEAS_SIZE x LANES``), ``ctl``, ``saved`` (``state_size x
    LANES``) and ``out`` (``2 x LANES``) are the block's scratch: every lane of a call is written
    before it is read, so what a previous call left there never matters.
    """
    n = states.shape[1]
    nl = nb * n
    ns = ctrl_state.shape[2]
    _copy_in(b0, nb, sc, ctl, states, plant, dist, frows, residual, held, metrics, record, ctrl_state)
    ran = np.zeros(nb, dtype=np.bool_)
    done = np.ones(nb, dtype=np.bool_)
    for t in range(nb):
        ran[t] = active[b0 + t] and status[b0 + t] == RUNNING
        done[t] = not ran[t]
    shaking = False  # any sinusoidal wheel disturbance in the block
    for r in range(nl):
        if sc[(Q_DIST + D_AMP1) * L + r] != 0.0 or sc[(Q_DIST + D_AMP2) * L + r] != 0.0:
            shaking = True
    logging = log.shape[0] > 0
    for r in range(nl):  # the controller's measurement rows that stay fixed over the call
        me[M_DT, r] = dt
        me[M_KBD, r] = sc[(Q_FORM + F_KBD) * L + r]
        me[M_KBPHI, r] = sc[(Q_FORM + F_KBPHI) * L + r]
    for k in range(n_steps + 1):
        final = k == n_steps  # the measurement at t_K, for the observation
        any_alive = False
        any_dead = False
        for t in range(nb):
            b = b0 + t
            if not done[t] and not final and step_count[b] + 1 >= leader.shape[0]:
                done[t] = True  # the track ends here: nothing to measure the next sample against
            any_alive = any_alive or not done[t]
            any_dead = any_dead or done[t]
            row = min(step_count[b], leader.shape[0] - 1)  # parked teams may sit past a shorter track
            sc[Q_LX * L + t] = leader[row, 0]
            sc[Q_LY * L + t] = leader[row, 1]
            sc[Q_LPSI * L + t] = leader[row, 2]
            sc[Q_LV * L + t] = leader[row, 3]
            sc[Q_LW * L + t] = leader[row, 4]
        # the leaders' rows, indexed by team; their headings' cos and sin in two row calls
        map_unary(COS, sc, Q_LPSI * L, Q_LCOS * L, nb)
        map_unary(SIN, sc, Q_LPSI * L, Q_LSIN * L, nb)
        for t in range(nb):
            b = b0 + t
            row = step_count[b]
            alive = not done[t]
            for i in range(n):
                r = i * nb + t
                sc[Q_MASK * L + r] = 1.0 if alive else 0.0
                sc[Q_TIME * L + r] = t0[b] + row * dt
                sc[Q_FIRST * L + r] = 1.0 if row == 0 else 0.0
        if not any_alive:
            break
        # 1. measure every follower at t_k (eqs. 4-9).
        if any_dead:
            _park_records(sc, nl, False)
        map_unary(COS, sc, Q_PSI * L, (Q_REC + R_COSPSI) * L, nl)
        map_unary(SIN, sc, Q_PSI * L, (Q_REC + R_SINPSI) * L, nl)
        _pass_frame(sc, parents, nb, n)
        map_atan2(sc, Q_YT * L, Q_XT * L, (Q_REC + R_PHI) * L, nl)
        capped = _pass_bearing(sc, me.reshape(me.size), nl)
        if final:
            _pass_alpha(sc, nl, scales[S_KD], scales[S_KPHI])
        if any_dead:
            _park_records(sc, nl, True)
        # a follower outside (7)-(8), outside the barrier set or not finite stops its team (the
        # record of all its followers then holds this sample's measurement)
        for t in range(nb):
            if done[t]:
                continue
            for i in range(n):
                code = int(sc[Q_CODE * L + i * nb + t])
                if code != RUNNING:
                    b = b0 + t
                    status[b] = code
                    sc[(Q_MT + MT_STOP) * L + i * nb + t] = 1.0
                    if code == VIOLATED:
                        sc[(Q_MT + MT_VIOL) * L + i * nb + t] += 1.0
                    done[t] = True
                    any_dead = True
                    for q in range(n):
                        sc[Q_MASK * L + q * nb + t] = 0.0
                    break
        if final:
            break
        # 2. the expert's command for every follower (lanes of stopped teams keep their state).
        if any_dead:
            saved[:, :nl] = ctl[:, :nl]
        out[:, :nl] = 0.0  # a kernel that leaves a lane alone commands zero there
        ctrl(me, ctrl_params, ctl, out, nl)
        if any_dead:
            for r in range(nl):
                if sc[Q_MASK * L + r] == 0.0:
                    for c in range(ns):
                        ctl[c, r] = saved[c, r]
        map_unary(LOG, sc, Q_BLFQ * L, Q_BLF * L, nl)
        if capped:  # rare: a lane at or past a cap gets the two-term value (guarded, see _pass_rk4)
            for r in range(nl):
                if sc[Q_BLFOK * L + r] == 0.0 and sc[Q_MASK * L + r] > 0.0:
                    sc[Q_BLFQ * L + r] = blf_capped_sum(
                        sc[(Q_REC + R_ZD) * L + r], sc[(Q_FORM + F_KBD) * L + r], sc[(Q_REC + R_ZPHI) * L + r],
                        sc[(Q_FORM + F_KBPHI) * L + r], BLF_CAP)
        # 3. trigger and metrics, then every plant advances one RK4 step with its held torque.
        _pass_trigger(sc, out, trig, nl)
        if logging:
            _write_log(sc, log, b0, nb, n, k)
        if shaking:
            for r in range(nl):
                ph = 2.0 * math.pi * sc[(Q_DIST + D_FREQ) * L + r] * sc[Q_TIME * L + r]
                sc[Q_DARG1 * L + r] = ph + sc[(Q_DIST + D_PHASE1) * L + r]
                sc[Q_DARG2 * L + r] = ph + sc[(Q_DIST + D_PHASE2) * L + r]
            map_unary(SIN, sc, Q_DARG1 * L, Q_DSIN1 * L, nl)
            map_unary(SIN, sc, Q_DARG2 * L, Q_DSIN2 * L, nl)
        if _pass_rk4(sc, nl, dt, tau_max):
            _fix_rk4(sc, nl, dt, tau_max)
        for t in range(nb):
            if not done[t]:
                step_count[b0 + t] += 1
    _copy_out(b0, nb, ran, sc, ctl, states, held, metrics, chunk, record, ctrl_state)
    return ran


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


@njit(**HOT)
def _advance_one(
    blk, blocks, ctrl, ctrl_params, ctrl_state, states, plant, dist, tau_max, parents, frows, scales, trig,
    held, residual, prev_residual, leader, t0, dt, n_steps, step_count, status, metrics, chunk, record,
    log, weights, obs, reward, active, scratch,
):
    b0, nb = blocks[blk, 0], blocks[blk, 1]
    sc, me, ctl, saved, out = scratch[0][blk], scratch[1][blk], scratch[2][blk], scratch[3][blk], scratch[4][blk]
    ran = advance_block(
        b0, nb, controller_at(ctrl), ctrl_params, ctrl_state, states, plant, dist, tau_max, parents, frows, scales,
        trig, held, residual, leader, t0, dt, n_steps, step_count, status, metrics, chunk, record, log, active,
        sc, me, ctl, saved, out,
    )
    for t in range(nb):
        if active[b0 + t]:
            if not ran[t]:
                for i in range(states.shape[1]):
                    for c in range(N_CHUNK):
                        chunk[b0 + t, i, c] = 0.0
            observe_team(b0 + t, record, held, frows, scales, trig, obs)
            reward_team(b0 + t, chunk, residual, prev_residual, status, metrics, weights, reward)


@njit(cache=True)
def advance(
    blocks, ctrl, ctrl_params, ctrl_state, states, plant, dist, tau_max, parents, frows, scales, trig,
    held, residual, prev_residual, leader, t0, dt, n_steps, step_count, status, metrics, chunk, record,
    log, weights, obs, reward, active, scratch,
):
    """Advance the active teams block after block and write their observations and rewards."""
    for blk in range(blocks.shape[0]):
        _advance_one(
            blk, blocks, ctrl, ctrl_params, ctrl_state, states, plant, dist, tau_max, parents, frows, scales,
            trig, held, residual, prev_residual, leader, t0, dt, n_steps, step_count, status, metrics, chunk,
            record, log, weights, obs, reward, active, scratch,
        )


@njit(cache=True, parallel=True)
def advance_parallel(
    blocks, ctrl, ctrl_params, ctrl_state, states, plant, dist, tau_max, parents, frows, scales, trig,
    held, residual, prev_residual, leader, t0, dt, n_steps, step_count, status, metrics, chunk, record,
    log, weights, obs, reward, active, scratch,
):
    """:func:`advance` with the blocks spread over numba's threads (blocks are independent and
    fixed by B and n alone, so the result does not depend on the thread count)."""
    for blk in prange(blocks.shape[0]):
        _advance_one(
            blk, blocks, ctrl, ctrl_params, ctrl_state, states, plant, dist, tau_max, parents, frows, scales,
            trig, held, residual, prev_residual, leader, t0, dt, n_steps, step_count, status, metrics, chunk,
            record, log, weights, obs, reward, active, scratch,
        )


def team_blocks(n_teams: int, n_followers: int) -> np.ndarray:
    """``(n_blocks, 2)`` rows ``(first team, team count)``: whole teams, at most LANES lanes a
    block, and at least eight blocks when there are enough teams (work for every thread). A
    function of B and n only, so results never depend on the thread count."""
    if n_followers > LANES:
        raise ValueError(f"the engine simulates at most {LANES} followers per team, got {n_followers}")
    per = max(1, min(LANES // n_followers, -(-n_teams // 8)))
    starts = np.arange(0, n_teams, per)
    return np.stack([starts, np.minimum(per, n_teams - starts)], axis=1).astype(np.int64)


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
        self._blocks = team_blocks(B, n)
        nblk = self._blocks.shape[0]
        self._scratch = (np.zeros((nblk, N_Q * LANES)), np.zeros((nblk, MEAS_SIZE, LANES)),
                         np.zeros((nblk, ns, LANES)), np.zeros((nblk, ns, LANES)), np.zeros((nblk, OUT_SIZE, LANES)))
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
            self._blocks, kernel_handle(self._kernel), self._cparams, self.ctrl_state, self.states, self.plant,
            self.dist, self.tau_max, self.parents, self.frows, self.scales, self.trig, self.held,
            self.residual, self.prev_residual, track, self.t0, self.dt, int(n_steps), self.step_count, self.status,
            self.metrics, self.chunk, self.record, self._no_log if log is None else log,
            self.weights, self.obs, self.reward, self._all if active is None else active, self._scratch,
        )

    @property
    def time(self) -> np.ndarray:
        return self.t0 + self.step_count * self.dt
