"""Stage 2, communicate: what a follower knows of its parent at ``t_k``.

Rows written: ``v_j``, ``omega_j``, ``psi_j`` with ``cos_j``, ``sin_j`` (of the leader for its
followers) and ``msg_sent`` (when the parent sent them), the link's broadcast state and
communication events (``n_comm``, ``call_comm``), and the relative heading
``gamma = phi + psi_i - psi_j`` with its cosine and sine, which need the parent heading the
follower knows.

Variants (fixed when the engine is built, :data:`VARIANTS`; a variant may keep state in rows of its
own, see :func:`communicate` for when to advance it):

``ideal``    the parent's state at ``t_k``, exactly and at once (the paper's assumption): one
             message per sample and link, never lost;
``channel``  messages over the network of :mod:`nmr_env.channel` (period, event trigger, loss,
             latency, jitter; the messages in flight are ``Teams.channel``).
"""

from __future__ import annotations

from numba import njit, uint64

from ..channel import (
    C_FLOOR,
    C_JITTER,
    C_LOSS,
    C_PERIOD,
    C_SLOTS,
    C_TRIGGER,
    MSG_ARRIVES,
    MSG_COS,
    MSG_OMEGA,
    MSG_PSI,
    MSG_SENT,
    MSG_SIN,
    MSG_V,
    arrival,
    lost,
    moved,
)
from ..formation import relative_heading
from ..jit import HOT, HOT_INLINE
from ..layout import L, R
from ..rng import counter

__all__ = ["CHANNEL", "FRESH", "IDEAL", "UNTOUCHED", "VARIANTS", "communicate"]

VARIANTS = ("ideal", "channel")
IDEAL, CHANNEL = 0, 1

FRESH = {IDEAL: ("v_j", "omega_j", "psi_j", "cos_j", "sin_j", "msg_sent")}
"""Per variant, the link rows it writes at every sample, for every lane, before anything reads them:
a call does not copy them into a block (:func:`nmr_env.layout.copy_rows`). A variant not listed
gets every row copied (a channel holds its last message from call to call)."""
UNTOUCHED = {IDEAL: ("tx_sample", "tx_v", "tx_omega", "tx_psi", "loss_bad")}
"""Per variant, the link rows it neither reads nor writes (the channel's broadcast and loss
state): a call copies them neither way."""


@njit(**HOT_INLINE)
def _heading(sc, r):
    """``gamma`` and its cosine and sine of lane ``r`` from the parent heading it knows."""
    gamma, cg, sg = relative_heading(
        sc[R.phi * L + r], sc[R.cos_phi * L + r], sc[R.sin_phi * L + r], sc[R.psi * L + r], sc[R.cos_psi * L + r],
        sc[R.sin_psi * L + r], sc[R.psi_j * L + r], sc[R.cos_j * L + r], sc[R.sin_j * L + r],
    )
    sc[R.gamma * L + r] = gamma
    sc[R.cos_gamma * L + r] = cg
    sc[R.sin_gamma * L + r] = sg


@njit(**HOT)
def _ideal(sc, parents, nb, n, final):
    for i in range(n):
        j = parents[i]
        base = i * nb
        if j == 0:
            for t in range(nb):
                r = base + t
                sc[R.psi_j * L + r] = sc[R.lead_psi * L + t]
                sc[R.cos_j * L + r] = sc[R.lead_cos * L + t]
                sc[R.sin_j * L + r] = sc[R.lead_sin * L + t]
                sc[R.v_j * L + r] = sc[R.lead_v * L + t]
                sc[R.omega_j * L + r] = sc[R.lead_omega * L + t]
        else:
            pbase = (j - 1) * nb
            for t in range(nb):
                r = base + t
                q = pbase + t
                sc[R.psi_j * L + r] = sc[R.psi * L + q]
                sc[R.cos_j * L + r] = sc[R.cos_psi * L + q]
                sc[R.sin_j * L + r] = sc[R.sin_psi * L + q]
                sc[R.v_j * L + r] = sc[R.v * L + q]
                sc[R.omega_j * L + r] = sc[R.omega * L + q]
    for r in range(n * nb):  # one message per sample and link (the final measurement repeats one)
        one = 0.0 if final else sc[R.mask * L + r]
        sc[R.msg_sent * L + r] = sc[R.sample * L + r]
        sc[R.n_comm * L + r] += one
        sc[R.call_comm * L + r] += one


