"""Emulated ADS-B Out / In (docs/sitl.md, "ADS-B"): traffic that does not depend on the agents.

Every aircraft's transponder broadcasts its true GPS state (position, horizontal velocity and
course, climb rate, geometric altitude) with its ICAO address and callsign at ``rate`` Hz; every
aircraft's ADS-B In receiver hears the OTHER aircraft (each report lost with probability
``loss``, independently per receiver) and its autopilot forwards what it hears to its agent as
MAVLink ``ADSB_VEHICLE`` on the vehicle link, as ArduPilot's AP_ADSB and PX4's ADS-B driver do.
The transponder keeps transmitting whatever happens to the agent (failsafe included).

ICAO address of system id ``s``: ``ICAO_BASE + s`` (:func:`icao_of`; the agent's
:class:`agent.peers.PeerTable` inverts it). Callsign ``"UAV<s>"``.

Schedule: reports go out on physics steps ``k`` with ``k % every == 0`` (``every`` = the
number of ``dt`` steps in ``1 / rate``, at least 1: at most one report per step), in the datagram of that step's telemetry, before a
lockstep fix (so in lockstep the schedule, and with ``seed`` the losses, are deterministic).

Units (MAVLink common.xml ADSB_VEHICLE): lat / lon degE7, altitude mm (geometric, AMSL), heading
cdeg (course over ground, 0..35999), hor_velocity cm/s, ver_velocity cm/s positive up, tslc s.
"""
from __future__ import annotations

import math

import numpy as np

from agent.link.dialect import mavlink
from agent.peers import ADSB_ICAO_BASE as ICAO_BASE   # ICAO address = ICAO_BASE + system id (both ends)
FLAGS = (mavlink.ADSB_FLAGS_VALID_COORDS | mavlink.ADSB_FLAGS_VALID_ALTITUDE
         | mavlink.ADSB_FLAGS_VALID_HEADING | mavlink.ADSB_FLAGS_VALID_VELOCITY
         | mavlink.ADSB_FLAGS_VALID_CALLSIGN | mavlink.ADSB_FLAGS_VERTICAL_VELOCITY_VALID
         | mavlink.ADSB_FLAGS_SIMULATED)


def icao_of(sysid: int) -> int:
    """The emulated transponder's 24-bit ICAO address of system id ``sysid``."""
    return ICAO_BASE + int(sysid)


def callsign_of(sysid: int) -> bytes:
    return f"UAV{int(sysid)}".encode()[:8]


class AdsbTraffic:
    """ADS-B Out of every aircraft and the ADS-B In forwarding of every autopilot."""

    def __init__(self, n: int, rate: float, dt: float, loss: float = 0.0, seed: int = 0):
        if not (math.isfinite(rate) and rate >= 0):
            raise ValueError(f"adsb rate {rate!r} must be >= 0 Hz")
        if not (0.0 <= loss <= 1.0):
            raise ValueError(f"adsb loss {loss!r} must be in [0, 1]")
        self.n, self.rate, self.loss = int(n), float(rate), float(loss)
        self.every = max(1, int(round(1.0 / (rate * dt)))) if rate > 0 else 0
        self.rng = np.random.default_rng([int(seed), 0xAD5B])
        self.counts = {"reports": 0, "forwarded": 0, "lost": 0}

    def due(self, step: int) -> bool:
        return self.every > 0 and step % self.every == 0

    def messages(self, vehicles, sts) -> list[list]:
        """Per receiving vehicle ``i``, the ADSB_VEHICLE messages its autopilot forwards now (the
        other aircraft's reports, encoded with vehicle ``i``'s MAVLink ids). ``sts``: the true
        :class:`simplant.vehicle_telemetry.VehicleState` of every aircraft."""
        self.counts["reports"] += self.n
        fields = [_fields(j + 1, st) for j, st in enumerate(sts)]
        heard = self.rng.random((self.n, self.n)) >= self.loss if self.loss > 0 else None
        out = []
        for i, veh in enumerate(vehicles):
            msgs = []
            for j, f in enumerate(fields):
                if j == i:
                    continue
                if heard is not None and not heard[i, j]:
                    self.counts["lost"] += 1
                    continue
                msgs.append(veh.mav.adsb_vehicle_encode(*f))
                self.counts["forwarded"] += 1
            out.append(msgs)
        return out

    def summary(self) -> dict:
        return {"rate": self.rate, "loss": self.loss, "icao_base": ICAO_BASE, **self.counts}


