"""agent.peers: decode peers' GLOBAL_POSITION_INT, freshest per id, staleness, rejection counters."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from agent.peers import PeerTable, encode_estimate, make_encoder

HOME = (47.0, 8.0, 500.0)
R = 6378137.0


def flat_to_ned(lat, lon, alt):
    """Spherical local tangent plane: enough for a test independent of agent.geo; (K, 3)."""
    lat, lon, alt = (np.atleast_1d(np.asarray(x, float)) for x in (lat, lon, alt))
    n = np.radians(lat - HOME[0]) * R
    e = np.radians(lon - HOME[1]) * R * math.cos(math.radians(HOME[0]))
    return np.stack([n, e, -(alt - HOME[2])], axis=-1)


def ned_to_geo(ned):
    lat = HOME[0] + math.degrees(ned[0] / R)
    lon = HOME[1] + math.degrees(ned[1] / (R * math.cos(math.radians(HOME[0]))))
    return lat, lon, HOME[2] - ned[2]


def packet(sysid, t, ned, compid=191):
    lat, lon, alt = ned_to_geo(ned)
    return encode_estimate(make_encoder(sysid, compid), t, lat, lon, alt, alt - HOME[2])


def table(own=1, n=3, stale=0.5, **kw):
    return PeerTable(own, range(1, n + 1), flat_to_ned, stale_after=stale, **kw)


def test_decode_slots_and_freshest():
    tab = table(own=2)
    assert tab.peer_ids == [1, 3] and tab.m == 2
    assert tab.feed_bytes(packet(3, 1.00, [10.0, 20.0, -100.0]), now=1.02) == 1
    assert tab.feed_bytes(packet(1, 1.00, [-5.0, 0.0, -100.0]), now=1.02) == 1
    pos, valid = tab.arrays(1.02)
    assert pos.shape == (1, 2, 3) and valid.shape == (1, 2) and valid.all()
    np.testing.assert_allclose(pos[0, 0], [-5.0, 0.0, -100.0], atol=0.02)   # 1e-7 deg ~ 1 cm
    np.testing.assert_allclose(pos[0, 1], [10.0, 20.0, -100.0], atol=0.02)
    # newer replaces, older and equal are refused
    assert tab.feed_bytes(packet(3, 1.04, [11.0, 20.0, -100.0]), now=1.05) == 1
    assert tab.feed_bytes(packet(3, 1.02, [99.0, 20.0, -100.0]), now=1.05) == 0
    assert tab.feed_bytes(packet(3, 1.04, [98.0, 20.0, -100.0]), now=1.05) == 0
    np.testing.assert_allclose(tab.arrays(1.05)[0][0, 1], [11.0, 20.0, -100.0], atol=0.02)
    c = tab.counters()
    assert (c["accepted"], c["old"], c["duplicate"]) == (3, 1, 1)


def test_staleness_removes_peer_from_neighbourhood():
    tab = table(stale=0.5)
    tab.feed_bytes(packet(2, 10.0, [0.0, 30.0, -100.0]), now=10.0)
    assert tab.arrays(10.5)[1].tolist() == [[True, False]]
    assert tab.arrays(10.51)[1].tolist() == [[False, False]]
    assert tab.n_valid(10.2) == 1
    tab.feed_bytes(packet(2, 10.6, [0.0, 31.0, -100.0]), now=10.6)   # comes back when heard again
    assert tab.n_valid(10.7) == 1


def test_rejections_are_counted():
    tab = table(own=1, max_distance=2000.0, max_future=1.0)
    own = np.array([0.0, 0.0, -100.0])
    cases = [
        (packet(1, 1.0, [5.0, 5.0, -100.0]), "own_sysid"),
        (packet(7, 1.0, [5.0, 5.0, -100.0]), "unknown_sysid"),
        (packet(2, 1.0, [3000.0, 0.0, -100.0]), "too_far"),
        (packet(2, 1.0, [1e6, 0.0, -100.0]), "too_far"),
        (packet(2, 9.0, [5.0, 5.0, -100.0]), "future"),
        (b"\xfd\x09\x00\x00garbage-not-mavlink", "bad_data"),
    ]
    for data, reason in cases:
        before = tab.counters()[reason]
        assert tab.feed_bytes(data, now=1.0, own_pos=own) == 0, reason
        assert tab.counters()[reason] > before, reason
    hb = make_encoder(2).heartbeat_encode(18, 8, 0, 0, 4)
    assert tab.feed_bytes(hb.pack(make_encoder(2)), now=1.0) == 0
    assert tab.counters()["other_msg"] == 1
    # out-of-range latitude (int32 lat of 100 deg)
    mav = make_encoder(3)
    bad = mav.global_position_int_encode(1000, int(100e7), 0, 0, 0, 0, 0, 0, 0).pack(mav)
    assert tab.feed_bytes(bad, now=1.0) == 0 and tab.counters()["bad_value"] == 1
    assert not tab.arrays(1.0)[1].any() and (tab.arrays(1.0)[0] == 0).all()
    # a converter returning NaN is refused too
    nan_tab = PeerTable(1, [1, 2], lambda *a: np.array([[np.nan, 0.0, 0.0]]), stale_after=1.0)
    assert nan_tab.feed_bytes(packet(2, 1.0, [0.0, 0.0, 0.0]), now=1.0) == 0
    assert nan_tab.counters()["bad_value"] == 1
    assert not tab.put(2, math.nan, np.zeros(3), now=1.0)
    assert not tab.put(2, 1.0, np.array([0.0, math.inf, 0.0]), now=1.0)


def test_several_messages_in_one_datagram_and_datagrams_independent():
    tab = table(own=3)
    data = packet(1, 2.0, [1.0, 2.0, -90.0]) + packet(2, 2.0, [3.0, 4.0, -90.0])
    assert tab.feed_bytes(data, now=2.0) == 2
    p = packet(1, 2.1, [1.5, 2.0, -90.0])
    assert tab.feed_bytes(p[:7], now=2.1) == 0       # a truncated datagram is dropped ...
    assert tab.feed_bytes(p, now=2.1) == 1           # ... and does not spoil the next one
    corrupt = bytearray(packet(2, 2.2, [3.0, 4.0, -90.0]))
    corrupt[-1] ^= 0xFF                              # CRC error
    assert tab.feed_bytes(bytes(corrupt), now=2.2) == 0 and tab.counters()["bad_data"] >= 1


def test_deferred_batch_conversion_with_own_fix():
    calls = []

    def counting(lat, lon, alt):
        calls.append(len(np.atleast_1d(lat)))
        return flat_to_ned(lat, lon, alt)

    tab = PeerTable(2, [1, 2, 3, 4], counting, stale_after=1.0, max_distance=1000.0)
    assert tab.feed_bytes(packet(1, 5.0, [10.0, 0.0, -100.0]), now=5.0, defer=True) == 1
    assert tab.feed_bytes(packet(3, 5.0, [20.0, 0.0, -100.0]), now=5.0, defer=True) == 1
    assert tab.feed_bytes(packet(4, 5.0, [5000.0, 0.0, -100.0]), now=5.0, defer=True) == 1
    assert calls == [] and tab.counters()["accepted"] == 0
    own = tab.resolve(own_geo=ned_to_geo([0.0, 0.0, -100.0]))
    assert calls == [4]                                   # one conversion for 3 peers + own fix
    np.testing.assert_allclose(own, [0.0, 0.0, -100.0], atol=1e-6)
    pos, valid = tab.arrays(5.0)
    assert valid.tolist() == [[True, True, False]] and tab.counters()["too_far"] == 1
    np.testing.assert_allclose(pos[0, 1], [20.0, 0.0, -100.0], atol=0.02)


def test_bad_construction():
    with pytest.raises(ValueError):
        PeerTable(4, [1, 2, 3], flat_to_ned, stale_after=1.0)


@settings(max_examples=40, deadline=None)
@given(n=st.integers(2, 8), own=st.integers(1, 8), seed=st.integers(0, 2**31))
def test_random_traffic_keeps_freshest_valid_estimate(n, own, seed):
    own = min(own, n)
    rng = np.random.default_rng(seed)
    tab = table(own=own, n=n, stale=0.3)
    truth: dict[int, tuple[float, np.ndarray]] = {}
    now = 0.0
    for _ in range(60):
        now += 0.02
        sid = int(rng.integers(1, n + 2))           # includes own and one unknown id
        t = round(max(0.0, now - rng.integers(0, 5) * 0.02), 3)
        ned = rng.uniform(-500, 500, 3)
        ok = tab.feed_bytes(packet(sid, t, ned), now=now)
        fresh = sid != own and sid <= n and (sid not in truth or t > truth[sid][0])
        assert ok == fresh
        if fresh:
            truth[sid] = (t, ned)
    pos, valid = tab.arrays(now)
    assert pos.shape == (1, n - 1, 3)
    for sid, j in tab.slot.items():
        if sid in truth:
            np.testing.assert_allclose(pos[0, j], truth[sid][1], atol=0.03)
            assert valid[0, j] == (now - truth[sid][0] <= 0.3 + 1e-9)
        else:
            assert not valid[0, j]


def test_velocity_age_and_advisory_of_a_peer():
    """The safe guidance reads each peer's velocity (GLOBAL_POSITION_INT vx, vy, vz), the age of
    its estimate and the advisory it addressed to us (NAMED_VALUE_INT "ADVTO" in the same
    datagram, stamped alike, value ``sysid << 3 | code``); those addressed to other aircraft are
    skipped, hostile values rejected, and an advisory without its estimate, or of another stamp,
    reads 0 (none)."""
    from agent.peers import ADVISORY_NAME, advisory_value

    tab = table(own=1)
    mav = make_encoder(2)
    lat, lon, alt = ned_to_geo(np.array([10.0, 0.0, -100.0]))
    gpi = encode_estimate(mav, 1.0, lat, lon, alt, alt - HOME[2], vel_ned=(42.0, -1.5, 0.25))
    nvi = lambda v: mav.named_value_int_encode(1000, ADVISORY_NAME.encode(), v).pack(mav)
    # to agent 3 (code 5), to us (code 6), a value no sender may send (to sysid 0, beyond 255, negative)
    adv = nvi(advisory_value(3, 5)) + nvi(advisory_value(1, 6)) + nvi(5) + nvi(256 << 3) + nvi(-8)
    assert tab.feed_bytes(gpi + adv, now=1.0) == 1
    # one peer packet (the advisories ride with it): the measured peer loss counts position frames
    assert (tab.frames, tab.advisories) == (1, 5) and tab.rejected["bad_advisory"] == 3
    with pytest.raises(ValueError, match="system id 0"):
        advisory_value(0, 1)
    from agent.records import PEER, empty
    rows = empty(PEER, (1, 2))
    tab.fill(rows, 1.1, t=11.1)                      # a guidance clock 10 s ahead of the link's
    np.testing.assert_allclose(rows["vel"][0, 0], (42.0, -1.5, 0.25))
    assert rows["stamp"][0, 0] == pytest.approx(11.0) and rows["stamp"][0, 1] == -math.inf
    assert rows["valid"].tolist() == [[True, False]]
    assert rows["advisory"][0, 0] == 6 and rows["advisory"][0, 1] == 0
    later = encode_estimate(mav, 1.02, lat, lon, alt, alt - HOME[2], vel_ned=(42.0, 0.0, 0.0))
    assert tab.feed_bytes(later, now=1.02) == 1                   # no advisory with this one
    tab.fill(rows, 1.04)
    assert rows["advisory"][0, 0] == 0 and rows["vel"][0, 0, 1] == 0.0 and rows["stamp"][0, 0] == pytest.approx(1.02)
