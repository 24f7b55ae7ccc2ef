"""Generic adapter: our simplant's velocity + yaw-rate setpoint (docs/sitl.md, "Setpoints").

SET_POSITION_TARGET_LOCAL_NED (#84), frame MAV_FRAME_LOCAL_NED, type_mask 1507: z (altitude,
z = -alt), vx, vy (speed |v| = v_cmd along the current course) and yaw_rate (turn-rate
command); x, y, vz, accelerations and yaw ignored. This is the setpoint uav-agent has always
sent (formerly ``VehicleLink.send_setpoint``), unchanged.
"""
from __future__ import annotations

import math

from .base import Adapter, Command, State, mavlink

#: use z, vx, vy and yaw_rate; ignore x, y, vz, accelerations and yaw (docs/sitl.md)
SETPOINT_TYPE_MASK = (mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
                      | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
                      | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                      | mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE)


def velocity_yawrate_setpoint(target_system: int, target_component: int, time_boot_ms: int,
                              v_cmd: float, course: float, omega_cmd: float, alt_cmd: float):
    """The SET_POSITION_TARGET_LOCAL_NED message of docs/sitl.md."""
    vx, vy = v_cmd * math.cos(course), v_cmd * math.sin(course)
    return mavlink.MAVLink_set_position_target_local_ned_message(
        int(time_boot_ms) & 0xFFFFFFFF, int(target_system), int(target_component),
        mavlink.MAV_FRAME_LOCAL_NED, SETPOINT_TYPE_MASK, 0.0, 0.0, -float(alt_cmd), vx, vy, 0.0,
        0.0, 0.0, 0.0, 0.0, float(omega_cmd))


class GenericAdapter(Adapter):
    kind = "generic"

    def messages(self, cmd: Command, st: State) -> list:
        self.counts["setpoints"] += 1
        return [velocity_yawrate_setpoint(self.ts, self.tc, cmd.time_boot_ms, cmd.v, st.psi,
                                          cmd.omega, cmd.alt)]
