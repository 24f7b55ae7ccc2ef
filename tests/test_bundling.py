"""Several MAVLink frames per UDP datagram (issue #5): the radio sends each destination one
datagram per relay call, the world one datagram per vehicle per tick; the .tlog keeps one
record per message. Socket-level checks use an in-process World on loopback (no subprocess)."""
from __future__ import annotations

import asyncio
import socket
import time

import numpy as np
import pytest
from pymavlink import mavutil

from agent.scenario import load_scenario
from simplant.mavlink_vehicle import mavlink
from agent.link.datagram import MAX_DATAGRAM, bundle
from simplant.radio import Radio
from simplant.world import World, WorldOptions

SCN = load_scenario("paper-collision")


def enc(sysid):
    return mavlink.MAVLink(None, sysid, 191)


def gpi(e, t_ms, lat=0):
    return e.global_position_int_encode(t_ms, lat, 2, 3, 4, 0, 0, 0, 0).pack(e)


def parse(data):
    p = mavlink.MAVLink(None)
    msgs = p.parse_buffer(data) or []
    assert p.buf_len() == 0
    return msgs


# ---------------------------------------------------------------- bundle()
def test_bundle_concatenates_in_order_and_caps_the_size():
    frames = [bytes([k]) * (100 + 7 * k) for k in range(30)]        # 100..303 bytes, 6045 in all
    out = bundle(frames)
    assert b"".join(out) == b"".join(frames)
    assert all(len(d) <= MAX_DATAGRAM for d in out)
    assert [len(d) for d in out] == [1315, 1337, 1165, 1340, 888]   # greedy cut, never mid-frame
    assert bundle([]) == [] and bundle([b"x" * 2000]) == [b"x" * 2000]
    assert bundle(frames, limit=10 ** 6) == [b"".join(frames)]


# ---------------------------------------------------------------- radio
def _radio(r_c=40.0):
    """Vehicles 1, 2, 3 on a line 30 m apart, r_c = 40: 1-2 and 2-3 in range, 1-3 not."""
    radio = Radio(3, r_c)
    for s in (1, 2, 3):                         # every agent makes its address known (marker)
        e = enc(s)
        radio.receive(e.system_time_encode(0, 0).pack(e), ("127.0.0.1", 1000 + s))
    pos = np.array([[0.0, 0.0, -100.0], [30.0, 0.0, -100.0], [60.0, 0.0, -100.0]])
    return radio, pos


def test_relay_bundles_per_destination_in_arrival_order_with_range_rule():
    radio, pos = _radio()
    e = {s: enc(s) for s in (1, 2, 3)}
    sent = [(1, gpi(e[1], 100)), (2, gpi(e[2], 101)), (1, gpi(e[1], 102)), (3, gpi(e[3], 103)),
            (2, gpi(e[2], 104))]
    for s, pkt in sent:
        assert radio.receive(pkt, ("127.0.0.1", 1000 + s)) == 1
    out = radio.relay(pos)
    a1, b2, c1, d3, e2 = (pkt for _, pkt in sent)
    # one datagram per destination, sysid order, its packets concatenated in arrival order
    assert out == [(b2 + e2, ("127.0.0.1", 1001)),           # to 1: 2's two packets (3 out of range)
                   (a1 + c1 + d3, ("127.0.0.1", 1002)),      # to 2: everybody else's, in order
                   (b2 + e2, ("127.0.0.1", 1003))]           # to 3: 2's (1 out of range)
    assert [m.time_boot_ms for m in parse(out[1][0])] == [100, 102, 103]
    c = radio.counts
    assert c["relayed"] == 7                      # packets x receivers, as before bundling
    assert c["out_of_range"] == 3                 # 1->3 twice, 3->1 once
    assert c["datagrams"] == 3                    # 7 sends before bundling
    assert c["unreachable"] == 0 and not radio.pending
    assert radio.relay(pos) == []                 # nothing pending: nothing sent


def test_relay_unlimited_range_and_determinism():
    outs = []
    for _ in range(2):
        radio, pos = _radio(float("inf"))
        e = {s: enc(s) for s in (1, 2, 3)}
        for k in range(6):
            s = 1 + k % 3
            radio.receive(gpi(e[s], k), ("127.0.0.1", 1000 + s))
        outs.append(radio.relay(pos))
        assert radio.counts["relayed"] == 12 and radio.counts["datagrams"] == 3
    assert outs[0] == outs[1]
    assert [[m.time_boot_ms for m in parse(d)] for d, _ in outs[0]] == [[1, 2, 4, 5], [0, 2, 3, 5],
                                                                        [0, 1, 3, 4]]


