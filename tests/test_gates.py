"""Safety gates (agent/gates.py): each gate refuses or hands back control when its condition is
broken; the agent never arms or changes mode unasked; on a hand-back it stops streaming at once.
Pure tests first, then two bounded SITL runs (loopback, free ports, no process left)."""
from __future__ import annotations

import json
import signal
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from agent.adapters import State, mavlink
from agent.adapters.control import HardwareControl, HardwareOptions
from agent.gates import (Fence, Observed, SafetyConfig, SafetyGate, mode_number, point_in_polygon,
                          px4_set_mode_params)
from tools.launch import procs

ENV = {"OMP_NUM_THREADS": "1"}
GOOD = dict(armed=True, custom_mode=15, fix_type=3, pos=(0.0, 0.0, -100.0), clock=True)


def gate(**kw):
    return SafetyGate(SafetyConfig(**{"autopilot": "ardupilot", **kw}))


def obs(**kw):
    return Observed(**{**GOOD, **kw})


# ---------------------------------------------------------------- pure gates
def test_all_good_passes():
    assert gate(fence=Fence(radius=500.0), alt_min=50, alt_max=150).preflight(obs()).ok


@pytest.mark.parametrize("kw, needle", [
    (dict(fix_type=2), "fix_type 2"),
    (dict(fix_type=None), "fix_type None"),
    (dict(pos=(600.0, 0.0, -100.0)), "geofence"),
    (dict(pos=(0.0, 0.0, -200.0)), "altitude 200.0"),
    (dict(pos=(0.0, 0.0, -20.0)), "altitude 20.0"),
    (dict(custom_mode=12), "mode LOITER, expected GUIDED"),
    (dict(armed=False), "disarmed"),
    (dict(armed=None, custom_mode=None), "no HEARTBEAT"),
])
def test_each_preflight_gate_refuses(kw, needle):
    v = gate(fence=Fence(radius=500.0), alt_min=50, alt_max=150).preflight(obs(**kw))
    assert not v.ok and any(needle in r for r in v.reasons), v
    assert v.action is None                      # never arm / switch without the flag


def test_arm_and_mode_only_with_their_flags():
    assert gate(allow_arm=True).preflight(obs(armed=False)).action == "arm"
    assert gate(set_mode=True).preflight(obs(custom_mode=12)).action == "set_mode"
    # PX4: OFFBOARD needs the setpoint stream first, so streaming is allowed before the switch
    g = SafetyGate(SafetyConfig(autopilot="px4"))
    v = g.preflight(obs(custom_mode=mode_number("px4", "HOLD")))
    assert v.ok and v.action is None and not g.in_control(obs(custom_mode=mode_number("px4", "HOLD")))
    assert px4_set_mode_params(mode_number("px4", "OFFBOARD")) == (6.0, 0.0)
    assert px4_set_mode_params(mode_number("px4", "RTL")) == (4.0, 5.0)


def test_clock_gate_for_vehicle_time():
    assert not gate(need_clock=True).preflight(obs(clock=False)).ok
    assert gate(need_clock=False).preflight(obs(clock=False)).ok


def test_polygon_fence():
    sq = [(-100, -100), (-100, 100), (100, 100), (100, -100)]
    assert point_in_polygon(0, 0, sq) and point_in_polygon(100, 0, sq) and not point_in_polygon(101, 0, sq)
    concave = [(0, 0), (0, 100), (100, 100), (100, 50), (50, 50), (50, 0)]
    assert point_in_polygon(25, 75, concave) and not point_in_polygon(75, 25, concave)
    assert not gate(fence=Fence(polygon=sq)).preflight(obs(pos=(0.0, 150.0, -100.0))).ok


