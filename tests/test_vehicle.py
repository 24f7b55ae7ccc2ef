"""simplant.mavlink_vehicle without sockets: messages in (decoded by pymavlink from bytes a
ground station's encoder packed), messages out (decoded again from the vehicle's encoder)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from simplant.mavlink_vehicle import MODE_CRUISE, MODE_GUIDED, MavlinkVehicle, VehicleConfig, mavlink
from simplant.vehicle_telemetry import VehicleState

HOME = (-35.363261, 149.165230, 584.0)
GCS = mavlink.MAVLink(None, 255, 190)
AGENT_MASK = (mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
              | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
              | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
              | mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE)
ALL_IGNORED = 0b110111111111


def wire(msg, enc=GCS):
    """Pack with ``enc`` and decode with a fresh parser, as the world does."""
    p = mavlink.MAVLink(None)
    return p.parse_buffer(msg.pack(enc))[0]


def state(psi=0.0, v=42.0, alt=100.0):
    return VehicleState(np.array([0.0, 0.0, -alt]), psi, v, 0.0, 0.0, 0.0, -353632610, 1491652300,
                        int((HOME[2] + alt) * 1000), int(alt * 1000))


def make(sysid=2, timeout=1.0):
    veh = MavlinkVehicle(VehicleConfig(sysid=sysid, home=HOME, setpoint_timeout=timeout), 42.0, 100.0, 0.0)
    veh.tick(0, state())
    return veh


def decode(veh, msgs):
    """Encode the vehicle's output and decode it with a plain parser (checks it is MAVLink 2)."""
    out = []
    for m in msgs:
        b = veh.encode(m)
        assert b[0] == 0xFD  # MAVLink 2 start byte
        d = mavlink.MAVLink(None).parse_buffer(b)[0]
        assert (d.get_srcSystem(), d.get_srcComponent()) == (veh.sysid, 1)
        out.append(d)
    return out


def cmd(veh, command, *params, target=2, use_int=False):
    p = list(params) + [0.0] * (7 - len(params))
    if use_int:
        m = GCS.command_int_encode(target, 1, 0, command, 0, 0, *p[:4], int(p[4]), int(p[5]), p[6])
    else:
        m = GCS.command_long_encode(target, 1, command, 0, *p)
    return decode(veh, veh.handle(wire(m), veh.t_us))


def local_sp(vx=0.0, vy=0.0, z=-100.0, yaw_rate=0.0, yaw=0.0, mask=AGENT_MASK, frame=1, target=2):
    return wire(GCS.set_position_target_local_ned_encode(0, target, 1, frame, mask, 0, 0, z, vx, vy,
                                                         0, 0, 0, 0, yaw, yaw_rate))


def test_heartbeat_and_default_stream_rates():
    veh = make(timeout=100.0)
    counts = {}
    for k in range(1, 1001):  # 10 s at 100 Hz
        for m in decode(veh, veh.tick(k * 10_000, state())):
            counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    hb = decode(veh, [veh.heartbeat()])[0]
    assert hb.type == mavlink.MAV_TYPE_FIXED_WING and hb.autopilot == mavlink.MAV_AUTOPILOT_GENERIC
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED and hb.custom_mode == MODE_GUIDED
    # 10 s at the default rates (ticks at 0..10 s inclusive: one extra of each)
    expected = {"HEARTBEAT": 10, "SYS_STATUS": 10, "SYSTEM_TIME": 10, "GPS_RAW_INT": 50,
                "ATTITUDE": 100, "VFR_HUD": 40, "GLOBAL_POSITION_INT": 500}
    for name, n in expected.items():
        assert counts[name] == n, (name, counts[name])


