"""PX4 fixed-wing personality (docs/hardware.md; PX4 docs "Offboard Mode", mavlink_receiver.cpp,
FixedwingPositionControl.cpp / FixedWingModeManager.cpp, commander).

- HEARTBEAT: MAV_AUTOPILOT_PX4, MAV_TYPE_FIXED_WING, custom_mode = main_mode << 16 |
  sub_mode << 24 (px4_custom_mode.h): OFFBOARD = main 6, Hold = AUTO(4)/LOITER(3),
  Return = AUTO(4)/RTL(5). base_mode CUSTOM_MODE_ENABLED | AUTO | GUIDED | STABILIZE in
  those modes (+ SAFETY_ARMED).
- SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED; the emulator's local origin is home):
  position valid iff x, y, z all unmasked and finite; velocity iff vx, vy, vz; acceleration
  iff afx, afy, afz. Every accepted one feeds the offboard "proof of life" (in any mode); it
  is flown only in OFFBOARD: position + velocity (+ acceleration) = path through the point,
  tangent the velocity, signed curvature from the normal acceleration (straight if none);
  position only = fly to the point, then orbit NAV_LOITER_RAD; velocity only (vx, vy
  finite) = hold the bearing atan2(vy, vx), altitude z when given (control_auto_velocity,
  FixedwingPositionControl.cpp; FixedWingModeManager.cpp enters its offboard branch only with
  the position flag, see docs/hardware.md). The velocity magnitude never sets the speed: the airspeed is FW_AIRSPD_TRIM
  (clamped to FW_AIRSPD_MIN..MAX), which PARAM_SET may change in flight; DO_CHANGE_SPEED is
  acknowledged but is cleared by the next offboard setpoint (no effect in OFFBOARD).
  Setpoint-type bits 4096..16384 (takeoff, land, loiter, idle) are not emulated (rejected).
- SET_MODE: a DO_SET_MODE from outside (mavlink_receiver.cpp handle_message_set_mode),
  answered by COMMAND_ACK command 176.
- OFFBOARD entry (DO_SET_MODE main 6 / SET_MODE): only while armed and setpoints have streamed
  for >= 1 s with no gap longer than COM_OF_LOSS_T, else TEMPORARILY_REJECTED.
- Offboard loss: no setpoint for COM_OF_LOSS_T s in OFFBOARD -> the COM_OBL_RC_ACT action
  (emulated: 3 Return, 5 Hold; default here 5), reported at once (STATUSTEXT, HEARTBEAT).
  PX4 stays in that mode when setpoints resume (re-entering OFFBOARD is the operator's call).
"""
from __future__ import annotations

import math

import numpy as np

from ..mavlink_vehicle import mavlink
from .base import PersonalityBase, course_rate, orbit_course

MAIN_AUTO, MAIN_OFFBOARD = 4, 6
SUB_LOITER, SUB_RTL = 3, 5


def px4_mode(main: int, sub: int = 0) -> int:
    return (int(main) << 16) | (int(sub) << 24)


OFFBOARD = px4_mode(MAIN_OFFBOARD)
HOLD = px4_mode(MAIN_AUTO, SUB_LOITER)
RETURN = px4_mode(MAIN_AUTO, SUB_RTL)
MODE_NAMES = {OFFBOARD: "OFFBOARD", HOLD: "HOLD", RETURN: "RETURN"}
LPN = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED


class PX4Vehicle(PersonalityBase):
    PARAMS = {"FW_AIRSPD_TRIM": 42.0, "FW_AIRSPD_MIN": 25.0, "FW_AIRSPD_MAX": 60.0, "FW_R_LIM": 45.0,
              "COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 5.0, "NAV_LOITER_RAD": 80.0, "RTL_RETURN_ALT": 100.0}

    def __init__(self, cfg, v0, alt0, psi0, pos0=(0.0, 0.0), limits=None):
        super().__init__(cfg, v0, alt0, psi0, pos0, limits)
        lim = limits or {}
        self.params.update({"FW_AIRSPD_TRIM": float(v0), "FW_AIRSPD_MIN": float(lim.get("v_min", 25.0)),
                            "FW_AIRSPD_MAX": float(lim.get("v_max", 60.0)),
                            "FW_R_LIM": math.degrees(float(lim.get("roll_max", math.radians(45.0)))),
                            "COM_OF_LOSS_T": float(self.own_timeout), "RTL_RETURN_ALT": float(alt0)})
        gpi = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
        self.interval_us[LPN] = self.interval_us.get(gpi, 20000)   # PX4 streams LOCAL_POSITION_NED
        self.default_interval_us[LPN] = self.interval_us[LPN]
        self.next_due_us[LPN] = 0
        self.mode = OFFBOARD               # the scenario starts under offboard control
        self.path = None                   # (P (2,), tangent course, curvature 1/m) | ("point", P)
        self.hold_center = self.pos0
        self.target_alt = float(alt0)
        self.last_sp_us = 0                # t = 0 counts as the stream's start (world start)
        self.stream_start_us = 0

    # ------------------------------------------------------------------ identity
    def heartbeat(self):
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.mode in (OFFBOARD, HOLD, RETURN):
            base |= (mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
                     | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED)
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        status = mavlink.MAV_STATE_CRITICAL if self.failsafe else mavlink.MAV_STATE_ACTIVE
        status = mavlink.MAV_STATE_POWEROFF if self.powering_off else status
        return self.mav.heartbeat_encode(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_PX4,
                                         base, self.mode, status)

    @property
    def custom_mode(self) -> int:
        return self.mode

    def message(self, msg_id: int):
        if msg_id == LPN and self.state is not None:
            s = self.state
            vn, ve = s.vel_ne
            return self.mav.local_position_ned_encode((self.t_us // 1000) & 0xFFFFFFFF, float(s.pos[0]),
                                                      float(s.pos[1]), float(s.pos[2]), vn, ve, -s.climb)
        return super().message(msg_id)

    def _stream_ok(self) -> bool:
        loss = self.params["COM_OF_LOSS_T"] * 1e6
        return (self.t_us - self.last_sp_us <= loss) and (self.t_us - self.stream_start_us >= 1e6 - 1)

    def _try_mode(self, mode: int):
        """(result, replies) of a mode request."""
        R = mavlink
        if mode not in MODE_NAMES:
            return R.MAV_RESULT_DENIED, []
        if mode == OFFBOARD and not (self.armed and self._stream_ok()):
            return R.MAV_RESULT_TEMPORARILY_REJECTED, self._once(
                f"offb{self.t_us // 1000000}", R.MAV_SEVERITY_CRITICAL, "Switching to Offboard is currently not available")
        s = self.state
        if mode == HOLD and s is not None:
            self.hold_center = (float(s.pos[0]), float(s.pos[1]))
            self.target_alt = s.rel_alt_mm / 1000.0
        if mode == RETURN:
            self.target_alt = self.params["RTL_RETURN_ALT"]
        self.mode = mode
        self.failsafe = False if mode == OFFBOARD else self.failsafe
        return R.MAV_RESULT_ACCEPTED, [self.heartbeat()]

    # ------------------------------------------------------------------ incoming
    def handle(self, msg, t_us: int | None = None) -> list:
        if msg.get_type() == "SET_MODE":
            if t_us is not None:
                self.t_us = int(t_us)
            self.counts["rx"] += 1
            if msg.target_system != self.sysid:
                self.reject()
                return []
            # mavlink_receiver.cpp handle_message_set_mode: a VEHICLE_CMD_DO_SET_MODE from outside,
            # which commander acknowledges (COMMAND_ACK, command 176)
            if int(msg.base_mode) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                res, out = self._try_mode(int(msg.custom_mode))
            else:
                res, out = mavlink.MAV_RESULT_DENIED, []
            if res != mavlink.MAV_RESULT_ACCEPTED:
                self.reject()
            ack = self.mav.command_ack_encode(mavlink.MAV_CMD_DO_SET_MODE, res, 0, 0, msg.get_srcSystem(),
                                              msg.get_srcComponent())
            return [ack] + out
        return super().handle(msg, t_us)

    def _command(self, msg) -> list:
        R = mavlink
        if not self._for_me(msg):
            return super()._command(msg)
        cmd, result, extra = msg.command, None, []
        if cmd == R.MAV_CMD_DO_SET_MODE:
            if int(msg.param1) & R.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                result, extra = self._try_mode(px4_mode(int(msg.param2), int(msg.param3)))
            else:
                result = R.MAV_RESULT_DENIED
        elif cmd == R.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            result, extra = self._try_mode(RETURN)
        elif cmd == R.MAV_CMD_NAV_LOITER_UNLIM:
            result, extra = self._try_mode(HOLD)
        elif cmd == R.MAV_CMD_DO_CHANGE_SPEED:
            result = R.MAV_RESULT_ACCEPTED          # acked; cleared by the next offboard setpoint
        if result is None:
            return super()._command(msg)
        self.counts["commands"] += 1
        return self._ack(msg, result, extra)

    def _setpoint(self, msg) -> list:
        if not self._for_me(msg):
            self.reject()
            return []
        if msg.get_type() != "SET_POSITION_TARGET_LOCAL_NED" or msg.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED:
            self.reject()
            return self._once(f"frame{msg.get_type()}{msg.coordinate_frame}", mavlink.MAV_SEVERITY_CRITICAL,
                              "SET_POSITION_TARGET: coordinate frame unsupported")
        mask = int(msg.type_mask)
        if mask & 0x7000:
            self.reject()
            return self._once("sptype", mavlink.MAV_SEVERITY_WARNING, "setpoint type bits not emulated")

        def vec(names, bits):
            if any(mask & b for b in bits):
                return None
            v = [float(getattr(msg, f)) for f in names]
            return v if all(math.isfinite(x) for x in v) else None
        p = vec(("x", "y", "z"), (1, 2, 4))
        v = vec(("vx", "vy"), (8, 16))            # FixedWingModeManager: velocity[0], [1] finite
        a = vec(("afx", "afy", "afz"), (64, 128, 256))
        z = vec(("z",), (4,))
        if p is None and v is None and a is None:
            self.reject()
            return []
        # proof of life (any mode)
        loss = self.params["COM_OF_LOSS_T"] * 1e6
        if self.t_us - self.last_sp_us > loss:
            self.stream_start_us = self.t_us
        self.last_sp_us = self.t_us
        self.last_setpoint_us = self.t_us
        self.counts["setpoints"] += 1
        out = []
        if self.mode != OFFBOARD:
            self.counts["ignored"] += 1
            return out
        if p is None:
            if v is not None and math.hypot(v[0], v[1]) > 0.1:
                # control_auto_velocity (FixedwingPositionControl.cpp): hold the bearing
                # atan2(vy, vx) at the cruise airspeed, the altitude of z when given
                self.path = ("course", math.atan2(v[1], v[0]))
                if z is not None:
                    self.target_alt = -z[0]
            return out
        self.target_alt = -p[2]
        if v is not None and math.hypot(v[0], v[1]) > 0.1:
            chi = math.atan2(v[1], v[0])
            kappa = 0.0
            if a is not None:
                vv = np.array(v[:2])
                vh = vv / np.linalg.norm(vv)
                aa = np.array(a[:2])
                an = aa - aa.dot(vh) * vh
                if np.linalg.norm(an) > 1e-9:
                    side = vh[0] * an[1] - vh[1] * an[0]          # > 0: toward the right (NED)
                    kappa = math.copysign(np.linalg.norm(an) / float(vv.dot(vv)), side)
            self.path = ("path", (p[0], p[1]), chi, kappa)
        else:
            self.path = ("point", (p[0], p[1]))
        return out

    # ------------------------------------------------------------------ flying
    def _follow(self, n, e, psi, v) -> float:
        L1 = max(2.0 * v, 20.0)
        if self.path[0] == "course":
            return course_rate(self.path[1], psi, 1.0)
        if self.path[0] == "point":
            P = self.path[1]
            if math.hypot(P[0] - n, P[1] - e) > self.params["NAV_LOITER_RAD"]:
                return course_rate(math.atan2(P[1] - e, P[0] - n), psi)
            return course_rate(orbit_course(n, e, P[0], P[1], self.params["NAV_LOITER_RAD"]), psi)
        _, P, chi, kappa = self.path
        if abs(kappa) < 1e-6:
            t = (math.cos(chi), math.sin(chi))
            xt = -(n - P[0]) * t[1] + (e - P[1]) * t[0]            # > 0: right of the path
            chi_d = chi - math.atan(xt / L1)
            return course_rate(chi_d, psi, 1.0)
        R = 1.0 / abs(kappa)
        side = 1.0 if kappa > 0 else -1.0
        cn, ce = P[0] - side * R * math.sin(chi), P[1] + side * R * math.cos(chi)
        d = math.hypot(n - cn, e - ce)
        gamma = math.atan2(e - ce, n - cn)
        chi_t = gamma + side * math.pi / 2
        chi_d = chi_t + side * math.atan((d - R) / L1)
        return side * v / R + course_rate(chi_d, psi, 1.0)

    def tick(self, t_us: int, state, stream_gpi: bool = True) -> list:
        self._dt(int(t_us))
        self.t_us, self.state = int(t_us), state
        out = []
        if self.mode == OFFBOARD and t_us - self.last_sp_us > self.params["COM_OF_LOSS_T"] * 1e6:
            act = int(self.params["COM_OBL_RC_ACT"])
            self._try_mode(RETURN if act == 3 else HOLD)
            self.failsafe = True
            self.counts["failsafe_events"] += 1
            out += [self._text(mavlink.MAV_SEVERITY_CRITICAL,
                               f"Failsafe: offboard lost, {MODE_NAMES[self.mode].lower()}"), self.heartbeat()]
        trim = min(max(self.params["FW_AIRSPD_TRIM"], self.params["FW_AIRSPD_MIN"]), self.params["FW_AIRSPD_MAX"])
        self.u[0] = trim
        self.u[2] = self.target_alt
        n, e, v = float(state.pos[0]), float(state.pos[1]), max(state.v, 1.0)
        if self.mode == OFFBOARD and self.path is not None:
            om = self._follow(n, e, state.psi, v)
        elif self.mode in (HOLD, RETURN):
            c = self.hold_center if self.mode == HOLD else (0.0, 0.0)
            om = course_rate(orbit_course(n, e, c[0], c[1], self.params["NAV_LOITER_RAD"]), state.psi)
        else:
            om = 0.0
        lim = math.radians(self.params["FW_R_LIM"])
        wmax = 9.80665 * math.tan(lim) / v
        self._turn = ("rate", max(-wmax, min(wmax, om)))
        return out + super().tick(t_us, state, stream_gpi)