def test_monitor_hands_back_or_releases():
    g = gate(fence=Fence(radius=500.0), alt_min=50, alt_max=150, position_timeout=1.0)
    now = 100.0
    assert g.monitor(obs(t_position=now), now).ok
    v = g.monitor(obs(t_position=now, pos=(0.0, 501.0, -100.0)), now)
    assert not v.ok and v.action == "handback" and "geofence" in v.reasons[0]
    v = g.monitor(obs(t_position=now, pos=(0.0, 0.0, -151.0)), now)
    assert v.action == "handback"
    v = g.monitor(obs(t_position=now - 1.5), now)
    assert v.action == "handback" and "position stream lost" in v.reasons[0]
    v = g.monitor(obs(t_position=now, custom_mode=11), now)          # someone chose RTL
    assert v.action == "release"
    assert g.monitor(obs(t_position=now, armed=False), now).action == "release"


class FakeLink:
    def __init__(self):
        self.sent = []

    def send(self, m):
        self.sent.append(m)


def hb(autopilot, custom_mode, armed=True):
    m = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_FIXED_WING, autopilot,
                                          mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                                          | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0),
                                          custom_mode, mavlink.MAV_STATE_ACTIVE, 3)
    m._header = mavlink.MAVLink_header(0, srcSystem=1, srcComponent=1)
    return m


def gps(fix):
    return mavlink.MAVLink_gps_raw_int_message(0, fix, 0, 0, 0, 0, 0, 0, 0, 10)


def test_control_never_streams_before_the_gates_and_hands_back_with_the_mode():
    link = FakeLink()
    hc = HardwareControl(HardwareOptions(safety=SafetyConfig(fence=Fence(radius=100.0), handback_mode="LOITER")),
                         1, link, lambda s: None)
    assert not hc.ready((0, 0, -100))                      # no HEARTBEAT yet
    hc.observe(hb(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 15))
    assert hc.kind == "ardupilot" and not hc.ready((0, 0, -100))   # no fix yet
    hc.observe(gps(3))
    assert not hc.ready((150, 0, -100))                    # outside the fence
    assert link.sent == []                                 # nothing sent while refused
    assert hc.ready((0, 0, -100)) and hc.state == "control"
    st = State(pos=(0, 0, -100), psi=0.0, speed=42.0, alt_amsl=684.0)
    hc.send(0, 42.0, 0.0, 100.0, st)
    assert link.sent[-1].get_type() == "SET_ATTITUDE_TARGET"
    assert not hc.ready((120, 0, -100))                    # left the fence: hand back
    assert hc.state == "released" and hc.exit_code == 5
    m = link.sent[-1]
    assert m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_DO_SET_MODE and m.param2 == 12
    n = len(link.sent)
    hc.send(20, 42.0, 0.0, 100.0, st)
    hc.resend_last()
    assert len(link.sent) == n                             # streaming stopped at once


def test_control_release_sends_nothing_and_arms_only_when_allowed():
    link = FakeLink()
    hc = HardwareControl(HardwareOptions(safety=SafetyConfig(handback_mode="RTL")), 1, link, lambda s: None)
    hc.observe(hb(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 15, armed=False))
    hc.observe(gps(3))
    assert not hc.ready((0, 0, -100)) and link.sent == []          # disarmed, no --allow-arm
    hc2 = HardwareControl(HardwareOptions(safety=SafetyConfig(allow_arm=True)), 1, link, lambda s: None)
    hc2.observe(hb(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 15, armed=False))
    hc2.observe(gps(3))
    assert not hc2.ready((0, 0, -100))
    assert link.sent[-1].command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and link.sent[-1].param1 == 1
    link.sent.clear()
    hc.observe(hb(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 15))
    assert hc.ready((0, 0, -100))
    hc.observe(hb(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 11))          # pilot switched to RTL
    assert not hc.ready((0, 0, -100)) and hc.state == "released" and link.sent == []


def test_vehicle_time_source():
    hc = HardwareControl(HardwareOptions(autopilot="generic", time_source="vehicle", t0_unix=1_000_000.0),
                         1, FakeLink(), lambda s: None)
    m = mavlink.MAVLink_system_time_message(int(1_000_010.5e6), 2_000)        # boot 2 s = UTC t0 + 10.5
    hc.observe(m)
    assert hc.leader_time(2_000, 2.0) == pytest.approx(10.5)
    assert hc.leader_time(2_020, 2.02) == pytest.approx(10.52)
    boot = HardwareControl(HardwareOptions(autopilot="generic"), 1, FakeLink(), lambda s: None)
    boot.observe(m)
    assert boot.leader_time(2_000, 2.0) == 2.0


