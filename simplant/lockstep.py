"""The lockstep barrier (docs/sitl.md): each guidance period's t_k fix, the wait for every agent's
answer, the repeats, and the drop / rejoin of agents that do not answer.

:class:`Lockstep` is a part of :class:`simplant.world.World` (which owns the physics, the clock
and the sockets it uses); :mod:`simplant.world_io` marks the setpoints that answer t_k.

Lockstep: at each guidance period t_k the world sends every agent GLOBAL_POSITION_INT stamped
t_k (repeated every ``resend`` s of wall time while it waits), waits until every vehicle took a
setpoint whose ``time_boot_ms`` is t_k and (``peer_wait = "marker"``, the default) every agent's
end-of-step marker (SYSTEM_TIME, time_boot_ms = t_k) came on the radio port, drains the radio
socket, relays the peer packets, steps the physics by one guidance period and repeats. ATTITUDE
and GLOBAL_POSITION_INT are sent stamped t_k once per period (not streamed) in lockstep.
"""
from __future__ import annotations

import asyncio
import sys
import time

from .mavlink_vehicle import mavlink

GPI = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
ATT = mavlink.MAVLINK_MSG_ID_ATTITUDE


class Lockstep:
    """The lockstep loop and barrier of :class:`simplant.world.World`."""

    def _check_answered(self) -> None:
        if self._wake is not None and all(a or i in self.dropped for i, a in enumerate(self.answered)) \
                and self._peers_done():
            self._wake.set()

    def _peers_done(self) -> bool:
        if self.o.peer_wait != "marker" or self.radio is None:
            return True
        ms = self.t_us // 1000
        return all(self.radio.marker_ms.get(i + 1) == ms for i in range(self.n) if i not in self.dropped)

    def _marker_ok(self, i: int) -> bool:
        return self.o.peer_wait != "marker" or self.radio is None or \
            self.radio.marker_ms.get(i + 1) == self.t_us // 1000

    def _drop_late(self) -> None:
        """Lockstep barrier timeout: stop waiting for the agents that have not answered t_k
        (a dead agent must not stall the world; its vehicle's failsafe then engages in
        simulated time). A dropped agent rejoins once it answers a t_k in time again."""
        for i in range(self.n):
            if i not in self.dropped and not (self.answered[i] and self._marker_ok(i)):
                self.dropped.add(i)
                self.stats["barrier_drops"] += 1
                print(f"simplant-world: agent of vehicle {i + 1} did not answer t = {self.t_us * 1e-6:.2f} s "
                      f"within {self.o.barrier_timeout:g} s; dropped from the lockstep barrier",
                      file=sys.stderr, flush=True)
        self._check_answered()

    def _rejoin(self) -> None:
        for i in sorted(self.dropped):
            if self.answered[i] and self._marker_ok(i):
                self.dropped.discard(i)
                self.stats["barrier_rejoins"] += 1
                print(f"simplant-world: agent of vehicle {i + 1} answered t = {self.t_us * 1e-6:.2f} s; "
                      f"back in the lockstep barrier", file=sys.stderr, flush=True)

    async def _run_lockstep(self) -> None:
        while not self._done():
            self.answered = [False] * self.n
            self._wake.clear()
            self.tick(stream_gpi=False, fix=True)    # due telemetry + ATTITUDE + GPI at t_k
            self._check_answered()
            t_wait = time.monotonic()
            while not self._wake.is_set():
                try:
                    await asyncio.wait_for(self._wake.wait(), timeout=self.o.resend)
                except asyncio.TimeoutError:
                    self.stats["gpi_resends"] += 1
                    self._send_gpi(None, resend=True)
                    bt = self.o.barrier_timeout
                    if bt is not None and bt > 0 and time.monotonic() - t_wait > bt:
                        self._drop_late()
            if self.dropped:
                self._rejoin()
            if self._stop.is_set():
                break
            if self.radio_link is not None:
                self.radio_link.serve(self.radio.receive)
                self.relay()
            for s in range(self.period_steps):
                if s:
                    self.tick(stream_gpi=False)
                self.advance()
            self.periods += 1

    def _send_gpi(self, sts=None, resend: bool = False) -> None:
        """Lockstep: ATTITUDE then GLOBAL_POSITION_INT stamped t_k (one datagram) to every
        agent; repeats go only to the vehicles whose setpoint for t_k has not come. The first
        sending of a period is :meth:`tick` with ``fix=True`` (with the due telemetry)."""
        if not resend:
            self._gpi_msgs = [[veh.message(ATT), veh.message(GPI)] for veh in self.vehicles]
        for i, msgs in enumerate(self._gpi_msgs):
            if not self.answered[i] or not resend:
                self.emit(i, msgs)
