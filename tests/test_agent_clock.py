"""The agent against a hand-driven vehicle: hostile stamps, vehicle clock resets, udpin peer.

One ``AgentProcess`` in this process (no event loop: ``_on_vehicle`` is called by hand) and a
fake vehicle socket on loopback that sends pymavlink-encoded HEARTBEAT / GPS_RAW_INT /
ATTITUDE / GLOBAL_POSITION_INT as the world's vehicle 1 would, and reads the setpoints back.
"""
from __future__ import annotations

import math
import select
import socket
import time

import numpy as np
import pytest

from agent.geo import DEFAULT_HOME, ned_to_mavlink
from agent.link.vehicle import mavlink
from agent.peers import make_encoder
from agent.process import AgentConfig, AgentProcess
from agent.runner import GuidanceRunner, TimeRangeError
from agent.scenario import load_scenario
from tools.launch import procs

from agent_helpers import pump


class FakeVehicle:
    """Vehicle 1 (component 1) on a loopback socket, talking to an agent's udpin port."""

    def __init__(self, agent_port: int, sysid: int = 1, signing=None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.dst = ("127.0.0.1", agent_port)
        self.enc = make_encoder(sysid, 1)
        if signing is not None:
            signing.attach(self.enc)
        self.scn = load_scenario("paper-collision")

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.enc), self.dst)

    def hello(self) -> None:
        m = mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        self.send(self.enc.heartbeat_encode(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_GENERIC,
                                            m, 15, mavlink.MAV_STATE_ACTIVE))
        self.send(self.enc.gps_raw_int_encode(0, 3, 0, 0, 0, 65535, 65535, 0, 0, 10))

    def position(self, t_ms: int, yawspeed: float = 0.0, v: float | None = None) -> None:
        fl = self.scn.fleet
        pos = np.asarray(fl.positions[0], float)
        psi, v0 = float(fl.headings[0]), float(fl.speeds[0]) if v is None else v
        pos = pos + v0 * (t_ms % 2**32) * 1e-3 * np.array([math.cos(psi), math.sin(psi), 0.0]) \
            if t_ms < 10**7 else pos
        la, lo, am, ra = ned_to_mavlink(pos[None, :], DEFAULT_HOME)
        t_ms = int(t_ms) & 0xFFFFFFFF
        self.send(self.enc.attitude_encode(t_ms, 0.0, 0.0, psi, 0.0, 0.0, yawspeed))
        hdg = int(round(math.degrees(psi) % 360 * 100)) % 36000
        self.send(self.enc.global_position_int_encode(
            t_ms, int(la[0]), int(lo[0]), int(am[0]), int(ra[0]), int(v0 * 100 * math.cos(psi)),
            int(v0 * 100 * math.sin(psi)), 0, hdg))

    def setpoints(self) -> list:
        out = []
        while True:
            try:
                data, _ = self.sock.recvfrom(65535)
            except BlockingIOError:
                return out
            p = mavlink.MAVLink(None)
            p.robust_parsing = True
            out += [m for m in (p.parse_buffer(data) or []) if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def agent(tmp_path):
    port = procs.free_udp_port()
    made = []

    def make(lockstep=True, **kw):
        cfg = AgentConfig(connect=f"udpin:127.0.0.1:{port}", sysid=1, scenario=load_scenario("paper-collision"),
                          lockstep=lockstep, peer_radio=("127.0.0.1", procs.free_udp_port()), quiet=True, **kw)
        proc = AgentProcess(cfg)
        veh = FakeVehicle(port, signing=kw.get("_veh_signing"))
        made.append((proc, veh))
        veh.hello()
        pump(proc)
        return proc, veh
    yield make
    for proc, veh in made:
        proc.close()
        veh.close()


def fly(proc, veh, t_ms_list, **kw):
    for t in t_ms_list:
        veh.position(t, **kw)
        pump(proc)
    return veh.setpoints()


# ---------------------------------------------------------------- fix 1: hostile stamps
def test_runner_refuses_a_stamp_near_2_32_without_allocating():
    scn = load_scenario("paper-collision")
    r = GuidanceRunner(scn, 0)
    size = r.t_grid.size
    with pytest.raises(TimeRangeError):
        r.index((2**32 - 1) * 1e-3)
    with pytest.raises(TimeRangeError):
        r.index(float("nan"))
    assert r.t_grid.size == size                      # nothing was built for the hostile stamp
    # inside the bound the reference still extends, never past duration + MAX_OVERRUN
    k = r.index(scn.duration + 10.0)
    assert k == round((scn.duration + 10.0) / scn.dt) and r.t_grid.size > k
    r.index(r.t_max)
    assert r.t_grid[-1] <= r.t_max + 1e-9


def test_agent_rejects_and_counts_a_hostile_position_stamp(agent):
    proc, veh = agent()
    sp = fly(proc, veh, [0, 20, 40])
    assert proc.steps == 3 and [m.time_boot_ms for m in sp] == [0, 20, 40]
    size = proc.runner.t_grid.size
    sp = fly(proc, veh, [2**32 - 1, 60, 80])        # one corrupt stamp (49.7 days) then normal
    assert [m.time_boot_ms for m in sp] == [60, 80]
    assert proc.runner.t_grid.size == size
    assert sum(proc.time_rejected.values()) >= 1
    assert proc.summary()["time_rejected"] == proc.time_rejected


# ---------------------------------------------------------------- fix 2: vehicle clock reset
@pytest.mark.parametrize("lockstep", [True, False])
def test_vehicle_clock_reset_resynchronises_bumplessly(agent, lockstep):
    proc, veh = agent(lockstep=lockstep)
    sp = fly(proc, veh, range(0, 3001, 20))            # 3 s of flight
    assert len(sp) == 151 and proc.steps == 151
    # world restart: the vehicle clock starts again at 0 (lockstep: t_0 repeated until answered),
    # flying at 27 m/s and turning at 0.05 rad/s now
    sp = fly(proc, veh, [0, 0, 0, 20, 40, 60] if lockstep else [0, 20, 40, 60, 80, 100],
             v=27.0, yawspeed=0.05)
    got = [m.time_boot_ms for m in sp]
    assert got[-3:] == ([20, 40, 60] if lockstep else [60, 80, 100]), got
    assert len(proc.resyncs) == 1 and "reset" in proc.resyncs[0]["why"]
    assert proc.resyncs[0]["v"] == pytest.approx(27.0, abs=0.02) and proc.resyncs[0]["omega"] == pytest.approx(0.05)
    assert proc.time_rejected["jump"] == 1
    # bumpless: the first speed command after the restart starts from the vehicle's speed
    # (the guidance state of before would have carried the old integrators and command)
    v_first = math.hypot(sp[0].vx, sp[0].vy)
    assert abs(v_first - 27.0) < 3.0, v_first


def test_one_stale_or_far_stamp_is_ignored_not_followed(agent):
    proc, veh = agent(lockstep=False)
    fly(proc, veh, range(0, 3001, 20))
    sp = fly(proc, veh, [0, 3020, 200_000, 3040, 3060])   # a replayed old one, a far one
    assert [m.time_boot_ms for m in sp] == [3020, 3040, 3060]
    assert proc.time_rejected["jump"] == 2 and proc.resyncs == []


def test_agent_joining_a_flight_in_progress_starts_from_the_vehicle_state(agent):
    proc, veh = agent(lockstep=True)
    sp = fly(proc, veh, [30_000, 30_020], v=26.0, yawspeed=-0.02)
    assert [m.time_boot_ms for m in sp] == [30_000, 30_020]
    assert len(proc.resyncs) == 1 and "joining" in proc.resyncs[0]["why"]
    assert proc.resyncs[0]["v"] == pytest.approx(26.0, abs=0.02)


# ---------------------------------------------------------------- fix 3: udpin peer address
def _recv_all(sock, wait=0.2):
    out, deadline = [], time.monotonic() + wait
    while time.monotonic() < deadline:
        r, _, _ = select.select([sock], [], [], 0.02)
        if r:
            out.append(sock.recvfrom(65535)[0])
    return out


def _link_and_vehicle(signed: bool):
    from agent.link.vehicle import VehicleLink
    port = procs.free_udp_port()
    link = VehicleLink(f"udpin:127.0.0.1:{port}", 1)
    vsign = None
    if signed:
        from agent.link.signing import LINK_AGENT, LINK_VEHICLE, LinkSigning
        key = bytes(range(32))
        link.use_signing(LinkSigning(key, LINK_AGENT))
        vsign = LinkSigning(key, LINK_VEHICLE)
    return link, FakeVehicle(port, signing=vsign)


@pytest.mark.parametrize("signed", [False, True])
def test_junk_datagram_does_not_redirect_the_vehicle_link(signed):
    link, veh = _link_and_vehicle(signed)
    atk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    atk.bind(("127.0.0.1", 0))
    try:
        veh.hello()
        _recv_all(link.conn.port, 0.0)
        time.sleep(0.05)
        assert any(m.get_type() == "HEARTBEAT" for m in link.poll())
        link.send_heartbeat()
        assert len(_recv_all(veh.sock)) == 1
        # junk, a truncated frame, a well-formed packet of another system, and (signed) an
        # unsigned packet claiming to be our vehicle: none may become the link's peer
        other = make_encoder(77, 1)
        forged = make_encoder(1, 1)
        hb = (mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_GENERIC, 0, 15, 4)
        junk = [b"\x00junk\xfe\xfd" * 7, forged.heartbeat_encode(*hb).pack(forged)[:9],
                other.heartbeat_encode(*hb).pack(other)]
        if signed:
            junk.append(forged.heartbeat_encode(*hb).pack(forged))
        for d in junk:
            atk.sendto(d, veh.dst)
        time.sleep(0.05)
        link.poll()
        link.send_heartbeat()
        assert _recv_all(atk, 0.1) == [], "the junk sender got our packets"
        assert len(_recv_all(veh.sock)) == 1, "the vehicle lost its setpoint stream"
        assert link.rejected["bad_data"] + link.rejected["unsigned"] >= 2
        assert link.peer == veh.sock.getsockname() and link.peer_changes == 1
        # a second authentic source while the first lives is ignored and said; once the first
        # has been silent SOURCE_SILENCE s, the next one is followed (our world restarted)
        from agent.link.vehicle import SOURCE_SILENCE
        said = []
        link.say = said.append
        veh2 = FakeVehicle(veh.dst[1], signing=None)
        if signed:
            veh2.enc = veh.enc                     # same signing stream, new socket
        veh2.hello()
        time.sleep(0.05)
        assert not any(m.get_type() == "HEARTBEAT" for m in link.poll())
        link.send_heartbeat()
        assert _recv_all(veh2.sock, 0.1) == [] and len(_recv_all(veh.sock)) == 1
        who = "%s:%d" % veh2.sock.getsockname()
        assert link.second_sources == {who: 2} and link.rejected["second_source"] == 2   # HEARTBEAT, GPS_RAW_INT
        assert len(said) == 1 and who in said[0] and "ignored" in said[0]
        time.sleep(SOURCE_SILENCE + 0.1)
        veh2.hello()
        time.sleep(0.05)
        assert any(m.get_type() == "HEARTBEAT" for m in link.poll())
        link.send_heartbeat()
        assert len(_recv_all(veh2.sock)) == 1 and link.peer_changes == 2
        assert len(said) == 2 and "following it" in said[1]
        veh2.close()
    finally:
        atk.close()
        veh.close()
        link.close()
