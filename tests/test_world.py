"""simplant.world over loopback UDP: a ground station (pymavlink mavutil) and scripted agents
(plain pymavlink encoders on UDP sockets) against an in-process world thread or the CLI."""
from __future__ import annotations

import asyncio
import json
import math
import os
import random
import signal
import socket
import subprocess
import sys
import threading
import time
from contextlib import contextmanager

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agent.scenario import load_scenario
from simplant.airframes import make_airframe
from simplant.mavlink_vehicle import MODE_CRUISE, MODE_GUIDED, mavlink
from simplant.world import World, WorldOptions

SCN = load_scenario("paper-collision")
T = mavlink
# what the agent sends: z, vx, vy, yaw_rate used; x, y, vz, accelerations, yaw ignored
AGENT_MASK = (T.POSITION_TARGET_TYPEMASK_X_IGNORE | T.POSITION_TARGET_TYPEMASK_Y_IGNORE
              | T.POSITION_TARGET_TYPEMASK_VZ_IGNORE | T.POSITION_TARGET_TYPEMASK_AX_IGNORE
              | T.POSITION_TARGET_TYPEMASK_AY_IGNORE | T.POSITION_TARGET_TYPEMASK_AZ_IGNORE
              | T.POSITION_TARGET_TYPEMASK_YAW_IGNORE)


