"""The inter-robot link: what a follower hears of its parent, over a network.

Block header
------------
Inputs      the parent's state ``(v_j, omega_j, psi_j)`` at each sample (the leader's for its
            followers), sent as messages.
State       per link: the held message (values and send time), the last broadcast (for the
            period and the event trigger), the loss process's state, and the messages in flight.
Outputs     the parent state the follower holds; communication events.
Parameters  :class:`ChannelConfig`.

Model (per link parent -> follower, per sample ``k``; SPEC is silent, every item is a [choice]
documented in ``docs/paper_deviations.md``):

1. **Broadcast.** The parent considers a broadcast every ``period`` (rounded to whole samples,
   at least one); with ``trigger > 0`` it sends only when one of ``(v, omega, psi)`` moved since
   its last broadcast ``x_tx`` by ``|x - x_tx| >= trigger |x_tx| + trigger_floor`` (event-triggered
   communication, the actuator's relative rule applied to the message). The first sample of an
   episode always sends. Every broadcast is a communication event (``n_comm``).
2. **Loss.** Each message is lost with probability ``loss``: independently (``burst = 1``), or by
   a Gilbert two-state chain stepped once per message (``burst > 1``): a message is lost in the
   bad state, the chain leaves it with probability ``1 / burst`` (so runs of losses last ``burst``
   messages on average) and enters it with ``p = loss / (burst (1 - loss))``, which makes ``loss``
   the stationary loss rate. (Independent losses have runs of ``1 / (1 - loss)`` on average, so
   a chain with ``burst`` below that is less bursty than independent losses.)
3. **Delay.** A message sent at sample ``k`` arrives at ``k + latency + j`` with ``j`` uniform in
   ``[0, jitter]`` (both rounded to whole samples). A follower takes, among the messages arrived,
   the one sent last; an older message arriving after a newer one is ignored.
4. **Hold.** Without a new message the follower keeps what it last heard; at the first sample of an
   episode it knows its parent's state (the formation starts from a known configuration).

The ideal channel (the defaults: no latency, jitter or loss, every sample, no trigger) is the
engine's ``ideal`` communicate variant, which is the paper's assumption and leaves every result
as it was. Random draws are counter-based (:mod:`nmr_env.rng`): seeded per team from the reset
seed, independent of the block layout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .checks import real
from .jit import CACHED, HOT_INLINE
from .rng import counter, uniform_at

__all__ = ["MAX_RING_BYTES", "ChannelConfig", "check_ring", "loss_sequence"]

# Layout of the engine's channel parameter row (ChannelConfig.params).
(C_LATENCY, C_JITTER, C_SLOTS, C_PERIOD, C_LOSS, C_ENTER, C_LEAVE, C_GILBERT, C_TRIGGER, C_FLOOR) = range(10)
N_PARAMS = 10
# Fields of a message in flight (Teams.channel[slot, b, i, :]), in the slot of the sample it arrives
# at (modulo the slots): a follower reads one slot a sample, the one arriving now, whatever the
# jitter. Slot-major: the links of a block read one slot per sample, next to each other; eight
# fields, one cache line a message.
MSG_SENT, MSG_ARRIVES, MSG_V, MSG_OMEGA, MSG_PSI, MSG_COS, MSG_SIN = range(7)
MSG_FIELDS = 8
# Streams of the counter-based draws.
STREAM_LOSS, STREAM_JITTER = 11, 12


@dataclass(frozen=True)
class ChannelConfig:
    """The network between a parent and its followers (module docstring).

    Args:
        latency: fixed delay of every message [s], rounded to whole samples.
        jitter: extra delay per message, uniform in ``[0, jitter]`` [s].
        loss: probability that a message is lost, in ``[0, 1)``.
        burst: mean run of consecutive losses in messages (>= 1); 1 = independent losses.
        period: the parent broadcasts every ``period`` [s] (``None``: every sample).
        trigger: relative threshold of event-triggered broadcasts (0: every period).
        trigger_floor: absolute part of that threshold [m/s, rad/s, rad].
    """

    latency: float = 0.0
    jitter: float = 0.0
    loss: float = 0.0
    burst: float = 1.0
    period: float | None = None
    trigger: float = 0.0
    trigger_floor: float = 0.01

    def __post_init__(self):
        real("channel.latency", self.latency, lambda v: v >= 0, "a delay >= 0 [s]")
        real("channel.jitter", self.jitter, lambda v: v >= 0, "a delay >= 0 [s]")
        loss = real("channel.loss", self.loss, lambda v: 0 <= v < 1, "a probability in [0, 1)")
        burst = real("channel.burst", self.burst, lambda v: v >= 1, "a mean run of losses >= 1 [messages]")
        if burst > 1 and loss / (burst * (1 - loss)) > 1:
            raise ValueError(f"channel.burst={burst} is too short for loss={loss}: a Gilbert chain with that loss "
                             f"rate has runs of at least loss / (1 - loss) = {loss / (1 - loss):.4g} messages")
        if self.period is not None:
            real("channel.period", self.period, lambda v: v > 0, "a broadcast period > 0 [s] (or None)")
        real("channel.trigger", self.trigger, lambda v: v >= 0, "a relative threshold >= 0 (0: no trigger)")
        real("channel.trigger_floor", self.trigger_floor, lambda v: v > 0, "an absolute threshold > 0")

    @property
    def ideal(self) -> bool:
        """Every sample, at once, never lost: the paper's assumption."""
        return (self.latency == 0 and self.jitter == 0 and self.loss == 0 and self.period is None
                and self.trigger == 0)

    def samples(self, dt: float) -> tuple[int, int, int]:
        """``(latency, jitter, period)`` in whole samples of ``dt``."""
        period = 1 if self.period is None else max(1, round(self.period / dt))
        return round(self.latency / dt), round(self.jitter / dt), period

    def params(self, dt: float) -> np.ndarray:
        """The engine's parameter row at sample period ``dt`` (layout ``C_*``)."""
        lat, jit, period = self.samples(dt)
        gilbert = self.burst > 1
        leave = 1.0 / self.burst
        enter = self.loss * leave / (1.0 - self.loss) if gilbert else self.loss
        return np.array([lat, jit, ring_slots(lat + jit), period, self.loss, enter, leave, 1.0 if gilbert else 0.0,
                         self.trigger, self.trigger_floor])


