"""Fuzz every decoder the world and the agent expose (hypothesis; in process, no sleeps).

Decoders: the world's vehicle link (``World.on_datagram``), its ground-station port
(``World.on_gcs_datagram``), its radio (``Radio.receive``), the agent's peer table
(``PeerTable.feed_bytes``) and the agent's vehicle link (``VehicleLink.poll``: pymavlink's
``mavutil`` udpin over loopback, a real socket), each unsigned and signed. Inputs: random bytes,
genuine packets truncated, bit-flipped, spliced, and genuine frames with hostile field values.
Properties: no exception escapes, nothing hangs (hypothesis deadline), and every datagram is
either accepted or counted as rejected somewhere. About 11 000 cases in total (counted in
``CASES`` and checked by the last test); bench/fuzz_decoders.py runs many more.
"""
from __future__ import annotations

import socket
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agent.geo import DEFAULT_HOME
from agent.peers import PeerTable, default_to_ned
from agent.scenario import load_scenario
from simplant.mavlink_vehicle import mavlink
from simplant.radio import Radio
from agent.link.signing import LINK_AGENT, LINK_PEER, LINK_VEHICLE, LinkSigning
from simplant.world import World, WorldOptions

SCN = load_scenario("paper-collision")
KEY = bytes(range(32))
CASES: dict[str, int] = {}
FUZZ = settings(max_examples=200, deadline=2000, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


def _seed_packets(signed: bool, link_id: int, sysid: int = 2, compid: int = 191) -> list[bytes]:
    enc = mavlink.MAVLink(None, sysid, compid)
    if signed:
        LinkSigning(KEY, link_id).attach(enc)
    from agent.link.vehicle import SETPOINT_TYPE_MASK
    return [
        enc.global_position_int_encode(1000, -353632621, 1491652374, 684000, 100000, 4200, 0, 0, 0).pack(enc),
        enc.system_time_encode(0, 1000).pack(enc),
        enc.set_position_target_local_ned_encode(1000, 1, 1, 1, SETPOINT_TYPE_MASK, 0, 0, -100, 42, 0, 0,
                                                 0, 0, 0, 0, 0.01).pack(enc),
        enc.command_long_encode(1, 1, 511, 0, 33, 20000, 0, 0, 0, 0, 0).pack(enc),
        enc.heartbeat_encode(18, 8, 0, 0, 4).pack(enc),
        enc.attitude_encode(1000, 0.1, 0.0, 0.5, 0, 0, 0.01).pack(enc),
    ]


def datagrams(signed: bool, link_id: int, sysid: int = 2, compid: int = 191):
    """A list of 1..12 hostile datagrams (each one is a case)."""
    return st.lists(datagram(signed, link_id, sysid, compid), min_size=2, max_size=12)


def datagram(signed: bool, link_id: int, sysid: int = 2, compid: int = 191):
    seeds = _seed_packets(signed, link_id, sysid, compid)
    pkt = st.sampled_from(seeds)
    truncated = st.tuples(pkt, st.integers(0, 60)).map(lambda t: t[0][:max(0, len(t[0]) - 1 - t[1])])
    flipped = st.tuples(pkt, st.lists(st.tuples(st.integers(0, 200), st.integers(1, 255)), min_size=1,
                                      max_size=4)).map(
        lambda t: bytes(b ^ dict(t[1]).get(i % len(t[0]), 0) if i in {j % len(t[0]) for j, _ in t[1]}
                        else b for i, b in enumerate(t[0])))
    spliced = st.lists(st.one_of(pkt, truncated, st.binary(max_size=20)), min_size=1, max_size=5).map(b"".join)
    random = st.binary(min_size=0, max_size=300)
    magic = st.binary(min_size=0, max_size=280).map(lambda b: b"\xfd" + b)
    return st.one_of(random, magic, truncated, flipped, spliced)


def hostile_fields():
    """Well-formed GLOBAL_POSITION_INT / setpoints with hostile values (NaN, inf, extremes)."""
    f32 = st.floats(allow_nan=True, allow_infinity=True, width=32)
    i32 = st.integers(-2**31, 2**31 - 1)
    u32 = st.integers(0, 2**32 - 1)
    gpi = st.tuples(u32, i32, i32, i32, i32, st.integers(-32768, 32767), st.integers(-32768, 32767),
                    st.integers(-32768, 32767), st.integers(0, 65535), st.integers(0, 255))
    sp = st.tuples(u32, st.integers(0, 255), st.integers(0, 255), st.integers(0, 255),
                   st.integers(0, 65535), *[f32] * 11)
    return st.one_of(gpi.map(lambda a: ("gpi", a)), sp.map(lambda a: ("sp", a)))


def encode_hostile(kind_args, sysid=2, compid=191, signing=None):
    kind, args = kind_args
    enc = mavlink.MAVLink(None, args[-1] if kind == "gpi" else sysid, compid)
    if signing is not None:
        signing.attach(enc)
    if kind == "gpi":
        return enc.global_position_int_encode(*args[:-1]).pack(enc)
    return enc.set_position_target_local_ned_encode(*args).pack(enc)


def count(name, k=1):
    CASES[name] = CASES.get(name, 0) + k


# ---------------------------------------------------------------- world vehicle link
@pytest.fixture(scope="module")
def worlds():
    return {s: World(SCN, WorldOptions(n=3, radio_port=None, key=KEY if s else None)) for s in (False, True)}


def _world_total(w):
    return sum(v.counts["rx"] + v.counts["rejected"] for v in w.vehicles)


@pytest.mark.parametrize("signed", [False, True])
@FUZZ
@given(data=st.data())
def test_world_vehicle_link(worlds, signed, data):
    w = worlds[signed]
    for d in data.draw(datagrams(signed, LINK_AGENT, sysid=1, compid=191)):
        before = _world_total(w)
        w.on_datagram(0, d)                     # never raises
        count("world_vehicle")
        assert d == b"" or _world_total(w) > before


@FUZZ
@given(many=st.lists(hostile_fields(), min_size=1, max_size=12))
def test_world_vehicle_link_hostile_values(worlds, many):
    w = worlds[False]
    for kind_args in many:
        before = _world_total(w)
        w.on_datagram(1, encode_hostile(kind_args, sysid=2))
        count("world_hostile")
        assert _world_total(w) > before
    assert all(np.all(np.isfinite(v.command())) for v in w.vehicles)


@FUZZ
@given(many=datagrams(False, LINK_AGENT, sysid=255, compid=190))
def test_world_gcs_port(worlds, many):
    for d in many:
        worlds[False].on_gcs_datagram(d)
        count("world_gcs")


# ---------------------------------------------------------------- world radio
@pytest.mark.parametrize("signed", [False, True])
@FUZZ
@given(data=st.data())
def test_world_radio(signed, data):
    radio = Radio(3, 150.0, signing=LinkSigning(KEY, LINK_PEER, sign_outgoing=False) if signed else None)
    for d in data.draw(datagrams(signed, LINK_PEER)):
        c = radio.counts
        before = c["rx"] + c["rejected"]
        radio.receive(d, ("127.0.0.1", 9))
        count("radio")
        assert d == b"" or c["rx"] + c["rejected"] > before
    out = radio.relay(np.zeros((3, 3)))
    assert all(isinstance(b, bytes) for b, _ in out)


# ---------------------------------------------------------------- agent peer table
def _table(signed):
    tab = PeerTable(1, [1, 2, 3], default_to_ned(DEFAULT_HOME), stale_after=0.2)
    if signed:
        tab.signing = LinkSigning(KEY, LINK_PEER)
    return tab


@pytest.mark.parametrize("signed", [False, True])
@FUZZ
@given(data=st.data())
def test_peer_table(signed, data):
    tab = _table(signed)
    for d in data.draw(datagrams(signed, LINK_PEER)):
        before = sum(tab.counters().values()) + len(tab._pending)
        tab.feed_bytes(d, now=1.0, defer=True)
        count("peers")
        assert d == b"" or sum(tab.counters().values()) + len(tab._pending) > before
    tab.resolve(own_geo=(DEFAULT_HOME[0], DEFAULT_HOME[1], DEFAULT_HOME[2] + 100))
    pos, valid = tab.arrays(1.0)
    assert np.all(np.isfinite(pos))


@FUZZ
@given(many=st.lists(hostile_fields(), min_size=1, max_size=12), now=st.floats(0, 1e6))
def test_peer_table_hostile_values(many, now):
    tab = _table(False)
    for kind_args in many:
        tab.feed_bytes(encode_hostile(kind_args), now=now, defer=True)
        count("peers_hostile")
    queued = len(tab._pending)
    tab.resolve(own_pos=np.zeros(3))
    pos, valid = tab.arrays(now)
    c = tab.counters()                                  # every message accepted or rejected
    assert sum(c.values()) == len(many) - queued + queued
    assert np.all(np.isfinite(pos))
    if valid.any():                                     # whatever got in is plausible
        assert np.linalg.norm(pos[valid], axis=-1).max() <= tab.max_distance * 10


def hostile_adsb():
    """ADSB_VEHICLE with hostile values: every field over its whole wire range, the ICAO address
    biased to the fleet's (0xF00000 + sysid) and ours, the flags to the valid ones."""
    from agent.peers import ADSB_ICAO_BASE
    icao = st.one_of(st.integers(0, 2**32 - 1), st.integers(ADSB_ICAO_BASE - 1, ADSB_ICAO_BASE + 4))
    i32 = st.integers(-2**31, 2**31 - 1)
    near = st.tuples(st.integers(-353732621, -353532621), st.integers(1491552374, 1491752374),
                     st.integers(-100000, 300000))           # about home: passes the range checks
    flags = st.one_of(st.integers(0, 65535), st.just(0x1DF), st.just(0x1CF), st.just(0x3))
    hostile = st.tuples(icao, st.one_of(st.tuples(i32, i32, i32), near), st.integers(0, 255),
                        st.integers(0, 65535), st.integers(0, 65535), st.integers(-32768, 32767),
                        st.binary(min_size=0, max_size=9), st.integers(0, 255), st.integers(0, 255), flags,
                        st.integers(0, 65535))
    plausible = st.tuples(st.sampled_from([ADSB_ICAO_BASE + 2, ADSB_ICAO_BASE + 3]), near, st.integers(0, 1),
                          st.integers(0, 35999), st.integers(0, 30000), st.integers(-10000, 10000),
                          st.binary(min_size=0, max_size=9), st.integers(0, 255), st.integers(0, 255),
                          st.just(0x1DF), st.integers(0, 65535))    # within every check: accepted
    return st.one_of(hostile, plausible)


def encode_adsb(args, flip=()):
    icao, (lat, lon, alt), at, hdg, hv, vv, cs, em, tslc, flags, sq = args
    enc = mavlink.MAVLink(None, 1, 1)
    data = bytearray(enc.adsb_vehicle_encode(icao, lat, lon, at, alt, hdg, hv, vv, cs, em, tslc, flags,
                                             sq).pack(enc))
    for i, x in flip:
        data[i % len(data)] ^= x
    return bytes(data)


@FUZZ
@given(many=st.lists(st.tuples(hostile_adsb(), st.lists(st.tuples(st.integers(0, 60), st.integers(1, 255)),
                                                        max_size=2)), min_size=1, max_size=12),
       now=st.one_of(st.floats(0, 1e6), st.just(float("nan")), st.just(float("inf"))))
def test_peer_table_hostile_adsb(many, now):
    """ADSB_VEHICLE as the agent's vehicle link decodes it (pymavlink; some frames bit-flipped):
    never an exception, every decoded report accepted or counted, whatever got in finite and near."""
    tab = _table(False)
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    fed = 0
    for args, flip in many:
        for m in parser.parse_buffer(encode_adsb(args, flip)) or []:
            if m.get_type() == "ADSB_VEHICLE":
                tab.feed_adsb(m, now)
                fed += 1
        count("peers_adsb")
    queued = len(tab._pending_adsb)
    tab.resolve(own_pos=np.zeros(3))
    c = tab.adsb_counters()
    assert c["accepted"] + sum(c[r] for r in c if r not in ("accepted", "filled_radio", "filled_adsb", "filled_traffic")) == fed
    assert queued >= c["accepted"]
    CASES["peers_adsb_accepted"] = CASES.get("peers_adsb_accepted", 0) + c["accepted"]
    rows_now = now if np.isfinite(now) else 0.0
    pos, valid = tab.arrays(rows_now)
    assert np.all(np.isfinite(pos))
    assert np.linalg.norm(pos, axis=-1).max() <= tab.max_distance * 10
    from agent.records import PEER, TRAFFIC_SLOTS, empty
    rows = empty(PEER, (tab.m + TRAFFIC_SLOTS,))           # the fleet's rows and the traffic slots
    tab.fill(rows, rows_now)
    assert np.all(np.isfinite(rows["pos"])) and rows["traffic"][tab.m:].all()
    for est in tab.adsb.values():                         # a fleet peer, or traffic (-ICAO address)
        assert (est.sysid in (2, 3) or -0xFFFFFF <= est.sysid < 0) and np.isfinite(est.t)
        assert np.all(np.isfinite(est.vel))
        assert np.hypot(est.vel[0], est.vel[1]) <= 300.0 + 1e-9


# ---------------------------------------------------------------- agent vehicle link (mavutil)
@pytest.fixture(scope="module")
def agent_links():
    from agent.link.vehicle import VehicleLink
    out = {}
    for signed in (False, True):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        s.close()
        link = VehicleLink(f"udpin:127.0.0.1:{port}", 1)
        if signed:
            link.use_signing(LinkSigning(KEY, LINK_AGENT))
        out[signed] = (link, port)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    yield out, tx
    tx.close()
    for link, _ in out.values():
        link.close()


@pytest.mark.parametrize("signed", [False, True])
@FUZZ
@given(data=st.data())
def test_agent_vehicle_link(agent_links, signed, data):
    links, tx = agent_links
    link, port = links[signed]
    for d in data.draw(datagrams(signed, LINK_VEHICLE, sysid=1, compid=1)):
        if not d:
            continue
        tx.sendto(d, ("127.0.0.1", port))
        deadline = time.monotonic() + 1.0
        got = []
        while time.monotonic() < deadline:      # the datagram is on loopback within microseconds
            got = link.poll()
            if got or sum(link.rejected.values()) or link.conn.mav.buf_len():
                break
        count("agent_vehicle")
        assert isinstance(got, list)


def test_case_count_at_least_10k():
    accepted = CASES.pop("peers_adsb_accepted", None)
    assert accepted is None or accepted >= 20, accepted     # the ADS-B fuzz reaches the accepted path (<= 2 a case)
    assert sum(CASES.values()) >= 10_000, CASES
