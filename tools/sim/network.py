"""In-process peer network for R runs of N agents (docs/interfaces.md, docs/sitl.md "Peer link").

Each guidance step k (time t_k) every agent broadcasts its own position estimate x̂_j(t_k),
its velocity estimate and its advisories in force, each addressed to one peer (the safe guidance's
coordination, agent/safe/sense.py): receiver i keeps the one its sender holds against it.
A packet from j to i is delivered when the true distance ||x_i - x_j|| <= r_c at t_k (Sec. 2:
beyond r_c UAVs "can no longer communicate") and it survives an independent Bernoulli loss
with probability ``loss``. It arrives ``L = max(1, ceil(delay / guidance_dt))`` guidance
steps later: as in the lockstep SITL, the peers' packets of step k are relayed before step
k+1, so the guidance at step k sees its peers' estimates of step k-1 at the freshest.
Receiver i keeps the freshest estimate per peer; a peer whose estimate is older than
``stale_after`` (by the time it refers to) is not in N_i (``peer_valid`` False).

Loss draws come from each run's own stream (:class:`simplant.sensors.RunStreams`), N(N-1)
uniforms per run per step, only when ``loss > 0``: a batch equals its runs one by one.
Gilbert-Elliott bursts and partitions are modelled here (:func:`send`); jitter, duplication and
reordering of :mod:`agent.impairment` are not.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from agent.geometry import in_neighbourhood
from agent.jit import njit
from agent.records import ADV_SLOTS, INPUT, OUTPUT, PEER, records
from agent.traffic import ROW as TRAFFIC_ROW, intruder_state, turn_rate
from simplant.sensors import RunStreams, draw_uniform
from tools.sim.radio import hash_uniform, make_channel, radio_on, radio_step


def peer_index(n: int) -> np.ndarray:
    """(N, N-1): the agents that are peer slots 0..N-2 of agent i (all j != i, in order)."""
    return np.array([[j for j in range(n) if j != i] for i in range(n)], dtype=int).reshape(n, n - 1)


#: one broadcast in flight (sender row r * N + j of a ring slot)
PACKET = np.dtype([("pos", np.float64, (3,)), ("vel", np.float64, (3,)), ("n_adv", np.int64),
                   ("adv_slot", np.int64, (ADV_SLOTS,)), ("adv_code", np.int64, (ADV_SLOTS,))], align=True)


class Link(NamedTuple):
    """The in-process peer link as the compiled laws read it (:attr:`PeerNetwork.link`)."""
    lag: int               # guidance steps from broadcast to delivery
    peer_index: np.ndarray  # (N, M): the agent in peer slot m of agent i
    q: np.ndarray          # (lag, B) PACKET: the broadcasts in flight, slot = step % lag
    q_heard: np.ndarray    # (lag, B, M) bool: receiver row b hears its slot m
    q_t: np.ndarray        # (lag,) time the slot's packets refer to
    q_due: np.ndarray      # (lag,) step the slot is due (-1: empty)
    table: np.ndarray      # (B, M) agent.records.PEER: what each receiver holds
    r_c: float
    loss: float            # loss probability (in the good state of a Gilbert-Elliott channel)
    stale_after: float
    counts: np.ndarray     # (2,) int64: packets sent, delivered
    burst_enter: float     # Gilbert-Elliott: good -> bad per step (0: independent loss)
    burst_exit: float      # bad -> good per step
    burst_loss: float      # loss probability in the bad state
    bad: np.ndarray        # (B, M) bool: the channel of receiver b from its slot m is bad
    part_agent: int        # partition: this agent (0-based) hears nobody and is heard by nobody ...
    part_t0: float         # ... from part_t0 ...
    part_t1: float         # ... to part_t1 (s); -1: no partition
    down: np.ndarray       # (B,) bool: the agent's process is down (a fault): it broadcasts nothing
    adsb_every: int        # guidance steps between ADS-B reports (0: no ADS-B)
    adsb_loss: float       # ADS-B report loss per receiver
    adsb_key: np.ndarray   # (R,) uint64: each run's key of its ADS-B loss draws
    adsb_counts: np.ndarray  # (2,) int64: ADS-B reports heard, taken into the peer tables (fresher than held)
    traffic: np.ndarray    # (K, 9): agent/traffic.py rows (position, velocity at t_cpa, t_cpa, ADS-B period in steps, turn rate)
    ch: object             # tools/sim/radio.py Channel: the shared channel and the broadcast rates
    views: np.ndarray      # (2,) int64: (receiver, fleet peer) views by the guidance, and those out of N_i (stale)
    dt: float              # s, the guidance step
    scratch: np.ndarray    # (6,) an intruder's state of this step (traffic_adsb)


@njit(borrowed=True)
def deliver(k, link) -> int:
    """Apply the packets due at step ``k`` (ring slot ``k % lag``, sent ``lag`` steps before),
    in place: receiver i keeps sender j's estimate when it is newer than the one it holds.
    The advisory held of the sender is the one it addressed to receiver i (none: CLEAR).
    Returns how many (also added to ``link.counts[1]``)."""
    slot = k % link.lag
    if link.q_due[slot] < 0 or link.q_due[slot] > k:
        return 0
    link.q_due[slot] = -1
    t_sent = link.q_t[slot]
    n = 0
    N, M = link.peer_index.shape
    table, q = link.table, link.q
    for b in range(table.shape[0]):
        r, i = b // N, b % N
        for m in range(M):
            held = table[b, m]
            if link.q_heard[slot, b, m] and t_sent >= held.stamp:   # >=: the radio wins a tie with ADS-B
                jj = link.peer_index[i, m]
                pk = q[slot, r * N + jj]
                for a in range(3):
                    held.pos[a] = pk.pos[a]
                    held.vel[a] = pk.vel[a]
                code = 0
                for e in range(pk.n_adv):
                    if link.peer_index[jj, pk.adv_slot[e]] == i:
                        code = pk.adv_code[e]
                held.advisory = code
                held.adsb = False
                held.stamp = t_sent
                n += 1
    link.counts[1] += n
    return n


@njit(borrowed=True)
def view(t, link):
    """``table.valid``: the estimate held of each peer refers to at most ``stale_after``
    before ``t`` (1e-9 s tolerance), i.e. the peer is in N_i; ``link.views`` counts the
    (receiver, fleet peer) views and those out of N_i."""
    table = link.table
    M = link.peer_index.shape[1]
    out = 0
    for b in range(table.shape[0]):
        for m in range(table.shape[1]):
            table[b, m].valid = in_neighbourhood(t, table[b, m].stamp, link.stale_after)
            if m < M and not table[b, m].valid:
                out += 1
    link.views[0] += table.shape[0] * M
    link.views[1] += out


@njit(borrowed=True)
def send(k, t, link, inp, out, pos_true, u, u_cursor) -> int:
    """Queue step k's broadcast in ring slot ``k % lag``, due at step ``k + lag``: every agent's
    estimate (``inp (B,)`` :data:`agent.records.INPUT`: pos, vel) and its advisories
    (``out (B,)`` :data:`agent.records.OUTPUT`: n_adv, adv_slot, adv_code); receiver i hears sender j when their true distance
    (``pos_true (B, 3)``) is <= r_c and, with ``loss > 0``, its uniform
    ``u[r, u_cursor, i * M + m] >= loss``; with a shared channel or the adaptive rate, only the
    broadcasts :func:`radio_step` (called first) left in ``link.ch.sent``. Returns the uniform
    calls used (0 or 1)."""
    slot = k % link.lag
    N, M = link.peer_index.shape
    B = inp.shape[0]
    rc2 = link.r_c * link.r_c
    loss = link.loss
    bursts = link.burst_enter > 0.0
    W = 2 if bursts else 1
    cut = link.part_agent >= 0 and link.part_t0 <= t < link.part_t1
    ch = link.ch
    gated = radio_on(ch)                               # link.ch.sent set by radio_step (the caller's, before)
    for b in range(B):
        r, i = b // N, b % N
        pk, me = link.q[slot, b], inp[b]
        for a in range(3):
            pk.pos[a] = me.pos[a]
            pk.vel[a] = me.vel[a]
        o = out[b]
        pk.n_adv = o.n_adv
        for e in range(o.n_adv):
            pk.adv_slot[e], pk.adv_code[e] = o.adv_slot[e], o.adv_code[e]
        for m in range(M):
            jj = link.peer_index[i, m]
            j = r * N + jj
            dn = pos_true[j, 0] - pos_true[b, 0]
            de = pos_true[j, 1] - pos_true[b, 1]
            dd = pos_true[j, 2] - pos_true[b, 2]
            ok = dn * dn + de * de + dd * dd <= rc2
            if (cut and (i == link.part_agent or jj == link.part_agent)) or link.down[j] or (gated and not ch.sent[j]):
                ok = False
            p = loss
            if bursts:
                x = u[r, u_cursor, (i * M + m) * W]
                link.bad[b, m] = (x >= link.burst_exit) if link.bad[b, m] else (x < link.burst_enter)
                if link.bad[b, m]:
                    p = link.burst_loss
            if (loss > 0 or bursts) and u[r, u_cursor, (i * M + m) * W + W - 1] < p:
                ok = False
            link.q_heard[slot, b, m] = ok
    link.q_t[slot] = t
    link.q_due[slot] = k + link.lag
    link.counts[0] += B * M
    return 1 if (loss > 0 or bursts) else 0




@njit(borrowed=True)
def adsb(k, t, link, y, rows) -> int:
    """ADS-B at step ``k`` (every ``adsb_every`` steps): every aircraft's transponder sends its
    true GPS state (position ``y[:, 0:3]``, course and ground speed ``y[:, 3:5]``, the climb of
    its receiver ``rows[:].vel_hat[2]``, down positive), whatever its agent does and whatever the peer radio's partition; every
    other aircraft of the run hears it unless lost (``adsb_loss``), and its agent takes it into
    the peer table when fresher than what it holds (no advisory). Heard before the next
    guidance step, as simplant-world forwards ADSB_VEHICLE. Returns the reports taken."""
    if link.adsb_every <= 0 or k % link.adsb_every != 0:
        return 0
    N, M = link.peer_index.shape
    table = link.table
    n = 0
    for b in range(table.shape[0]):
        r, i = b // N, b % N
        for m in range(M):
            jj = link.peer_index[i, m]
            if link.adsb_loss > 0.0 and hash_uniform(link.adsb_key[r], k, i, jj) < link.adsb_loss:
                continue
            link.adsb_counts[0] += 1
            held = table[b, m]
            if t > held.stamp:
                j = r * N + jj
                for a in range(3):
                    held.pos[a] = y[j, a]
                held.vel[0], held.vel[1], held.vel[2] = y[j, 4] * math.cos(y[j, 3]), y[j, 4] * math.sin(y[j, 3]), rows[j].vel_hat[2]
                held.advisory = 0
                held.adsb = True
                held.stamp = t
                n += 1
    link.adsb_counts[1] += n
    return n


@njit(borrowed=True)
def traffic_adsb(k, t, link) -> int:
    """The intruders' ADS-B at step ``k``: intruder q (peer slot ``M + q`` of every agent, a
    ``traffic`` slot) sends its state every ``traffic[q, 7]`` steps, lost per receiver with
    ``adsb_loss``. Returns the reports taken."""
    N, M = link.peer_index.shape
    table = link.table
    n = 0
    x = link.scratch
    for q in range(link.traffic.shape[0]):
        tr = link.traffic[q]
        every = int(tr[7])
        if every <= 0 or k % every != 0:
            continue
        intruder_state(tr, t, x)
        for b in range(table.shape[0]):
            r, i = b // N, b % N
            if link.adsb_loss > 0.0 and hash_uniform(link.adsb_key[r], k, i, N + q) < link.adsb_loss:
                continue
            held = table[b, M + q]
            w = turn_rate(held.vel[0], held.vel[1], held.stamp, x[3], x[4], t)
            for a in range(3):
                held.pos[a] = x[a]
                held.vel[a] = x[3 + a]
            held.advisory, held.adsb, held.stamp, held.turn = 0, True, t, w
            n += 1
    link.adsb_counts[0] += n
    link.adsb_counts[1] += n
    return n


class PeerNetwork:
    """Broadcast peer link with range r_c, loss, fixed delay and staleness (module docstring).

    The packets in flight sit in a ring of ``lag`` slots (one broadcast per step, each due
    ``lag`` steps later); :func:`deliver`, :func:`view` and :func:`send` are the compiled
    laws, which the simulator's compiled loop calls on the same arrays.
    """

    def __init__(self, runs: int, n: int, r_c: float, guidance_dt: float, loss: float = 0.0,
                 delay: float = 0.0, stale_after: float = 0.2, rng: RunStreams | None = None,
                 burst=(0.0, 1.0, 1.0), partition=None, adsb_rate: float = 0.0, adsb_loss: float = 0.0,
                 adsb_keys=None, traffic=None, radio=None):
        if not 0.0 <= loss <= 1.0:
            raise ValueError(f"network loss = {loss} must lie in [0, 1]")
        be, bx, bl = (float(x) for x in burst)
        if not (0.0 <= be <= 1.0 and 0.0 <= bx <= 1.0 and 0.0 <= bl <= 1.0) or (be > 0 and bx <= 0):
            raise ValueError(f"network bursts = {burst}: probabilities in [0, 1], exit > 0 when enter > 0")
        if delay < 0 or stale_after <= 0:
            raise ValueError(f"network delay = {delay} must be >= 0 and stale_after = {stale_after} > 0")
        if (loss > 0 or be > 0) and rng is None:
            raise ValueError("network loss > 0 needs a random stream")
        self.width = 2 if be > 0 else 1                  # uniforms per link and step
        pa, p0, p1 = (-1, -1.0, -1.0) if partition is None else (int(partition[0]), float(partition[1]),
                                                                   float(partition[2]))
        self.R, self.n, self.r_c = runs, n, float(r_c)
        self.loss, self.stale_after, self.rng = float(loss), float(stale_after), rng
        self.lag = max(1, math.ceil(delay / guidance_dt - 1e-9))
        M = max(n - 1, 0)
        B, L = runs * n, self.lag
        traffic = (np.zeros((0, TRAFFIC_ROW)) if traffic is None
                   else np.asarray(traffic, float).reshape(-1, TRAFFIC_ROW))
        table = records(np.zeros((B, M + traffic.shape[0]), PEER))   # freshest received estimate per peer
        table["stamp"] = -np.inf                         # time it refers to: never heard
        table["traffic"][:, M:] = True                   # the intruders' slots after the fleet's
        q_due = np.full(L, -1, np.int64)                 # step a slot's packets are due, -1 empty
        self.link = Link(L, peer_index(n).astype(np.int64).reshape(n, M), records(np.zeros((L, B), PACKET)),
                         np.zeros((L, B, M), bool), np.zeros(L), q_due, table, self.r_c, self.loss,
                         self.stale_after, np.zeros(2, np.int64), be, bx, bl, np.zeros((B, M), bool), pa, p0, p1,
                         np.zeros(B, bool), max(1, int(round(1.0 / (adsb_rate * guidance_dt)))) if adsb_rate > 0 else 0,
                         float(adsb_loss), np.asarray(np.zeros(runs) if adsb_keys is None else adsb_keys, np.uint64),
                         np.zeros(2, np.int64), np.ascontiguousarray(traffic),
                         make_channel(radio, runs, n, guidance_dt), np.zeros(2, np.int64), float(guidance_dt),
                         np.zeros(6))

    @property
    def sent(self) -> int:
        return int(self.link.counts[0])

    @property
    def delivered(self) -> int:
        return int(self.link.counts[1])

    def deliver(self, k: int) -> None:
        """Apply the packets due at guidance step ``k`` (sent at step k - lag)."""
        deliver(int(k), self.link)

    def view(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(peer_pos (B, M, 3), peer_valid (B, M)) for the guidance at time ``t``; B = R * N."""
        view(float(t), self.link)
        return self.link.table["pos"], self.link.table["valid"]

    @property
    def random(self) -> bool:
        """Whether the link draws: independent loss or Gilbert-Elliott bursts."""
        return (self.loss > 0 or self.link.burst_enter > 0) and self.n >= 2

    @property
    def per_row(self) -> int:
        """Uniforms per agent and step: ``width (N - 1)``."""
        return self.width * (self.n - 1)

    def uniforms(self, calls: int) -> np.ndarray:
        """The loss draws of the next ``calls`` steps, ``(R, >= calls, N width (N - 1))`` (a
        zero array without loss)."""
        if self.random:
            if isinstance(self.rng, RunStreams):
                return self.rng.window("uniform", self.per_row, calls)
            return draw_uniform(self.rng, self.R * self.n, self.per_row).reshape(1, 1, -1)
        return np.zeros((self.R, 1, 1))

    def send(self, k: int, t: float, pos_hat: np.ndarray, pos_true: np.ndarray, vel_hat=None) -> None:
        """Broadcast step k's estimates ``pos_hat`` (B, 3) (and ``vel_hat`` (B, 3); no
        advisories); range from ``pos_true`` (B, 3)."""
        if self.n < 2:
            return
        u = self.uniforms(1)
        B = self.R * self.n
        inp = records(np.zeros(B, INPUT))
        inp["pos"] = np.asarray(pos_hat, float).reshape(B, 3)
        if vel_hat is not None:
            inp["vel"] = np.asarray(vel_hat, float).reshape(B, 3)
        out = records(np.zeros(B, OUTPUT))
        ln = self.link
        if radio_on(ln.ch):
            radio_step(int(k), float(t), ln, inp, out)
        used = send(int(k), float(t), ln, inp, out, np.ascontiguousarray(np.asarray(pos_true, float).reshape(-1, 3)), u, 0)
        if used and isinstance(self.rng, RunStreams):
            self.rng.advance("uniform", self.per_row, used)
