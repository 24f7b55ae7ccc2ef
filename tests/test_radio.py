"""The peer radio's shared channel and adaptive broadcast rate (tools/sim/radio.py, docs/network.md
"Radio at scale"): the CSMA and ALOHA channels frame by frame, the rate law, and fleets of 20 on
a 1 Mbit/s channel at the fixed and the adaptive rate."""
from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings, strategies as st

from agent.scenario_specs import NetworkSpec
from tools.sim.radio import ADV_BYTES, GPI_BYTES, airtime, channel_step, make_channel, next_rate

R_P = 5.0


def _frames(kind: str, airs, key: int = 7, k: int = 3, cw: int = 32, free: float = 0.0, dt: float = 0.02):
    """One step of one run's frames on a fresh channel: (channel, busy seconds)."""
    n = len(airs)
    ch = make_channel(NetworkSpec(channel=kind, cw=cw), 1, max(n, 1), dt)
    ch.free[0] = free
    for a, air in enumerate(airs):
        ch.tx_agent[a], ch.tx_air[a] = a, air
    busy = channel_step(k, 0.0, dt, ch, 0, n, key)
    return ch, busy


def test_a_frame_lasts_its_bytes_at_the_bit_rate_plus_the_preamble():
    ch = make_channel(NetworkSpec(channel="csma"), 1, 2, 0.02)
    assert math.isclose(airtime(ch, 0), 192e-6 + (64 + GPI_BYTES) * 8 / 1e6)     # 1.024 ms
    assert math.isclose(airtime(ch, 2) - airtime(ch, 0), 2 * ADV_BYTES * 8 / 1e6)


@settings(max_examples=150, deadline=None)
@given(n=st.integers(1, 63), air=st.floats(20e-6, 3e-3), key=st.integers(0, 2**32), cw=st.integers(1, 64),
       free=st.floats(-0.01, 0.01))
def test_csma_frames_on_air_never_overlap_unless_they_collided(n, air, key, cw, free):
    """Carrier sense: two intact frames never share the air; a frame starts after it is ready
    (and after DIFS); only frames starting within one slot of each other collide; a frame not
    on air within its step is dropped; the busy time is the airtime that started."""
    ch, busy = _frames("csma", [air] * n, key=key, cw=cw, free=free)
    start, lost = ch.tx_start[:n], ch.tx_lost[:n]
    on = np.isfinite(start)
    assert np.all(start[on] >= ch.tx_ready[:n][on] + ch.difs - 1e-12)
    assert np.all(start[on] < 0.02 + ch.slot) and np.all(lost[~on])                  # within its step
    intact = np.flatnonzero(on & ~lost)
    s = np.sort(start[intact])
    assert np.all(np.diff(s) >= air - 1e-12)                                     # one at a time
    for a in np.flatnonzero(on & lost):                                          # each collision has a partner
        assert np.any((np.abs(start[on] - start[a]) < ch.slot) & (np.arange(n)[on] != a))
    assert math.isclose(busy, air * on.sum(), rel_tol=1e-9)
    assert ch.counts[0] == on.sum() and ch.counts[1] == (on & lost).sum() and ch.counts[2] == (~on).sum()


def test_csma_without_contention_delivers_everything_and_saturation_drops():
    for key in range(20):                                                         # 3 short frames in 20 ms:
        ch, _ = _frames("csma", [50e-6] * 3, key=key)                             # lost only if ready within a slot
        rd = ch.tx_ready[:3]
        close = np.array([np.any((np.abs(rd - rd[a]) < ch.slot + 50e-6) & (np.arange(3) != a)) for a in range(3)])
        assert not (ch.tx_lost[:3] & ~close).any()
    ch, busy = _frames("csma", [1.024e-3] * 50, key=11)                          # 50 ms of frames for a 20 ms step
    on = np.isfinite(ch.tx_start[:50])
    events = np.unique(np.floor(np.sort(ch.tx_start[:50][on]) / ch.slot))         # transmissions (a collision is one)
    assert 10 <= events.size <= 21 and (~on).sum() >= 20                         # the step holds at most ~19
    ch, _ = _frames("csma", [1e-3] * 4, cw=1, key=5, free=0.03)                   # all wait, one backoff value
    assert ch.tx_lost[:4].all()                                                   # they start together: all collide