def test_every_command_gets_one_ack_with_the_right_result():
    veh = make()
    R = mavlink
    cases = [
        ((R.MAV_CMD_COMPONENT_ARM_DISARM, 1), R.MAV_RESULT_ACCEPTED),
        ((R.MAV_CMD_COMPONENT_ARM_DISARM, 0), R.MAV_RESULT_DENIED),       # in flight, no force
        ((R.MAV_CMD_COMPONENT_ARM_DISARM, 7), R.MAV_RESULT_DENIED),
        ((R.MAV_CMD_DO_SET_MODE, 1, MODE_CRUISE), R.MAV_RESULT_ACCEPTED),
        ((R.MAV_CMD_DO_SET_MODE, 1, 3), R.MAV_RESULT_DENIED),             # AUTO: not emulated
        ((R.MAV_CMD_DO_SET_MODE, 0, MODE_GUIDED), R.MAV_RESULT_DENIED),   # no custom-mode flag
        ((R.MAV_CMD_DO_SET_MODE, 1, MODE_GUIDED), R.MAV_RESULT_ACCEPTED),
        ((R.MAV_CMD_SET_MESSAGE_INTERVAL, 74, 50_000), R.MAV_RESULT_ACCEPTED),
        ((R.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 50_000), R.MAV_RESULT_DENIED),
        ((R.MAV_CMD_SET_MESSAGE_INTERVAL, 74, -7), R.MAV_RESULT_DENIED),
        ((R.MAV_CMD_GET_MESSAGE_INTERVAL, 74), R.MAV_RESULT_ACCEPTED),
        ((R.MAV_CMD_REQUEST_MESSAGE, R.MAVLINK_MSG_ID_AUTOPILOT_VERSION), R.MAV_RESULT_ACCEPTED),
        ((R.MAV_CMD_REQUEST_MESSAGE, 33), R.MAV_RESULT_ACCEPTED),
        ((R.MAV_CMD_REQUEST_MESSAGE, 9999), R.MAV_RESULT_DENIED),
        ((R.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1), R.MAV_RESULT_ACCEPTED),
        ((R.MAV_CMD_NAV_TAKEOFF,), R.MAV_RESULT_UNSUPPORTED),
        ((R.MAV_CMD_DO_REPOSITION,), R.MAV_RESULT_UNSUPPORTED),
        ((R.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196), R.MAV_RESULT_ACCEPTED),  # forced disarm
    ]
    for use_int in (False, True):
        veh = make()
        for args, result in cases:
            out = cmd(veh, *args, use_int=use_int)
            acks = [m for m in out if m.get_type() == "COMMAND_ACK"]
            assert len(acks) == 1 and acks[0].command == args[0] and acks[0].result == result, (args, acks)
            assert (acks[0].target_system, acks[0].target_component) == (255, 190)
    assert not veh.armed
    assert veh.counts["commands"] == len(cases)


