"""Our estimate to the peers (docs/sitl.md, "Peer link"): one GLOBAL_POSITION_INT per guidance
step, and with it, in the same packet (lost or delayed together), the safe guidance's advisories
in force, one NAMED_VALUE_INT "ADVTO" each, addressed to the peer it is against and stamped alike
(:func:`agent.peers.advisory_value`; agent/safe/sense.py; agent/peers.py reads it), through
the sender-side :class:`~agent.impairment.Impairer`, and in lockstep the end-of-step marker in the
same datagram.

Lockstep impairment runs in vehicle time: a packet due at ``d`` is released at the first step
``t_k`` with ``d <= t_k + guidance_dt`` so that it is relayed before ``t_{k+1}``: a delay ``D``
reaches the peers ``max(1, ceil(D / guidance_dt))`` steps later, as tools/sim/network.py models.
In real time it runs on the monotonic clock with an event-loop timer.
"""
from __future__ import annotations

import time

from agent.link.datagram import bundle
from agent.peers import ADVISORY_NAME, advisory_value


class PeerBroadcaster:
    """Sends our estimate (the vehicle's GLOBAL_POSITION_INT fields, re-sent with our system id
    and component 191) to the radio; ``cut`` (``--partition``) sends only the lockstep marker."""

    def __init__(self, radio, enc, imp, hw, lockstep: bool, guidance_dt: float, fail):
        self.radio, self.enc, self.imp, self.hw = radio, enc, imp, hw
        self.lockstep, self.gdt, self._fail = lockstep, float(guidance_dt), fail
        self.unstamped = 0         # broadcasts not sent: fleet time not representable (before t0)
        self.cut = False           # peer link partitioned at this step (--partition)
        self.loop = None           # the event loop (real time: release timer)
        self._release_handle = None

    def send(self, gpi, t: float, advisories=()) -> None:
        """Broadcast our estimate ``gpi`` at guidance time ``t`` with ``advisories``: ``(peer
        system id, code)`` pairs (module docstring)."""
        # stamp: the vehicle's time_boot_ms (--time-source boot) or the fleet time in ms
        # (vehicle: UTC - t0, what every peer compares with; docs/hardware.md, "Time")
        stamp = self.hw.peer_stamp_ms(gpi.time_boot_ms)
        if stamp is None:                         # before t0 / clock unknown: no estimate sent
            self.unstamped += 1
            pkt = None
        else:
            msg = self.enc.global_position_int_encode(stamp, gpi.lat, gpi.lon, gpi.alt,
                                                      gpi.relative_alt, gpi.vx, gpi.vy, gpi.vz, gpi.hdg)
            pkt = msg.pack(self.enc)
            for sysid, code in advisories:
                pkt += self.enc.named_value_int_encode(stamp, ADVISORY_NAME.encode(),
                                                       advisory_value(sysid, code)).pack(self.enc)
        if self.cut:                              # partitioned (--partition): only the marker
            if self.lockstep:
                self.radio.send(self.enc.system_time_encode(0, gpi.time_boot_ms).pack(self.enc))
            return
        if self.lockstep:
            # released packets then the end-of-step marker (docs/sitl.md), in one datagram
            # (the marker keeps the vehicle's time_boot_ms: it is the world's barrier)
            if self.imp is None:
                out = [] if pkt is None else [pkt]
            else:
                if pkt is not None:
                    self.imp.submit(pkt, t)
                out = self.imp.pop_due(t + self.gdt + 1e-9)
            out.append(self.enc.system_time_encode(0, gpi.time_boot_ms).pack(self.enc))
            for data in bundle(out):              # one datagram (cut beyond 1400 bytes, in order)
                self.radio.send(data)
        elif self.imp is None:
            if pkt is not None:
                self.radio.send(pkt)
        else:
            if pkt is not None:
                self.imp.submit(pkt, time.monotonic())
            self.release()

    def release(self) -> None:
        for p in self.imp.pop_due(time.monotonic()):
            self.radio.send(p)
        nxt = self.imp.next_due()
        if self._release_handle is not None:
            self._release_handle.cancel()
            self._release_handle = None
        if nxt is not None and self.loop is not None:
            self._release_handle = self.loop.call_at(nxt, self._release_safe)

    def _release_safe(self) -> None:
        try:
            self._release_handle = None
            self.release()
        except Exception as e:  # noqa: BLE001
            self._fail(e)
