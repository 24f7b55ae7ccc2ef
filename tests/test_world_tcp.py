"""ArduPilot SITL's TCP "serial 0" of each vehicle, 5760 + 10 i (issue #14; docs/sitl.md,
"Processes and ports"): a ground station (pymavlink, as MAVProxy connects) on TCP gets its
vehicle's stream and is answered; signed, each TCP frame is link 4's; an agent can fly its
vehicle over TCP."""
from __future__ import annotations

import json
import os
import time

from pymavlink import mavutil

from agent.link.signing import LINK_SERIAL0, LinkSigning, new_key_file
from simplant.mavlink_vehicle import MODE_GUIDED
from tools.launch import procs
from tools.launch.ports import tcp_block
from world_helpers import T, running_world

KEY = bytes(range(32))
ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


def _connect(port):
    return mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255, source_component=190)


def _heartbeat(conn, sysid, timeout=5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if m is not None and m.get_srcSystem() == sysid:
            return m
    return None


def test_each_vehicle_serves_its_serial0_on_tcp_5760_plus_10i():
    tcp = tcp_block(2)
    with running_world(n=2, tcp_base_port=tcp, setpoint_timeout=30.0) as (world, ports):
        c1, c2 = _connect(tcp), _connect(tcp + 10)
        try:
            hb1, hb2 = _heartbeat(c1, 1), _heartbeat(c2, 2)
            assert hb1 is not None and hb2 is not None
            assert hb1.type == T.MAV_TYPE_FIXED_WING and hb1.custom_mode == MODE_GUIDED
            assert c1.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=2).get_srcSystem() == 1
            c2.mav.command_long_send(2, 1, T.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            ack = c2.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
            assert ack is not None and ack.get_srcSystem() == 2 and ack.result == T.MAV_RESULT_ACCEPTED
            assert world.vehicles[1].counts["commands"] == 1 and world.vehicles[0].counts["commands"] == 0
        finally:
            c1.close()
            c2.close()
        time.sleep(0.2)
        assert [t["connections"] for t in world.tcp_summary] == [1, 1]
    assert [t["port"] for t in world.final["tcp"]] == [tcp, tcp + 10]


def test_signed_tcp_frames_are_link_4s_and_a_keyed_gcs_is_served():
    tcp = tcp_block(1)
    with running_world(n=1, tcp_base_port=tcp, key=KEY, setpoint_timeout=30.0) as (world, ports):
        c = _connect(tcp)
        try:
            LinkSigning(KEY, 0).attach(c.mav)           # MAVProxy's first link: link id 0
            hb = _heartbeat(c, 1)
            assert hb is not None and hb.get_signed() and hb.get_link_id() == LINK_SERIAL0
            c.mav.command_long_send(1, 1, T.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            ack = c.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
            assert ack is not None and ack.result == T.MAV_RESULT_ACCEPTED
        finally:
            c.close()
    assert world.final["signing"]["tcp"][0]["good"] >= 1


def test_an_agent_flies_its_vehicle_over_tcp(tmp_path):
    key = tmp_path / "fleet.key"
    new_key_file(key)
    tcp = tcp_block(1)
    ports = procs.pick_ports(1, defaults=False)
    world = procs.Child("world", procs.python_module(
        "simplant.world_cli", "--n", "1", "--base-port", str(ports["base"]), "--radio-port", str(ports["radio"]),
        "--tcp-base-port", str(tcp), "--duration", "6", "--json", "--key", str(key), "--setpoint-timeout", "30"),
        tmp_path, env=ENV)
    deadline = time.monotonic() + 30
    while procs.tcp_port_free(tcp) and time.monotonic() < deadline:
        time.sleep(0.1)
    agent = procs.Child("agent1", procs.python_module(
        "agent.cli", "--connect", f"tcp:127.0.0.1:{tcp}", "--sysid", "1", "--peer-radio", f"127.0.0.1:{ports['radio']}",
        "--key", str(key), "--startup-timeout", "30"), tmp_path, env=ENV)
    try:
        assert world.p.wait(timeout=60) == 0, world.stderr_text()
        assert agent.p.wait(timeout=20) == 0, agent.stderr_text()
    finally:
        procs.stop_all([world, agent], grace=2)
    summary = json.loads(world.out_path.read_text().strip().splitlines()[-1])
    v = summary["vehicles"][0]
    assert v["setpoints"] > 100 and v["failsafe_events"] == 0, v
    assert summary["tcp"][0]["connections"] == 1
    assert "in control" in agent.stderr_text()
    assert summary["signing"]["tcp"][0]["good"] > 100
    assert sum(summary["signing"]["tcp"][0][r] for r in ("unsigned", "bad_signature", "wrong_link")) == 0