@njit(**HOT_INLINE)
def _hold(sc, r, v, w, psi, c, s, sent):
    sc[R.v_j * L + r] = v
    sc[R.omega_j * L + r] = w
    sc[R.psi_j * L + r] = psi
    sc[R.cos_j * L + r] = c
    sc[R.sin_j * L + r] = s
    sc[R.msg_sent * L + r] = sent


@njit(**HOT_INLINE)
def _link(sc, r, chan, b, cp, key, v, w, psi, c, s, final):
    """One sample of the link into lane ``r``, follower ``key`` of team ``b`` (the parent's values
    ``v, w, psi, c, s``; the link's messages in flight ``chan[:, b, key]`` ``(slots, MSG_FIELDS)``,
    indexed in place: a view per lane and sample would cost a reference count each).

    At the observation's sample (``final``) the link is only read: the follower holds what it
    would hold after this sample (the broadcast decision, the loss draw and the delay are pure
    functions of the link's state and of the sample number), but nothing is sent, counted or
    stored; the next call's first sample, the same instant, does that and holds the same."""
    k = sc[R.sample * L + r]
    seed = int(sc[R.noise_seed * L + r])
    slots = int(cp[C_SLOTS])
    if sc[R.first * L + r] > 0.0:  # the start is known; the first message is sent and heard at once
        if not final:
            for q in range(slots):
                chan[q, b, key, MSG_SENT] = -1.0
                chan[q, b, key, MSG_ARRIVES] = -1.0
            sc[R.tx_sample * L + r] = k
            sc[R.tx_v * L + r] = v
            sc[R.tx_omega * L + r] = w
            sc[R.tx_psi * L + r] = psi
            sc[R.loss_bad * L + r] = 0.0
            sc[R.n_comm * L + r] += 1.0
            sc[R.call_comm * L + r] += 1.0
        _hold(sc, r, v, w, psi, c, s, k)
        return
    due = k - sc[R.tx_sample * L + r] >= cp[C_PERIOD]
    if due and cp[C_TRIGGER] > 0.0:
        tr, fl = cp[C_TRIGGER], cp[C_FLOOR]
        due = (moved(v, sc[R.tx_v * L + r], tr, fl) or moved(w, sc[R.tx_omega * L + r], tr, fl)
               or moved(psi, sc[R.tx_psi * L + r], tr, fl))
    # the message's draws (loss, jitter) share the counter: drawn only on a lossy or jittery link
    counted = counter(seed, key, int(k)) if cp[C_LOSS] > 0.0 or cp[C_JITTER] > 0.0 else uint64(0)
    gone, bad = False, sc[R.loss_bad * L + r]
    if due and cp[C_LOSS] > 0.0:
        gone, bad = lost(cp, counted, bad)
    heard = due and not gone
    delayed = slots > 1  # latency or jitter: messages wait in the ring buffer
    if not final and due:
        sc[R.tx_sample * L + r] = k
        sc[R.tx_v * L + r] = v
        sc[R.tx_omega * L + r] = w
        sc[R.tx_psi * L + r] = psi
        sc[R.loss_bad * L + r] = bad
        sc[R.n_comm * L + r] += 1.0
        sc[R.call_comm * L + r] += 1.0
    if not delayed:  # this sample's message, if it was sent and not lost, is heard at once
        if heard:
            _hold(sc, r, v, w, psi, c, s, k)
        return
    arrives = arrival(cp, counted, k) if heard else -1.0
    at_once = heard and arrives <= k  # no latency and no jitter drawn: the newest message, at once
    if heard and not final and not at_once:
        # a message waits in the slot of the sample it arrives at: the messages in flight arrive
        # within latency + jitter samples of each other, fewer than the slots, so none is overwritten
        # but by a later one arriving at the same sample, the newer of the two
        q = int(arrives) & (slots - 1)  # a power of two (nmr_env.channel.ring_slots)
        chan[q, b, key, MSG_SENT] = k
        chan[q, b, key, MSG_ARRIVES] = arrives
        chan[q, b, key, MSG_V] = v
        chan[q, b, key, MSG_OMEGA] = w
        chan[q, b, key, MSG_PSI] = psi
        chan[q, b, key, MSG_COS] = c
        chan[q, b, key, MSG_SIN] = s
    # else the newest message arriving now, unless a newer one arrived before it: the follower holds
    # the newest message that has arrived (held, by induction, at every earlier sample). Selected,
    # not branched: whether a message arrives now is a coin toss under jitter, and a mispredicted
    # branch per lane and sample cost more than the loads
    q = int(k) & (slots - 1)
    sent = chan[q, b, key, MSG_SENT]
    arrived = (chan[q, b, key, MSG_ARRIVES] == k) & (sent > sc[R.msg_sent * L + r])
    take = at_once | arrived
    sc[R.v_j * L + r] = (v if at_once else chan[q, b, key, MSG_V]) if take else sc[R.v_j * L + r]
    sc[R.omega_j * L + r] = (w if at_once else chan[q, b, key, MSG_OMEGA]) if take else sc[R.omega_j * L + r]
    sc[R.psi_j * L + r] = (psi if at_once else chan[q, b, key, MSG_PSI]) if take else sc[R.psi_j * L + r]
    sc[R.cos_j * L + r] = (c if at_once else chan[q, b, key, MSG_COS]) if take else sc[R.cos_j * L + r]
    sc[R.sin_j * L + r] = (s if at_once else chan[q, b, key, MSG_SIN]) if take else sc[R.sin_j * L + r]
    sc[R.msg_sent * L + r] = (k if at_once else sent) if take else sc[R.msg_sent * L + r]


