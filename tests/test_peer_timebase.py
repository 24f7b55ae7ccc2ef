"""The peer link's time base on hardware: vehicles that booted at different moments.

With ``--time-source vehicle`` the agents agree on the fleet time (vehicle UTC minus ``--t0``);
the peer broadcast's GLOBAL_POSITION_INT.time_boot_ms then carries that fleet time (ms), and
the peer table's staleness and "future" tests compare in it (docs/hardware.md, "Time"). With
``--time-source boot`` (SITL: every simplant vehicle shares one clock) the vehicles' own
time_boot_ms are compared, which breaks as soon as the boot clocks differ - reproduced below to
document why boot mode is for SITL only.

Pure pieces first (HardwareControl's clock + PeerTable), then two in-process AgentProcesses on
hand-driven fake vehicles and a loopback relay standing in for the radio (no subprocesses).
"""
from __future__ import annotations

import math
import select
import socket
import time

import numpy as np
import pytest

from agent.adapters.control import HardwareControl, HardwareOptions
from agent.geo import DEFAULT_HOME, ned_to_mavlink
from agent.link.vehicle import mavlink
from agent.peers import PeerTable, make_encoder
from agent.process import AgentConfig, AgentProcess
from agent.scenario import load_scenario
from tools.launch import procs

from agent_helpers import pump

T0 = 1_700_000_000.0            # mission epoch (UTC s), the same --t0 on every agent
BOOT_OFFSET_MS = 37_000         # vehicle 1 booted 37 s before vehicle 2
BOOT_AT_T0_MS = {1: 100_000 + BOOT_OFFSET_MS, 2: 100_000}   # each vehicle's time_boot_ms at t0
STALE = 0.2                     # paper-collision network.stale_after (s)


class _Link:
    def send(self, msg):
        pass


def _clock(sysid: int, source: str) -> HardwareControl:
    hc = HardwareControl(HardwareOptions(autopilot="generic", time_source=source, t0_unix=T0),
                         sysid, _Link(), lambda s: None)
    boot = BOOT_AT_T0_MS[sysid] + 5_000          # SYSTEM_TIME at fleet time 5 s
    hc.observe(mavlink.MAVLink_system_time_message(int(T0 * 1e6) + 5_000_000, boot))
    return hc


def _boot_ms(sysid: int, t_fleet: float) -> int:
    return BOOT_AT_T0_MS[sysid] + int(round(t_fleet * 1000))


def _to_ned(lat, lon, alt):
    from agent.geo import geodetic_to_ned
    return np.asarray(geodetic_to_ned(lat, lon, alt, DEFAULT_HOME), float).reshape(-1, 3)


def _packet(sysid: int, stamp_ms: int, ned) -> bytes:
    enc = make_encoder(sysid)
    la, lo, am, ra = ned_to_mavlink(np.asarray(ned, float)[None, :], DEFAULT_HOME)
    return enc.global_position_int_encode(stamp_ms, int(la[0]), int(lo[0]), int(am[0]), int(ra[0]),
                                          4200, 0, 0, 0).pack(enc)


def _exchange(source: str, t_fleet: float = 20.0, age: float = 0.0):
    """Vehicle 2's broadcast, stamped ``age`` s of fleet time before ``t_fleet``, judged by
    agent 1 at ``t_fleet`` (and vice versa): ((table of 1, time of 1), (table of 2, time of 2))."""
    out = []
    for me, peer in ((1, 2), (2, 1)):
        hc_me, hc_peer = _clock(me, source), _clock(peer, source)
        tab = PeerTable(me, (1, 2, 3), _to_ned, stale_after=STALE)
        ms_me = _boot_ms(me, t_fleet)
        now = hc_me.peer_time(ms_me, ms_me * 1e-3)
        stamp = hc_peer.peer_stamp_ms(_boot_ms(peer, t_fleet - age))
        tab.feed_bytes(_packet(peer, stamp, (-30.0, 30.0 * (peer - 1), -100.0)), now)
        out.append((tab, now))
    return out


