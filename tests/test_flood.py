"""Floods of one port must not freeze the world (issue #14; docs/network.md, "Floods").

A real-time signed world (``simplant-world``, 3 vehicles) and, for 10 s, a flooder at full
loopback rate on vehicle 1's socket: 64 kB datagrams of random bytes, of wrong-key signed
setpoints and of unsigned setpoints, and 1400-byte bundles of wrong-key frames. Vehicles 2 and
3 must keep streaming GLOBAL_POSITION_INT with no gap of 0.1 s or more (arrival times are the
kernel's receive stamps, SO_TIMESTAMPNS, so this test's own scheduling does not count) and the
world must still write its summary, with the flood counted.
"""
from __future__ import annotations

import json
import os
import select
import signal
import socket
import struct
import subprocess
import sys
import time

from agent.link.datagram import BoundedReader, Budget, parse_bounded
from agent.link.signing import new_key_file
from simplant.mavlink_vehicle import mavlink
from world_helpers import free_ports

FLOOD_S = 10.0
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)      # Linux: kernel receive time, timespec
ENV = {**os.environ, "OMP_NUM_THREADS": "1"}

FLOODER = r"""
import os, socket, sys, time
os.nice(10)                       # an attacker: it takes what the machine leaves the world
from pymavlink.dialects.v20 import common as m2
host, port, seconds = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
wrong = m2.MAVLink(None, 1, 191)
wrong.signing.secret_key, wrong.signing.sign_outgoing = os.urandom(32), True
plain = m2.MAVLink(None, 1, 191)
def sp(enc):
    return enc.set_position_target_local_ned_encode(0, 1, 1, 1, 3576, 0, 0, -100, 40, 0, 0, 0, 0, 0, 0, 0).pack(enc)
f_wrong, f_plain = sp(wrong), sp(plain)
payloads = [os.urandom(65000), f_wrong * (65000 // len(f_wrong)), f_plain * (65000 // len(f_plain)),
            f_wrong * (1400 // len(f_wrong))]
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.setblocking(False)
n, end = 0, time.monotonic() + seconds
while time.monotonic() < end:
    for p in payloads:
        try:
            s.sendto(p, (host, port))
            n += 1
        except OSError:
            pass
print(n)
"""


def _stamped(sock):
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    except OSError:                  # no kernel stamps: this process's receive time instead
        pass
    return sock


def _recv(sock):
    """(kernel receive time s, source address, GPI count) of one datagram."""
    data, anc, _, addr = sock.recvmsg(65535, socket.CMSG_SPACE(16))
    t = None
    for level, kind, value in anc:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
            sec, ns = struct.unpack("qq", value[:16])
            t = sec + ns * 1e-9
    p = mavlink.MAVLink(None)
    p.robust_parsing = True
    n = sum(m.get_type() == "GLOBAL_POSITION_INT" for m in (p.parse_buffer(data) or []))
    return (time.time() if t is None else t), addr, n


