"""Hostile input to simplant.world: random, truncated and mutated datagrams and well-formed
packets with hostile field values (hypothesis, in process), and junk on live ports."""
from __future__ import annotations

import random
import time

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from simplant.mavlink_vehicle import mavlink
from simplant.world import World, WorldOptions
from world_helpers import AGENT_MASK, SCN, T, agents, running_world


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