@settings(max_examples=100, deadline=None)
@given(n=st.integers(2, 63), air=st.floats(20e-6, 2e-3), key=st.integers(0, 2**32))
def test_aloha_loses_exactly_the_frames_that_overlap(n, air, key):
    ch, busy = _frames("aloha", [air] * n, key=key)
    s = ch.tx_start[:n]
    overlap = np.array([np.any((np.abs(s - s[a]) < air) & (np.arange(n) != a)) for a in range(n)])
    assert np.array_equal(ch.tx_lost[:n], overlap)
    assert math.isclose(busy, air * n, rel_tol=1e-9) and ch.counts[2] == 0


@settings(max_examples=200, deadline=None)
@given(rate=st.floats(0.1, 50.0), busy=st.floats(0.0, 3.0), nearest=st.floats(0.0, 1e4) | st.just(math.inf))
def test_the_adaptive_rate_stays_in_its_band_and_moves_slowly(rate, busy, nearest):
    ch = make_channel(NetworkSpec(channel="csma", rate="adaptive"), 1, 2, 0.02)
    r = next_rate(ch, rate, busy, nearest)
    assert ch.rate_min <= r <= ch.rate_max
    if busy > 0.0 and r > ch.rate_min and nearest <= ch.r_near and rate * 1.05 <= ch.rate_max:
        assert rate * 0.95 - 1e-9 <= r <= rate * 1.05 + 1e-9
    if nearest >= ch.r_far:
        assert r <= ch.rate_far
    assert next_rate(ch, 50.0, 0.0, 10.0) == 50.0                                # an idle channel, a close peer


def test_fifty_aircraft_saturate_the_channel_at_50_hz_and_the_adaptive_rate_holds_it():
    """N = 50 joining up on a ring (fleet-launch --n 50's scenario), 1 Mbit/s CSMA: at the fixed
    50 Hz (2.6 s of airtime offered per second) three quarters of the frames collide or never get
    on air and peers drop out of N_i (reports older than stale_after) in over 4 % of the views;
    the adaptive rate sends under half as many, loses under a third, hears every peer at least as
    often and halves the stale views. Every pair stays beyond r_p either way."""
    from agent.scenario import load_scenario
    from agent.shapes import PLACE_SPACING
    from tools.launch.scaled import scaled_scenario
    from tools.sim.engine import simulate
    import tempfile
    from pathlib import Path
    with tempfile.TemporaryDirectory() as d:
        scn = load_scenario(scaled_scenario(load_scenario("paper-collision"), 50, Path(d) / "s.toml", spacing=PLACE_SPACING))
    out = {}
    for rate in ("fixed", "adaptive"):
        res = simulate(scn.override({"network.channel": "csma", "network.rate": rate}), duration=40.0, record_dt=1.0)
        assert res.d.min() >= R_P
        ns = res.net_stats
        out[rate] = dict(ns, loss=(ns["collided"] + ns["dropped"]) / ns["broadcasts"], stale=ns["stale_views"] / ns["views"])
    f, a = out["fixed"], out["adaptive"]
    assert f["broadcasts"] == 50 * 2000 and f["loss"] > 0.6 and f["stale"] > 0.04
    assert a["broadcasts"] < 0.5 * f["broadcasts"] and a["loss"] < 0.35 and a["stale"] < 0.5 * f["stale"]
    assert a["delivered"] >= f["delivered"]
    quiet = simulate(scn, duration=5.0, record_dt=1.0).net_stats                  # no channel: nothing counted
    assert quiet["on_air"] == quiet["collided"] == quiet["dropped"] == 0
