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

from agent.link.dialect import mavlink

from .base import G, Adapter, Command, Limits, RateLimit, State  # noqa: F401 (the package's names)

KINDS = ("generic", "ardupilot", "px4")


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