INTRUDER_ICAO_BASE = 0xE00000   #: ICAO address of the scenario's intruder k: INTRUDER_ICAO_BASE + k


class IntruderTraffic:
    """The ADS-B Out of the scenario's intruders (``[[intruders]]``, agent/scenario_specs.py
    ``Intruder``: straight and level, outside the fleet), heard by every aircraft's ADS-B In and
    forwarded to its agent, each at its own rate on the physics steps (``every`` as
    :class:`AdsbTraffic`). The same lines and turns as the in-process simulator's
    (tools/sim/engine.py ``traffic_rows``), from the scenario's reference."""

    def __init__(self, scn, home, dt: float):
        from agent.traffic import intruder_rows
        self.home, self.dt = home, float(dt)
        self.rows = intruder_rows(scn, dt)              # its ADS-B period in physics steps (dt)
        self.counts = {"reports": 0, "forwarded": 0}

    def positions(self, t) -> np.ndarray:
        """``(n, K, 3)`` NED true positions at times ``t (n,)`` (agent/traffic.py)."""
        from agent.traffic import intruder_positions
        return intruder_positions(self.rows, t)

    def messages(self, vehicles, step: int) -> list[list]:
        """Per vehicle, the ADSB_VEHICLE messages of the intruders due at physics ``step``."""
        from agent.geo import ned_to_mavlink
        due = [k for k in range(self.rows.shape[0]) if step % int(self.rows[k, 7]) == 0]
        if not due:
            return [[] for _ in vehicles]
        from agent.traffic import intruder_states
        x = intruder_states(self.rows, step * self.dt)[0, due]
        la, lo, am, _ = ned_to_mavlink(x[:, 0:3], self.home)
        fields = []
        for q, k in enumerate(due):
            vn, ve, vd = x[q, 3:6]
            hdg = int(round(math.degrees(math.atan2(ve, vn)) * 100.0)) % 36000
            hv = int(max(0, min(65535, round(math.hypot(vn, ve) * 100.0))))
            fields.append((INTRUDER_ICAO_BASE + k, int(la[q]), int(lo[q]), mavlink.ADSB_ALTITUDE_TYPE_GEOMETRIC,
                           int(am[q]), hdg, hv, int(round(-vd * 100.0)), f"INT{k}".encode(),
                           mavlink.ADSB_EMITTER_TYPE_LIGHT, 0, FLAGS, 0))
        self.counts["reports"] += len(due)
        self.counts["forwarded"] += len(due) * len(vehicles)
        return [[veh.mav.adsb_vehicle_encode(*f) for f in fields] for veh in vehicles]


def _fields(sysid: int, st) -> tuple:
    vn, ve = st.vel_ne
    course = math.atan2(ve, vn)
    hdg = int(round(math.degrees(course) * 100.0)) % 36000
    hv = int(max(0, min(65535, round(math.hypot(vn, ve) * 100.0))))
    vv = int(max(-32768, min(32767, round(st.climb * 100.0))))
    return (icao_of(sysid), int(st.lat_e7), int(st.lon_e7), mavlink.ADSB_ALTITUDE_TYPE_GEOMETRIC,
            int(st.alt_mm), hdg, hv, vv, callsign_of(sysid), mavlink.ADSB_EMITTER_TYPE_UAV, 0, FLAGS, 0)