# ---------------------------------------------------------------- pure pieces
def test_vehicle_mode_stamps_fleet_time_independent_of_boot_time():
    a, b = _clock(1, "vehicle"), _clock(2, "vehicle")
    for t in (0.0, 12.34, 3600.0):
        assert a.peer_stamp_ms(_boot_ms(1, t)) == b.peer_stamp_ms(_boot_ms(2, t)) == round(t * 1000)
        assert a.peer_time(_boot_ms(1, t), 0.0) == pytest.approx(t)
        assert b.peer_time(_boot_ms(2, t), 0.0) == pytest.approx(t)
    assert a.peer_stamp_ms(_boot_ms(1, -0.5)) is None          # before t0: not representable
    assert a.peer_stamp_ms(_boot_ms(1, 2**32 / 1000 + 1)) is None   # past ~49.7 days after t0
    unknown = HardwareControl(HardwareOptions(autopilot="generic", time_source="vehicle", t0_unix=T0),
                              1, _Link(), lambda s: None)
    assert unknown.peer_stamp_ms(150_000) is None and unknown.peer_time(150_000, 150.0) is None
    boot = _clock(1, "boot")                                   # boot: unchanged
    assert boot.peer_stamp_ms(150_000) == 150_000 and boot.peer_time(150_000, 150.0) == 150.0


def test_vehicle_mode_peers_fresh_despite_37_s_boot_offset():
    for tab, now in _exchange("vehicle"):
        assert tab.accepted == 1 and sum(tab.rejected.values()) == 0, tab.counters()
        assert tab.arrays(now)[1][0].tolist() == [True, False]   # the peer in N_i, vehicle 3 unheard


def test_vehicle_mode_genuinely_old_packet_is_stale():
    for tab, now in _exchange("vehicle", age=STALE + 0.05):
        assert tab.accepted == 1
        assert not tab.arrays(now)[1][0, 0]
    for tab, now in _exchange("vehicle", age=STALE - 0.05):     # just inside stale_after: kept
        assert tab.arrays(now)[1][0, 0]


def test_boot_mode_reproduces_the_old_behaviour_with_offset_boot_clocks():
    """Boot mode compares raw time_boot_ms: the early-booted vehicle 1 is 37 s 'in the future'
    for vehicle 2 (rejected), vehicle 2 is 37 s old for vehicle 1 (stale). SITL only."""
    (tab1, now1), (tab2, now2) = _exchange("boot")
    assert tab1.accepted == 1 and not tab1.arrays(now1)[1][0, 0]          # 2 held, stale
    assert tab2.accepted == 0 and tab2.rejected["future"] == 1            # 1 rejected
    assert not tab2.arrays(now2)[1][0, 0]


# ---------------------------------------------------------------- two agent processes
class Vehicle:
    """Hand-driven vehicle ``sysid`` (component 1) with its own boot clock and the fleet's UTC."""

    def __init__(self, agent_port: int, sysid: int, scn):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.dst = ("127.0.0.1", agent_port)
        self.sysid = sysid
        self.enc = make_encoder(sysid, 1)
        fl = scn.fleet
        self.p0 = np.asarray(fl.positions[sysid - 1], float)
        self.psi, self.v = float(fl.headings[sysid - 1]), float(fl.speeds[sysid - 1])

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.enc), self.dst)

    def hello(self, t_fleet: float) -> None:
        m = mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        self.send(self.enc.heartbeat_encode(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_GENERIC,
                                            m, 15, mavlink.MAV_STATE_ACTIVE))
        self.send(self.enc.gps_raw_int_encode(0, 3, 0, 0, 0, 65535, 65535, 0, 0, 10))
        self.send(self.enc.system_time_encode(int(round((T0 + t_fleet) * 1e6)), _boot_ms(self.sysid, t_fleet)))

    def position(self, t_fleet: float) -> None:
        t_ms = _boot_ms(self.sysid, t_fleet)
        pos = self.p0 + self.v * t_fleet * np.array([math.cos(self.psi), math.sin(self.psi), 0.0])
        la, lo, am, ra = ned_to_mavlink(pos[None, :], DEFAULT_HOME)
        self.send(self.enc.attitude_encode(t_ms, 0.0, 0.0, self.psi, 0.0, 0.0, 0.0))
        hdg = int(round(math.degrees(self.psi) % 360 * 100)) % 36000
        self.send(self.enc.global_position_int_encode(
            t_ms, int(la[0]), int(lo[0]), int(am[0]), int(ra[0]),
            int(self.v * 100 * math.cos(self.psi)), int(self.v * 100 * math.sin(self.psi)), 0, hdg))

    def close(self) -> None:
        self.sock.close()


