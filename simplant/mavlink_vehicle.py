"""One emulated fixed-wing autopilot speaking MAVLink 2 (docs/sitl.md, "Vehicle behaviour").

A socket-free state machine: :meth:`MavlinkVehicle.handle` takes one decoded pymavlink message
and the time and returns the messages to send; :meth:`MavlinkVehicle.tick` takes the time and
the aircraft's true state and returns the telemetry due (and failsafe reports), leaving the
guidance command ``U = [v_cmd, omega_cmd, alt_cmd]`` for the airframe in :attr:`u`. Messages are
``mavutil.mavlink`` objects; :meth:`encode` turns one into bytes with this vehicle's MAVLink 2
encoder (system id, component MAV_COMP_ID_AUTOPILOT1, sequence numbers), nothing hand-packed.

Definitions followed (MAVLink common.xml): HEARTBEAT (#0), SYS_STATUS (#1), SYSTEM_TIME (#2),
GPS_RAW_INT (#24), ATTITUDE (#30), GLOBAL_POSITION_INT (#33), VFR_HUD (#74), COMMAND_INT (#75),
COMMAND_LONG (#76), COMMAND_ACK (#77), SET_POSITION_TARGET_LOCAL_NED (#84),
SET_POSITION_TARGET_GLOBAL_INT (#86), AUTOPILOT_VERSION (#148), MESSAGE_INTERVAL (#244),
STATUSTEXT (#253); commands MAV_CMD_DO_SET_MODE (176), MAV_CMD_COMPONENT_ARM_DISARM (400),
MAV_CMD_GET_MESSAGE_INTERVAL (510), MAV_CMD_SET_MESSAGE_INTERVAL (511),
MAV_CMD_REQUEST_MESSAGE (512), MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES (520); enums MAV_RESULT,
POSITION_TARGET_TYPEMASK, MAV_FRAME. Custom modes use ArduPlane's numbers: GUIDED = 15 (takes
setpoints), CRUISE = 7 (holds course and altitude; also reported while the setpoint failsafe
is engaged).

Setpoints: speed = |(vx, vy)| of the velocity components the type_mask keeps (the course is
not taken from the velocity), turn rate = yaw_rate, altitude from z / alt; yaw (heading hold)
is used only when yaw_rate is masked. A setpoint that asks for x, y, vz, accelerations (or yaw
together with yaw_rate) has those fields ignored and named once in a STATUSTEXT.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from agent.navigation import wrap as wrap_pi  # noqa: E402  (one angle wrap, the guidance core's)

if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":  # imported earlier without MAVLINK20
    os.environ["MAVLINK20"] = "1"
    mavutil.set_dialect(mavutil.current_dialect)
mavlink = mavutil.mavlink

MODE_CRUISE, MODE_GUIDED = 7, 15
MODES = {MODE_CRUISE: "CRUISE", MODE_GUIDED: "GUIDED"}
FORCE_DISARM_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: force
HEADING_HOLD_GAIN = 0.5     # 1/s, omega_cmd = k wrap(psi_hold - psi) (yaw setpoints, failsafe)

# POSITION_TARGET_TYPEMASK bit -> field name; a set bit means "ignore this field"
TM = {"x": 1, "y": 2, "z": 4, "vx": 8, "vy": 16, "vz": 32, "afx": 64, "afy": 128, "afz": 256,
      "yaw": 1024, "yaw_rate": 2048}
UNSUPPORTED_FIELDS = ("x", "y", "vz", "afx", "afy", "afz")
LOCAL_FRAMES_ABS = {mavlink.MAV_FRAME_LOCAL_NED}
LOCAL_FRAMES_REL = {mavlink.MAV_FRAME_LOCAL_OFFSET_NED, mavlink.MAV_FRAME_BODY_NED,
                    mavlink.MAV_FRAME_BODY_OFFSET_NED}
GLOBAL_FRAMES_AMSL = {mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT}
GLOBAL_FRAMES_REL = {mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}

#: message id -> default stream rate (Hz); GLOBAL_POSITION_INT's default is the guidance rate
DEFAULT_RATES = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0, mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0, mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 5.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 10.0, mavlink.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
}
SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | mavlink.MAV_SYS_STATUS_SENSOR_GPS
           | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
           | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
           | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL)
CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT)


class VehicleState(NamedTuple):
    """State of one aircraft at a tick as its autopilot knows it (NED metres, radians, m/s; ints
    as MAVLink units): the truth, or with position and heading the sensors' estimate
    (simplant/world.py, "Sensors"), ``course`` then keeping the true direction of the velocity."""
    pos: np.ndarray
    psi: float
    v: float
    omega: float
    phi: float
    climb: float
    lat_e7: int
    lon_e7: int
    alt_mm: int
    rel_alt_mm: int
    course: float | None = None     # direction of the reported velocity; None: psi

    @property
    def vel_ne(self) -> tuple[float, float]:
        """Horizontal velocity (north, east), m/s, along ``course`` (``psi`` when not given)."""
        c = self.psi if self.course is None else self.course
        return self.v * math.cos(c), self.v * math.sin(c)


class _Sink:
    """File-like object that keeps what pymavlink's MAVLink.send writes."""
    def __init__(self):
        self.chunks: list[bytes] = []

    def write(self, b):
        self.chunks.append(bytes(b))


