"""simplant personalities: ArduPlane and PX4 semantics of the emulated vehicle (state machines,
no sockets; the flights against them are in tests/test_adapters.py)."""
from __future__ import annotations

import math

import pytest

from simplant.mavlink_vehicle import mavlink
from simplant.personalities import px4 as P
from vehicle_helpers import rt, state, vehicle

G = 9.80665


def ack(replies):
    return [m for m in replies if m.get_type() == "COMMAND_ACK"][0].result


def cmd_int(command, frame=0, p1=0.0, p2=0.0, p3=0.0, z=0.0):
    return rt(mavlink.MAVLink_command_int_message(1, 1, frame, command, 0, 0, p1, p2, p3, 0.0, 0, 0, z))


def cmd_long(command, *p):
    p = list(p) + [0.0] * (7 - len(p))
    return rt(mavlink.MAVLink_command_long_message(1, 1, command, 0, *p))


def att_target(phi, mask=198, t_ms=0):
    from agent.adapters.ardupilot import euler_to_quaternion
    return rt(mavlink.MAVLink_set_attitude_target_message(t_ms, 1, 1, mask, euler_to_quaternion(phi, 0, 0),
                                                          0, 0, 0, 0))


def vel_setpoint(vx, vy, yaw_rate, t_ms=0):
    return rt(mavlink.MAVLink_set_position_target_local_ned_message(
        t_ms, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 1507, 0, 0, -100, vx, vy, 0, 0, 0, 0, 0, yaw_rate))


# ---------------------------------------------------------------- ArduPlane
def test_ardupilot_identity():
    veh = vehicle("ardupilot")
    hb = veh.heartbeat()
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.type == mavlink.MAV_TYPE_FIXED_WING
    assert hb.custom_mode == 15 and hb.base_mode & mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED


def test_ardupilot_flies_the_forced_roll_then_navigates_after_guid_timeout():
    veh = vehicle("ardupilot")
    phi = math.radians(20)
    veh.handle(att_target(phi), 0)
    assert veh.counts["setpoints"] == 1
    veh.tick(10_000, state())
    assert veh.command()[1] == pytest.approx(G * math.tan(phi) / 42.0)
    # roll beyond ROLL_LIMIT_DEG is clamped
    veh.handle(att_target(math.radians(80)), 20_000)
    veh.tick(30_000, state())
    assert veh.command()[1] == pytest.approx(G * math.tan(math.radians(45)) / 42.0)
    # a mask that forces nothing of roll (roll-rate ignored, attitude ignored) leaves the roll alone
    veh.handle(att_target(math.radians(5), mask=199), 40_000)
    assert veh.forced_roll == pytest.approx(math.radians(80))
    # GUID_TIMEOUT (3 s) later the navigation controller loiters about the guided waypoint,
    # still in GUIDED
    veh.tick(3_100_000, state(n=500.0))
    assert veh.mode == 15 and veh.counts["failsafe_events"] == 1
    assert veh.command()[1] != pytest.approx(G * math.tan(math.radians(45)) / 42.0)


def test_ardupilot_ignores_velocity_and_attitude_outside_guided():
    veh = vehicle("ardupilot")
    out = veh.handle(vel_setpoint(20.0, 0.0, 0.3), 0)
    veh.tick(10_000, state())
    assert veh.command()[0] == 42.0 and veh.command()[1] != pytest.approx(0.3)   # neither flown
    assert any(m.get_type() == "STATUSTEXT" and "ignores velocity" in m.text for m in out)
    assert ack(veh.handle(cmd_long(mavlink.MAV_CMD_NAV_LOITER_UNLIM), 0)) == mavlink.MAV_RESULT_ACCEPTED
    assert veh.mode == 12
    n = veh.counts["setpoints"]
    veh.handle(att_target(0.3), 0)
    assert veh.counts["setpoints"] == n and veh.counts["ignored"] >= 1
    assert ack(veh.handle(cmd_int(mavlink.MAV_CMD_GUIDED_CHANGE_SPEED, p2=40.0), 0)) == mavlink.MAV_RESULT_FAILED


def test_ardupilot_guided_change_speed_and_altitude():
    veh = vehicle("ardupilot")
    R = mavlink
    assert ack(veh.handle(cmd_long(R.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 40.0), 0)) == R.MAV_RESULT_UNSUPPORTED
    assert ack(veh.handle(cmd_int(R.MAV_CMD_GUIDED_CHANGE_SPEED, p2=70.0), 0)) == R.MAV_RESULT_DENIED
    assert ack(veh.handle(cmd_int(R.MAV_CMD_GUIDED_CHANGE_SPEED, p1=1, p2=40.0), 0)) == R.MAV_RESULT_DENIED
    assert ack(veh.handle(cmd_int(R.MAV_CMD_GUIDED_CHANGE_SPEED, p2=38.0), 0)) == R.MAV_RESULT_ACCEPTED
    veh.tick(10_000, state())
    assert veh.command()[0] == 38.0
    f = R.MAV_FRAME_GLOBAL_RELATIVE_ALT
    assert ack(veh.handle(cmd_int(R.MAV_CMD_GUIDED_CHANGE_ALTITUDE, frame=f, z=0.0), 0)) == R.MAV_RESULT_DENIED
    assert ack(veh.handle(cmd_int(R.MAV_CMD_GUIDED_CHANGE_ALTITUDE, frame=8, z=120.0), 0)) == R.MAV_RESULT_DENIED
    assert ack(veh.handle(cmd_int(R.MAV_CMD_GUIDED_CHANGE_ALTITUDE, frame=f, z=120.0), 0)) == R.MAV_RESULT_ACCEPTED
    veh.tick(20_000, state())
    assert veh.command()[2] == 120.0


