"""Signed links across links and restarts (issue #14; docs/network.md, "Signed links").

MAVLink 2 replay protection is per stream (link id, system id, component id) with a monotonic
timestamp. A receiver binds each of its links to the streams it expects, keeps the stream
timestamps across all its sockets, and never learns a return address from a frame it has not
authenticated for that link; senders stamp from the wall clock (10 us units since 2015), so a
restarted sender is always ahead of what it sent before. In process, no sleeps: the wall clock
is moved by hand where the test is about time.
"""
from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from agent.link import signing
from agent.link.signing import LINK_AGENT, LINK_PEER, LINK_VEHICLE, LinkSigning
from agent.link.vehicle import SETPOINT_TYPE_MASK
from agent.peers import make_encoder
from agent.scenario import load_scenario
from simplant.mavlink_vehicle import mavlink
from simplant.world import World, WorldOptions
from tools.launch import procs

SCN = load_scenario("paper-collision")
KEY = bytes(range(32))


def agent_encoder(sysid, link_id=LINK_AGENT, ctx=None):
    enc = make_encoder(sysid)
    LinkSigning(KEY, link_id).attach(enc)
    return enc


def setpoints(enc, sysid, n):
    return [enc.set_position_target_local_ned_encode(
        20 * k, sysid, 1, mavlink.MAV_FRAME_LOCAL_NED, SETPOINT_TYPE_MASK, 0, 0, -100, 40, 0, 0,
        0, 0, 0, 0, 0.01).pack(enc) for k in range(n)]


def gpi(enc, k):
    return enc.global_position_int_encode(1000 + 20 * k, -353632621, 1491652374, 684000, 100000,
                                          4200, 0, 0, 0).pack(enc)


# ---------------------------------------------------------------- replay onto another link
@pytest.mark.parametrize("vehicle_first", [True, False])
def test_agent_setpoints_replayed_to_the_gcs_port_are_rejected(vehicle_first):
    """100 setpoints of agent 1's vehicle link sent to the world's GCS socket: none executed,
    counted by cause (whether the vehicle link saw them first or not)."""
    w = World(SCN, WorldOptions(n=2, radio_port=None, key=KEY))
    pkts = setpoints(agent_encoder(1), 1, 100)
    veh = w.vehicles[0]
    if vehicle_first:
        for p in pkts:
            w.on_datagram(0, p)
        assert veh.counts["setpoints"] == 100
    before = veh.counts["setpoints"]
    for p in pkts:
        w.on_gcs_datagram(p)
    assert veh.counts["setpoints"] == before, "replayed setpoints executed through the GCS port"
    gcs = w.summary()["signing"]["gcs"]
    assert gcs["wrong_link"] + gcs["replayed"] == 100 and gcs["good"] == 0
    assert w.summary()["gcs_rejected"] == 100


def test_a_gcs_signs_with_its_own_stream_and_is_served():
    """A ground station (system 255) with the key still commands any vehicle through the GCS port."""
    w = World(SCN, WorldOptions(n=2, radio_port=None, key=KEY))
    gcs = make_encoder(255, 190)
    LinkSigning(KEY, 0).attach(gcs)       # MAVProxy's first link signs with link id 0
    w.on_gcs_datagram(gcs.command_long_encode(2, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 7, 0, 0, 0, 0, 0).pack(gcs))
    assert w.vehicles[1].counts["commands"] == 1 and w.summary()["signing"]["gcs"]["good"] == 1


def test_vehicle_telemetry_replayed_to_the_radio_is_not_relayed_nor_a_route():
    """Vehicle 2's (world-signed) telemetry sent to the radio from an attacker's address: not
    accepted, and agent 2's peer traffic still goes to agent 2, never to the attacker."""
    w = World(SCN, WorldOptions(n=3, radio_port=15550, radio_range=float("inf"), key=KEY))
    radio = w.radio
    tele = w.vehicles[1].encode(w.vehicles[1].heartbeat())          # signed by the world, link 0
    agent1, agent2 = agent_encoder(1, LINK_PEER), agent_encoder(2, LINK_PEER)
    radio.receive(gpi(agent2, 0), ("127.0.0.1", 2002))             # agent 2 makes itself known
    assert radio.receive(tele, ("127.0.0.1", 6666)) == 0
    assert radio.addr[2] == ("127.0.0.1", 2002), "the radio learned a route from a replayed frame"
    radio.pending.clear()
    radio.receive(gpi(agent1, 1), ("127.0.0.1", 2001))
    dests = [addr for _, addr in radio.relay(np.zeros((3, 3)))]
    assert dests == [("127.0.0.1", 2002)]
    s = w.summary()["signing"]["radio"]
    assert s["wrong_link"] == 1 and s["good"] == 2


def test_own_peer_frames_replayed_to_the_vehicle_link_are_rejected_and_not_a_peer():
    """Agent 1's own peer broadcasts (its system id, link 2) sent to its vehicle port from another
    address: they must not count as its vehicle's packets nor redirect its setpoints."""
    from agent.process import AgentConfig, AgentProcess
    from agent_helpers import pump
    port = procs.free_udp_port()
    proc = AgentProcess(AgentConfig(connect=f"udpin:127.0.0.1:{port}", sysid=1, scenario=SCN, key=KEY,
                                    peer_radio=("127.0.0.1", procs.free_udp_port()), quiet=True))
    veh = make_encoder(1, 1)
    LinkSigning(KEY, LINK_VEHICLE).attach(veh)
    own_peer = agent_encoder(1, LINK_PEER)
    vs, atk = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    try:
        for s in (vs, atk):
            s.bind(("127.0.0.1", 0))
        vs.sendto(veh.heartbeat_encode(1, 0, 0, 15, 4).pack(veh), ("127.0.0.1", port))
        pump(proc)
        assert proc.last_rx is not None and proc.vehicle.peer == vs.getsockname()
        for k in range(20):
            atk.sendto(gpi(own_peer, k), ("127.0.0.1", port))
        deadline = time.monotonic() + 2.0
        while sum(proc.vehicle.rejected.values()) < 20 and time.monotonic() < deadline:
            pump(proc, 0.05)
        assert proc.vehicle.rejected["wrong_link"] == 20 and proc.steps == 0
        assert proc.vehicle.peer == vs.getsockname() and proc.vehicle.peer_changes == 1
    finally:
        vs.close()
        atk.close()
        proc.close()


