"""MAVLink 2 signing (agent/link/signing.py, docs/network.md "Signed links").

In process (fast): the key file, and 100 % rejection of unsigned, forged (wrong key, flipped
signature) and replayed packets by every signed decoder: the world's vehicle link, the world's
radio, the agent's peer table and the agent's vehicle link (a real mavutil udpin socket on
loopback). End to end (lockstep SITL, ~15 s wall): a signed fleet at 10 % loss flies exactly
as the unsigned one (same truth, bit for bit), with zero rejections of its own packets.
"""
from __future__ import annotations

import json
import os
import socket
import stat
import subprocess
import sys
import time

import numpy as np
import pytest

from agent.peers import PeerTable, make_encoder
from agent.scenario import load_scenario
from simplant.mavlink_vehicle import mavlink
from simplant.radio import Radio
from agent.link.signing import (LINK_AGENT, LINK_PEER, LINK_VEHICLE, KeyFileError, LinkSigning,
                              load_key, new_key_file, signature_valid)
from simplant.world import World, WorldOptions
from tools import fleet_key

ENV = {**os.environ, "OMP_NUM_THREADS": "1"}
SCN = load_scenario("paper-collision")
KEY = bytes(range(32))
OTHER = bytes(range(1, 33))
N_EACH = 300


# ---------------------------------------------------------------- key file
def test_fleet_key_new_0600_refuses_overwrite(tmp_path, capsys):
    path = tmp_path / "fleet.key"
    old = os.umask(0)
    try:
        assert fleet_key.main(["new", str(path)]) == 0
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    key = load_key(path)
    assert len(key) == 32
    assert fleet_key.main(["new", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "exists" in err and "--force" in err
    assert load_key(path) == key                     # untouched
    assert fleet_key.main(["new", str(path), "--force"]) == 0
    assert load_key(path) != key and stat.S_IMODE(path.stat().st_mode) == 0o600
    assert fleet_key.main(["check", str(path)]) == 0


@pytest.mark.parametrize("content, mode, needle", [
    ("00" * 32, 0o644, "too open"),
    ("zz" * 32, 0o600, "not a key file"),
    ("00" * 16, 0o600, "not a key file"),
    (None, None, "No such file"),
])
def test_bad_key_files_rejected(tmp_path, content, mode, needle):
    p = tmp_path / "k"
    if content is not None:
        p.write_text(content)
        os.chmod(p, mode)
    with pytest.raises(KeyFileError, match=needle):
        load_key(p)


# ---------------------------------------------------------------- packet factories
def signed_encoder(sysid, compid, key, link_id):
    enc = mavlink.MAVLink(None, sysid, compid)
    LinkSigning(key, link_id).attach(enc)
    return enc


def unsigned_encoder(sysid, compid):
    return mavlink.MAVLink(None, sysid, compid)


def flip_signature(pkt: bytes, i: int) -> bytes:
    b = bytearray(pkt)
    b[-1 - (i % 6)] ^= 1 + (i % 255)
    return bytes(b)


def hostile_sets(make_msg, sysid, compid, link_id):
    """(genuine, {kind: packets}) for one stream; make_msg(enc, i) -> message."""
    good = signed_encoder(sysid, compid, KEY, link_id)
    genuine = [make_msg(good, i).pack(good) for i in range(N_EACH)]
    un = unsigned_encoder(sysid, compid)
    wrong = signed_encoder(sysid, compid, OTHER, link_id)
    forged_ts = bytearray(genuine[0])
    forged_ts[-12:-6] = b"\xff" * 6                  # max timestamp, signature not redone
    return genuine, {
        "unsigned": [make_msg(un, i).pack(un) for i in range(N_EACH)],
        "wrong_key": [make_msg(wrong, i).pack(wrong) for i in range(N_EACH)],
        "flipped": [flip_signature(genuine[i], i) for i in range(N_EACH)],
        "replayed": list(genuine),                   # every genuine packet, sent a second time
        "forged_ts": [bytes(forged_ts)] * 3,
    }


EXPECTED_REASON = {"unsigned": "unsigned", "wrong_key": "bad_signature", "flipped": "bad_signature",
                   "replayed": "replayed", "forged_ts": "bad_signature"}


def gpi(enc, i):
    return enc.global_position_int_encode(1000 + 20 * i, -353632621, 1491652374, 684000, 100000,
                                          4200, 0, 0, 0)


def setpoint(enc, i):
    from agent.link.vehicle import SETPOINT_TYPE_MASK
    return enc.set_position_target_local_ned_encode(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED,
                                                    SETPOINT_TYPE_MASK, 0, 0, -100, 42, 0, 0, 0, 0, 0,
                                                    0, 0.01)


def run_decoder(feed, genuine, hostile, counters):
    """Interleave: genuine i, then every hostile packet i (replay of i after it). Returns the
    accepted count of genuine and of hostile packets, and the rejection counters."""
    acc_good = acc_bad = 0
    sent = {k: 0 for k in hostile}
    for i, g in enumerate(genuine):
        acc_good += feed(g)
        for kind, pkts in hostile.items():
            if i < len(pkts):
                acc_bad += feed(pkts[i])
                sent[kind] += 1
    return acc_good, acc_bad, sent, counters()


def check(acc_good, acc_bad, sent, counts):
    total = sum(sent.values())
    assert acc_bad == 0, f"{acc_bad} of {total} hostile packets accepted"
    assert acc_good == N_EACH, f"only {acc_good} of {N_EACH} genuine packets accepted"
    want = {}
    for kind, k in sent.items():
        want[EXPECTED_REASON[kind]] = want.get(EXPECTED_REASON[kind], 0) + k
    for reason, k in want.items():
        assert counts[reason] == k, (reason, counts, sent)


def test_world_vehicle_link_rejects_all_hostile_packets():
    w = World(SCN, WorldOptions(n=3, radio_port=None, key=KEY))
    genuine, hostile = hostile_sets(setpoint, 1, 191, LINK_AGENT)
    veh = w.vehicles[0]

    def feed(pkt):
        before = veh.counts["setpoints"]
        w.on_datagram(0, pkt)
        return veh.counts["setpoints"] - before
    check(*run_decoder(feed, genuine, hostile, w.signing[0].counters))
    assert veh.counts["rejected"] >= sum(len(v) for v in hostile.values())
    s = w.summary()["signing"]["vehicles"][0]
    assert s["good"] == N_EACH


def test_world_radio_rejects_all_hostile_packets():
    radio = Radio(3, 150.0, signing=LinkSigning(KEY, LINK_PEER, sign_outgoing=False))
    genuine, hostile = hostile_sets(gpi, 2, 191, LINK_PEER)

    def feed(pkt):
        n = radio.receive(pkt, ("127.0.0.1", 9))
        radio.pending.clear()
        return n
    check(*run_decoder(feed, genuine, hostile, radio.signing.counters))


def test_peer_table_rejects_all_hostile_packets():
    from agent.geo import DEFAULT_HOME
    from agent.peers import default_to_ned
    tab = PeerTable(1, [1, 2, 3], default_to_ned(DEFAULT_HOME), stale_after=0.2)
    tab.signing = LinkSigning(KEY, LINK_PEER)
    genuine, hostile = hostile_sets(gpi, 2, 191, LINK_PEER)
    # each genuine packet has a newer time_boot_ms; replays carry the same one (the peer table
    # would call them duplicates; signing must catch them first)
    check(*run_decoder(lambda p: tab.feed_bytes(p, now=100.0), genuine, hostile, tab.counters))
    assert tab.counters()["duplicate"] == 0


def test_agent_vehicle_link_rejects_all_hostile_packets():
    from agent.link.vehicle import VehicleLink
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    link = VehicleLink(f"udpin:127.0.0.1:{port}", 1)
    link.use_signing(LinkSigning(KEY, LINK_AGENT))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    genuine, hostile = hostile_sets(gpi, 1, 1, LINK_VEHICLE)
    try:
        def feed(pkt):
            tx.sendto(pkt, ("127.0.0.1", port))
            got, deadline = [], time.monotonic() + 2.0
            before = sum(link.rejected.values())
            while not got and sum(link.rejected.values()) == before and time.monotonic() < deadline:
                got = link.poll()
            return len(got)

        def counters():
            return dict(link.rejected)
        check(*run_decoder(feed, genuine, hostile, counters))
    finally:
        tx.close()
        link.close()


def test_forged_max_timestamp_does_not_block_the_stream():
    """pymavlink records the stream timestamp before checking the HMAC; ours does not."""
    from pymavlink.dialects.v20 import common as m2
    genuine, hostile = hostile_sets(gpi, 2, 191, LINK_PEER)
    forged = hostile["forged_ts"][0]
    assert not signature_valid(KEY, forged)

    plain = m2.MAVLink(None)                      # stock pymavlink: the stream is dead
    plain.robust_parsing = True
    plain.signing = LinkSigning(KEY, LINK_PEER).state
    plain.parse_buffer(genuine[0])
    plain.parse_buffer(forged)
    stock = [m.get_type() for m in plain.parse_buffer(genuine[1])]

    sg = LinkSigning(KEY, LINK_PEER)
    sg.parser().parse_buffer(genuine[0])
    sg.parser().parse_buffer(forged)
    ours = [m.get_type() for m in sg.parser().parse_buffer(genuine[1])]
    assert stock == ["BAD_DATA"] and ours == ["GLOBAL_POSITION_INT"]


def test_peer_link_encoder_signs_and_radio_relays_byte_for_byte():
    enc = make_encoder(2)
    LinkSigning(KEY, LINK_PEER).attach(enc)
    pkt = gpi(enc, 0).pack(enc)
    assert signature_valid(KEY, pkt)
    radio = Radio(3, float("inf"), signing=LinkSigning(KEY, LINK_PEER, sign_outgoing=False))
    radio.receive(b"", ("127.0.0.1", 1))
    for s, a in ((1, 1), (3, 3)):                  # receivers make themselves known
        e = make_encoder(s)
        LinkSigning(KEY, LINK_PEER).attach(e)
        radio.receive(e.system_time_encode(0, 0).pack(e), ("127.0.0.1", a))
    assert radio.receive(pkt, ("127.0.0.1", 2)) == 1
    out = radio.relay(np.zeros((3, 3)))
    assert [b for b, _ in out] == [pkt, pkt]


# ---------------------------------------------------------------- end to end
def _launch(tmp_path, name, extra):
    out = tmp_path / name
    r = subprocess.run([sys.executable, "-m", "tools.fleet_launch", "--lockstep", "--duration", "6",
                        "--loss", "0.1", "--delay", "5ms", "--seed", "3", "--out", str(out), "--json",
                        "--quiet", "--free-ports", "--no-figures", "--wall-timeout", "80", *extra],
                       capture_output=True, text=True, timeout=100, env=ENV)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1]), out


