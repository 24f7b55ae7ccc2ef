"""PX4 fixed-wing OFFBOARD adapter (docs/hardware.md, "PX4").

PX4's fixed-wing position controller in OFFBOARD turns each trajectory setpoint into a path
(FixedwingPositionControl / FixedWingModeManager): position -> the path point, velocity (all
three components finite) -> the path tangent, acceleration (all three finite) -> the signed
path curvature ``|v|^2 / |a_n|`` from the part of the acceleration normal to the velocity.
Velocity and acceleration are ignored unless all three of their components are finite, so
vz and az are sent (0). The *magnitude* of the velocity does not set the airspeed: the
controller clears ``cruising_speed`` on every offboard setpoint and flies FW_AIRSPD_TRIM.

Mapping per step, SET_POSITION_TARGET_LOCAL_NED (#84), MAV_FRAME_LOCAL_NED, type_mask 3072
(yaw, yaw_rate ignored; position, velocity, acceleration used; none of PX4's setpoint-type
bits 4096..16384 set):

- point: ``lookahead`` s ahead on the commanded arc (radius v/omega from the present position
  and course), expressed in PX4's local frame as an offset from its LOCAL_POSITION_NED (so
  the EKF origin need not be our home);
- velocity: the arc's tangent there, magnitude the present ground speed;
- acceleration: ``v omega`` normal to it, toward the turn centre (curvature omega / v);
- z: PX4 local z of the commanded altitude.

Speed: PARAM_SET FW_AIRSPD_TRIM (REAL32), clamped to [FW_AIRSPD_MIN, FW_AIRSPD_MAX] and
rate-limited (``speed_mode = "param"``, the default), or not sent at all (``"none"``: the
vehicle flies its trim airspeed). Setpoints must stream at > 2 Hz for 1 s before PX4 accepts
OFFBOARD and keep streaming while in it (COM_OF_LOSS_T).
"""
from __future__ import annotations

import math

from .base import Adapter, Command, Limits, RateLimit, State, mavlink

PATH_MASK = mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE


def arc_point(n: float, e: float, psi: float, v: float, omega: float, T: float):
    """Point, course and normal acceleration ``T`` s ahead on the arc (v, omega) from (n, e, psi)."""
    s = v * T
    if abs(omega) * T < 1e-6:
        dn, de = s * math.cos(psi), s * math.sin(psi)
    else:
        R = v / omega
        dn = R * (math.sin(psi + omega * T) - math.sin(psi))
        de = R * (math.cos(psi) - math.cos(psi + omega * T))
    chi = psi + omega * T
    return n + dn, e + de, chi


class PX4Adapter(Adapter):
    kind = "px4"

    def __init__(self, target_system: int, target_component: int = mavlink.MAV_COMP_ID_AUTOPILOT1,
                 limits: Limits | None = None, lookahead: float = 1.0, speed_mode: str = "param",
                 speed_quantum: float = 0.1, speed_interval: float = 0.2, refresh: float = 5.0):
        super().__init__(target_system, target_component, limits)
        if speed_mode not in ("param", "none"):
            raise ValueError(f"px4 speed_mode {speed_mode!r}: expected 'param' or 'none'")
        self.T = float(lookahead)
        self.speed_mode = speed_mode
        self.speed_rl = RateLimit(speed_quantum, speed_interval, refresh)

    def trim_airspeed(self, v: float):
        return mavlink.MAVLink_param_set_message(self.ts, self.tc, b"FW_AIRSPD_TRIM", float(v),
                                                 mavlink.MAV_PARAM_TYPE_REAL32)

    def path_setpoint(self, cmd: Command, st: State):
        n, e, _ = (float(x) for x in st.pos)
        v = max(float(st.speed), 1.0)
        pn, pe, chi = arc_point(n, e, st.psi, v, cmd.omega, self.T)
        alt_amsl_cmd = self.lim.home_alt + max(float(cmd.alt), self.lim.alt_min)
        if st.local_ned is not None:        # PX4's local frame: offsets from its own position
            x0, y0, z0 = st.local_ned
            px, py = x0 + (pn - n), y0 + (pe - e)
            pz = z0 - (alt_amsl_cmd - st.alt_amsl)
        else:                               # its origin assumed at our home
            px, py, pz = pn, pe, -(alt_amsl_cmd - self.lim.home_alt)
        vx, vy = v * math.cos(chi), v * math.sin(chi)
        a = v * cmd.omega                   # + = right turn: acceleration toward +90 deg of course
        ax, ay = -a * math.sin(chi), a * math.cos(chi)
        return mavlink.MAVLink_set_position_target_local_ned_message(
            int(cmd.time_boot_ms) & 0xFFFFFFFF, self.ts, self.tc, mavlink.MAV_FRAME_LOCAL_NED, PATH_MASK,
            px, py, pz, vx, vy, 0.0, ax, ay, 0.0, 0.0, 0.0)

    def messages(self, cmd: Command, st: State) -> list:
        out = []
        t = cmd.time_boot_ms * 1e-3
        if self.speed_mode == "param":
            v = round(self.clamp_speed(cmd.v), 2)
            if self.speed_rl.due(v, t):
                out.append(self.trim_airspeed(v))
                self.speed_rl.mark(v, t)
                self.counts["commands"] += 1
        out.append(self.path_setpoint(cmd, st))
        self.counts["setpoints"] += 1
        return out