def test_the_gcs_copy_of_telemetry_is_the_gcs_links_own_frame():
    """The world sends each link its own frame (link id 3 to the GCS, 0 to the agent): telemetry
    taken from the GCS stream and sent to an agent is a frame of another link there."""
    from agent.link.signing import LINK_GCS, StreamFilter

    class Capture:
        def __init__(self):
            self.sent = []

        def send(self, data, addr=None):
            self.sent.append(data)
    w = World(SCN, WorldOptions(n=1, radio_port=None, key=KEY))
    w.links, w.gcs_link = [Capture()], Capture()
    w.emit(0, [w.vehicles[0].heartbeat()])
    to_agent, to_gcs = w.links[0].sent[0], w.gcs_link.sent[0]
    assert to_agent[-13] == LINK_VEHICLE and to_gcs[-13] == LINK_GCS
    assert to_agent[:-13] == to_gcs[:-13]                       # the same message
    agent = signing.SigningContext(KEY).link(LINK_AGENT, accept=StreamFilter([LINK_VEHICLE], [1]))
    assert agent.parser().parse_buffer(to_gcs)[0].get_type() == "BAD_DATA"
    assert agent.counters()["wrong_link"] == 1
    assert agent.parser().parse_buffer(to_agent)[0].get_type() == "HEARTBEAT"


def test_stream_timestamps_are_kept_across_the_receivers_links():
    """One process, one table: a frame taken on one of its links is old on every other."""
    ctx = signing.SigningContext(KEY)
    a = ctx.link(LINK_AGENT, name="a")
    b = ctx.link(LINK_AGENT, name="b")
    enc = agent_encoder(1)
    pkt = setpoints(enc, 1, 1)[0]
    assert [m.get_type() for m in a.parser().parse_buffer(pkt)] == ["SET_POSITION_TARGET_LOCAL_NED"]
    assert [m.get_type() for m in b.parser().parse_buffer(pkt)] == ["BAD_DATA"]
    assert b.counters()["replayed"] == 1


# ---------------------------------------------------------------- restarts and the wall clock
class WallClock:
    """``time.time`` moved by hand (everything else keeps the real clock)."""

    def __init__(self, monkeypatch, t0=1.8e9):
        self.t = t0
        monkeypatch.setattr(time, "time", lambda: self.t)


def test_a_receiver_restarted_after_a_minute_accepts_the_vehicle_stream(monkeypatch):
    """The issue's restart: the world's vehicle stream must carry wall-clock timestamps, so an
    agent (re)started 90 s after the world accepts it (before: 'replayed' forever)."""
    clock = WallClock(monkeypatch)
    w = World(SCN, WorldOptions(n=1, radio_port=None, key=KEY))
    veh = w.vehicles[0]
    for _ in range(500):                      # 90 s of a few packets per second
        veh.encode(veh.heartbeat())
        clock.t += 0.18
    agent = LinkSigning(KEY, LINK_AGENT)      # the restarted agent's vehicle link
    frame = veh.encode(veh.heartbeat())
    assert [m.get_type() for m in agent.parser().parse_buffer(frame)] == ["HEARTBEAT"]


def test_a_restarted_sender_is_ahead_of_everything_it_sent_before(monkeypatch):
    """A sender that ran far faster than 100 000 packets/s (timestamps ahead of the clock) and
    restarts within a second: still never behind what it sent (the receiver keeps the stream)."""
    clock = WallClock(monkeypatch)
    world = LinkSigning(KEY, LINK_VEHICLE)    # the receiving side, alive throughout
    enc = agent_encoder(1)
    for p in setpoints(enc, 1, 3000):         # 3000 packets inside one 10 us tick
        assert world.parser().parse_buffer(p)[0].get_type() != "BAD_DATA"
    clock.t += 1.0                            # restart one second later
    enc2 = agent_encoder(1)
    first = setpoints(enc2, 1, 1)[0]
    assert world.parser().parse_buffer(first)[0].get_type() == "SET_POSITION_TARGET_LOCAL_NED"


def test_signing_timestamp_is_the_wall_clock_in_10us_since_2015(monkeypatch):
    clock = WallClock(monkeypatch, t0=1420070400 + 86400.0)      # 2015-01-02 00:00 UTC
    enc = agent_encoder(1)
    clock.t += 1.0
    pkt = setpoints(enc, 1, 1)[0]
    ts = int.from_bytes(pkt[-12:-6], "little")
    assert ts == (86400 + 1) * 100_000                            # not the start time + a count


def test_a_sender_rejected_for_its_timestamp_gets_one_line(monkeypatch):
    said = []
    ctx = signing.SigningContext(KEY, say=said.append)
    link = ctx.link(LINK_AGENT, name="vehicle link")
    enc = agent_encoder(1)
    pkts = setpoints(enc, 1, 50)
    for p in pkts:
        link.parser().parse_buffer(p)
    for p in pkts:                                                # every one replayed
        link.parser().parse_buffer(p)
    assert link.counters()["replayed"] == 50
    assert len(said) == 1, said
    line = said[0]
    assert "\n" not in line and "vehicle link" in line and "sysid 1" in line and "replayed" in line
