"""ADS-B (docs/sitl.md "ADS-B"): the world's emulated ADS-B Out / In forwarding (simplant/adsb.py)
and the peer table's second source (agent/peers.py feed_adsb, fill)."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

from agent.geo import geodetic_to_ned
from agent.link.dialect import mavlink
from agent.peers import ADSB_ICAO_BASE, PeerTable
from agent.records import PEER, empty
from agent.scenario import load_scenario
from simplant.world import World, WorldOptions
from tests.test_peers import HOME, flat_to_ned, ned_to_geo, packet

SCN = load_scenario("paper-collision")


# ---------------------------------------------------------------- the world's ADS-B Out / In
def world_ticks(steps, **kw):
    """Run an in-process world (no sockets) for ``steps`` physics steps; the messages each
    vehicle would send, per step: {step: [msgs of vehicle 1, ...]}."""
    w = World(SCN, WorldOptions(n=3, radio_port=None, **kw))
    out = {}
    parser = mavlink.MAVLink(None)

    def emit(i, msgs):                     # as the agent would decode the datagram
        got = out.setdefault(w.steps, [[] for _ in range(w.n)])[i]
        for m in msgs:
            if m is not None:
                got.extend(parser.parse_buffer(w.vehicles[i].encode(m)) or [])
    w.emit = emit
    truth = {}
    for _ in range(steps):
        truth[w.steps] = w.states()
        w.tick()
        w.advance()
    return w, out, truth


def adsb_of(msgs):
    return [m for m in msgs if m.get_type() == "ADSB_VEHICLE"]


def test_world_forwards_the_others_adsb_at_the_rate_in_mavlink_units():
    w, out, truth = world_ticks(120)                  # 1.2 s at dt = 0.01, default 2 Hz
    steps = sorted(k for k, per in out.items() if any(adsb_of(m) for m in per))
    assert steps == [0, 50, 100]
    home = w.home
    for k in steps:
        for i, msgs in enumerate(out[k]):
            got = {m.ICAO_address: m for m in adsb_of(msgs)}
            assert sorted(got) == sorted(ADSB_ICAO_BASE + j + 1 for j in range(3) if j != i)   # never its own
            for j in range(3):
                if j == i:
                    continue
                m, st = got[ADSB_ICAO_BASE + j + 1], truth[k][j]
                ned = geodetic_to_ned(np.array([m.lat * 1e-7]), np.array([m.lon * 1e-7]),
                                      np.array([m.altitude * 1e-3]), home).reshape(3)
                assert np.linalg.norm(ned - st.pos) < 0.05                 # degE7, mm AMSL
                vn, ve = st.vel_ne
                assert m.hor_velocity == pytest.approx(math.hypot(vn, ve) * 100, abs=1)   # cm/s
                assert m.heading == round(math.degrees(math.atan2(ve, vn)) * 100) % 36000  # cdeg
                assert m.ver_velocity == round(st.climb * 100)                # cm/s, up
                assert m.callsign == f"UAV{j + 1}" and m.tslc == 0
                assert m.altitude_type == mavlink.ADSB_ALTITUDE_TYPE_GEOMETRIC
                need = (mavlink.ADSB_FLAGS_VALID_COORDS | mavlink.ADSB_FLAGS_VALID_ALTITUDE
                        | mavlink.ADSB_FLAGS_VALID_HEADING | mavlink.ADSB_FLAGS_VALID_VELOCITY)
                assert m.flags & need == need
                assert m.get_srcSystem() == i + 1 and m.get_srcComponent() == 1    # from our autopilot
    assert w.summary()["adsb"]["forwarded"] == 3 * 2 * 3


def test_world_adsb_rate_zero_is_off_and_rate_is_configurable():
    w, out, _ = world_ticks(120, adsb_rate=0.0)
    assert not any(adsb_of(m) for per in out.values() for m in per) and w.summary()["adsb"] is None
    _, out, _ = world_ticks(120, adsb_rate=1.0)
    assert sorted(k for k, per in out.items() if any(adsb_of(m) for m in per)) == [0, 100]


def test_world_adsb_loss_is_seeded_and_about_its_probability():
    def lost(seed):
        w, out, _ = world_ticks(1001, adsb_rate=10.0, adsb_loss=0.3, seed=seed)
        return w.summary()["adsb"], [[len(adsb_of(m)) for m in per] for _, per in sorted(out.items())]
    a, b, c = lost(1), lost(1), lost(2)
    assert a == b and a != c                           # deterministic per seed
    s = a[0]
    assert s["forwarded"] + s["lost"] == 101 * 6
    assert 0.2 < s["lost"] / (101 * 6) < 0.4


def test_world_cli_adsb_rate_option():
    from simplant.world_cli import build_parser
    p = build_parser()
    assert p.parse_args([]).adsb_rate == 2.0
    assert p.parse_args(["--adsb-rate", "0"]).adsb_rate == 0.0
    with pytest.raises(SystemExit):
        p.parse_args(["--adsb-rate", "-1"])


# ---------------------------------------------------------------- the peer table's second source
ENC = mavlink.MAVLink(None, 1, 1)
FLAGS = 0x1DF


def adsb_msg(sysid, ned, tslc=0, vel=(40.0, 0.0, 0.0), flags=FLAGS, icao=None, heading=None, hv=None):
    lat, lon, alt = ned_to_geo(ned)
    hdg = round(math.degrees(math.atan2(vel[1], vel[0])) * 100) % 36000 if heading is None else heading
    hv = round(math.hypot(vel[0], vel[1]) * 100) if hv is None else hv
    m = ENC.adsb_vehicle_encode(ADSB_ICAO_BASE + sysid if icao is None else icao, round(lat * 1e7),
                                round(lon * 1e7), 1, round(alt * 1000), hdg, hv, round(-vel[2] * 100),
                                b"UAV", 14, tslc, flags, 0)
    return ENC.decode(bytearray(m.pack(ENC)))


def table(own=1, stale=0.2):
    return PeerTable(own, [1, 2, 3], flat_to_ned, stale_after=stale)


def fill(tab, now):
    rows = empty(PEER, (tab.m,))
    tab.fill(rows, now)
    return rows


def test_adsb_alone_fills_the_peer_with_advisory_zero_and_its_age():
    tab = table()
    assert tab.feed_adsb(adsb_msg(3, (100.0, 20.0, -100.0), tslc=1, vel=(0.0, 30.0, -2.0)), now=10.0)
    rows = fill(tab, 10.0)
    r = rows[1]                                        # slot 1 = sysid 3
    assert np.allclose(r["pos"], (100.0, 20.0, -100.0), atol=0.02)
    assert np.allclose(r["vel"], (0.0, 30.0, -2.0), atol=0.01)
    assert r["stamp"] == pytest.approx(9.0) and r["advisory"] == 0
    assert not r["valid"]                              # 1 s old > stale_after 0.2: not in N_i
    assert tab.source == ["", "adsb"] and not rows[0]["valid"] and rows[0]["stamp"] == -np.inf
    assert fill(tab, 9.1)[1]["valid"]                  # 0.1 s old: in N_i by the same rule


def test_fill_takes_the_fresher_source_radio_on_a_tie():
    tab = table()
    tab.feed_bytes(packet(2, 5.0, (10.0, 0.0, -100.0)), now=5.0)
    tab.advisory[2] = (5.0, 7)
    tab.feed_adsb(adsb_msg(2, (11.0, 0.0, -100.0)), now=5.0)       # same age: the radio's
    rows = fill(tab, 5.0)
    assert tab.source[0] == "radio" and rows[0]["advisory"] == 7
    assert rows[0]["pos"][0] == pytest.approx(10.0, abs=0.02)
    tab.feed_adsb(adsb_msg(2, (14.0, 0.0, -100.0)), now=5.1)       # fresher: ADS-B, advisory 0
    rows = fill(tab, 5.1)
    assert tab.source[0] == "adsb" and rows[0]["advisory"] == 0 and rows[0]["valid"]
    assert rows[0]["pos"][0] == pytest.approx(14.0, abs=0.02) and rows[0]["stamp"] == pytest.approx(5.1)
    tab.feed_bytes(packet(2, 5.2, (18.0, 0.0, -100.0)), now=5.2)   # the radio again
    assert fill(tab, 5.2)[0]["pos"][0] == pytest.approx(18.0, abs=0.02) and tab.source[0] == "radio"
    c = tab.adsb_counters()
    assert c["accepted"] == 2 and c["filled_radio"] == 2 and c["filled_adsb"] == 1


def test_adsb_keeps_a_peer_whose_radio_went_silent():
    tab = table()
    tab.feed_bytes(packet(2, 1.0, (0.0, 0.0, -100.0)), now=1.0)
    for k in range(1, 20):                             # 2 Hz for 9.5 s after the radio stopped
        tab.feed_adsb(adsb_msg(2, (k * 21.0, 0.0, -100.0)), now=1.0 + 0.5 * k)
        rows = fill(tab, 1.0 + 0.5 * k + 0.02)
        assert tab.source[0] == "adsb" and rows[0]["stamp"] == pytest.approx(1.0 + 0.5 * k)
    assert rows[0]["pos"][0] == pytest.approx(19 * 21.0, abs=0.05)


@pytest.mark.parametrize("kw, reason", [
    ({"icao": ADSB_ICAO_BASE + 1}, "own_icao"), ({"icao": 0}, "unknown_icao"), ({"flags": 0}, "incomplete"),
    ({"flags": FLAGS & ~mavlink.ADSB_FLAGS_VALID_ALTITUDE}, "incomplete"),
    ({"heading": 36000}, "bad_value"), ({"hv": 65535}, "bad_value"),
    ({"vel": (40.0, 0.0, -200.0)}, "bad_value"),
])
def test_adsb_rejections_are_counted(kw, reason):
    tab = table()
    assert not tab.feed_adsb(adsb_msg(2, (0.0, 0.0, -100.0), **kw), now=1.0)
    assert tab.adsb_counters()[reason] == 1 and tab.adsb_counters()["accepted"] == 0
    assert tab.counters()["accepted"] == 0 and sum(tab.counters().values()) == 0   # the radio's untouched


def test_adsb_old_duplicate_far_and_bad_position():
    tab = table()
    assert tab.feed_adsb(adsb_msg(2, (0.0, 0.0, -100.0)), now=2.0)
    assert not tab.feed_adsb(adsb_msg(2, (0.0, 0.0, -100.0)), now=2.0)            # duplicate
    tab.resolve(own_pos=np.zeros(3))
    assert not tab.feed_adsb(adsb_msg(2, (0.0, 0.0, -100.0), tslc=1), now=2.5)   # refers to 1.5 s: old
    assert tab.feed_adsb(adsb_msg(3, (9000.0, 0.0, -100.0)), now=2.0)
    tab.resolve(own_pos=np.zeros(3))                                             # 9 km: too far
    m = adsb_msg(3, (0.0, 0.0, -100.0))
    m.lat = 91 * 10 ** 7
    assert not tab.feed_adsb(m, now=3.0)
    m = adsb_msg(3, (0.0, 0.0, -100.0))
    m.altitude = None                                                            # hostile object
    assert not tab.feed_adsb(m, now=3.0)
    c = tab.adsb_counters()
    assert (c["accepted"], c["duplicate"], c["old"], c["too_far"], c["bad_value"]) == (1, 1, 1, 1, 2)
    tab.clear()
    assert not tab.adsb and fill(tab, 3.0)["stamp"][0] == -np.inf


# ---------------------------------------------------------------- from an autopilot (hardware path)
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4", "generic"])
def test_agent_reads_adsb_vehicle_from_its_autopilot(autopilot):
    """An in-process agent on vehicle 1 of an emulated ArduPlane / PX4 / generic fleet (real time,
    real sockets): the adapter is the autopilot's, and the ADSB_VEHICLE its autopilot forwards
    become the peer table's ADS-B estimates of vehicles 2 and 3 -- dead reckoned to the world's
    time they are where the world has them (the receipt-time stamp holds in real time)."""
    from agent.process import AgentConfig, AgentProcess
    from tests.agent_helpers import pump
    from tests.world_helpers import running_world
    with running_world(n=3, autopilot=autopilot) as (world, ports):
        proc = AgentProcess(AgentConfig(connect=f"udpin:127.0.0.1:{ports[0]}", sysid=1, scenario=SCN,
                                        peer_radio=("127.0.0.1", ports[3]), quiet=True, tlog=False))
        try:
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline and proc.peers.adsb_accepted < 6:
                pump(proc, 0.05)
            assert proc.hw.kind == autopilot
            assert proc.peers.adsb_accepted >= 6, proc.peers.adsb_counters()
            c = proc.peers.adsb_counters()
            assert c["own_icao"] == c["unknown_icao"] == c["bad_value"] == c["incomplete"] == 0
            pump(proc, 0.05)
            t_w, truth = world.t_us * 1e-6, world.true_positions()
            lag = proc._t_peer + (time.perf_counter() - proc._rx_step) - t_w    # our clock vs the world's
            for sysid in (2, 3):
                est = proc.peers.adsb[sysid]
                dr = est.pos + np.asarray(est.vel) * (t_w + lag - est.t)
                assert np.linalg.norm(dr - truth[sysid - 1]) < 4.0, (sysid, dr, truth[sysid - 1])
                assert np.hypot(est.vel[0], est.vel[1]) == pytest.approx(42.0, abs=1.0)
        finally:
            proc.close()


def test_aircraft_outside_the_fleet_fill_the_traffic_slots():
    """An ICAO address that is no fleet member is traffic: it takes one of the TRAFFIC_SLOTS rows
    after the fleet's (``traffic`` and ``adsb`` set), keeps it while heard; a fifth takes the slot
    of the oldest report. With no traffic slots it is rejected as unknown."""
    from agent.records import TRAFFIC_SLOTS
    tab = table()
    for k in range(TRAFFIC_SLOTS + 1):
        assert tab.feed_adsb(adsb_msg(0, (100.0 * (k + 1), 0.0, -100.0), icao=0xE00000 + k), now=1.0 + k)
    rows = empty(PEER, (tab.m + TRAFFIC_SLOTS,))
    tab.fill(rows, 6.0)
    assert not rows["traffic"][:tab.m].any() and rows["traffic"][tab.m:].all()
    assert rows["adsb"][tab.m:].all() and not np.isfinite(rows["stamp"][:tab.m]).any()
    held = sorted(round(float(p)) for p in rows["pos"][tab.m:, 0])
    assert held == [200, 300, 400, 500]                    # the oldest (100 m, t = 1 s) gave way
    assert fill(tab, 6.0)["stamp"].tolist() == [-np.inf, -np.inf]   # a table of fleet rows only
    none = PeerTable(1, [1, 2, 3], flat_to_ned, stale_after=0.2, traffic_slots=0)
    assert not none.feed_adsb(adsb_msg(0, (0.0, 0.0, -100.0), icao=0xABCDEF), now=1.0)
    assert none.adsb_counters()["unknown_icao"] == 1



def test_a_turning_aircraft_gets_its_turn_rate_from_two_reports():
    """Two ADS-B reports of an aircraft outside the fleet whose heading went from 0 to 6 deg in
    1 s: its traffic row carries 6 deg/s (agent/traffic.py turn_rate); a first report, or two
    more than TURN_GAP apart, carry none."""
    from agent.records import TRAFFIC_SLOTS
    tab = table()
    icao = 0xE00001
    v0, v1 = (40.0, 0.0, 0.0), (40.0 * math.cos(math.radians(6)), 40.0 * math.sin(math.radians(6)), 0.0)
    rows = empty(PEER, (tab.m + TRAFFIC_SLOTS,))
    assert tab.feed_adsb(adsb_msg(0, (500.0, 0.0, -100.0), vel=v0, icao=icao), now=1.0)
    tab.fill(rows, 1.0)
    assert rows["turn"][tab.m] == 0.0
    assert tab.feed_adsb(adsb_msg(0, (540.0, 2.0, -100.0), vel=v1, icao=icao), now=2.0)
    tab.fill(rows, 2.0)
    assert math.degrees(rows["turn"][tab.m]) == pytest.approx(6.0, abs=0.02)
    assert tab.feed_adsb(adsb_msg(0, (700.0, 9.0, -100.0), vel=v0, icao=icao), now=6.0)
    tab.fill(rows, 6.0)
    assert rows["turn"][tab.m] == 0.0                                     # 4 s later: no rate
