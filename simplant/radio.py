"""The world's peer radio (docs/sitl.md, "Peer link"): range-limited relay of MAVLink packets.

Agents send their own packets (their system id; in practice GLOBAL_POSITION_INT, component
191) to the radio's UDP port. Each decodable packet whose system id belongs to the fleet is
forwarded, byte for byte as pymavlink decoded it (``msg.get_msgbuf()``), to every *other* agent
whose true position lies within ``r_c`` of the sender's true position (``r_c = inf`` disables
the range limit), at the address that agent's own radio packets came from. Agents that never
sent anything are not reachable (the radio learns addresses as a router learns routes).
Impairments (loss, delay, ...) belong to the sender, not here. SYSTEM_TIME packets are the
agents' lockstep end-of-step markers (time_boot_ms = t_k): recorded in :attr:`marker_ms`, never
relayed.

Socket-free: :meth:`Radio.receive` takes a datagram, :meth:`Radio.relay` returns
``(bytes, addr)`` pairs to send for the given true positions. In real time the world relays
once per physics step what came in that step (``WorldOptions.realtime_io = "receipt"``: on
receipt, whatever is waiting on the radio socket then); in lockstep it relays everything
received for step k before step k+1.

Bundling: one relay call sends each destination **one datagram** holding all of its packets,
concatenated in arrival order (MAVLink over UDP allows several frames per datagram, as
ArduPilot's UDP output sends them; every receiver here parses every frame of a datagram). A
bundle is cut before a frame that would take it past :data:`agent.link.datagram.MAX_DATAGRAM` = 1400 bytes (a
typical 1500-byte Ethernet MTU less IP/UDP headers, and within the 2048-byte receive buffers
common in C MAVLink clients); frames are never split (a MAVLink 2 frame is at most 280 bytes).
Sends cost per datagram, not per byte, so this turns the N (N - 1) sends of a broadcast round
into N. ``counts["relayed"]`` still counts packets (one per packet and receiver);
``counts["datagrams"]`` counts the bundles.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

from agent.link.datagram import bundle, datagram_parser, parse_bounded

from .mavlink_vehicle import mavlink

class Radio:
    def __init__(self, n: int, r_c: float, signing=None):
        self.n = int(n)
        self.signing = signing                    # agent.link.signing.LinkSigning or None
        self.r_c = float(r_c)
        if not self.r_c > 0:
            raise ValueError(f"radio range r_c = {r_c} must be > 0 (inf for unlimited)")
        self.addr: dict[int, tuple] = {}          # sysid -> last source address
        self.pending: deque = deque()             # (sysid, msg) not yet relayed
        self.marker_ms: dict[int, int] = {}       # sysid -> time_boot_ms of its last marker
        self.counts = {"rx": 0, "rejected": 0, "relayed": 0, "out_of_range": 0, "unreachable": 0,
                       "datagrams": 0}

    def receive(self, data: bytes, addr, budget=None) -> int:
        """Decode one datagram (at most ``budget.frames`` frames, :func:`parse_bounded`); queue the
        fleet's packets. Returns the number queued."""
        parser = datagram_parser(self.signing, mavlink)
        try:
            msgs, cut = parse_bounded(parser, data, budget)
        except Exception:  # pymavlink can raise on hostile bytes; never let it out
            self.counts["rejected"] += 1
            return 0
        if cut or parser.buf_len() > 0:          # trailing truncated packet / beyond the budget
            self.counts["rejected"] += 1
        queued = 0
        for m in msgs:
            sysid = m.get_srcSystem()
            if m.get_type() == "BAD_DATA" or not 1 <= sysid <= self.n:
                if self.signing is not None and m.get_type() == "BAD_DATA":
                    self.signing.classify(m)
                self.counts["rejected"] += 1
                continue
            self.counts["rx"] += 1
            self.addr[sysid] = addr
            if m.get_type() == "SYSTEM_TIME":      # lockstep end-of-step marker: not relayed
                self.marker_ms[sysid] = int(m.time_boot_ms)
                continue
            self.pending.append((sysid, m))
            queued += 1
        return queued

    def relay(self, pos: np.ndarray) -> list:
        """Everything pending -> list of (bytes, addr): for each receiver within r_c of a
        packet's sender, one datagram holding all of its packets in arrival order (split only
        beyond :data:`MAX_DATAGRAM`).

        ``pos`` is the fleet's true NED positions (N, 3); receivers are listed in system-id
        order, so the output is a deterministic function of the arrival order.
        """
        out = []
        if not self.pending:
            return out
        pos = np.asarray(pos, dtype=float)
        if math.isfinite(self.r_c):  # one distance matrix per call, not one norm per pair
            d2 = ((pos[:, None, :] - pos[None, :, :]) ** 2).sum(axis=-1)
            reach = d2 <= self.r_c * self.r_c
        else:
            reach = np.ones((self.n, self.n), dtype=bool)
        known = [(dst, self.addr[dst]) for dst in range(1, self.n + 1) if dst in self.addr]
        unknown = self.n - len(known)
        frames: dict[int, list] = {dst: [] for dst, _ in known}
        c = self.counts
        while self.pending:
            src, m = self.pending.popleft()
            buf = bytes(m.get_msgbuf())
            row = reach[src - 1]
            c["unreachable"] += unknown - (src not in self.addr)
            for dst, _ in known:
                if dst == src:
                    continue
                if row[dst - 1]:
                    frames[dst].append(buf)
                    c["relayed"] += 1
                else:
                    c["out_of_range"] += 1
        for dst, addr in known:
            if frames[dst]:
                for data in bundle(frames[dst]):
                    out.append((data, addr))
        c["datagrams"] += len(out)
        return out