MAX_RING_BYTES = 1 << 28
"""The most memory the messages in flight of one engine may take (every link's ring together, 256
MiB, beside the ~100 MB of an episode's longest leader track). A ring keeps one slot per sample of
delay, a power of two above it (:func:`ring_slots`: the slot is the arrival sample masked, which a
jittered channel needs, since messages may overtake one another), of 64 B: 1 MiB a team of four
at a 3 s delay, but 512 MiB at 2000 s and gigabytes for a batch of teams at minutes. A bound by
the messages in flight would not help: the default channel sends every sample, so every slot
holds one. :func:`check_ring` refuses what is above this."""


def check_ring(config: ChannelConfig, dt: float, links: int) -> int:
    """Slots of each link's ring for ``links`` links (teams x followers) at sample period ``dt``,
    or a ``ValueError`` naming the delay fields and the memory the rings would take when that is
    more than :data:`MAX_RING_BYTES`."""
    lat, jit, _ = config.samples(dt)
    slots = ring_slots(lat + jit)
    need = slots * links * MSG_FIELDS * 8
    if need > MAX_RING_BYTES:
        raise ValueError(
            f"channel.latency + channel.jitter = {config.latency:g} + {config.jitter:g} s is {lat + jit} samples of "
            f"dt = {dt:g} s: the messages in flight on {links} links would take {need / 2**30:.4g} GiB ({slots} "
            f"slots of {MSG_FIELDS * 8} B a link), more than the {MAX_RING_BYTES / 2**20:g} MiB allowed "
            "(nmr_env.channel.MAX_RING_BYTES); a shorter delay fits, or, in a batch, fewer teams"
        )
    return slots


def ring_slots(delay: int) -> int:
    """Slots of a link's ring buffer for messages delayed by up to ``delay`` samples: more than
    ``delay`` (the messages in flight arrive within ``delay`` samples of each other) and a power of
    two, so that a slot is the sample number masked, not divided (two integer divisions per lane and
    sample were 30 of the channel stage's 75 ns per lane and sample); 1 for an undelayed link."""
    return 1 if delay == 0 else 1 << int(delay).bit_length()


@njit(**HOT_INLINE)
def moved(x, x_tx, trigger, floor):
    """Whether ``x`` moved from its last broadcast ``x_tx`` enough for an event-triggered message."""
    return abs(x - x_tx) >= trigger * abs(x_tx) + floor


@njit(**HOT_INLINE)
def lost(cp, counted, bad):
    """Whether a message is lost, and the loss chain's state after it (``bad``: 1.0 in the Gilbert
    chain's bad state); ``counted``: :func:`nmr_env.rng.counter` of ``(seed, link key, sample sent)``,
    which the message's draws share."""
    u = uniform_at(counted, STREAM_LOSS)
    if cp[C_GILBERT] == 0.0:
        return u < cp[C_LOSS], 0.0
    now_bad = (u >= cp[C_LEAVE]) if bad > 0.0 else (u < cp[C_ENTER])
    return now_bad, 1.0 if now_bad else 0.0


@njit(**HOT_INLINE)
def arrival(cp, counted, sent):
    """The sample at which the message sent at ``sent`` arrives (``counted`` as for :func:`lost`)."""
    extra = 0.0
    if cp[C_JITTER] > 0.0:
        extra = math.floor(uniform_at(counted, STREAM_JITTER) * (cp[C_JITTER] + 1.0))
    return sent + cp[C_LATENCY] + extra


@njit(**CACHED)
def _losses(cp, seed, key, out):
    bad = 0.0
    for k in range(out.shape[0]):
        out[k], bad = lost(cp, counter(seed, key, k), bad)


def loss_sequence(config: ChannelConfig, n: int, seed: int = 0, key: int = 0) -> np.ndarray:
    """Which of ``n`` consecutive messages of one link are lost (the engine's draws; tests)."""
    out = np.zeros(n, dtype=np.bool_)
    _losses(config.params(1e-3), np.int64(seed), np.int64(key), out)
    return out
