"""The peer radio's shared channel and its broadcast rate (docs/network.md, "Radio at scale").

Without a channel (``[network] channel = "none"``, the default) every broadcast goes out and the
link alone decides who hears it (tools/sim/network.py). With one, each broadcast is a frame of
``preamble + (frame_overhead + 40 + 25 n_adv) 8 / bitrate`` seconds on air: the MAVLink 2
GLOBAL_POSITION_INT of the position report (40 bytes) and one NAMED_VALUE_INT "ADVTO" (25 bytes)
per advisory in force, in one UDP datagram (agent/peers.py), over 802.11's framing. Every agent
of a run shares the one channel (one carrier-sense and interference domain: every frame on air
collides with every other that overlaps it, wherever the receiver is: the pessimistic case of a
fleet smaller than its radio's range):

- ``csma`` (802.11 DCF, as broadcasts use it: no acknowledgement, no retry): a frame is ready
  at a uniformly drawn moment of its guidance step; it goes out ``DIFS`` after that if the
  channel is idle, else after the frame on air plus ``DIFS`` plus a backoff of ``U{0..cw-1}``
  slots, the counter frozen while others transmit. Frames starting within one slot of each
  other cannot sense each other and collide; a frame not on air by the end of its step is
  dropped (the next report replaces it: the radio keeps the freshest).
- ``aloha`` (no carrier sense, as ADS-B's 1090 MHz squitters): each frame goes out at its drawn
  moment; frames that overlap collide.

A collided frame is lost at every receiver. The draws are hashes of the run's key, the step and
the agent (:data:`hash_uniform`): a batch equals its runs flown one by one,
and a flight without a channel draws nothing.

**The broadcast rate** (``rate = "adaptive"``): after each broadcast an agent sets its next one
from what it knows (:func:`next_rate`), in the spirit of the congestion control of vehicular
networks (ETSI's decentralised congestion control adapts the message rate to the channel busy
ratio it measures): the full guidance rate while its nearest peer is within ``r_near``, down to
``rate_far`` beyond ``r_far``, and at most what keeps the channel's measured busy ratio near
``busy_target`` (a multiplicative step of at most 5 % per broadcast), never below ``rate_min``
(ADS-B's 2 Hz). The busy ratio is the channel's airtime over the last ``BUSY_TAU`` (every
frame started, collided or not: what a radio's clear-channel assessment sees).
"""
from __future__ import annotations

import math

from typing import NamedTuple

import numpy as np

import numba

from agent.jit import njit

_M64 = (1 << 64) - 1


def _hash_uniform_py(key, k, i, j):
    """:func:`hash_uniform` in Python integers (``NUMBA_DISABLE_JIT=1``: the same numbers,
    the 64-bit wrap-around written out)."""
    x = int(key) ^ (((k + 1) * 0x9E3779B97F4A7C15) & _M64) ^ (i * 65536 + j)
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & _M64
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & _M64
    x = x ^ (x >> 31)
    return float(x >> 11) * (1.0 / 9007199254740992.0)


@njit
def _hash_uniform_jit(key, k, i, j):
    x = np.uint64(key) ^ (np.uint64(k + 1) * np.uint64(0x9E3779B97F4A7C15)) ^ np.uint64(i * 65536 + j)
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    x = x ^ (x >> np.uint64(31))
    return float(x >> np.uint64(11)) * (1.0 / 9007199254740992.0)


#: a uniform draw in [0, 1) that depends only on ``(key, k, i, j)`` (splitmix64): the ADS-B
#: losses of a run are the same flown alone or in any batch
hash_uniform = _hash_uniform_py if numba.config.DISABLE_JIT else _hash_uniform_jit


GPI_BYTES = 40          #: MAVLink 2 GLOBAL_POSITION_INT frame (12 + 28 bytes)
ADV_BYTES = 25          #: MAVLink 2 NAMED_VALUE_INT "ADVTO" frame (12 + 13 bytes, trailing zeros trimmed)
BUSY_TAU = 0.2          #: s, the time constant of the measured busy ratio
RATE_STEP = 0.05        #: the adaptive rate moves by at most this fraction per broadcast
CHANNELS = ("none", "csma", "aloha")
NEARBY_AGE = 1.0        #: s, a peer heard this recently counts for the nearest range