@dataclass
class VehicleConfig:
    sysid: int
    home: tuple = (0.0, 0.0, 0.0)
    compid: int = mavlink.MAV_COMP_ID_AUTOPILOT1
    setpoint_timeout: float = 1.0     # s without an accepted setpoint -> failsafe
    rates: dict = field(default_factory=lambda: dict(DEFAULT_RATES))
    max_rate: float = 100.0           # Hz, fastest stream (the physics rate)
    epoch_us: int = 0                 # SYSTEM_TIME.time_unix_usec at t = 0


class MavlinkVehicle:
    """State machine of one emulated autopilot; see the module docstring."""

    def __init__(self, cfg: VehicleConfig, v0: float, alt0: float, psi0: float):
        self.cfg = cfg
        self.sysid, self.compid = int(cfg.sysid), int(cfg.compid)
        self._sink = _Sink()
        self.mav = mavlink.MAVLink(self._sink, self.sysid, self.compid)
        self.armed, self.mode, self.failsafe = True, MODE_GUIDED, False
        self.u = np.array([float(v0), 0.0, float(alt0)])
        self._turn = ("hold", float(psi0))       # ("rate", omega) | ("hold", psi_target)
        self.last_setpoint_us = 0
        self.interval_us = {k: (round(1e6 / r) if r > 0 else 0) for k, r in cfg.rates.items()}
        self.default_interval_us = dict(self.interval_us)
        self.next_due_us = {k: 0 for k in self.interval_us}
        self.state: VehicleState | None = None
        self.t_us = 0
        self.counts = {"rx": 0, "rejected": 0, "tx": 0, "setpoints": 0, "commands": 0,
                       "failsafe_events": 0}
        self._reported: set[str] = set()

    # ------------------------------------------------------------------ encoding
    def encode(self, msg) -> bytes:
        """Pack ``msg`` with this vehicle's MAVLink 2 encoder (advances its sequence number)."""
        self.mav.send(msg)
        self.counts["tx"] += 1
        return self._sink.chunks.pop()

    def reject(self, n: int = 1) -> None:
        self.counts["rejected"] += n

    def _text(self, severity: int, text: str):
        return self.mav.statustext_encode(severity, text[:50].encode())

    def _once(self, key: str, severity: int, text: str) -> list:
        if key in self._reported:
            return []
        self._reported.add(key)
        return [self._text(severity, text)]

    @property
    def custom_mode(self) -> int:
        return MODE_CRUISE if self.failsafe else self.mode

    # ------------------------------------------------------------------ telemetry
    def heartbeat(self):
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if self.custom_mode == MODE_GUIDED:
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        status = mavlink.MAV_STATE_CRITICAL if self.failsafe else mavlink.MAV_STATE_ACTIVE
        return self.mav.heartbeat_encode(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_GENERIC,
                                         base, self.custom_mode, status)

    def message(self, msg_id: int):
        """Build the streamable message ``msg_id`` from the last state (None if unknown)."""
        s, ms = self.state, (self.t_us // 1000) & 0xFFFFFFFF
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return self.heartbeat()
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return self.mav.autopilot_version_encode(
                CAPABILITIES, 0x00010000, 0, 0, 0, bytes(8), bytes(8), bytes(8), 0, 0,
                self.sysid, bytes(18))
        if s is None:
            return None
        hdg = int(round(math.degrees(s.psi) * 100)) % 36000
        vn, ve = s.vel_ne
        if msg_id == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            return self.mav.global_position_int_encode(
                ms, s.lat_e7, s.lon_e7, s.alt_mm, s.rel_alt_mm, _i16(vn * 100), _i16(ve * 100),
                _i16(-s.climb * 100), hdg)
        if msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE:
            pitch = math.asin(max(-1.0, min(1.0, s.climb / s.v))) if s.v > 0 else 0.0
            return self.mav.attitude_encode(ms, s.phi, pitch, wrap_pi(s.psi), 0.0, 0.0, s.omega)
        if msg_id == mavlink.MAVLINK_MSG_ID_VFR_HUD:
            thr = int(max(0, min(100, round(100 * s.v / 60.0))))
            return self.mav.vfr_hud_encode(s.v, s.v, hdg // 100, thr, s.alt_mm / 1000.0, s.climb)
        if msg_id == mavlink.MAVLINK_MSG_ID_SYS_STATUS:
            return self.mav.sys_status_encode(SENSORS, SENSORS, SENSORS, 100, 12600, -1, -1,
                                              0, 0, 0, 0, 0, 0)
        if msg_id == mavlink.MAVLINK_MSG_ID_GPS_RAW_INT:
            return self.mav.gps_raw_int_encode(
                self.t_us, mavlink.GPS_FIX_TYPE_3D_FIX, s.lat_e7, s.lon_e7, s.alt_mm, 80, 120,
                _u16(s.v * 100), hdg if s.course is None else int(round(math.degrees(s.course) * 100)) % 36000, 12)
        if msg_id == mavlink.MAVLINK_MSG_ID_SYSTEM_TIME:
            return self.mav.system_time_encode(self.cfg.epoch_us + self.t_us, ms)
        return None

    def tick(self, t_us: int, state: VehicleState, stream_gpi: bool = True) -> list:
        """Advance to ``t_us`` with the aircraft's true ``state``: update the failsafe and
        return the messages due (telemetry, failsafe reports). ``stream_gpi=False`` (lockstep)
        leaves GLOBAL_POSITION_INT and ATTITUDE to the caller."""
        self.t_us, self.state = int(t_us), state
        out = []
        if (self.mode == MODE_GUIDED and not self.failsafe
                and t_us - self.last_setpoint_us > self.cfg.setpoint_timeout * 1e6):
            self.failsafe = True
            self.counts["failsafe_events"] += 1
            self._turn = ("hold", state.psi)
            self.u[2] = state.rel_alt_mm / 1000.0
            out += [self._text(mavlink.MAV_SEVERITY_WARNING,
                               f"Failsafe: no setpoint {self.cfg.setpoint_timeout:g}s, CRUISE"),
                    self.heartbeat()]
        for msg_id, iv in self.interval_us.items():
            if iv <= 0 or t_us < self.next_due_us[msg_id]:
                continue
            if not stream_gpi and msg_id in (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                                             mavlink.MAVLINK_MSG_ID_ATTITUDE):
                continue
            nxt = self.next_due_us[msg_id] + iv
            self.next_due_us[msg_id] = nxt if nxt > t_us else t_us + iv
            out.append(self.message(msg_id))
        return out

    def command(self) -> np.ndarray:
        """The guidance command ``U = [v_cmd, omega_cmd, alt_cmd]`` for the airframe now (the
        airframe applies its own limits); heading-hold turns use the last ticked state."""
        kind, val = self._turn
        psi = self.state.psi if self.state is not None else val
        self.u[1] = val if kind == "rate" else HEADING_HOLD_GAIN * wrap_pi(val - psi)
        return self.u.copy()

    # ------------------------------------------------------------------ incoming
    def handle(self, msg, t_us: int | None = None) -> list:
        """Process one decoded message; returns the replies. Counts it received or rejected."""
        if t_us is not None:
            self.t_us = int(t_us)
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            self.reject()
            return []
        self.counts["rx"] += 1
        try:
            if mtype in ("COMMAND_LONG", "COMMAND_INT"):
                return self._command(msg)
            if mtype in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT"):
                return self._setpoint(msg)
            if mtype == "SET_MODE":
                if msg.target_system == self.sysid and msg.custom_mode in MODES:
                    return self._set_mode(int(msg.custom_mode))
                self.reject()
        except (ValueError, OverflowError, TypeError):  # NaN/inf where an integer is needed
            self.reject()
        return []

    def _for_me(self, msg) -> bool:
        return msg.target_system in (0, self.sysid) and msg.target_component in (0, self.compid)

    def _set_mode(self, mode: int) -> list:
        self.mode = mode
        if mode == MODE_GUIDED and self.failsafe:     # re-commanded GUIDED (a restarted agent's
            self.failsafe = False                     # --set-mode): the setpoint timer restarts
            self.last_setpoint_us = self.t_us
        if mode == MODE_CRUISE:
            s = self.state
            self._turn = ("hold", s.psi if s else self._turn[1])
            if s:
                self.u[2] = s.rel_alt_mm / 1000.0
        return [self.heartbeat()]

    def _command(self, msg) -> list:
        if not self._for_me(msg):
            self.reject()
            return []
        self.counts["commands"] += 1
        cmd = msg.command
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        extra, R = [], mavlink
        if cmd == R.MAV_CMD_DO_SET_MODE:
            if int(p[0]) & R.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and int(p[1]) in MODES:
                result, extra = R.MAV_RESULT_ACCEPTED, self._set_mode(int(p[1]))
            else:
                result = R.MAV_RESULT_DENIED
        elif cmd == R.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1.0:
                result, self.armed = R.MAV_RESULT_ACCEPTED, True
            elif p[0] == 0.0 and p[1] == FORCE_DISARM_MAGIC:
                result, self.armed = R.MAV_RESULT_ACCEPTED, False
            else:  # disarming in flight needs force; other param1 values are invalid
                result = R.MAV_RESULT_DENIED
            extra = [self.heartbeat()] if result == R.MAV_RESULT_ACCEPTED else []
        elif cmd == R.MAV_CMD_SET_MESSAGE_INTERVAL:
            mid, iv = int(p[0]), p[1]
            if mid in self.interval_us and (iv >= 0 or iv == -1):
                self.interval_us[mid] = (self.default_interval_us[mid] if iv == 0 else
                                         -1 if iv == -1 else max(int(iv), int(1e6 / self.cfg.max_rate)))
                # next slot on the interval's own grid from t = 0, so streams of one interval go
                # out together (ArduPilot schedules equal-interval messages in one bucket)
                new = self.interval_us[mid]
                self.next_due_us[mid] = -(-self.t_us // new) * new if new > 0 else self.t_us
                result = R.MAV_RESULT_ACCEPTED
            else:
                result = R.MAV_RESULT_DENIED
        elif cmd == R.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = int(p[0])
            if 0 <= mid <= 0xFFFF:  # MESSAGE_INTERVAL.message_id is a uint16
                result = R.MAV_RESULT_ACCEPTED
                iv = self.interval_us.get(mid, 0)
                extra = [self.mav.message_interval_encode(mid, -1 if iv < 0 else iv)]
            else:
                result = R.MAV_RESULT_DENIED
        elif cmd in (R.MAV_CMD_REQUEST_MESSAGE, R.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            mid = int(p[0]) if cmd == R.MAV_CMD_REQUEST_MESSAGE else R.MAVLINK_MSG_ID_AUTOPILOT_VERSION
            reply = self.message(mid) if (mid in self.interval_us or
                                          mid == R.MAVLINK_MSG_ID_AUTOPILOT_VERSION) else None
            result = R.MAV_RESULT_ACCEPTED if reply is not None else R.MAV_RESULT_DENIED
            extra = [reply] if reply is not None else []
        else:
            result = R.MAV_RESULT_UNSUPPORTED
        return self._ack(msg, result, extra)

    def _ack(self, msg, result: int, extra: list) -> list:
        """COMMAND_ACK (MAVLink common.xml) to the sender of COMMAND_LONG/INT ``msg``, then ``extra``."""
        ack = self.mav.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        return [ack] + extra

    def _setpoint(self, msg) -> list:
        """SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT -> (speed, turn, altitude) command."""
        if not self._for_me(msg):
            self.reject()
            return []
        name = msg.get_type()
        frame, mask = msg.coordinate_frame, msg.type_mask
        used = {f for f, bit in TM.items() if not mask & bit}
        local = name == "SET_POSITION_TARGET_LOCAL_NED"
        if frame not in ((LOCAL_FRAMES_ABS | LOCAL_FRAMES_REL) if local else
                         (GLOBAL_FRAMES_AMSL | GLOBAL_FRAMES_REL)):
            self.reject()
            return self._once(f"frame{frame}", mavlink.MAV_SEVERITY_WARNING,
                              f"setpoint: MAV_FRAME {frame} unsupported")
        if not (self.armed and self.mode == MODE_GUIDED):
            self.reject()
            return self._once("mode", mavlink.MAV_SEVERITY_WARNING, "setpoint: not armed in GUIDED")
        zname = "z" if local else "alt"
        vals = {"z": getattr(msg, zname), "vx": msg.vx, "vy": msg.vy, "yaw": msg.yaw,
                "yaw_rate": msg.yaw_rate}
        if any(not math.isfinite(vals[f]) for f in used if f in vals):
            self.reject()
            return self._once("nan", mavlink.MAV_SEVERITY_WARNING, "setpoint: non-finite field")
        ignored = [f for f in UNSUPPORTED_FIELDS if f in used]
        if "yaw" in used and "yaw_rate" in used:
            ignored.append("yaw")
        out = []
        if ignored:
            shown = ["lat" if f == "x" and not local else "lon" if f == "y" and not local else f
                     for f in ignored]
            out = self._once("ign:" + ",".join(shown), mavlink.MAV_SEVERITY_NOTICE,
                             "setpoint ignores " + ",".join(shown))
        if not used & {"z", "vx", "vy", "yaw", "yaw_rate"}:
            self.reject()
            return out
        speed = [vals[f] for f in ("vx", "vy") if f in used]
        if speed:
            self.u[0] = math.hypot(*speed) if len(speed) == 2 else abs(speed[0])
        if "yaw_rate" in used:
            self._turn = ("rate", float(vals["yaw_rate"]))
        elif "yaw" in used:
            self._turn = ("hold", float(vals["yaw"]))
        if "z" in used:
            z = float(vals["z"])
            cur = self.state.rel_alt_mm / 1000.0 if self.state else self.u[2]
            if local:
                self.u[2] = -z if frame in LOCAL_FRAMES_ABS else cur - z
            else:
                self.u[2] = z - float(self.cfg.home[2]) if frame in GLOBAL_FRAMES_AMSL else z
        self.counts["setpoints"] += 1
        self.last_setpoint_us = self.t_us
        if self.failsafe:
            self.failsafe = False
            out += [self._text(mavlink.MAV_SEVERITY_INFO, "Failsafe cleared: setpoints resumed"),
                    self.heartbeat()]
        return out


def _i16(x: float) -> int:
    return int(max(-32768, min(32767, round(x))))


def _u16(x: float) -> int:
    return int(max(0, min(65534, round(x))))