def test_relay_splits_beyond_the_cap_and_agent_parses_every_frame():
    from agent.peers import PeerTable
    radio, pos = _radio(float("inf"))
    e = enc(1)
    pkts = [gpi(e, k, lat=-335000000 + k) for k in range(100)]        # 29 bytes each (zeros trimmed)
    for pkt in pkts:
        radio.receive(pkt, ("127.0.0.1", 1001))
    out = radio.relay(pos)
    to2 = [d for d, a in out if a == ("127.0.0.1", 1002)]
    assert b"".join(to2) == b"".join(pkts)
    assert {len(p) for p in pkts} == {29} and [len(d) for d in to2] == [1392, 1392, 116]  # 48+48+4
    assert radio.counts["relayed"] == 200
    assert radio.counts["datagrams"] == 2 * len(to2)
    tab = PeerTable(2, [1, 2, 3], lambda *a: np.zeros((1, 3)), stale_after=10.0)
    frames = []
    tab.update = lambda m, now: frames.append(m.time_boot_ms) or False   # what the table is fed
    for d in to2:                                   # the agent's own datagram parser
        tab.feed_bytes(d, 0.2)
    assert frames == list(range(100)) and tab.rejected["bad_data"] == 0


# ---------------------------------------------------------------- world
@pytest.fixture
def world_on_sockets(tmp_path):
    """World n = 2 (lockstep options, tlog on) whose links point at our sockets; not run."""
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(3)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
        s.settimeout(1.0)
    gcs = socks[2]
    w = World(SCN, WorldOptions(n=2, lockstep=True, radio_port=None, tlog_dir=str(tmp_path),
                                gcs=gcs.getsockname(), epoch_us=10 ** 15))
    loop = asyncio.new_event_loop()
    w.open(loop)
    for link, s in zip(w.links, socks):
        link.peer = s.getsockname()
    try:
        yield w, socks[:2], gcs, loop
    finally:
        w.close(loop)
        loop.close()
        for s in socks:
            s.close()


def datagrams(sock, first: float = 1.0):
    """Every datagram waiting on ``sock`` (waits up to ``first`` s for the first one)."""
    out = []
    sock.settimeout(first)
    try:
        out.append(sock.recv(65535))
        sock.setblocking(False)
        while True:
            out.append(sock.recv(65535))
    except (BlockingIOError, socket.timeout):
        pass
    return out


def tlog_msgs(path):
    log = mavutil.mavlink_connection(str(path))
    out = []
    while (m := log.recv_match()) is not None:
        out.append(m)
    return out


def test_lockstep_tick_one_datagram_per_vehicle_and_tlog_one_record_per_message(world_on_sockets, tmp_path):
    w, agents, gcs, loop = world_on_sockets
    w.tick(stream_gpi=False, fix=True)              # t_0: due telemetry + ATTITUDE + GPI
    got = [datagrams(s) for s in agents]
    assert [len(g) for g in got] == [1, 1]          # one datagram per vehicle (7 sends before)
    types = [m.get_type() for m in parse(got[0][0])]
    assert types[-2:] == ["ATTITUDE", "GLOBAL_POSITION_INT"]
    assert types[0] == "HEARTBEAT" and len(types) == w.vehicles[0].counts["tx"] == 8
    assert types.count("ADSB_VEHICLE") == 1         # the other aircraft's ADS-B, forwarded (docs/sitl.md)
    assert all(m.get_srcSystem() == 1 for m in parse(got[0][0]))
    assert all(m.get_srcSystem() == 2 for m in parse(got[1][0]))
    g = datagrams(gcs)
    assert sorted(g) == sorted([got[0][0], got[1][0]])  # the ground station: the same 2 datagrams
    w._send_gpi(resend=True)                        # a repeat of t_0: ATTITUDE + GPI, one datagram
    rep = [datagrams(s) for s in agents]
    assert [[m.get_type() for m in parse(d)] for d in rep[0]] == [["ATTITUDE", "GLOBAL_POSITION_INT"]]
    w.answered[1] = True                            # answered agents get no repeat
    w._send_gpi(resend=True)
    assert len(datagrams(agents[0])) == 1 and datagrams(agents[1]) == []
    gcs_count = len(datagrams(gcs))
    assert gcs_count == 3
    sent = w.summary()["datagrams_sent"]
    assert sent == {"vehicles": 5, "gcs": 5, "radio": 0}
    tx = w.vehicles[0].counts["tx"]
    w.close(loop)
    assert w.summary()["datagrams_sent"] == sent   # kept after close
    recs = tlog_msgs(tmp_path / "vehicle1.tlog")
    assert len(recs) == tx == 8 + 2 + 2             # one record per message, not per datagram
    wire = got[0][0] + rep[0][0] + b""
    assert b"".join(m.get_msgbuf() for m in recs[:10]) == wire
    assert all(m._timestamp == 1e9 for m in recs)   # epoch_us + t_us, microseconds -> s