class Channel(NamedTuple):
    """The channel and the broadcast rates as the compiled laws read them (:func:`make_channel`)."""
    kind: int              # CHANNELS index (0: none)
    adaptive: bool         # the broadcast rate adapts (rate = "adaptive")
    bitrate: float         # bit/s
    preamble: float        # s
    overhead: float        # bytes per frame beyond the datagram
    slot: float            # s
    difs: float            # s: SIFS + 2 slots (SIFS = slot / 2, 802.11b 10 us)
    cw: int                # slots
    rate_max: float        # Hz: the guidance rate
    rate_min: float
    rate_far: float
    r_near: float
    r_far: float
    busy_target: float
    free: np.ndarray       # (R,) s: the channel is busy until then
    busy: np.ndarray       # (R,) the measured busy ratio
    rate: np.ndarray       # (B,) Hz: each agent's broadcast rate
    credit: np.ndarray     # (B,) broadcasts owed (one goes out at >= 1)
    sent: np.ndarray       # (B,) bool: the agent's broadcast of this step is on air and intact
    due: np.ndarray        # (B,) bool: the agent broadcasts at this step (its rate)
    tx_agent: np.ndarray   # (N,) int64: scratch of one step (the frames of one run)
    tx_air: np.ndarray     # (N,)
    tx_ready: np.ndarray   # (N,)
    tx_start: np.ndarray   # (N,)
    tx_left: np.ndarray    # (N,) backoff slots left
    tx_order: np.ndarray   # (N,) int64
    tx_lost: np.ndarray    # (N,) bool
    counts: np.ndarray     # (4,) int64: frames on air, collided, dropped, broadcasts due


def make_channel(nw, runs: int, n: int, guidance_dt: float) -> Channel:
    """The :class:`Channel` of a ``[network]`` table (agent/scenario_specs.py ``NetworkSpec``;
    None: its defaults) for ``runs`` runs of ``n`` agents; every agent starts at the full rate,
    the adaptive ones with their first broadcasts spread over one step."""
    if nw is None:
        from agent.scenario_specs import NetworkSpec
        nw = NetworkSpec()
    B = runs * n
    rate_max = 1.0 / guidance_dt
    credit = np.ones(B)
    if nw.rate == "adaptive":
        credit = 1.0 - (np.tile(np.arange(n), runs) * 0.6180339887498949) % 1.0
    slot = float(nw.slot)
    return Channel(CHANNELS.index(nw.channel), nw.rate == "adaptive", float(nw.bitrate), float(nw.preamble),
                   float(nw.frame_overhead), slot, 2.5 * slot, int(nw.cw), rate_max, min(float(nw.rate_min), rate_max),
                   min(float(nw.rate_far), rate_max), float(nw.r_near), max(float(nw.r_far), float(nw.r_near) + 1e-9),
                   float(nw.busy_target), np.zeros(runs), np.zeros(runs), np.full(B, rate_max), credit,
                   np.ones(B, bool), np.ones(B, bool), np.zeros(n, np.int64), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n),
                   np.zeros(n, np.int64), np.zeros(n, bool), np.zeros(4, np.int64))


@njit
def radio_on(ch) -> bool:
    """Whether the link's broadcasts go through :func:`radio_step`: a shared channel or the
    adaptive rate (else every broadcast goes out, as without this module)."""
    return ch.kind > 0 or ch.adaptive


@njit
def airtime(ch, n_adv) -> float:
    """Seconds on air of one broadcast with ``n_adv`` advisories (module docstring)."""
    return ch.preamble + (ch.overhead + GPI_BYTES + ADV_BYTES * n_adv) * 8.0 / ch.bitrate


@njit
def next_rate(ch, rate, busy, nearest) -> float:
    """The broadcast rate (Hz) after one broadcast at ``rate``, with the channel's measured busy
    ratio ``busy`` and the range ``nearest`` (m) of the nearest peer heard (module docstring)."""
    if nearest <= ch.r_near:
        r_range = ch.rate_max
    elif nearest >= ch.r_far:
        r_range = ch.rate_far
    else:
        r_range = ch.rate_max + (ch.rate_far - ch.rate_max) * (nearest - ch.r_near) / (ch.r_far - ch.r_near)
    r_load = ch.rate_max
    if busy > 0.0:
        r_load = min(max(rate * ch.busy_target / busy, rate * (1.0 - RATE_STEP)), rate * (1.0 + RATE_STEP))
    return max(ch.rate_min, min(r_range, r_load, ch.rate_max))


@njit
def _sort_by(keys, idx, n):
    """Insertion sort of ``idx[:n]`` by ``keys[idx]`` (n <= 63: no allocation)."""
    for a in range(1, n):
        v = idx[a]
        b = a - 1
        while b >= 0 and keys[idx[b]] > keys[v]:
            idx[b + 1] = idx[b]
            b -= 1
        idx[b + 1] = v


