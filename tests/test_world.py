"""simplant.world over loopback UDP: a ground station (pymavlink mavutil) and scripted agents
(plain pymavlink encoders on UDP sockets, tests/world_helpers.py) against an in-process world
thread. Hostile input: tests/test_world_fuzz.py; the command line: tests/test_world_cli.py."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

from simplant.airframes import make_airframe
from simplant.mavlink_vehicle import MODE_CRUISE, MODE_GUIDED
from world_helpers import AGENT_MASK, SCN, T, agents, free_ports, lockstep, running_world


def test_ground_station_sees_every_vehicle_and_gets_acks():
    from pymavlink import mavutil
    n = 3
    ports = free_ports(n + 2)
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{ports[n + 1]}", source_system=255,
                                     source_component=190)
    try:
        with running_world(n=n, gcs=("127.0.0.1", ports[n + 1]), setpoint_timeout=30.0):
            seen, deadline = set(), time.monotonic() + 5
            while len(seen) < 2 * n and time.monotonic() < deadline:
                m = gcs.recv_match(type=["HEARTBEAT", "GLOBAL_POSITION_INT"], blocking=True, timeout=0.5)
                if m is not None:
                    assert m.get_srcComponent() == 1
                    if m.get_type() == "HEARTBEAT":
                        assert m.type == T.MAV_TYPE_FIXED_WING and m.custom_mode == MODE_GUIDED
                    seen.add((m.get_type(), m.get_srcSystem()))
            assert seen == {(t, s) for t in ("HEARTBEAT", "GLOBAL_POSITION_INT") for s in (1, 2, 3)}
            results = {}
            for command, p1, p2 in [(T.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0), (T.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0),
                                    (T.MAV_CMD_NAV_TAKEOFF, 0, 0), (T.MAV_CMD_DO_SET_MODE, 1, MODE_CRUISE)]:
                gcs.mav.command_long_send(2, 1, command, 0, p1, p2, 0, 0, 0, 0, 0)
                ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=2)
                assert ack is not None and ack.get_srcSystem() == 2 and ack.command == command
                results[(command, p1)] = ack.result
            assert list(results.values()) == [T.MAV_RESULT_ACCEPTED, T.MAV_RESULT_DENIED,
                                              T.MAV_RESULT_UNSUPPORTED, T.MAV_RESULT_ACCEPTED]
            hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=2,
                                condition="HEARTBEAT.get_srcSystem() == 2 and HEARTBEAT.custom_mode == 7")
            assert hb is not None
    finally:
        gcs.close()


def test_vehicle_port_acks_and_own_sysid_only():
    with running_world(n=2, setpoint_timeout=30.0) as (world, ports), agents(ports, 2) as ags:
        a = ags[1]
        hb = a.wait(lambda m: m.get_type() == "HEARTBEAT")
        assert hb.get_srcSystem() == 2
        a.send(a.enc.command_long_encode(2, 1, T.MAV_CMD_REQUEST_MESSAGE, 0,
                                         T.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0))
        a.send(a.enc.command_int_encode(2, 1, 0, T.MAV_CMD_DO_SET_MODE, 0, 0, 1, 3, 0, 0, 0, 0, 0))
        acks = [a.wait(lambda m: m.get_type() == "COMMAND_ACK") for _ in range(2)]
        assert [(k.command, k.result) for k in acks] == [(512, T.MAV_RESULT_ACCEPTED), (176, T.MAV_RESULT_DENIED)]
        for _ in range(20):
            assert all(m.get_srcSystem() == 2 for m in a.recv(0.5))


def test_lockstep_turn_rate_speed_and_ignored_fields():
    """10 s: sysid 1 turns at 0.15 rad/s and speeds up to 48 m/s; sysid 2 asks 1.0 rad/s and gets
    the airframe's limit; sysid 3's yaw_rate and velocity are masked out, so it flies straight."""
    ignore = AGENT_MASK | T.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE | T.POSITION_TARGET_TYPEMASK_VX_IGNORE \
        | T.POSITION_TARGET_TYPEMASK_VY_IGNORE
    cmds = {1: (48.0, 0.15, AGENT_MASK), 2: (42.0, 1.0, AGENT_MASK), 3: (55.0, 0.3, ignore)}
    with running_world(n=3, lockstep=True) as (world, ports), agents(ports, 3) as ags:
        traj = lockstep(ags, 501, lambda k, s: cmds[s])
    tr = {s: [r for r in traj if r[1] == s] for s in (1, 2, 3)}
    # time_boot_ms advances exactly by the guidance period
    assert [r[0] for r in tr[1]] == [20 * k for k in range(501)]
    hdg = {s: np.unwrap(np.radians([r[5] / 100 for r in tr[s]])) for s in tr}
    rate = {s: (hdg[s][500] - hdg[s][250]) / 5.0 for s in tr}   # 5..10 s: steady turn
    speed = {s: math.hypot(tr[s][500][6], tr[s][500][7]) / 100 for s in tr}
    limit = float(make_airframe(SCN.airframe).turn_rate_limit(42.0))
    assert rate[1] == pytest.approx(0.15, rel=0.01) and speed[1] == pytest.approx(48.0, abs=0.3)
    assert rate[2] == pytest.approx(limit, rel=0.02) and limit < 0.5
    assert abs(hdg[3][500] - hdg[3][0]) < 1e-3 and speed[3] == pytest.approx(42.0, abs=0.05)
    s = world.final["vehicles"]
    assert [v["setpoints"] for v in s] == [501] * 3 and world.final["periods"] == 501


def test_lockstep_waits_for_every_setpoint_and_marker():
    with running_world(n=2, lockstep=True, resend=0.1) as (world, ports), agents(ports, 2) as ags:
        a1, a2 = ags
        a1.gpi(0), a2.gpi(0)
        a1.marker(0), a1.setpoint(0, 42, 0)
        a2.marker(0)                                # marker without its setpoint
        time.sleep(0.4)
        assert world.t_us == 0 and world.periods == 0
        assert a2.gpi(0, timeout=1).time_boot_ms == 0   # repeated to the one that did not answer
        a2.setpoint(0, 42, 0)
        assert a1.gpi(20).time_boot_ms == 20 and a2.gpi(20).time_boot_ms == 20
        assert world.t_us == 20_000 and world.steps == 2  # one guidance period = 2 RK4 steps
        a2.marker(20), a2.setpoint(20, 42, 0)
        a1.setpoint(20, 42, 0)                      # setpoint without its marker
        a1.marker(10)                               # a marker for the wrong step does not count
        time.sleep(0.3)
        assert world.t_us == 20_000
        a1.marker(20)
        assert a1.gpi(40).time_boot_ms == 40 and world.steps == 4


def test_lockstep_runs_are_identical():
    def policy(k, s):
        return 40.0 + 5.0 * math.sin(0.01 * k + s), 0.2 * math.sin(0.02 * k * s), AGENT_MASK

    runs = []
    for _ in range(2):
        with running_world(n=2, lockstep=True) as (world, ports), agents(ports, 2) as ags:
            traj = lockstep(ags, 150, policy)
        runs.append((traj, world.X.copy()))
    assert runs[0][0] == runs[1][0]
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


def test_radio_relays_within_range_only():
    with running_world(n=3, radio_range=40.0, setpoint_timeout=30.0) as (world, ports), \
            agents(ports, 3) as ags:
        for a in ags:                               # register each agent's radio address
            a.radio_send(a.enc.heartbeat_encode(18, 8, 0, 0, 4))
        time.sleep(0.2)
        [a.radio.recv(0) if False else None for a in ags]
        for a in ags:                               # drain the heartbeats relayed so far
            while a.recv(0.05, a.radio):
                pass
        a1 = ags[0]
        a1.radio_send(a1.enc.global_position_int_encode(1234, 1, 2, 3, 4, 0, 0, 0, 0))
        a1.marker(1234)                              # markers are never relayed
        got2 = ags[1].wait(lambda m: True, timeout=1.0, sock=ags[1].radio)
        assert got2.get_type() == "GLOBAL_POSITION_INT" and got2.get_srcSystem() == 1
        assert got2.time_boot_ms == 1234
        assert ags[2].wait(lambda m: True, timeout=0.3, sock=ags[2].radio) is None  # 60 m away
        assert ags[1].wait(lambda m: True, timeout=0.2, sock=ags[1].radio) is None  # no marker
        a1.radio.sendto(b"\xfd\x09garbage" + bytes(20), ("127.0.0.1", ports[3]))
        time.sleep(0.1)
        c = world.radio.counts
        assert c["out_of_range"] >= 1 and c["relayed"] >= 1 and c["rejected"] >= 1
        assert world.radio.marker_ms == {1: 1234}


def test_failsafe_engages_within_timeout_plus_one_period_and_releases():
    timeout = 0.3
    with running_world(n=1, setpoint_timeout=timeout, radio_port=None) as (world, ports), \
            agents(ports, 1, radio=False) as (a,):
        last_sp = None
        t_end = time.monotonic() + 0.5
        while time.monotonic() < t_end:             # answer every position at the guidance rate
            g = a.wait(lambda m: m.get_type() == "GLOBAL_POSITION_INT")
            last_sp = g.time_boot_ms
            a.setpoint(g.time_boot_ms, 42.0, 0.05)
        seen_gpi, fs = last_sp, None
        deadline = time.monotonic() + 3
        while fs is None and time.monotonic() < deadline:
            for m in a.recv(0.5):
                if m.get_type() == "GLOBAL_POSITION_INT":
                    seen_gpi = m.time_boot_ms
                elif m.get_type() == "STATUSTEXT" and "Failsafe" in m.text:
                    fs = seen_gpi
        assert fs is not None, "no failsafe report"
        hb = a.wait(lambda m: m.get_type() == "HEARTBEAT", timeout=2)
        assert hb.custom_mode == MODE_CRUISE and hb.system_status == T.MAV_STATE_CRITICAL
        # engaged (in simulated time) after the timeout and within timeout + one guidance period
        # (+ one 20 ms position-stamp granularity on each end of the measurement)
        assert timeout * 1000 - 20 <= fs - last_sp <= timeout * 1000 + 20 + 20, (fs, last_sp)
        g = a.wait(lambda m: m.get_type() == "GLOBAL_POSITION_INT")
        a.setpoint(g.time_boot_ms, 42.0, 0.05)
        hb = a.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == MODE_GUIDED, timeout=1)
        assert hb is not None and not world.vehicles[0].failsafe
        assert world.vehicles[0].counts["failsafe_events"] == 1