# ---------------------------------------------------------------- PX4
def path_sp(n, e, psi, v, omega, alt=100.0, t_ms=0):
    a = v * omega
    return rt(mavlink.MAVLink_set_position_target_local_ned_message(
        t_ms, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 3072, n, e, -alt, v * math.cos(psi), v * math.sin(psi), 0,
        -a * math.sin(psi), a * math.cos(psi), 0, 0, 0))


def test_px4_identity_and_mode_encoding():
    veh = vehicle("px4")
    hb = veh.heartbeat()
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4 and hb.custom_mode == 6 << 16 == P.OFFBOARD
    assert P.HOLD == (4 << 16) | (3 << 24) and P.RETURN == (4 << 16) | (5 << 24)


def test_px4_follows_the_path_and_flies_trim_airspeed():
    veh = vehicle("px4")
    veh.handle(path_sp(0, 0, 0.0, 42.0, 0.1), 0)
    veh.tick(10_000, state())
    assert veh.command()[1] == pytest.approx(0.1, rel=1e-3)     # on the circle: v * curvature
    assert veh.command()[0] == 42.0
    # velocity magnitude never sets the speed; FW_AIRSPD_TRIM does (PARAM_SET -> PARAM_VALUE)
    veh.handle(path_sp(0, 0, 0.0, 55.0, 0.0), 20_000)
    veh.tick(30_000, state())
    assert veh.command()[0] == 42.0
    out = veh.handle(rt(mavlink.MAVLink_param_set_message(1, 1, b"FW_AIRSPD_TRIM", 47.5,
                                                          mavlink.MAV_PARAM_TYPE_REAL32)), 30_000)
    assert out[0].get_type() == "PARAM_VALUE" and out[0].param_value == 47.5
    veh.tick(40_000, state())
    assert veh.command()[0] == 47.5
    # DO_CHANGE_SPEED is acknowledged but has no effect in OFFBOARD
    assert ack(veh.handle(cmd_long(mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 30.0), 40_000)) == mavlink.MAV_RESULT_ACCEPTED
    veh.handle(path_sp(0, 0, 0.0, 42.0, 0.0), 50_000)
    veh.tick(60_000, state())
    assert veh.command()[0] == 47.5
    # off the path to the right: steers left, back to it
    veh.handle(path_sp(0, 0, 0.0, 42.0, 0.0), 60_000)
    veh.tick(70_000, state(e=20.0))
    assert veh.command()[1] < 0


def test_px4_offboard_loss_holds_and_reentry_needs_a_stream():
    veh = vehicle("px4")
    veh.handle(path_sp(0, 0, 0.0, 42.0, 0.0), 0)
    out = veh.tick(1_020_000, state())                # COM_OF_LOSS_T = 1 s without a setpoint
    assert veh.mode == P.HOLD and veh.counts["failsafe_events"] == 1
    assert any(m.get_type() == "HEARTBEAT" and m.custom_mode == P.HOLD for m in out)
    # setpoints again: PX4 stays in Hold; OFFBOARD refused until they streamed for 1 s
    t = 1_100_000
    veh.handle(path_sp(0, 0, 0.0, 42.0, 0.0), t)
    req = cmd_long(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
    assert ack(veh.handle(req, t)) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED and veh.mode == P.HOLD
    for k in range(1, 60):
        veh.handle(path_sp(0, 0, 0.0, 42.0, 0.0), t + k * 20_000)
    assert ack(veh.handle(req, t + 59 * 20_000)) == mavlink.MAV_RESULT_ACCEPTED and veh.mode == P.OFFBOARD
    # Return on COM_OBL_RC_ACT = 3
    veh.params["COM_OBL_RC_ACT"] = 3
    veh.tick(t + 59 * 20_000 + 1_100_000, state())
    assert veh.mode == P.RETURN


def test_px4_rejects_unsupported_frames_and_setpoint_type_bits():
    veh = vehicle("px4")
    n = veh.counts["rejected"]
    m = rt(mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_OFFSET_NED, 3072, 0, 0, -100, 42, 0, 0, 0, 0, 0, 0, 0))
    veh.handle(m, 0)
    loiter = rt(mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 12288 | 3072, 0, 0, -100, 42, 0, 0, 0, 0, 0, 0, 0))
    veh.handle(loiter, 0)
    assert veh.counts["rejected"] == n + 2
