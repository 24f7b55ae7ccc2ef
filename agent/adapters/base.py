"""The shared pieces of the autopilot adapters (agent/adapters/__init__.py): the command, the
vehicle state, the envelope, the rate limit and the base class."""
from __future__ import annotations

import math
from dataclasses import dataclass

from agent.link.dialect import mavlink

G = 9.80665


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