def test_command_side_effects():
    veh = make()
    out = cmd(veh, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    av = [m for m in out if m.get_type() == "AUTOPILOT_VERSION"][0]
    assert av.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    out = cmd(veh, mavlink.MAV_CMD_DO_SET_MODE, 1, MODE_CRUISE)
    assert [m.custom_mode for m in out if m.get_type() == "HEARTBEAT"] == [MODE_CRUISE]
    # VFR_HUD at 20 Hz, ATTITUDE off, then GET_MESSAGE_INTERVAL reports both
    cmd(veh, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 74, 50_000)
    cmd(veh, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 30, -1)
    names = [m.get_type() for k in range(1, 101) for m in veh.tick(k * 10_000, state())]
    # one at once, then every 50 ms of the (0, 1] s window
    assert names.count("VFR_HUD") == 21 and names.count("ATTITUDE") == 0
    out = cmd(veh, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 30)
    assert [m.interval_us for m in out if m.get_type() == "MESSAGE_INTERVAL"] == [-1]
    cmd(veh, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 0)  # back to the default (10 Hz)
    assert veh.interval_us[30] == 100_000


def test_a_requested_stream_joins_the_grid_of_its_interval():
    """A rate asked for mid-flight starts on the interval's grid from t = 0, not at the request:
    ATTITUDE asked at 50 Hz at t = 10 ms (between two 50 Hz slots) goes out in the same ticks as
    the 50 Hz GLOBAL_POSITION_INT (ArduPilot sends equal-interval streams from one bucket), so
    one tick's messages make one datagram; started at the request it went out at 10, 30, 50 ms."""
    veh = make()
    veh.tick(10_000, state())
    cmd(veh, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 20_000)
    seen = {"ATTITUDE": [], "GLOBAL_POSITION_INT": []}
    for k in range(2, 31):                                     # 20 .. 300 ms, 100 Hz ticks
        for m in veh.tick(k * 10_000, state()):
            if m.get_type() in seen:
                seen[m.get_type()].append(k * 10)
    assert seen["ATTITUDE"] == list(range(20, 301, 20))
    assert seen["ATTITUDE"] == seen["GLOBAL_POSITION_INT"]


def test_commands_for_another_system_are_not_acked_but_counted():
    veh = make()
    assert cmd(veh, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=5) == []
    assert veh.counts["rejected"] == 1
    assert len(cmd(veh, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=0)) >= 1  # broadcast


def test_setpoint_maps_to_speed_turn_altitude():
    veh = make()
    out = veh.handle(local_sp(vx=30.0, vy=40.0, z=-150.0, yaw_rate=0.2), 0)
    assert out == []                               # the agent's mask: nothing to report
    np.testing.assert_allclose(veh.command(), [50.0, 0.2, 150.0])
    veh.handle(local_sp(vx=44.0, z=10.0, yaw_rate=-0.1, frame=mavlink.MAV_FRAME_BODY_OFFSET_NED), 0)
    np.testing.assert_allclose(veh.command(), [44.0, -0.1, 90.0])  # z relative to the current 100 m
    g = wire(GCS.set_position_target_global_int_encode(0, 2, 1, mavlink.MAV_FRAME_GLOBAL_INT, AGENT_MASK,
                                                       0, 0, HOME[2] + 120.0, 0.0, 35.0, 0, 0, 0, 0, 0, 0.05))
    veh.handle(g, 0)
    np.testing.assert_allclose(veh.command(), [35.0, 0.05, 120.0])
    g = wire(GCS.set_position_target_global_int_encode(0, 2, 1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                                       AGENT_MASK, 0, 0, 80.0, 0, 0, 0, 0, 0, 0, 0, 0.0))
    veh.handle(g, 0)
    assert veh.command()[2] == pytest.approx(80.0)


def test_type_mask_honoured_exactly():
    veh = make()
    veh.handle(local_sp(vx=40.0, vy=0.0, z=-100.0, yaw_rate=0.1), 0)
    T = mavlink
    # ignore yaw_rate (and yaw) -> the velocity's course is held (north here: no turn, issue #14);
    # ignore velocity -> speed unchanged; ignore z -> alt unchanged
    veh.handle(local_sp(vx=55.0, z=-100.0, yaw_rate=0.4,
                        mask=AGENT_MASK | T.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE), 0)
    np.testing.assert_allclose(veh.command(), [55.0, 0.0, 100.0])
    veh.handle(local_sp(vx=20.0, vy=20.0, z=-100.0, yaw_rate=0.3,
                        mask=AGENT_MASK | T.POSITION_TARGET_TYPEMASK_VX_IGNORE | T.POSITION_TARGET_TYPEMASK_VY_IGNORE), 0)
    np.testing.assert_allclose(veh.command(), [55.0, 0.3, 100.0])
    veh.handle(local_sp(vx=30.0, vy=0.0, z=-250.0, yaw_rate=0.0,
                        mask=AGENT_MASK | T.POSITION_TARGET_TYPEMASK_Z_IGNORE), 0)
    np.testing.assert_allclose(veh.command(), [30.0, 0.0, 100.0])
    # only vy used: speed = |vy|
    veh.handle(local_sp(vx=99.0, vy=-33.0, mask=AGENT_MASK | T.POSITION_TARGET_TYPEMASK_VX_IGNORE
                        | T.POSITION_TARGET_TYPEMASK_Z_IGNORE | T.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE), 0)
    np.testing.assert_allclose(veh.command(), [33.0, 0.0, 100.0])
    # yaw (heading hold) when yaw_rate is masked: omega = 0.5 * wrap(yaw - psi)
    veh.handle(local_sp(vx=30.0, yaw=0.4, mask=(AGENT_MASK & ~T.POSITION_TARGET_TYPEMASK_YAW_IGNORE)
                        | T.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE | T.POSITION_TARGET_TYPEMASK_Z_IGNORE), 0)
    assert veh.command()[1] == pytest.approx(0.2)
    # everything ignored: not a setpoint at all (rejected, does not feed the failsafe timer)
    n = veh.counts["setpoints"]
    veh.handle(local_sp(mask=ALL_IGNORED), 0)
    assert veh.counts["setpoints"] == n and veh.counts["rejected"] == 1


def test_unsupported_fields_reported_once():
    veh = make()
    texts = lambda out: [m.text for m in decode(veh, out) if m.get_type() == "STATUSTEXT"]
    out = veh.handle(local_sp(vx=40.0, yaw_rate=0.1, mask=0), 0)   # everything "used"
    assert texts(out) == ["setpoint ignores x,y,vz,afx,afy,afz,yaw"]
    np.testing.assert_allclose(veh.command(), [40.0, 0.1, 100.0])  # the supported part applies
    assert texts(veh.handle(local_sp(vx=40.0, yaw_rate=0.1, mask=0), 0)) == []  # once only
    g = wire(GCS.set_position_target_global_int_encode(0, 2, 1, 6, AGENT_MASK & ~3, 1, 2, 100.0, 40, 0,
                                                       0, 0, 0, 0, 0, 0.0))
    assert texts(veh.handle(g, 0)) == ["setpoint ignores lat,lon"]
    assert texts(veh.handle(local_sp(frame=mavlink.MAV_FRAME_GLOBAL), 0)) == ["setpoint: MAV_FRAME 0 unsupported"]


def test_bad_setpoints_rejected():
    veh = make()
    veh.handle(local_sp(vx=40.0, yaw_rate=0.1), 0)
    u = veh.command()
    for bad in (local_sp(vx=float("nan")), local_sp(yaw_rate=float("inf")), local_sp(target=7),
                local_sp(frame=mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT)):
        veh.handle(bad, 0)
    assert veh.counts["rejected"] == 4 and veh.counts["setpoints"] == 1
    np.testing.assert_array_equal(veh.command(), u)
    cmd(veh, mavlink.MAV_CMD_DO_SET_MODE, 1, MODE_CRUISE)            # not GUIDED: setpoints refused
    veh.handle(local_sp(vx=30.0), 0)
    assert veh.counts["setpoints"] == 1
    # NaN where the command needs an integer: rejected, not raised, and still acked? no: dropped
    out = veh.handle(wire(GCS.command_long_encode(2, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, float("nan"),
                                                  0, 0, 0, 0, 0, 0)), 0)
    assert out == [] and veh.counts["rejected"] == 6


def test_failsafe_engages_after_timeout_and_releases():
    veh = make(timeout=1.0)
    dt = 10_000
    veh.handle(local_sp(vx=45.0, z=-100.0, yaw_rate=0.15), 50 * dt)   # last setpoint at 0.5 s
    engaged_at, msgs = None, []
    for k in range(51, 400):
        out = decode(veh, veh.tick(k * dt, state(psi=0.3)))
        if veh.failsafe and engaged_at is None:
            engaged_at, msgs = k * dt, out
    assert engaged_at == 1_510_000   # first tick later than 0.5 s + 1 s: within timeout + one step
    assert [m.custom_mode for m in msgs if m.get_type() == "HEARTBEAT"] == [MODE_CRUISE]
    assert any(m.get_type() == "STATUSTEXT" and "Failsafe" in m.text for m in msgs)
    v, w, alt = veh.command()
    assert v == 45.0 and alt == pytest.approx(100.0) and w == pytest.approx(0.0)  # holds psi 0.3
    assert veh.command()[1] == 0.0
    veh.tick(400 * dt, state(psi=0.5))              # blown off course: heading hold steers back
    assert veh.command()[1] == pytest.approx(0.5 * (0.3 - 0.5))
    out = decode(veh, veh.handle(local_sp(vx=45.0, z=-100.0, yaw_rate=0.15), 401 * dt))
    assert not veh.failsafe and [m.custom_mode for m in out if m.get_type() == "HEARTBEAT"] == [MODE_GUIDED]
    assert veh.counts["failsafe_events"] == 1 and veh.command()[1] == pytest.approx(0.15)


def test_telemetry_units():
    veh = make()
    s = state(psi=math.radians(270.0), v=40.0)._replace(climb=2.0, phi=0.3, omega=-0.1)
    out = {m.get_type(): m for m in decode(veh, veh.tick(20_000, s) + [veh.message(i) for i in (24, 30, 74)])}
    gpi = out["GLOBAL_POSITION_INT"]
    assert gpi.time_boot_ms == 20 and gpi.hdg == 27000 and gpi.vx == 0 and gpi.vy == -4000 and gpi.vz == -200
    assert gpi.relative_alt == 100_000 and gpi.alt == int((HOME[2] + 100) * 1000)
    att = out["ATTITUDE"]
    assert att.yaw == pytest.approx(-math.pi / 2) and att.roll == pytest.approx(0.3) and att.yawspeed == pytest.approx(-0.1)
    assert out["VFR_HUD"].heading == 270 and out["VFR_HUD"].groundspeed == pytest.approx(40.0)
    assert out["GPS_RAW_INT"].fix_type == 3 and out["GPS_RAW_INT"].cog == 27000
