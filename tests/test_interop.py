"""Real ground tools see a simplant vehicle while an agent flies it: MAVProxy and MAVSDK
(interop extra, docs/hardware.md). Each skips, naming the package, when it is not installed.
Loopback only, free ports, every child bounded in time and stopped."""
from __future__ import annotations

import importlib.util
import os
import shutil
import sys
import time

import pytest
from pymavlink import mavutil

from tools.launch import procs

ENV = {"OMP_NUM_THREADS": "1"}


def fleet_of_one(tmp, autopilot, gcs_port):
    ports = procs.pick_ports(1, defaults=False)
    agent = procs.Child("agent1", procs.python_module(
        "agent.cli", "--connect", f"udpin:127.0.0.1:{ports['vehicles'][0]}", "--sysid", "1",
        "--peer-radio", f"127.0.0.1:{ports['radio']}", "--silence-timeout", "3", "--startup-timeout", "30"),
        tmp, env=ENV)
    assert procs.wait_for_text(agent, "up:", 60), agent.stderr_text()
    world = procs.Child("world", procs.python_module(
        "simplant.world_cli", "--n", "1", "--base-port", str(ports["base"]), "--radio-port", str(ports["radio"]),
        "--duration", "40", "--autopilot", autopilot, "--gcs", f"udpout:127.0.0.1:{gcs_port}"), tmp, env=ENV)
    return world, agent


@pytest.mark.skipif(shutil.which("mavproxy.py") is None and importlib.util.find_spec("MAVProxy") is None,
                    reason="MAVProxy not installed (pip install -e .[interop] or pip install mavproxy)")
def test_mavproxy_sees_position_mode_and_armed(tmp_path):
    gcs, fwd = procs.free_udp_port(), procs.free_udp_port()
    world, agent = fleet_of_one(tmp_path, "ardupilot", gcs)
    mp_cmd = [sys.executable, "-m", "MAVProxy.mavproxy"] if importlib.util.find_spec("MAVProxy") else ["mavproxy.py"]
    mp = procs.Child("mavproxy", [*mp_cmd, f"--master=udpin:127.0.0.1:{gcs}", f"--out=udpout:127.0.0.1:{fwd}",
                                  "--non-interactive", "--daemon", "--default-modules=", "--state-basedir",
                                  str(tmp_path), "--logfile", str(tmp_path / "mav.tlog")], tmp_path, env=ENV)
    listener = mavutil.mavlink_connection(f"udpin:127.0.0.1:{fwd}", source_system=250)
    seen = {}
    try:
        assert procs.wait_for_text(agent, "in control", 40), agent.stderr_text()
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and len(seen) < 2:
            m = listener.recv_match(type=["HEARTBEAT", "GLOBAL_POSITION_INT"], blocking=True, timeout=0.5)
            if m is not None and m.get_srcSystem() == 1 and m.get_srcComponent() == 1:
                seen[m.get_type()] = m
        assert set(seen) == {"HEARTBEAT", "GLOBAL_POSITION_INT"}, (seen, mp.stderr_text()[-800:])
        hb = seen["HEARTBEAT"]
        assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert mavutil.mode_string_v10(hb) == "GUIDED"
        assert hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert abs(seen["GLOBAL_POSITION_INT"].relative_alt / 1000.0 - 100.0) < 20.0
        assert mp.p.poll() is None                               # MAVProxy kept running
    finally:
        listener.close()
        procs.stop_all([mp, world, agent], grace=3)
    for c in (mp, world, agent):
        assert not procs.alive(c.pid)


def _mavsdk_native():
    """MAVSDK-Python >= 4 is the native binding (Mavsdk, plugins.telemetry); older = gRPC."""
    if importlib.util.find_spec("mavsdk") is None:
        return None
    try:
        from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: F401
        from mavsdk.plugins.telemetry import Telemetry  # noqa: F401
        return True
    except ImportError:
        return False


@pytest.mark.skipif(_mavsdk_native() is None,
                    reason="MAVSDK not installed (pip install -e .[interop] or pip install mavsdk)")
@pytest.mark.skipif(_mavsdk_native() is False, reason="mavsdk < 4 (gRPC API) installed; the test uses mavsdk >= 4")
def test_mavsdk_sees_position_mode_and_armed(tmp_path):
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.telemetry import FlightMode, Telemetry
    gcs = procs.free_udp_port()
    world, agent = fleet_of_one(tmp_path, "px4", gcs)
    sdk = None
    try:
        assert procs.wait_for_text(agent, "in control", 40), agent.stderr_text()
        sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        sdk.add_any_connection(f"udpin://127.0.0.1:{gcs}")
        system = sdk.first_autopilot(timeout_s=15.0)
        assert system is not None, "MAVSDK found no autopilot"
        tel = Telemetry(system)
        deadline = time.monotonic() + 15
        pos = armed = mode = None
        while time.monotonic() < deadline:
            pos, armed, mode = tel.position(), tel.armed(), tel.flight_mode()
            if armed and mode != FlightMode.UNKNOWN and abs(pos.latitude_deg) > 1.0:
                break
            time.sleep(0.2)
        assert system.get_system_id() == 1
        assert armed is True and mode == FlightMode.OFFBOARD, (armed, mode)
        assert abs(pos.relative_altitude_m - 100.0) < 20.0
    finally:
        procs.stop_all([world, agent], grace=3)
        del sdk
    for c in (world, agent):
        assert not procs.alive(c.pid)


def test_serial_link_over_a_pty():
    """uav-agent's serial path (/dev/...,BAUD through pymavlink/pyserial) on a pty pair."""
    pytest.importorskip("serial", reason="pyserial not installed (pymavlink needs it for serial links)")
    import select
    from agent.adapters import Command, State, make_adapter
    from agent.link.vehicle import VehicleLink, mavlink
    master, slave = os.openpty()
    link = VehicleLink(f"{os.ttyname(slave)},921600", 1)
    try:
        enc = mavlink.MAVLink(None, 1, 1)                  # the autopilot's side of the wire
        os.write(master, enc.heartbeat_encode(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                              mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 15, 4).pack(enc))
        got, deadline = [], time.monotonic() + 5
        while not got and time.monotonic() < deadline:
            got = [m for m in link.poll() if m.get_type() == "HEARTBEAT"]
            time.sleep(0.02)
        assert got and got[0].custom_mode == 15 and got[0].get_srcSystem() == 1
        ad = make_adapter("ardupilot", 1)
        for m in ad.messages(Command(40, 42.0, 0.1, 100.0), State((0, 0, -100), 0.0, 42.0, 684.0)):
            link.send(m)
        parser, seen, deadline = mavlink.MAVLink(None), [], time.monotonic() + 5
        while len(seen) < 3 and time.monotonic() < deadline:
            if select.select([master], [], [], 0.2)[0]:
                seen += [m.get_type() for m in parser.parse_buffer(os.read(master, 4096)) or []]
        assert seen == ["COMMAND_INT", "COMMAND_INT", "SET_ATTITUDE_TARGET"], seen
    finally:
        link.close()
        os.close(master)
        try:
            os.close(slave)
        except OSError:
            pass