def test_signed_fleet_flies_as_the_unsigned_one_at_10pct_loss(tmp_path):
    key = tmp_path / "fleet.key"
    new_key_file(key)
    signed, out_s = _launch(tmp_path, "signed", ["--key", str(key)])
    plain, out_p = _launch(tmp_path, "plain", ["--no-sign"])          # fleet-launch signs by default
    assert signed["failure"] is None and plain["failure"] is None
    ts = np.loadtxt(out_s / "truth.csv", delimiter=",", skiprows=1)
    tp = np.loadtxt(out_p / "truth.csv", delimiter=",", skiprows=1)
    assert ts.shape == tp.shape and ts.shape[0] > 800
    assert np.array_equal(ts, tp)                 # signing changes nothing in the flight
    sg = signed["world"]["signing"]
    assert all(v["good"] > 0 and v["unsigned"] == v["bad_signature"] == v["replayed"] == 0
               for v in sg["vehicles"])
    assert sg["radio"]["good"] > 0 and sg["radio"]["bad_signature"] == 0
    for a in signed["agents"]:
        assert a["signing"]["peer"]["good"] > 0
        assert sum(a["vehicle_rejected"].values()) == 0
        assert a["peers"]["unsigned"] == a["peers"]["bad_signature"] == a["peers"]["replayed"] == 0
    assert plain["world"]["signing"] is None