@njit(**HOT)
def _channel(sc, parents, nb, n, final, chan, b0, cp):
    for i in range(n):
        j = parents[i]
        for t in range(nb):
            r = i * nb + t
            if sc[R.mask * L + r] == 0.0:
                continue
            if j == 0:
                v, w = sc[R.lead_v * L + t], sc[R.lead_omega * L + t]
                psi, c, s = sc[R.lead_psi * L + t], sc[R.lead_cos * L + t], sc[R.lead_sin * L + t]
            else:
                q = (j - 1) * nb + t
                v, w = sc[R.v * L + q], sc[R.omega * L + q]
                psi, c, s = sc[R.psi * L + q], sc[R.cos_psi * L + q], sc[R.sin_psi * L + q]
            _link(sc, r, chan, b0 + t, cp, i, v, w, psi, c, s, final)


@njit(**HOT)
def communicate(variant, sc, parents, nb, n, final, chan, b0, cp):
    """The parent's state as known to each lane and the relative heading (``variant``: a code of
    :data:`VARIANTS`; ``chan`` the teams' messages in flight, ``b0`` the block's first team,
    ``cp`` the :class:`nmr_env.channel.ChannelConfig` parameters). Runs after
    :func:`nmr_env.stages.sense.sense` of the same sample.

    ``final`` marks the measurement after a call's last sample, for the observation: the next
    call's first sample measures the same instant again, so a variant with state (a delay line,
    a channel) must read it then without advancing it."""
    if variant == IDEAL:
        _ideal(sc, parents, nb, n, final)
    elif variant == CHANNEL:
        _channel(sc, parents, nb, n, final, chan, b0, cp)
    for r in range(n * nb):  # a loop of its own over every lane: it vectorises better than per parent
        _heading(sc, r)
