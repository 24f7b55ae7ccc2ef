"""What an ArduPilot or PX4 user expects of the emulated autopilot (issue #14; docs/hardware.md
"simplant personalities", docs/sitl.md "Vehicle behaviour"), on every personality, no sockets:
SET_MODE is acknowledged, SYS_STATUS never reports a fence breach it does not have, and a
velocity-only SET_POSITION_TARGET is flown as the real autopilot's source flies it."""
from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from simplant.mavlink_vehicle import mavlink
from simplant.personalities import px4 as P
from vehicle_helpers import rt, state, vehicle

KINDS = ("generic", "ardupilot", "px4")
CRUISE = {"generic": 7, "ardupilot": 7, "px4": P.HOLD}
R = mavlink


# ---------------------------------------------------------------- SET_MODE -> COMMAND_ACK
@pytest.mark.parametrize("kind", KINDS)
def test_set_mode_is_acknowledged(kind):
    """ArduPilot answers SET_MODE with COMMAND_ACK, command = 11 (the message id;
    GCS_Common.cpp handle_set_mode), to the sender; PX4 turns it into DO_SET_MODE (176) and
    acknowledges that (mavlink_receiver.cpp handle_message_set_mode)."""
    veh = vehicle(kind)
    command = R.MAV_CMD_DO_SET_MODE if kind == "px4" else R.MAVLINK_MSG_ID_SET_MODE
    out = veh.handle(rt(R.MAVLink_set_mode_message(1, R.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, CRUISE[kind])), 1000)
    acks = [m for m in out if m.get_type() == "COMMAND_ACK"]
    assert len(acks) == 1 and acks[0].command == command and acks[0].result == R.MAV_RESULT_ACCEPTED
    assert (acks[0].target_system, acks[0].target_component) == (255, 190)
    assert veh.custom_mode == CRUISE[kind]
    # an unknown mode: refused and said so; no custom-mode flag: refused; another system's: silence
    bad = veh.handle(rt(R.MAVLink_set_mode_message(1, R.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 99)), 1000)
    assert [m.result for m in bad if m.get_type() == "COMMAND_ACK"] == [R.MAV_RESULT_DENIED]
    noflag = veh.handle(rt(R.MAVLink_set_mode_message(1, 0, CRUISE[kind])), 1000)
    assert [m.result for m in noflag if m.get_type() == "COMMAND_ACK"] == [R.MAV_RESULT_DENIED]
    assert veh.handle(rt(R.MAVLink_set_mode_message(2, R.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, CRUISE[kind])), 1000) == []


# ---------------------------------------------------------------- SYS_STATUS geofence bit
class _FenceWatcher(SimpleNamespace):
    """The state MAVProxy's fence module keeps (present False, enabled False, healthy True)."""

    def __init__(self):
        super().__init__(present=False, enabled=False, healthy=True, said=[],
                         console=SimpleNamespace(set_status=lambda *a, **k: None))

    def say(self, text):
        self.said.append(text)


@pytest.mark.parametrize("kind", KINDS)
def test_sys_status_geofence_bit_never_reads_as_a_breach(kind):
    """ArduPilot reports MAV_SYS_STATUS_GEOFENCE healthy unless breached (GCS_MAVLINK
    update_sensor_status_flags: health |= GEOFENCE unless the fence failed) and present /
    enabled only with a fence; MAVProxy's fence module says "fence breach" when the health bit
    is clear. No fence is emulated: no breach, not present, not enabled."""
    veh = vehicle(kind)
    msg = rt(veh.message(R.MAVLINK_MSG_ID_SYS_STATUS))
    bit = R.MAV_SYS_STATUS_GEOFENCE
    assert msg.onboard_control_sensors_health & bit
    assert not msg.onboard_control_sensors_present & bit and not msg.onboard_control_sensors_enabled & bit
    fence = pytest.importorskip("MAVProxy.modules.mavproxy_fence")    # MAVProxy's own check
    w = _FenceWatcher()
    fence.FenceModule.handle_sys_status(w, msg)
    assert w.said == [] and w.healthy


# ---------------------------------------------------------------- velocity-only setpoints
def velocity_only(vn, ve, frame=R.MAV_FRAME_LOCAL_NED, z=None):
    keep = 8 | 16 | (0 if z is None else 4)                        # vx, vy (and z); not x, y, vz, a, yaw, rate
    mask = (1 | 2 | 4 | 8 | 16 | 32 | 64 | 128 | 256 | 1024 | 2048) & ~keep
    return rt(R.MAVLink_set_position_target_local_ned_message(0, 1, 1, frame, mask, 0, 0,
                                                              -100.0 if z is None else -z, vn, ve, 0, 0, 0, 0, 0, 0))


def fly(veh, setpoint, seconds=20.0, dt=0.02):
    """Integrate the vehicle's (speed, turn, altitude) command on a point-mass, re-sending the
    setpoint at 50 Hz; returns the final (course, speed command)."""
    n = e = 0.0
    psi = 0.0
    v = 42.0
    for k in range(int(seconds / dt)):
        t_us = int(k * dt * 1e6)
        veh.tick(t_us, state(n, e, psi, v))
        veh.handle(setpoint, t_us)
        u = veh.command()
        omega = max(-0.3, min(0.3, float(u[1])))
        psi = (psi + omega * dt + math.pi) % (2 * math.pi) - math.pi
        v += max(-3.0 * dt, min(3.0 * dt, float(u[0]) - v))
        n, e = n + v * math.cos(psi) * dt, e + v * math.sin(psi) * dt
    return psi, float(veh.command()[0])


def test_generic_flies_the_course_and_speed_of_a_velocity_only_setpoint():
    """Told to fly east at 40 m/s (vx = 0, vy = 40, no yaw / yaw rate), heading north at 42:
    the generic vehicle turns east and flies 40 m/s (before: kept north)."""
    psi, v_cmd = fly(vehicle("generic"), velocity_only(0.0, 40.0))
    assert abs(psi - math.pi / 2) < math.radians(3) and v_cmd == pytest.approx(40.0)


def test_px4_flies_the_course_of_a_velocity_only_setpoint_at_trim_airspeed():
    """PX4 fixed-wing offboard, velocity only: control_auto_velocity (FixedwingPositionControl.cpp)
    holds the bearing atan2(vy, vx) at the cruise (trim) airspeed: |v| does not set the speed."""
    veh = vehicle("px4")
    psi, v_cmd = fly(veh, velocity_only(0.0, 30.0))
    assert abs(psi - math.pi / 2) < math.radians(3)
    assert v_cmd == pytest.approx(veh.params["FW_AIRSPD_TRIM"])


def test_ardupilot_ignores_the_velocity_of_a_setpoint_as_arduplane_does():
    """ArduPlane GUIDED (GCS_Mavlink.cpp handle_set_position_target_local_ned / _global_int): only
    an altitude is taken; a velocity-only setpoint changes nothing (it keeps its guided
    navigation about the guided waypoint), and says once that it ignored it."""
    veh = vehicle("ardupilot")
    ref = vehicle("ardupilot")
    out = veh.handle(velocity_only(0.0, 40.0), 0)
    assert any(m.get_type() == "STATUSTEXT" and "ignores" in m.text for m in out)
    assert fly(veh, velocity_only(0.0, 40.0), 10.0) == pytest.approx(fly(ref, rt(R.MAVLink_heartbeat_message(
        6, 8, 0, 0, 4, 3)), 10.0))
