"""Long fuzz of every decoder (world vehicle link, GCS port, radio, agent peer table), signed
and unsigned: seeded random mutation of genuine frames, far more cases than tests/test_fuzz.py.

    python bench/fuzz_decoders.py [--cases 200000] [--seed 0]

Prints cases per decoder, accepted / rejected counts and cases per second; exits 1 on the first
exception that escapes a decoder (with the datagram in hex).
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from agent.geo import DEFAULT_HOME
from agent.peers import PeerTable, default_to_ned
from agent.scenario import load_scenario
from simplant.radio import Radio
from agent.link.signing import LINK_AGENT, LINK_PEER, LinkSigning
from simplant.world import World, WorldOptions

sys.path.insert(0, "tests")
from test_fuzz import KEY, _seed_packets  # noqa: E402


def mutate(rng, seeds):
    p = bytearray(seeds[rng.integers(len(seeds))])
    op = rng.integers(5)
    if op == 0:
        return bytes(rng.integers(0, 256, rng.integers(0, 300), dtype=np.uint8))
    if op == 1:
        return bytes(p[:rng.integers(0, len(p))])
    if op == 2:
        for _ in range(rng.integers(1, 5)):
            p[rng.integers(len(p))] ^= int(rng.integers(1, 256))
        return bytes(p)
    if op == 3:
        return b"".join(bytes(seeds[rng.integers(len(seeds))])[:rng.integers(1, 60)] for _ in range(3))
    return bytes(p) * int(rng.integers(1, 4))


def main() -> int:
    a = argparse.ArgumentParser()
    a.add_argument("--cases", type=int, default=200_000)
    a.add_argument("--seed", type=int, default=0)
    args = a.parse_args()
    rng = np.random.default_rng(args.seed)
    scn = load_scenario("paper-collision")
    for signed in (False, True):
        key = KEY if signed else None
        w = World(scn, WorldOptions(n=3, radio_port=None, key=key))
        radio = Radio(3, 150.0, signing=LinkSigning(KEY, LINK_PEER, sign_outgoing=False) if signed else None)
        tab = PeerTable(1, [1, 2, 3], default_to_ned(DEFAULT_HOME), stale_after=0.2)
        if signed:
            tab.signing = LinkSigning(KEY, LINK_PEER)
        decoders = {"world_vehicle": (lambda d: w.on_datagram(0, d), _seed_packets(signed, LINK_AGENT, 1)),
                    "world_gcs": (w.on_gcs_datagram, _seed_packets(signed, LINK_AGENT, 255, 190)),
                    "radio": (lambda d: (radio.receive(d, ("127.0.0.1", 9)), radio.pending.clear()),
                              _seed_packets(signed, LINK_PEER)),
                    "peers": (lambda d: tab.feed_bytes(d, now=1.0), _seed_packets(signed, LINK_PEER))}
        per = args.cases // (2 * len(decoders))
        for name, (fn, seeds) in decoders.items():
            t0 = time.perf_counter()
            for _ in range(per):
                d = mutate(rng, seeds)
                try:
                    fn(d)
                except Exception as e:  # noqa: BLE001
                    print(f"{name} signed={signed}: {type(e).__name__}: {e} on {d.hex()}")
                    return 1
            dt = time.perf_counter() - t0
            print(f"{name:14} signed={signed!s:5} {per:8d} cases {per / dt:9.0f}/s")
        print(f"  world rejected {[v.counts['rejected'] for v in w.vehicles]}, radio {radio.counts}, "
              f"peers {tab.counters()}" + (f", signing {w.signing[0].counters()}" if signed else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