# ---------------------------------------------------------------- SITL
def start(tmp, autopilot, agent_args, duration=30.0):
    ports = procs.pick_ports(1, defaults=False)
    agent = procs.Child("agent1", procs.python_module(
        "agent.cli", "--connect", f"udpin:127.0.0.1:{ports['vehicles'][0]}", "--sysid", "1",
        "--peer-radio", f"127.0.0.1:{ports['radio']}", "--log", str(tmp / "agents"), "--lockstep",
        "--silence-timeout", "3", "--startup-timeout", "30", *agent_args), tmp, env=ENV)
    assert procs.wait_for_text(agent, "up:", 60), agent.stderr_text()
    world = procs.Child("world", procs.python_module(
        "simplant.world_cli", "--n", "1", "--base-port", str(ports["base"]), "--radio-port", str(ports["radio"]),
        "--duration", str(duration), "--json", "--lockstep", "--autopilot", autopilot, "--peer-wait", "setpoint"),
        tmp, env=ENV)
    return world, agent


def agent_sent(tlog: Path):
    mlog = mavutil.mavlink_connection(str(tlog))
    out = []
    while True:
        m = mlog.recv_msg()
        if m is None:
            return out
        if m.get_srcComponent() == 191:
            out.append(m)


def test_sitl_refuses_outside_the_fence_no_setpoint_ever(tmp_path):
    world, agent = start(tmp_path, "ardupilot", ["--fence-radius", "20"])     # vehicle 1 starts 42 m out
    try:
        assert procs.wait_for_text(agent, "not taking control: outside the geofence", 30), agent.stderr_text()
        time.sleep(1.0)
        world.signal_group(signal.SIGTERM)
        assert world.p.wait(timeout=15) == 0
        summary = json.loads((tmp_path / "world.out").read_text().strip().splitlines()[-1])
        assert summary["vehicles"][0]["setpoints"] == 0 and summary["periods"] == 0
        assert agent.p.wait(timeout=15) == 0
    finally:
        procs.stop_all([world, agent], grace=2)
    sent = agent_sent(tmp_path / "agents" / "vehicle1.tlog")
    assert sent and not {m.get_type() for m in sent} & {"SET_ATTITUDE_TARGET", "COMMAND_INT",
                                                         "SET_POSITION_TARGET_LOCAL_NED"}
    assert not any(m.get_type() == "COMMAND_LONG" and m.command in (176, 400) for m in sent)  # no mode, no arm


def test_sitl_hands_back_on_leaving_the_fence_and_stops_streaming(tmp_path):
    world, agent = start(tmp_path, "ardupilot", ["--fence-radius", "120", "--handback-mode", "LOITER"])
    try:
        assert agent.p.wait(timeout=40) == 5, agent.stderr_text()
        assert "handing back (outside the geofence" in agent.stderr_text()
        world.signal_group(signal.SIGTERM)
        assert world.p.wait(timeout=15) == 0
    finally:
        procs.stop_all([world, agent], grace=2)
    for c in (world, agent):
        assert not procs.alive(c.pid)
    sent = agent_sent(tmp_path / "agents" / "vehicle1.tlog")
    kinds = [m.get_type() for m in sent]
    k = max(i for i, m in enumerate(sent) if m.get_type() == "COMMAND_LONG" and m.command == 176)
    assert sent[k].param2 == 12                                  # ArduPlane LOITER
    assert "SET_ATTITUDE_TARGET" in kinds[:k]
    assert not {"SET_ATTITUDE_TARGET", "COMMAND_INT"} & set(kinds[k + 1:])   # nothing after it
    summary = json.loads((tmp_path / "world.out").read_text().strip().splitlines()[-1])
    assert 1.5 < summary["sim_time"] < 6.0                       # 120 m from home at 42 m/s
