"""What comes in to the agent process (docs/sitl.md): its vehicle's messages, judged by
:class:`~agent.vehicle_clock.VehicleClock` (step, early, ignore; resynchronise to a new
clock; join a flight in progress), the vehicle powering off at the world's end, and the peer
radio's datagrams between steps, and the ADS-B traffic the autopilot forwards (ADSB_VEHICLE, to the
peer table as its second source). :class:`VehicleInput` is a part of
:class:`agent.process.AgentProcess` (which owns the state it uses and the step it calls).
"""
from __future__ import annotations

import math
import time

from agent.link.vehicle import mavlink
from agent.vehicle_clock import EARLY, IGNORE


def _ignore(data, budget) -> None:
    """A datagram read and dropped (partition, clock unknown)."""


def wind_of(msg):
    """The wind (NED m/s, horizontal) an autopilot's message reports: ArduPilot's WIND (the
    direction it blows from, degrees, and its speed) or PX4's WIND_COV (NED components); None
    for a non-finite or implausible one (over 100 m/s)."""
    try:
        if msg.get_type() == "WIND":
            c, sp = math.radians(float(msg.direction)), float(msg.speed)
            w = (-sp * math.cos(c), -sp * math.sin(c), 0.0)
        else:
            w = (float(msg.wind_x), float(msg.wind_y), 0.0)
    except (AttributeError, TypeError, ValueError, OverflowError):
        return None
    return w if all(math.isfinite(x) for x in w) and math.hypot(w[0], w[1]) <= 100.0 else None


