"""ArduPlane GUIDED adapter (docs/hardware.md, "ArduPlane").

ArduPlane does not fly a velocity from SET_POSITION_TARGET_* (GCS_Mavlink.cpp: LOCAL_NED is
taken only in MAV_FRAME_LOCAL_OFFSET_NED and only for z; GLOBAL_INT for the position/altitude
of the guided waypoint). So, in GUIDED:

- turn: SET_ATTITUDE_TARGET (#82) with the bank of the coordinated turn
  ``phi = atan(v omega / g)``, clamped to the roll limit. ArduPlane reads the roll from the
  quaternion's Euler roll when BODY_ROLL_RATE_IGNORE is clear (its handler uses the three
  rate-ignore bits to pick which Euler angles of ``q`` it forces; the rates themselves are not
  flown), and forces pitch only when BODY_PITCH_RATE_IGNORE is clear or ATTITUDE_IGNORE is
  clear. type_mask = BODY_PITCH_RATE_IGNORE | BODY_YAW_RATE_IGNORE | THROTTLE_IGNORE |
  ATTITUDE_IGNORE = 198: roll forced, pitch and throttle left to TECS. The forced roll holds
  for GUID_TIMEOUT (3 s) after the last message (mode_guided.cpp).
- speed: MAV_CMD_GUIDED_CHANGE_SPEED (43000) as COMMAND_INT, param1 = SPEED_TYPE_AIRSPEED,
  param2 within [AIRSPEED_MIN, AIRSPEED_MAX] (else DENIED), param3 = acceleration (0 = max).
- altitude: MAV_CMD_GUIDED_CHANGE_ALTITUDE (43001) as COMMAND_INT, frame
  MAV_FRAME_GLOBAL_RELATIVE_ALT (accepted by every version that has the command), z = metres
  above home (0 and -1 are refused by ArduPlane), param3 = climb rate (0 = max).

Speed: ArduPlane puts no rate limit of its own on GUIDED_CHANGE_SPEED
(GCS_MAVLINK_Plane::handle_command_int_guided_slew_commands -> ModeGuided::handle_change_airspeed
checks the mode, the speed type and AIRSPEED_MIN..MAX, and returns ACCEPTED without effect when
the speed equals the current guided target), so by default the speed goes whenever it changed
by ``speed_quantum`` = 0.01 m/s, at the guidance rate (``speed_interval`` = 0), as the guidance
asks for it (the former 0.1 m/s / >= 0.1 s hold ended the 40 s turning test flight at 9.1 m,
above r_d; docs/hardware.md). Lower the link load with ``speed_quantum`` / ``speed_interval``
(docs/hardware.md, "Link budget").
Altitude: re-sent when it moved >= ``alt_quantum`` and ``alt_interval`` s passed. Both are
refreshed every ``refresh`` s (a lost command heals) and sent before the SET_ATTITUDE_TARGET,
which carries the step's time_boot_ms (the lockstep barrier).
"""
from __future__ import annotations

import math

from .base import G, Adapter, Command, Limits, RateLimit, State, mavlink

ROLL_ONLY_MASK = (mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                  | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
                  | mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
                  | mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE)     # = 198


def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> list:
    """(w, x, y, z) of the aerospace ZYX rotation (MAVLink's q convention)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


def quaternion_roll(q) -> float:
    w, x, y, z = q
    return math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))


def bank_for_turn(v: float, omega: float, roll_max: float) -> float:
    """Coordinated turn: psi' = g tan(phi) / v  ->  phi = atan(v omega / g), clamped."""
    phi = math.atan(max(v, 0.0) * omega / G)
    return min(max(phi, -roll_max), roll_max)


class ArduPlaneAdapter(Adapter):
    kind = "ardupilot"

    def __init__(self, target_system: int, target_component: int = mavlink.MAV_COMP_ID_AUTOPILOT1,
                 limits: Limits | None = None, speed_quantum: float = 0.01, speed_interval: float = 0.0,
                 alt_quantum: float = 0.5, alt_interval: float = 0.5, refresh: float = 2.0,
                 accel: float = 0.0, climb_rate: float = 0.0):
        super().__init__(target_system, target_component, limits)
        self.speed_rl = RateLimit(speed_quantum, speed_interval, refresh)
        self.alt_rl = RateLimit(alt_quantum, alt_interval, refresh)
        self.accel, self.climb_rate = float(accel), float(climb_rate)

    def change_speed(self, v: float):
        return mavlink.MAVLink_command_int_message(
            self.ts, self.tc, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0,
            float(mavlink.SPEED_TYPE_AIRSPEED), float(v), self.accel, 0.0, 0, 0, 0.0)

    def change_altitude(self, alt_rel: float):
        return mavlink.MAVLink_command_int_message(
            self.ts, self.tc, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_CMD_GUIDED_CHANGE_ALTITUDE,
            0, 0, 0.0, 0.0, self.climb_rate, 0.0, 0, 0, float(alt_rel))

    def attitude_target(self, time_boot_ms: int, phi: float, yaw: float):
        return mavlink.MAVLink_set_attitude_target_message(
            int(time_boot_ms) & 0xFFFFFFFF, self.ts, self.tc, ROLL_ONLY_MASK,
            euler_to_quaternion(phi, 0.0, yaw), 0.0, 0.0, 0.0, 0.0)

    def messages(self, cmd: Command, st: State) -> list:
        t = cmd.time_boot_ms * 1e-3
        out = []
        v = round(self.clamp_speed(cmd.v), 2)
        if self.speed_rl.due(v, t):
            out.append(self.change_speed(v))
            self.speed_rl.mark(v, t)
        alt = round(max(float(cmd.alt), self.lim.alt_min), 1)
        if alt in (0.0, -1.0):           # ArduPlane refuses these two values
            alt = self.lim.alt_min
        if self.alt_rl.due(alt, t):
            out.append(self.change_altitude(alt))
            self.alt_rl.mark(alt, t)
        self.counts["commands"] += len(out)
        phi = bank_for_turn(st.speed, cmd.omega, self.lim.roll_max)
        out.append(self.attitude_target(cmd.time_boot_ms, phi, st.psi))
        self.counts["setpoints"] += 1
        return out
