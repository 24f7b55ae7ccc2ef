"""What an emulated autopilot reports (docs/sitl.md, "Vehicle behaviour"): the state it knows
(:class:`VehicleState`), its default stream rates, and :class:`Telemetry`, the part of
:class:`simplant.mavlink_vehicle.MavlinkVehicle` that builds HEARTBEAT and the streamed messages
(SYS_STATUS, SYSTEM_TIME, GPS_RAW_INT, ATTITUDE, GLOBAL_POSITION_INT, VFR_HUD,
AUTOPILOT_VERSION) from the last state.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from agent.link.dialect import mavlink
from agent.navigation import wrap as wrap_pi  # (one angle wrap, the guidance core's)

MODE_CRUISE, MODE_GUIDED = 7, 15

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
#: ArduPilot sets the geofence health bit unless a fence is breached, present / enabled only
#: with a fence (GCS_MAVLINK::update_sensor_status_flags; MAVProxy says "fence breach" when the
#: health bit clears): no fence is emulated, so healthy, not present, not enabled
GEOFENCE_HEALTHY = mavlink.MAV_SYS_STATUS_GEOFENCE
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
    wind: tuple = (0.0, 0.0, 0.0)   # the air's velocity at the aircraft (NED m/s; simplant/wind.py)

    @property
    def vel_ne(self) -> tuple[float, float]:
        """Horizontal velocity over the ground (north, east), m/s: the airspeed along ``course``
        (``psi`` when not given) plus the wind."""
        c = self.psi if self.course is None else self.course
        return self.v * math.cos(c) + self.wind[0], self.v * math.sin(c) + self.wind[1]



class Telemetry:
    """HEARTBEAT and the streamable messages of :class:`simplant.mavlink_vehicle.MavlinkVehicle`
    (which owns ``mav``, ``state``, ``t_us``, ``cfg``, ``armed``, ``failsafe``, ``custom_mode``).
    ``powering_off``: the world is ending; HEARTBEAT says MAV_STATE_POWEROFF (its last ones)."""

    powering_off = False

    def heartbeat(self):
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if self.custom_mode == MODE_GUIDED:
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        status = mavlink.MAV_STATE_CRITICAL if self.failsafe else mavlink.MAV_STATE_ACTIVE
        status = mavlink.MAV_STATE_POWEROFF if self.powering_off else status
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
            return self.mav.vfr_hud_encode(s.v, math.hypot(vn, ve), hdg // 100, thr, s.alt_mm / 1000.0, s.climb)
        if msg_id == mavlink.MAVLINK_MSG_ID_WIND:           # ArduPilot's: where it blows from, its speed
            wn, we, wd = s.wind
            return self.mav.wind_encode(math.degrees(math.atan2(-we, -wn)) % 360.0, math.hypot(wn, we), -wd)
        if msg_id == mavlink.MAVLINK_MSG_ID_WIND_COV:       # PX4's: NED components
            wn, we, wd = s.wind
            return self.mav.wind_cov_encode(self.t_us, wn, we, wd, 0.0, 0.0, s.alt_mm / 1000.0, 0.0, 0.0)
        if msg_id == mavlink.MAVLINK_MSG_ID_SYS_STATUS:
            return self.mav.sys_status_encode(SENSORS, SENSORS, SENSORS | GEOFENCE_HEALTHY, 100, 12600, -1, -1,
                                              0, 0, 0, 0, 0, 0)
        if msg_id == mavlink.MAVLINK_MSG_ID_GPS_RAW_INT:
            return self.mav.gps_raw_int_encode(
                self.t_us, mavlink.GPS_FIX_TYPE_3D_FIX, s.lat_e7, s.lon_e7, s.alt_mm, 80, 120,
                _u16(math.hypot(vn, ve) * 100), int(round(math.degrees(math.atan2(ve, vn)) * 100)) % 36000
                if s.wind != (0.0, 0.0, 0.0) else (hdg if s.course is None else int(round(math.degrees(s.course) * 100)) % 36000),
                12)
        if msg_id == mavlink.MAVLINK_MSG_ID_SYSTEM_TIME:
            return self.mav.system_time_encode(self.cfg.epoch_us + self.t_us, ms)
        return None


def _i16(x: float) -> int:
    return int(max(-32768, min(32767, round(x))))


def _u16(x: float) -> int:
    return int(max(0, min(65534, round(x))))
