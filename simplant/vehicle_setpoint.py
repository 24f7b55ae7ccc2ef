"""How the generic emulated autopilot reads SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT
(docs/sitl.md, "Vehicle behaviour"): :class:`SetpointHandling`, the part of
:class:`simplant.mavlink_vehicle.MavlinkVehicle` that turns one into its (speed, turn,
altitude) command.
"""
from __future__ import annotations

import math

from agent.link.dialect import mavlink

from .vehicle_telemetry import MODE_GUIDED

# POSITION_TARGET_TYPEMASK bit -> field name; a set bit means "ignore this field"
TM = {"x": 1, "y": 2, "z": 4, "vx": 8, "vy": 16, "vz": 32, "afx": 64, "afy": 128, "afz": 256,
      "yaw": 1024, "yaw_rate": 2048}
UNSUPPORTED_FIELDS = ("x", "y", "vz", "afx", "afy", "afz")
LOCAL_FRAMES_ABS = {mavlink.MAV_FRAME_LOCAL_NED}
LOCAL_FRAMES_REL = {mavlink.MAV_FRAME_LOCAL_OFFSET_NED, mavlink.MAV_FRAME_BODY_NED,
                    mavlink.MAV_FRAME_BODY_OFFSET_NED}
GLOBAL_FRAMES_AMSL = {mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT}
GLOBAL_FRAMES_REL = {mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}


class SetpointHandling:
    """``_setpoint`` of :class:`simplant.mavlink_vehicle.MavlinkVehicle` (which owns ``u``,
    ``_turn``, ``state``, ``cfg``, ``counts``, ``failsafe`` and the reply helpers)."""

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
        elif len(speed) == 2 and math.hypot(*speed) > 0.1:   # velocity only: fly its course
            self._turn = ("hold", math.atan2(vals["vy"], vals["vx"]))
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