def free_ports(n: int) -> list[int]:
    """n distinct UDP ports free on loopback, consecutive (the world's --port-step 1)."""
    for _ in range(200):
        base = random.randint(20000, 60000)
        socks = []
        try:
            for p in range(base, base + n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", p))
            return list(range(base, base + n))
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free port block")


@contextmanager
def running_world(n=2, **kw):
    """A World in a thread; yields (world, ports) with ports = vehicle ports + [radio, gcs]."""
    ports = free_ports(n + 2)
    kw.setdefault("radio_port", ports[n])
    opts = WorldOptions(n=n, base_port=ports[0], port_step=1, **kw)
    world = World(SCN, opts)
    loop = asyncio.new_event_loop()
    out = {}

    def target():
        asyncio.set_event_loop(loop)
        out["summary"] = loop.run_until_complete(world.run())

    th = threading.Thread(target=target, daemon=True)
    th.start()
    t0 = time.monotonic()
    while world._stop is None or not world.ports:
        assert time.monotonic() - t0 < 5 and th.is_alive(), "world did not start"
        time.sleep(0.005)
    try:
        yield world, ports
    finally:
        loop.call_soon_threadsafe(world.stop)
        th.join(5)
        assert not th.is_alive(), "world thread did not stop"
        loop.close()
        world.final = out.get("summary")


class Agent:
    """A scripted agent: listens on its vehicle's port, answers with setpoints and markers."""

    def __init__(self, port: int, sysid: int, radio_port: int | None = None):
        self.sysid = sysid
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.radio = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.radio.bind(("127.0.0.1", 0))
        self.radio_addr = ("127.0.0.1", radio_port) if radio_port else None
        self.enc = mavlink.MAVLink(None, sysid, 191)
        self.world = None
        self.backlog: list = []

    def close(self):
        self.sock.close()
        self.radio.close()

    def recv(self, timeout: float, sock=None) -> list:
        sock = sock or self.sock
        sock.settimeout(timeout)
        try:
            data, addr = sock.recvfrom(65535)
        except socket.timeout:
            return []
        if sock is self.sock:
            self.world = addr
        return mavlink.MAVLink(None).parse_buffer(data) or []

    def wait(self, pred, timeout: float = 5.0, sock=None):
        deadline = time.monotonic() + timeout
        while True:
            if sock is None:
                for i, m in enumerate(self.backlog):
                    if pred(m):
                        del self.backlog[: i + 1]
                        return m
                self.backlog.clear()
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            msgs = self.recv(left, sock)
            if sock is None:
                self.backlog.extend(msgs)
            else:
                for m in msgs:
                    if pred(m):
                        return m

    def gpi(self, t_ms: int, timeout: float = 5.0):
        m = self.wait(lambda m: m.get_type() == "GLOBAL_POSITION_INT" and m.time_boot_ms == t_ms, timeout)
        assert m is not None, f"sysid {self.sysid}: no GLOBAL_POSITION_INT for t = {t_ms} ms"
        return m

    def send(self, msg):
        self.sock.sendto(msg.pack(self.enc), self.world)

    def setpoint(self, t_ms, v, omega, alt=100.0, mask=AGENT_MASK, course=0.0):
        self.send(self.enc.set_position_target_local_ned_encode(
            t_ms, self.sysid, 1, T.MAV_FRAME_LOCAL_NED, mask, 0, 0, -alt, v * math.cos(course),
            v * math.sin(course), 0, 0, 0, 0, 0, omega))

    def radio_send(self, msg):
        self.radio.sendto(msg.pack(self.enc), self.radio_addr)

    def marker(self, t_ms):
        self.radio_send(self.enc.system_time_encode(0, t_ms))


@contextmanager
def agents(ports, n, radio=True):
    ags = [Agent(ports[i], i + 1, ports[n] if radio else None) for i in range(n)]
    try:
        yield ags
    finally:
        for a in ags:
            a.close()


def lockstep(ags, steps, policy, k0=0):
    """Answer ``steps`` periods; returns [(t_ms, sysid, lat, lon, alt, hdg, vx, vy)]."""
    traj = []
    for k in range(k0, k0 + steps):
        for a in ags:
            g = a.gpi(20 * k)
            traj.append((g.time_boot_ms, a.sysid, g.lat, g.lon, g.alt, g.hdg, g.vx, g.vy))
        for a in ags:
            v, w, mask = policy(k, a.sysid)
            a.marker(20 * k)
            a.setpoint(20 * k, v, w, mask=mask)
    for a in ags:                                   # the world took the last answers
        a.gpi(20 * (k0 + steps))
    return traj


# ---------------------------------------------------------------------------- tests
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


def _flip(packet: bytes, edits) -> bytes:
    b = bytearray(packet)
    for pos, x in edits:
        b[pos % len(b)] ^= x
    return bytes(b)


def _bytes_cases():
    enc = mavlink.MAVLink(None, 255, 190)
    valid = [enc.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(enc),
             enc.set_position_target_local_ned_encode(0, 1, 1, 1, AGENT_MASK, 0, 0, -100, 40, 0, 0,
                                                      0, 0, 0, 0, 0.1).pack(enc),
             enc.heartbeat_encode(6, 8, 0, 0, 4).pack(enc)]
    pick = st.sampled_from(valid)
    truncated = st.tuples(pick, st.integers(1, 40)).map(lambda t: t[0][: max(1, len(t[0]) - t[1])])
    edits = st.lists(st.tuples(st.integers(0, 60), st.integers(1, 255)), min_size=1, max_size=4)
    mutated = st.tuples(pick, edits).map(lambda t: _flip(*t))
    return st.one_of(st.binary(min_size=0, max_size=300), truncated, mutated,
                     st.binary(max_size=20).map(lambda b: b"\xfd" + b), st.lists(pick, max_size=3).map(b"".join))


_FUZZ_WORLD = []


def _fuzz_world() -> World:
    if not _FUZZ_WORLD:
        w = World(SCN, WorldOptions(n=1))
        w.tick()
        _FUZZ_WORLD.append(w)
    return _FUZZ_WORLD[0]


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_bytes_cases())
def test_hostile_bytes_never_crash_and_are_counted(data):
    world = _fuzz_world()
    veh = world.vehicles[0]
    ref = mavlink.MAVLink(None)
    ref.robust_parsing = True
    try:
        msgs = ref.parse_buffer(data) or []
        bad = any(m.get_type() == "BAD_DATA" for m in msgs) or ref.buf_len() > 0
    except Exception:
        bad = True
    before = veh.counts["rejected"]
    world.on_datagram(0, data)
    world.advance()
    world.tick()
    assert veh.counts["rejected"] > before or not bad
    assert np.isfinite(world.X).all()


_F = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32),
               st.sampled_from([0.0, 1.0, -1.0, 21196.0, 33.0, 148.0, 65536.0, 1e30, -1e30]))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 65535), st.lists(_F, min_size=7, max_size=7), st.integers(0, 255),
       st.integers(0, 4095), st.integers(0, 255), st.lists(_F, min_size=11, max_size=11))
