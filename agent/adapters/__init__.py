"""Autopilot adapters: guidance output + vehicle state -> the MAVLink messages that autopilot
obeys (docs/hardware.md has each mapping and its sources).

Pure: an adapter keeps only its own rate-limiting memory, builds pymavlink message objects
and never touches a socket. The caller sends each message through its own
``mavutil`` connection (``VehicleLink.send``), so the header, the sequence number and
MAVLink 2 signing are applied there, on the one path every outgoing packet takes.

- ``generic``: SET_POSITION_TARGET_LOCAL_NED velocity + yaw-rate (our simplant, docs/sitl.md).
- ``ardupilot``: ArduPlane GUIDED: SET_ATTITUDE_TARGET (roll only; pitch and throttle left
  to TECS) + MAV_CMD_GUIDED_CHANGE_SPEED / _ALTITUDE (COMMAND_INT), rate-limited.
- ``px4``: PX4 fixed-wing OFFBOARD: SET_POSITION_TARGET_LOCAL_NED with position, velocity
  and acceleration (a path: point ahead on the commanded arc, its tangent, its curvature),
  plus the airspeed through FW_AIRSPD_TRIM (PARAM_SET), rate-limited.

Choose with :func:`make_adapter` from the vehicle's HEARTBEAT ``autopilot`` field
(:func:`autopilot_kind`) or force one (``uav-agent --autopilot ardupilot|px4|generic``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from agent.link.dialect import mavlink
G = 9.80665
KINDS = ("generic", "ardupilot", "px4")


@dataclass(frozen=True)
class Command:
    """One guidance output: speed (m/s), turn rate (rad/s, + = clockwise seen from above,
    NED), altitude (m above home), and the vehicle time it answers (ms, echoed)."""
    time_boot_ms: int
    v: float
    omega: float
    alt: float


@dataclass(frozen=True)
class State:
    """What the agent knows of its vehicle at this step (from its own telemetry)."""
    pos: tuple            # NED m about the scenario home
    psi: float            # course / heading, rad
    speed: float          # ground speed, m/s (GLOBAL_POSITION_INT vx, vy)
    alt_amsl: float       # m (GLOBAL_POSITION_INT alt)
    local_ned: tuple | None = None   # LOCAL_POSITION_NED (x, y, z) of the autopilot, if streamed


@dataclass
class Limits:
    """The vehicle's own envelope (set these to the autopilot's parameters)."""
    v_min: float = 25.0          # ArduPlane AIRSPEED_MIN / PX4 FW_AIRSPD_MIN
    v_max: float = 60.0          # ArduPlane AIRSPEED_MAX / PX4 FW_AIRSPD_MAX
    roll_max: float = math.radians(45.0)   # ArduPlane ROLL_LIMIT_DEG / PX4 FW_R_LIM
    alt_min: float = 10.0        # never ask for less than this (m above home)
    home_alt: float = 0.0        # AMSL of home (m)


@dataclass
class RateLimit:
    """Send a value again only when it moved by ``quantum`` and ``min_interval`` s passed,
    or when ``refresh`` s passed (the value is re-sent so a lost packet heals)."""
    quantum: float
    min_interval: float
    refresh: float
    last_value: float | None = None
    last_t: float = -math.inf

    def due(self, value: float, t: float) -> bool:
        if self.last_value is None:
            return True
        if t - self.last_t >= self.refresh:
            return True
        return t - self.last_t >= self.min_interval and abs(value - self.last_value) >= self.quantum - 1e-9

    def mark(self, value: float, t: float) -> None:
        self.last_value, self.last_t = value, t


class Adapter:
    """Base class: ``messages(cmd, state)`` -> list of pymavlink messages, last one the
    time-stamped setpoint (lockstep barrier: the world steps on it)."""
    kind = "base"

    def __init__(self, target_system: int, target_component: int = mavlink.MAV_COMP_ID_AUTOPILOT1,
                 limits: Limits | None = None):
        self.ts, self.tc = int(target_system), int(target_component)
        self.lim = limits or Limits()
        self.counts = {"setpoints": 0, "commands": 0}

    def messages(self, cmd: Command, st: State) -> list:  # pragma: no cover - abstract
        raise NotImplementedError

    def clamp_speed(self, v: float) -> float:
        return min(max(float(v), self.lim.v_min), self.lim.v_max)


def autopilot_kind(autopilot: int) -> str:
    """HEARTBEAT.autopilot -> adapter kind (MAV_AUTOPILOT enum, common.xml)."""
    if autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return "ardupilot"
    if autopilot == mavlink.MAV_AUTOPILOT_PX4:
        return "px4"
    return "generic"


def make_adapter(kind: str, target_system: int, limits: Limits | None = None, **kw) -> Adapter:
    if kind == "generic":
        from .generic import GenericAdapter
        return GenericAdapter(target_system, limits=limits, **kw)
    if kind == "ardupilot":
        from .ardupilot import ArduPlaneAdapter
        return ArduPlaneAdapter(target_system, limits=limits, **kw)
    if kind == "px4":
        from .px4 import PX4Adapter
        return PX4Adapter(target_system, limits=limits, **kw)
    raise ValueError(f"autopilot {kind!r}: expected one of {', '.join(KINDS)}")


def limits_from_scenario(scn, home_alt: float = 0.0) -> Limits:
    """Limits from the scenario's airframe spec (the vehicle we fly in SITL)."""
    af = getattr(scn, "airframe", None)
    get = (af.get if isinstance(af, dict) else lambda k, d=None: getattr(af, k, d)) if af is not None \
        else (lambda k, d=None: d)
    params = get("params", None) or {}
    phi = params.get("phi_max") if isinstance(params, dict) else None
    return Limits(v_min=float(get("v_min", 25.0) or 25.0), v_max=float(get("v_max", 60.0) or 60.0),
                  roll_max=float(phi) if phi else math.radians(45.0), home_alt=float(home_alt))


__all__ = ["Adapter", "Command", "State", "Limits", "RateLimit", "make_adapter", "autopilot_kind",
           "limits_from_scenario", "KINDS", "G", "mavlink"]