def flood_world(tmp_path, seconds: float = FLOOD_S) -> dict:
    """A real-time signed world of 3 vehicles, vehicle 1's socket flooded for ``seconds``:
    {"gaps": {sysid: [s, ...] of vehicles 2, 3 during the flood}, "sent": datagrams flooded,
    "summary": the world's JSON summary, "returncode", "stderr"} (bench/bench_flood.py prints it)."""
    key = tmp_path / "fleet.key"
    new_key_file(key)
    ports = free_ports(5)
    socks = [_stamped(socket.socket(socket.AF_INET, socket.SOCK_DGRAM)) for _ in range(3)]
    for s, p in zip(socks, ports):
        s.bind(("127.0.0.1", p))
        s.setblocking(False)
    world = subprocess.Popen(
        [sys.executable, "-m", "simplant.world_cli", "--n", "3", "--base-port", str(ports[0]), "--port-step", "1",
         "--radio-port", str(ports[3]), "--key", str(key), "--setpoint-timeout", "1000", "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    flooder = None
    arrivals = {2: [], 3: []}
    sent, out, err = 0, "", ""
    try:
        target, deadline = None, time.monotonic() + 60
        while target is None and time.monotonic() < deadline and world.poll() is None:
            if select.select([socks[0]], [], [], 0.5)[0]:
                target = _recv(socks[0])[1]                       # vehicle 1's world socket
        if target is None:
            raise RuntimeError("no telemetry from the world")
        t_start = time.monotonic()
        flooder = subprocess.Popen([sys.executable, "-c", FLOODER, target[0], str(target[1]), str(seconds)],
                                   stdout=subprocess.PIPE, env=ENV, text=True)
        t_flood0 = time.time()
        while time.monotonic() - t_start < seconds + 0.5:
            ready, _, _ = select.select(socks, [], [], 0.05)
            for s in ready:
                i = socks.index(s)
                try:
                    while True:
                        if i == 0:                                # vehicle 1: keep its socket empty
                            s.recv(65535)
                            continue
                        t, _, n = _recv(s)
                        if n:
                            arrivals[i + 1].append(t)
                except (BlockingIOError, InterruptedError):
                    pass
        sent = int(flooder.communicate(timeout=30)[0].strip() or 0)
        world.send_signal(signal.SIGTERM)
        out, err = world.communicate(timeout=30)
    finally:
        for p in (flooder, world):
            if p is not None and p.poll() is None:
                p.kill()
                p.communicate()
        for s in socks:
            s.close()
    t_flood1 = t_flood0 + seconds
    gaps = {}
    for sysid, ts in arrivals.items():
        during = [t for t in ts if t_flood0 <= t <= t_flood1]
        gaps[sysid] = [b - a for a, b in zip(during, during[1:])]
    lines = out.strip().splitlines()
    return {"gaps": gaps, "sent": sent, "summary": json.loads(lines[-1]) if lines else None,
            "returncode": world.returncode, "stderr": err, "seconds": seconds}


def test_flood_of_one_port_leaves_the_others_on_time_and_the_summary_intact(tmp_path):
    r = flood_world(tmp_path)
    assert r["returncode"] == 0, r["stderr"][-2000:]
    assert r["sent"] > 10_000, f"the flooder sent only {r['sent']} datagrams"
    for sysid, gaps in r["gaps"].items():
        assert len(gaps) > 0.8 * 50 * FLOOD_S, (sysid, len(gaps))
        assert max(gaps) < 0.1, f"vehicle {sysid}: GLOBAL_POSITION_INT gap {max(gaps):.3f} s under the flood"
    summary = r["summary"]                                          # the world's summary, intact
    flood = summary["inbound"]["vehicles"][0]
    assert flood["oversize"] > 0 and flood["over_budget"] + flood["kernel_dropped"] > 0, flood
    assert summary["inbound"]["vehicles"][1]["datagrams"] == 0
    assert summary["signing"]["vehicles"][0]["good"] == 0


def test_bounded_reader_and_parser_keep_to_the_budget():
    """The pieces in process: a 64 kB datagram is cut by the kernel and dropped unparsed; frames
    beyond the round's budget are dropped and counted; the next round reads again."""
    rx, tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM), socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        rx.bind(("127.0.0.1", 0))
        rx.setblocking(False)
        reader = BoundedReader(rx, datagrams=8, frames=10, nbytes=100_000)
        enc = mavlink.MAVLink(None, 1, 191)
        hb = enc.heartbeat_encode(1, 0, 0, 0, 4).pack(enc)
        for d in [os.urandom(65000), hb * 30, hb, hb]:
            tx.sendto(d, rx.getsockname())
        time.sleep(0.05)
        b = reader.budget()
        got = []
        for data, _ in reader.read(b):
            msgs, cut = parse_bounded(mavlink.MAVLink(None), data, b)
            got.append((len(msgs), cut))
        assert got == [(10, True)]                       # 30 frames: 10 taken, the rest dropped
        assert reader.counts["oversize"] == 1 and reader.counts["over_budget"] == 2
        b2 = Budget(8, 10, 100_000)
        tx.sendto(hb, rx.getsockname())
        time.sleep(0.02)
        assert [len(parse_bounded(mavlink.MAVLink(None), d, b2)[0]) for d, _ in reader.read(b2)] == [1]
    finally:
        rx.close()
        tx.close()


def test_the_agents_links_read_one_budget_per_wakeup():
    """The agent's vehicle link (udpin) and radio socket: one poll / drain takes at most its
    budget of a flood (the event loop comes back for the rest), so a flooded port cannot hold
    the agent in one read."""
    from agent.link.radio import RADIO_BUDGET, PeerRadio
    from agent.link.vehicle import VEHICLE_LINK_BUDGET, VehicleLink
    from tools.launch import procs
    port = procs.free_udp_port()
    link = VehicleLink(f"udpin:127.0.0.1:{port}", 1)
    radio = PeerRadio(("127.0.0.1", procs.free_udp_port()))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    enc = mavlink.MAVLink(None, 7, 1)                  # another system's frames: parsed, not ours
    frames = enc.heartbeat_encode(1, 0, 0, 0, 4).pack(enc) * 30
    try:
        for _ in range(100):
            tx.sendto(frames, ("127.0.0.1", port))
            tx.sendto(frames, radio.address)
        time.sleep(0.1)
        got = link.poll()
        c = link.reader.counts
        assert c["datagrams"] == VEHICLE_LINK_BUDGET[0] and len(got) == VEHICLE_LINK_BUDGET[1]
        assert c["over_budget"] == VEHICLE_LINK_BUDGET[0] - 3      # 64 frames = 2 datagrams + a cut one
        parsed = []
        n = radio.drain(lambda d, b: parsed.append(len(parse_bounded(mavlink.MAVLink(None), d, b)[0])))
        assert n <= RADIO_BUDGET[0] and sum(parsed) <= RADIO_BUDGET[1]
        assert radio.reader.counts["datagrams"] == RADIO_BUDGET[0]
        assert len(link.poll()) == VEHICLE_LINK_BUDGET[1]           # the next wake-up reads on
    finally:
        tx.close()
        link.close()
        radio.close()