def test_realtime_tick_sends_its_due_messages_as_one_datagram(world_on_sockets):
    w, agents, gcs, loop = world_on_sockets
    veh, seen, adsb = w.vehicles[0], [], []
    for _ in range(20):                             # 0.2 s of 10 ms ticks, real-time streaming
        tx = veh.counts["tx"]
        w.tick()
        w.advance()
        due = veh.counts["tx"] - tx
        d = datagrams(agents[0], first=1.0 if due else 0.05)
        assert len(d) == (1 if due else 0)          # every tick's messages in one datagram
        types = [m.get_type() for m in parse(d[0])] if d else []
        adsb.append(types.count("ADSB_VEHICLE"))    # the other aircraft's ADS-B, forwarded (docs/sitl.md)
        seen.append([t for t in types if t != "ADSB_VEHICLE"])
        assert len(types) == due
        datagrams(agents[1], first=0.05)
    assert seen[0] == ["HEARTBEAT", "SYS_STATUS", "SYSTEM_TIME", "GPS_RAW_INT", "ATTITUDE", "VFR_HUD",
                       "GLOBAL_POSITION_INT"]               # 7 frames, one datagram (7 sends before)
    gpi_only, att_gpi = ["GLOBAL_POSITION_INT"], ["ATTITUDE", "GLOBAL_POSITION_INT"]  # 50 / 10 Hz
    assert seen[1::2] == [[]] * 10 and seen[2::2] == [gpi_only] * 4 + [att_gpi] + [gpi_only] * 4
    assert sum(map(len, seen)) + sum(adsb) == veh.counts["tx"] == 7 + 9 + 1 + 1
    assert adsb == [1] + [0] * 19                   # 2 Hz: in tick 0's datagram, with its telemetry


def test_realtime_step_reads_every_socket_once_and_relays_one_bundle_per_receiver(tmp_path):
    """realtime_io = "step": three agents' broadcasts and setpoints wait on the sockets; one
    World.poll() handles all of them at the step's time and sends each agent one datagram."""
    w = World(SCN, WorldOptions(n=3, radio_port=0, radio_range=float("inf"), setpoint_timeout=30.0))
    loop = asyncio.new_event_loop()
    w.open(loop)
    veh_socks, radio_socks = [], []
    try:
        for link in w.links:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            link.peer = s.getsockname()
            veh_socks.append(s)
        radio = w.radio_link.sock.getsockname()
        sent = {}
        for k in range(2):                      # two broadcasts each, interleaved by sender
            for s in (1, 2, 3):
                if k == 0:
                    r = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                    r.bind(("127.0.0.1", 0))
                    radio_socks.append(r)
                pkt = gpi(enc(s), 20 * k + s)
                sent.setdefault(s, []).append(pkt)
                radio_socks[s - 1].sendto(pkt, radio)
        e = mavlink.MAVLink(None, 1, 191)
        sp = e.set_position_target_local_ned_encode(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 1507, 0, 0, -100,
                                                    30, 0, 0, 0, 0, 0, 0, 0.1).pack(e)
        veh_socks[0].sendto(sp, w.links[0].sock.getsockname())
        time.sleep(0.05)                        # everything is on the world's sockets now
        w.poll()
        assert w.vehicles[0].counts["setpoints"] == 1
        assert w.radio.counts["rx"] == 6 and w.radio.counts["relayed"] == 12
        for s in (1, 2, 3):
            got = datagrams(radio_socks[s - 1])
            others = [o for o in (1, 2, 3) if o != s]
            # one datagram, arrival order (k = 0 of both senders, then k = 1)
            assert got == [sent[others[0]][0] + sent[others[1]][0] + sent[others[0]][1] + sent[others[1]][1]]
        assert w.radio.counts["datagrams"] == 3
    finally:
        w.close(loop)
        loop.close()
        for s in veh_socks + radio_socks:
            s.close()