@njit
def channel_step(k, t, dt, ch, r, n_tx, key):
    """The frames of run ``r`` at guidance step ``k`` (time ``t``, step ``dt``) on the channel:
    ``ch.tx_agent[:n_tx]`` the agents (0-based) with a frame ready, ``ch.tx_air`` their airtimes;
    sets ``ch.tx_lost[:n_tx]`` (collided or dropped) and returns the seconds of airtime started
    (the step's busy time). ``ch.free[r]`` carries the end of the last frame into the next step."""
    ready, start, left = ch.tx_ready, ch.tx_start, ch.tx_left
    idx = ch.tx_order
    for a in range(n_tx):
        i = ch.tx_agent[a]
        ready[a] = t + hash_uniform(key, k, i, 7001) * dt
        left[a] = math.floor(hash_uniform(key, k, i, 7002) * ch.cw)
        ch.tx_lost[a] = False
        idx[a] = a
    _sort_by(ready, idx, n_tx)
    busy = 0.0
    end_step = t + dt
    if ch.kind == 2:                                    # aloha: out at the drawn moment, overlaps collide
        last_end = ch.free[r]
        for q in range(n_tx):
            a = idx[q]
            s = ready[a]
            start[a] = s
            if s < last_end and q > 0:
                ch.tx_lost[a] = True
                ch.tx_lost[idx[q - 1]] = True
            elif s < last_end:
                ch.tx_lost[a] = True                    # into the tail of the last step's frame
            last_end = max(last_end, s + ch.tx_air[a])
            busy += ch.tx_air[a]
        ch.free[r] = last_end
        _count(ch, n_tx)
        return busy
    difs = ch.difs
    free = ch.free[r]
    done = 0
    for a in range(n_tx):
        start[a] = -1.0
    while done < n_tx:
        t_min = math.inf
        for q in range(n_tx):                           # when each pending frame would start
            a = idx[q]
            if start[a] >= 0.0:
                continue
            ta = (free + difs + left[a] * ch.slot) if ready[a] < free else ready[a] + difs
            if ta < t_min:
                t_min = ta
        if t_min >= end_step:                           # the rest miss their step: dropped
            for q in range(n_tx):
                a = idx[q]
                if start[a] < 0.0:
                    start[a] = math.inf
                    ch.tx_lost[a] = True
                    done += 1
            break
        n_go = 0
        end = t_min
        for q in range(n_tx):
            a = idx[q]
            if start[a] >= 0.0:
                continue
            ta = (free + difs + left[a] * ch.slot) if ready[a] < free else ready[a] + difs
            if ta < t_min + ch.slot:                    # within one slot: cannot sense each other
                start[a] = ta
                end = max(end, ta + ch.tx_air[a])
                busy += ch.tx_air[a]
                n_go += 1
                done += 1
        for q in range(n_tx):
            a = idx[q]
            if start[a] >= 0.0 and start[a] >= t_min and start[a] < t_min + ch.slot and n_go > 1:
                ch.tx_lost[a] = True                    # collided
            elif start[a] < 0.0 and ready[a] < free:    # waited through idle slots: its counter ran down
                left[a] = max(left[a] - max(math.floor((t_min - free - difs) / ch.slot), 0.0), 0.0)
        free = end
    ch.free[r] = free
    _count(ch, n_tx)
    return busy


@njit
def _count(ch, n_tx):
    """``ch.counts`` += frames on air, collided, dropped (never on air) of the step."""
    for a in range(n_tx):
        if ch.tx_start[a] == math.inf:
            ch.counts[2] += 1
        else:
            ch.counts[0] += 1
            if ch.tx_lost[a]:
                ch.counts[1] += 1


@njit
def nearest_heard(t, table_row, me) -> float:
    """The range (m, horizontal) of the nearest fleet peer heard within :data:`NEARBY_AGE`
    (inf: none), from an agent's own table row and its own position ``me``."""
    best = math.inf
    for m in range(table_row.shape[0]):
        p = table_row[m]
        if p.traffic or t - p.stamp > NEARBY_AGE:
            continue
        best = min(best, math.hypot(p.pos[0] - me[0], p.pos[1] - me[1]))
    return best


@njit
def radio_step(k, t, link, inp, out):
    """Which broadcasts of step ``k`` go out intact (``link.ch.sent``; module docstring): those
    due at the agents' broadcast rates, through the shared channel when there is one; then each
    run's measured busy ratio and, with the adaptive rate, each sender's next rate."""
    ch = link.ch
    N = link.peer_index.shape[0]
    R = inp.shape[0] // N
    dt = link.dt
    cut = link.part_agent >= 0 and link.part_t0 <= t < link.part_t1   # the partitioned agent sends nothing
    for r in range(R):
        n_tx = 0
        for i in range(N):
            b = r * N + i
            due = True
            if ch.adaptive:
                ch.credit[b] += ch.rate[b] * dt
                due = ch.credit[b] >= 1.0 - 1e-9
                if due:
                    ch.credit[b] -= 1.0
            if due:
                ch.counts[3] += 1
            ch.sent[b] = ch.due[b] = due
            if due and ch.kind > 0 and not link.down[b] and not (cut and i == link.part_agent):
                ch.tx_agent[n_tx], ch.tx_air[n_tx] = i, airtime(ch, out[b].n_adv)
                n_tx += 1
        busy = 0.0
        if ch.kind > 0 and n_tx > 0:
            busy = channel_step(k, t, dt, ch, r, n_tx, link.adsb_key[r])
            for a in range(n_tx):
                if ch.tx_lost[a]:
                    ch.sent[r * N + ch.tx_agent[a]] = False
        ch.busy[r] += (busy / dt - ch.busy[r]) * min(dt / BUSY_TAU, 1.0)
        if ch.adaptive:
            for i in range(N):
                b = r * N + i
                if ch.due[b]:                          # the rate moves once per broadcast
                    ch.rate[b] = next_rate(ch, ch.rate[b], ch.busy[r], nearest_heard(t, link.table[b], inp[b].pos))