def test_hostile_content_in_valid_packets(command, params, target, mask, frame, sp):
    """Well-formed packets with arbitrary field values: handled or rejected, never raised."""
    world = _fuzz_world()
    enc = mavlink.MAVLink(None, 255, 190)
    pkts = [enc.command_long_encode(target % 3, 1, command, 0, *params).pack(enc),
            enc.command_int_encode(1, 0, frame, command, 0, 0, *params[:4], 5, -5, params[6]).pack(enc),
            enc.set_position_target_local_ned_encode(0, 1, 1, frame, mask, *sp).pack(enc),
            enc.set_position_target_global_int_encode(0, 1, 0, frame, mask, 7, -7, *sp[2:]).pack(enc)]
    veh = world.vehicles[0]
    n_cmd = veh.counts["commands"]
    for b in pkts:
        world.on_datagram(0, b)
    world.advance()
    world.tick()
    assert np.isfinite(world.X).all()
    assert veh.counts["commands"] >= n_cmd


def test_hostile_traffic_on_live_ports():
    rng = random.Random(5)
    with running_world(n=1, setpoint_timeout=30.0) as (world, ports), agents(ports, 1) as (a,):
        a.wait(lambda m: m.get_type() == "HEARTBEAT")
        for i in range(300):
            junk = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 200)))
            if i % 3 == 0:
                junk = b"\xfd" + junk
            a.sock.sendto(junk, a.world)
            a.radio.sendto(junk, ("127.0.0.1", ports[1]))
        time.sleep(0.3)
        assert world.vehicles[0].counts["rejected"] >= 250 and world.radio.counts["rejected"] >= 250
        a.send(a.enc.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        ack = a.wait(lambda m: m.get_type() == "COMMAND_ACK", timeout=2)
        assert ack is not None and ack.result == T.MAV_RESULT_ACCEPTED   # still serving


def _cli(*args):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-m", "simplant.world_cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_cli_signal_json_and_tlog(tmp_path, sig):
    from pymavlink import mavutil
    ports = free_ports(3)
    p = _cli("--n", "2", "--base-port", str(ports[0]), "--port-step", "1", "--radio-port", str(ports[2]),
             "--json", "--tlog-dir", str(tmp_path))
    try:
        with agents(ports, 2) as ags:
            a = ags[0]
            assert a.wait(lambda m: m.get_type() == "HEARTBEAT", timeout=10) is not None
            a.send(a.enc.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
            assert a.wait(lambda m: m.get_type() == "COMMAND_ACK", timeout=3) is not None
            a.sock.sendto(b"\xfe\x00junk", a.world)
            time.sleep(0.2)
            p.send_signal(sig)
            out, err = p.communicate(timeout=10)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 0, err
    summary = json.loads(out)
    assert summary["steps"] > 0 and summary["n"] == 2
    v1 = summary["vehicles"][0]
    assert v1["received"] == 1 and v1["rejected"] >= 1 and v1["commands"] == 1
    log = mavutil.mavlink_connection(str(tmp_path / "vehicle1.tlog"))
    seen, stamps = [], []
    while (m := log.recv_match()) is not None:
        seen.append(((m.get_srcSystem(), m.get_srcComponent()), m.get_type()))
        stamps.append(m._timestamp)
    assert ((1, 191), "COMMAND_LONG") in seen and ((1, 1), "COMMAND_ACK") in seen
    assert ((1, 1), "HEARTBEAT") in seen and all(s == (1, 1) for s, t in seen if t != "COMMAND_LONG")
    assert stamps == sorted(stamps) and abs(stamps[0] - time.time()) < 60


@pytest.mark.parametrize("args, needle", [
    (["--n", "0"], "--n 0"), (["--gcs", "tcp:1:2"], "udpout:HOST:PORT"),
    (["--scenario", "nope"], "nope"), (["--radio-range", "-3"], "radio-range"),
    (["--base-port", "65530", "--n", "3"], "exceeds 65535"), (["--bogus"], "unrecognized"),
    (["--base-port", "14550", "--radio-port", "14560"], "collides"), (["--home", "91,0,0"], "--home"),
    (["--setpoint-timeout", "0"], "setpoint-timeout"), (["--speed", "-1"], "--speed"),
])
def test_cli_bad_options_one_line(args, needle, capsys):
    from simplant.world_cli import main
    try:
        rc = main(args)
    except SystemExit as e:  # argparse's own checks
        rc = e.code
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and len(err.strip().splitlines()) == 1, err


def test_cli_bad_option_subprocess():
    p = _cli("--n", "-2")
    out, err = p.communicate(timeout=20)
    assert p.returncode == 2 and err.strip() == "simplant-world: error: --n -2 must be >= 1"
