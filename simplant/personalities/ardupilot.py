"""ArduPlane personality (docs/hardware.md; ArduPlane/GCS_Mavlink.cpp, ArduPlane/mode_guided.cpp).

- HEARTBEAT: MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_TYPE_FIXED_WING, ArduPlane mode numbers
  (CRUISE 7, RTL 11, LOITER 12, GUIDED 15 emulated; others DENIED here), base_mode as
  GCS_MAVLINK_Plane::base_mode (GUIDED_ENABLED | STABILIZE_ENABLED in GUIDED/LOITER/RTL).
- SET_ATTITUDE_TARGET: GUIDED only (else dropped, as ArduPlane does). type_mask decoded as
  ArduPlane does: inverted, roll from q's Euler roll when BODY_ROLL_RATE_IGNORE is clear or
  ATTITUDE_IGNORE is clear; pitch likewise (forced pitch is not modelled: counted, TECS keeps
  the altitude); throttle when THROTTLE_IGNORE is clear (not modelled, counted). The forced
  roll, clamped to ROLL_LIMIT_DEG, holds for GUID_TIMEOUT s; then the navigation controller
  takes the roll back and the aircraft loiters (WP_LOITER_RAD) about the guided waypoint,
  still in GUIDED (no mode change: that is ArduPlane's "failsafe" for a silent companion).
- SET_POSITION_TARGET_LOCAL_NED: GUIDED, MAV_FRAME_LOCAL_OFFSET_NED only, z only (altitude
  change); velocity, yaw, yaw rate are ignored (named once in a STATUSTEXT: an emulator aid,
  ArduPlane itself is silent): a velocity-only setpoint changes nothing, the aircraft keeps
  its guided navigation. SET_POSITION_TARGET_GLOBAL_INT: GUIDED, alt -> guided altitude only
  (GCS_MAVLINK_Plane::handle_set_position_target_global_int builds ``Location{0, 0, alt}``:
  lat/lon are discarded, as are velocity and yaw).
- SET_MODE: COMMAND_ACK with command 11 (GCS_Common.cpp handle_set_mode).
- COMMAND_INT MAV_CMD_GUIDED_CHANGE_SPEED (GUIDED else FAILED; param1 != airspeed, or param2
  outside [AIRSPEED_MIN, AIRSPEED_MAX] -> DENIED; slews at param3, 0 = at once),
  MAV_CMD_GUIDED_CHANGE_ALTITUDE (GUIDED else FAILED; z 0 or -1 -> DENIED; frames GLOBAL,
  GLOBAL_RELATIVE_ALT and their _INT forms; climbs at param3 m/s, 0 = the airframe's best),
  MAV_CMD_GUIDED_CHANGE_HEADING (course/heading hold), MAV_CMD_NAV_LOITER_UNLIM -> LOITER,
  MAV_CMD_NAV_RETURN_TO_LAUNCH -> RTL. The GUIDED_CHANGE_* commands as COMMAND_LONG are
  UNSUPPORTED (ArduPlane handles them in its COMMAND_INT handler only).
"""
from __future__ import annotations

import math

from ..mavlink_vehicle import mavlink, wrap_pi
from .base import PersonalityBase, course_rate, orbit_course

G = 9.80665
MANUAL, CIRCLE, STABILIZE, FBWA, FBWB, CRUISE, AUTO, RTL, LOITER, GUIDED = 0, 1, 2, 5, 6, 7, 10, 11, 12, 15
MODE_NAMES = {MANUAL: "MANUAL", CIRCLE: "CIRCLE", STABILIZE: "STABILIZE", FBWA: "FBWA", FBWB: "FBWB",
              CRUISE: "CRUISE", AUTO: "AUTO", RTL: "RTL", LOITER: "LOITER", GUIDED: "GUIDED"}
EMULATED = {CRUISE, RTL, LOITER, GUIDED}
GUIDED_LIKE = {AUTO, RTL, LOITER, GUIDED, CIRCLE}