class Relay:
    """The radio: forwards each agent's datagrams to the other agents, recording the stamps."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.addr: dict = {}
        self.stamps: dict[int, list[int]] = {}

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def forward(self, wait: float = 0.05) -> None:
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline:
            r, _, _ = select.select([self.sock], [], [], 0.01)
            if not r:
                continue
            data, src = self.sock.recvfrom(65535)
            p = mavlink.MAVLink(None)
            for m in p.parse_buffer(data) or []:
                if m.get_type() == "GLOBAL_POSITION_INT":
                    self.stamps.setdefault(m.get_srcSystem(), []).append(int(m.time_boot_ms))
            for sysid, a in self.addr.items():
                if a != src:
                    self.sock.sendto(data, a)

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def pair():
    made = []

    def make(source: str):
        scn = load_scenario("paper-collision")
        relay = Relay()
        agents = []
        for sysid in (1, 2):
            port = procs.free_udp_port()
            cfg = AgentConfig(connect=f"udpin:127.0.0.1:{port}", sysid=sysid, scenario=scn,
                              peer_radio=("127.0.0.1", relay.port), quiet=True,
                              hardware=HardwareOptions(time_source=source, t0_unix=T0))
            proc = AgentProcess(cfg)
            veh = Vehicle(port, sysid, scn)
            relay.addr[sysid] = ("127.0.0.1", proc.radio.address[1])
            made.append((proc, veh))
            agents.append((proc, veh))
            veh.hello(10.0)
            pump(proc)
        made.append(relay)
        return agents, relay
    yield make
    for item in made:
        if isinstance(item, Relay):
            item.close()
        else:
            item[0].close()
            item[1].close()


def _fly(agents, relay, times, only=None):
    for t in times:
        for sysid, (proc, veh) in enumerate(agents, 1):
            if only is None or sysid in only:
                veh.position(t)
                pump(proc)
        relay.forward()


def _valid(proc) -> bool:
    return bool(proc.peers.arrays(proc._t_peer)[1][0, 0])


def test_two_agents_vehicle_mode_keep_each_other_and_drop_a_silent_peer(pair):
    agents, relay = pair("vehicle")
    steps = [10.0 + 0.02 * k for k in range(10)]
    _fly(agents, relay, steps)
    (p1, _), (p2, _) = agents
    assert p1.steps == p2.steps == len(steps)
    # both broadcast the same fleet time (ms after t0), not their boot clocks 37 s apart
    assert relay.stamps[1] == relay.stamps[2] == [round(t * 1000) for t in steps]
    for p in (p1, p2):
        assert _valid(p), p.peers.counters()
        assert p.peers.rejected["future"] == 0 and p.peers.accepted == len(steps) - 1
        assert p.peer_unstamped == 0 and p._t_peer == pytest.approx(steps[-1])
    # vehicle 2's agent falls silent: older than stale_after in fleet time, it leaves N_1
    _fly(agents, relay, [steps[-1] + 0.02 * k for k in range(1, 16)], only=(1,))
    assert not _valid(p1) and p1._t_peer - p1.peers.latest[2].t > STALE


def test_two_agents_boot_mode_with_offset_boot_clocks_lose_each_other(pair):
    """The old behaviour (and why boot mode is for SITL only): stamps are boot clocks."""
    agents, relay = pair("boot")
    steps = [10.0 + 0.02 * k for k in range(10)]
    _fly(agents, relay, steps)
    (p1, _), (p2, _) = agents
    assert relay.stamps[1][0] - relay.stamps[2][0] == BOOT_OFFSET_MS
    assert p1.peers.accepted == len(steps) - 1 and not _valid(p1)       # 2: 37 s old = stale
    assert p2.peers.accepted == 0 and p2.peers.rejected["future"] == len(steps) - 1   # 1: future
    assert not _valid(p2)