class VehicleInput:
    """The input handlers of :class:`agent.process.AgentProcess`."""

    def _on_vehicle(self) -> None:
        try:
            self._alive()
            t_rx = time.perf_counter()
            msgs = self.vehicle.poll()
            last_gpi = None
            if self._backlog:            # after a stall: what queued meanwhile is old; every message
                for _ in range(1000):    # is observed (the newest HEARTBEAT says the mode), only the
                    more = self.vehicle.poll()   # newest position is flown
                    if not more:
                        break
                    msgs += more
            for m in msgs:
                if m.get_srcSystem() != self.cfg.sysid:
                    continue
                if self._backlog and m.get_type() == "GLOBAL_POSITION_INT":
                    last_gpi = m
                    self.last_rx = time.monotonic()
                    self.hw.observe(m)
                    continue
                if self.last_rx is None:
                    self._first_contact()
                self.last_rx = time.monotonic()
                self.hw.observe(m)
                mt = m.get_type()
                if mt == "ATTITUDE":
                    self.att = m
                elif mt == "GLOBAL_POSITION_INT":
                    self._on_position(m, t_rx)
                elif mt == "ADSB_VEHICLE":
                    self._on_adsb(m)
                elif mt in ("WIND", "WIND_COV"):
                    self._on_wind(m)
                elif mt == "HEARTBEAT" and m.system_status == mavlink.MAV_STATE_POWEROFF and \
                        m.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1:
                    self._vehicle_off()
                    return
            if self._backlog:
                self._backlog = False
                if last_gpi is not None:
                    self._on_position(last_gpi, t_rx)
        except Exception as e:  # noqa: BLE001 - any failure ends the process cleanly, logs flushed
            self._fail(e)

    def _on_adsb(self, msg) -> None:
        """The peer table's ADS-B input (:meth:`agent.peers.PeerTable.feed_adsb`) bound to our
        peer-link time now: that of the last guidance step plus, in lockstep, one period (the
        world forwards ADS-B in the datagram of the next fix, before it), in real time the
        wall time since that step's fix arrived (at most 5 periods)."""
        base = self._t_peer if self.hw.o.time_source == "vehicle" else self.t_last
        if base is None or self._rx_step is None:
            self.peers._adsb_reject("no_clock")
            return
        lag = self.gdt if self.cfg.lockstep else min(max(time.perf_counter() - self._rx_step, 0.0), 5 * self.gdt)
        self.peers.feed_adsb(msg, base + lag)

    def _on_wind(self, msg) -> None:
        """The autopilot's wind estimate (:func:`wind_of`) held for the guidance (INPUT ``wind``)."""
        w = wind_of(msg)
        if w is not None:
            self._wind[:] = w

    def _vehicle_off(self) -> None:
        """Our autopilot powers off (HEARTBEAT MAV_STATE_POWEROFF: the world ended normally):
        our job is done; stop, exit 0 (unless something failed before)."""
        if self.ended:
            return
        self.ended = True
        self._say(f"vehicle {self.cfg.sysid} powers off (HEARTBEAT MAV_STATE_POWEROFF): flight over", always=True)
        self._request_stop(0)

    def _first_contact(self) -> None:
        """Ask for ATTITUDE at the guidance rate (real time; udpin can only answer once the
        vehicle has spoken)."""
        if not self.cfg.lockstep:      # lockstep: the world sends both, stamped t_k, itself
            # GLOBAL_POSITION_INT already streams at the guidance rate by default (asking again
            # would re-phase this vehicle's stream against the others'); ATTITUDE is 10 Hz
            self.vehicle.request_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, 1.0 / self.gdt)
        self.vehicle.send_heartbeat()

    def _on_position(self, gpi, t_rx: float) -> None:
        t = gpi.time_boot_ms * 1e-3
        verdict = self.clock.judge(t, self.t_last, started=self.steps > 0)
        if verdict.jump is not None:
            self._reject_time("jump", verdict.jump)
        for why in verdict.resync:
            self._resync(gpi, t, why)
        if verdict.action == IGNORE:                 # a clock jump not confirmed yet
            return
        if verdict.action == EARLY:                  # faster than the guidance rate, or a repeat
            if self.cfg.lockstep and self._last_sp is not None and gpi.time_boot_ms == self._last_sp[0]:
                self.hw.resend_last()                        # the world repeats t_k: answer again
            return
        self._rx_step = t_rx
        self.step(gpi, t_rx)

    def _resync(self, gpi, t: float, why: str) -> None:
        """Restart the guidance bumplessly from the vehicle's current speed and turn rate, drop
        the peer estimates and held peer packets of the old clock, and go on from ``t``."""
        v = math.hypot(gpi.vx, gpi.vy) / 100.0
        att = self.att
        omega = float(att.yawspeed) if att is not None and abs(att.time_boot_ms - gpi.time_boot_ms) < 200 else 0.0
        self.runner.reset(v, omega)
        self.peers.clear()
        if self.imp is not None:
            self.imp.flush()
        self.t_last = None
        self._last_sp = None
        self.resyncs.append({"t": t, "why": why, "v": v, "omega": omega, "step": self.steps})
        self._say(f"resynchronised: {why}; guidance restarted from v = {v:.2f} m/s, "
                  f"omega = {omega:.4f} rad/s", always=True)

    def _reject_time(self, why: str, text: str) -> None:
        self.time_rejected[why] = self.time_rejected.get(why, 0) + 1
        n = self.time_rejected[why]
        if n & (n - 1) == 0:                  # 1st, 2nd, 4th, 8th, ...: say it, do not flood
            self._say(f"vehicle stamp rejected ({why}, {n} so far): {text}")

    def _heading(self, gpi) -> float:
        att = self.att
        if att is not None and (self.cfg.lockstep and att.time_boot_ms == gpi.time_boot_ms
                                or not self.cfg.lockstep and abs(att.time_boot_ms - gpi.time_boot_ms) < 200):
            return float(att.yaw)
        if gpi.hdg != 65535:
            h = math.radians(gpi.hdg / 100.0)
            return h - 2 * math.pi if h > math.pi else h
        return math.atan2(gpi.vy, gpi.vx)

    def _on_radio(self) -> None:
        try:
            if self.hw.o.time_source == "vehicle":      # fleet time of the last step
                now = self._t_peer
            else:
                now = self.t_last if self.t_last is not None else 0.0
            if now is None:                            # vehicle clock not known yet: cannot judge
                self.radio.drain(_ignore)
                return
            self._peer_now = now + self.gdt
            self.radio.drain(self._feed_peer)
        except Exception as e:  # noqa: BLE001
            self._fail(e)

    def _feed_peer(self, data, budget) -> None:
        """One peer datagram, judged at the peer-link time ``_peer_now`` (bound once: no closure
        made per step)."""
        self.peers.feed_bytes(data, self._peer_now, defer=True, budget=budget)