class ArduPlaneVehicle(PersonalityBase):
    PARAMS = {"AIRSPEED_MIN": 25.0, "AIRSPEED_MAX": 60.0, "ROLL_LIMIT_DEG": 45.0, "GUID_TIMEOUT": 3.0,
              "WP_LOITER_RAD": 60.0, "RTL_ALTITUDE": 100.0, "TECS_CLMB_MAX": 5.0}

    def __init__(self, cfg, v0, alt0, psi0, pos0=(0.0, 0.0), limits=None):
        super().__init__(cfg, v0, alt0, psi0, pos0, limits)
        lim = limits or {}
        self.params.update({"AIRSPEED_MIN": float(lim.get("v_min", 25.0)),
                            "AIRSPEED_MAX": float(lim.get("v_max", 60.0)),
                            "ROLL_LIMIT_DEG": math.degrees(float(lim.get("roll_max", math.radians(45.0)))),
                            "RTL_ALTITUDE": float(alt0)})
        self.mode = GUIDED
        self.guided_wp = self.pos0                 # set on GUIDED entry: the position then
        self.loiter_center = self.pos0
        self.target_alt = float(alt0)              # m above home
        self.target_airspeed = float(v0)
        self.airspeed_accel = 1000.0
        self.climb_rate = 0.0                      # 0: the airframe's own best
        self.forced_roll = None
        self.last_roll_us = None
        self.forced_pitch_count = self.forced_throttle_count = 0
        self.heading_hold = None                   # MAV_CMD_GUIDED_CHANGE_HEADING course (rad)
        self.roll_active = False

    # ------------------------------------------------------------------ identity
    def heartbeat(self):
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.mode in GUIDED_LIKE:
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        return self.mav.heartbeat_encode(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                         base, self.mode, mavlink.MAV_STATE_POWEROFF if self.powering_off
                                         else mavlink.MAV_STATE_ACTIVE)

    @property
    def custom_mode(self) -> int:
        return self.mode

    def _pos(self):
        s = self.state
        return (float(s.pos[0]), float(s.pos[1])) if s is not None else self.pos0

    def _set_mode(self, mode: int) -> list:
        n, e = self._pos()
        self.mode = mode
        if mode == GUIDED:
            self.guided_wp = (n, e)
            self.forced_roll = self.last_roll_us = None
            self.heading_hold = None
        elif mode == LOITER:
            self.loiter_center = (n, e)
        elif mode == RTL:
            self.target_alt = self.params["RTL_ALTITUDE"]
        elif mode == CRUISE:
            self.heading_hold = self.state.psi if self.state is not None else self._turn[1]
        return [self.heartbeat()]

    # ------------------------------------------------------------------ incoming
    def handle(self, msg, t_us: int | None = None) -> list:
        mt = msg.get_type()
        if mt == "SET_ATTITUDE_TARGET":
            if t_us is not None:
                self.t_us = int(t_us)
            self.counts["rx"] += 1
            try:
                return self._attitude_target(msg)
            except (ValueError, OverflowError, TypeError):
                self.reject()
                return []
        if mt == "SET_MODE":
            if t_us is not None:
                self.t_us = int(t_us)
            self.counts["rx"] += 1
            return self._set_mode_message(msg, EMULATED)
        return super().handle(msg, t_us)

    def _attitude_target(self, msg) -> list:
        if not self._for_me(msg):
            self.reject()
            return []
        if self.mode != GUIDED:            # "don't screw up failsafes": dropped outside GUIDED
            self.counts["ignored"] += 1
            return []
        q = [float(x) for x in msg.q]
        if not all(math.isfinite(x) for x in q) or sum(x * x for x in q) < 1e-6:
            self.reject()
            return self._once("q", mavlink.MAV_SEVERITY_WARNING, "SET_ATTITUDE_TARGET: bad quaternion")
        inv = (~int(msg.type_mask)) & 0xFF
        att = inv & 0b10000111
        w, x, y, z = q
        if att & 0b10000001 or att == 0b10000000:
            self.forced_roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
            self.last_roll_us = self.t_us
        if att & 0b10000010 or att == 0b10000000:
            self.forced_pitch_count += 1
        if inv & 0b01000000:
            self.forced_throttle_count += 1
        self.counts["setpoints"] += 1
        self.last_setpoint_us = self.t_us
        return []

    def _setpoint(self, msg) -> list:
        if not self._for_me(msg):
            self.reject()
            return []
        if self.mode != GUIDED:
            self.counts["ignored"] += 1
            return []
        name, mask, frame = msg.get_type(), int(msg.type_mask), msg.coordinate_frame
        out = []
        if mask & 0b111000 != 0b111000 or not mask & 2048 or not mask & 1024:
            out += self._once("ign-vel", mavlink.MAV_SEVERITY_NOTICE,
                              "ArduPlane ignores velocity/yaw setpoints")
        if name == "SET_POSITION_TARGET_LOCAL_NED":
            if frame == mavlink.MAV_FRAME_LOCAL_OFFSET_NED and not mask & 4 and math.isfinite(msg.z):
                self.target_alt += -float(msg.z)
        else:
            if not mask & 1 or not mask & 2:       # handle_set_position_target_global_int: lat, lon = 0
                out += self._once("ign-pos", mavlink.MAV_SEVERITY_NOTICE,
                                  "ArduPlane takes only alt of a GLOBAL_INT setpoint")
            if not mask & 4 and math.isfinite(msg.alt):
                if frame in (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT):
                    self.target_alt = float(msg.alt) - float(self.cfg.home[2])
                elif frame in (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
                    self.target_alt = float(msg.alt)
                else:
                    out += self._once("frame", mavlink.MAV_SEVERITY_WARNING,
                                      "Invalid coord frame in SET_POSTION_TARGET_GLOBAL_INT")
        self.counts["setpoints"] += 1      # taken (what it can use of it): the step may go on
        self.last_setpoint_us = self.t_us
        return out

    def _command(self, msg) -> list:
        R = mavlink
        cmd = msg.command
        if not self._for_me(msg):
            return super()._command(msg)
        result, extra = None, []
        is_int = msg.get_type() == "COMMAND_INT"
        if cmd == R.MAV_CMD_DO_SET_MODE:
            if int(msg.param1) & R.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and int(msg.param2) in EMULATED:
                result, extra = R.MAV_RESULT_ACCEPTED, self._set_mode(int(msg.param2))
            else:
                result = R.MAV_RESULT_DENIED
        elif cmd == R.MAV_CMD_NAV_LOITER_UNLIM:
            result, extra = R.MAV_RESULT_ACCEPTED, self._set_mode(LOITER)
        elif cmd == R.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            result, extra = R.MAV_RESULT_ACCEPTED, self._set_mode(RTL)
        elif is_int and cmd == R.MAV_CMD_GUIDED_CHANGE_SPEED:
            if self.mode != GUIDED:
                result = R.MAV_RESULT_FAILED
            elif int(msg.param1) != R.SPEED_TYPE_AIRSPEED or not (
                    self.params["AIRSPEED_MIN"] <= msg.param2 <= self.params["AIRSPEED_MAX"]):
                result = R.MAV_RESULT_DENIED
            else:
                self.target_airspeed = float(msg.param2)
                self.airspeed_accel = 1000.0 if msg.param3 == 0 else abs(float(msg.param3))
                result = R.MAV_RESULT_ACCEPTED
        elif is_int and cmd == R.MAV_CMD_GUIDED_CHANGE_ALTITUDE:
            frames_amsl = (R.MAV_FRAME_GLOBAL, R.MAV_FRAME_GLOBAL_INT)
            frames_rel = (R.MAV_FRAME_GLOBAL_RELATIVE_ALT, R.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
            if self.mode != GUIDED:
                result = R.MAV_RESULT_FAILED
            elif msg.z in (0.0, -1.0) or not math.isfinite(msg.z) or msg.frame not in frames_amsl + frames_rel:
                result = R.MAV_RESULT_DENIED
            else:
                self.target_alt = float(msg.z) - (float(self.cfg.home[2]) if msg.frame in frames_amsl else 0.0)
                self.climb_rate = abs(float(msg.param3))
                result = R.MAV_RESULT_ACCEPTED
        elif is_int and cmd == R.MAV_CMD_GUIDED_CHANGE_HEADING:
            if self.mode != GUIDED:
                result = R.MAV_RESULT_FAILED
            elif not 0.0 <= msg.param2 < 360.0 or int(msg.param1) not in (0, 1):
                result = R.MAV_RESULT_DENIED
            else:
                self.heading_hold = wrap_pi(math.radians(msg.param2))
                result = R.MAV_RESULT_ACCEPTED
        if result is None:
            return super()._command(msg)
        self.counts["commands"] += 1
        return self._ack(msg, result, extra)

    # ------------------------------------------------------------------ flying
    def tick(self, t_us: int, state, stream_gpi: bool = True) -> list:
        dt = self._dt(int(t_us))
        self.t_us, self.state = int(t_us), state
        v_now = max(state.v, 1.0)
        # speed: TECS flies the guided target airspeed (slewed), else the cruise speed it had
        dv = self.target_airspeed - self.u[0]
        step = abs(self.airspeed_accel) * dt
        self.u[0] += max(-step, min(step, dv))
        # altitude
        if self.climb_rate > 0:
            h = state.rel_alt_mm / 1000.0
            self.u[2] = h + max(-self.climb_rate, min(self.climb_rate, self.target_alt - h)) * 1.0
        else:
            self.u[2] = self.target_alt
        # roll: forced by the companion within GUID_TIMEOUT, else the navigation controller
        n, e = float(state.pos[0]), float(state.pos[1])
        timeout_us = self.params["GUID_TIMEOUT"] * 1e6
        roll_fresh = (self.mode == GUIDED and self.last_roll_us is not None
                      and t_us - self.last_roll_us < timeout_us)
        if self.roll_active and not roll_fresh and self.mode == GUIDED:
            self.counts["failsafe_events"] += 1     # companion silent: ArduPlane navigates again
        self.roll_active = roll_fresh
        if roll_fresh:
            lim = math.radians(self.params["ROLL_LIMIT_DEG"])
            phi = max(-lim, min(lim, self.forced_roll))
            self._turn = ("rate", G * math.tan(phi) / v_now)
        elif self.mode == GUIDED and self.heading_hold is not None:
            self._turn = ("rate", course_rate(self.heading_hold, state.psi))
        elif self.mode in (GUIDED, LOITER, RTL):
            c = self.guided_wp if self.mode == GUIDED else self.loiter_center if self.mode == LOITER else (0.0, 0.0)
            chi = orbit_course(n, e, c[0], c[1], self.params["WP_LOITER_RAD"])
            self._turn = ("rate", course_rate(chi, state.psi))
        else:                                       # CRUISE: hold the course
            hh = self.heading_hold if self.heading_hold is not None else state.psi
            self.heading_hold = hh
            self._turn = ("rate", course_rate(hh, state.psi))
        return super().tick(t_us, state, stream_gpi)
