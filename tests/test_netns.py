"""Kernel impairment mode (tools/netsweep/netns.py, topology.py; docs/network.md "Kernel mode").

Real-time paper-tracking flights: agents in their own network namespaces, the peer-radio
traffic impaired by the kernel, against the same flight over loopback with the sender-side
impairment. Skips with the reason when the machine does not allow namespaces / tc.
"""
from __future__ import annotations

import math
import threading

import pytest

from agent.impairment import ImpairmentConfig
from tools.launch import procs
from tools.netsweep import netns, topology

DURATION = 12.0          # s of real-time flight (paper-tracking from its line-abreast start)


def test_netem_and_bpf_arguments():
    imp = ImpairmentConfig(loss=0.1, delay=0.005, jitter=0.001)
    assert topology.netem_args(imp) == ["netem", "limit", "10000", "delay", "5ms", "1ms", "loss", "random", "10%"]
    ge = ImpairmentConfig(loss=0.01, burst_enter=0.02, burst_exit=0.1, burst_loss=1.0)
    assert topology.netem_args(ge)[-6:] == ["loss", "gemodel", "2%", "10%", "100%", "1%"]
    bc = topology.bpf_drop_bytecode(0.25, 15550).split(",")
    assert bc[0] == "11" and bc[7] == "21 0 3 15550" and bc[9] == f"53 1 0 {2 ** 30}"
    assert topology.bpf_drop_bytecode(1.0, 1).split(",")[9] == f"53 1 0 {2 ** 32 - 1}"


@pytest.fixture(scope="module")
def backend():
    ks = topology.kernel_support()
    if ks["backend"] is None:
        pytest.skip(f"kernel mode not available here: {ks['reason']}")
    return ks["backend"]


def _pair(imp, seed, tmp_path):
    """The netns flight and the sender-side flight of the same settings, flown at the same time
    (same machine load)."""
    out = {}

    def sender():
        out["sender"] = netns.fly_sender_side("paper-tracking", imp, seed, DURATION,
                                              tmp_path / f"sender-{imp.loss}-{seed}", timeout=120)
    t = threading.Thread(target=sender)
    t.start()
    try:
        out["netns"] = netns.fly("paper-tracking", imp, seed, DURATION, tmp_path / f"netns-{imp.loss}-{seed}",
                                 timeout=120)
    finally:
        t.join(timeout=180)
    return out["netns"], out["sender"]


def _binomial_ok(measured, p, n, extra=0):
    tol = 4.0 * math.sqrt(max(p * (1 - p), 1e-4) / n) + (extra + 3) / n
    return abs(measured - p) <= tol, tol


def test_kernel_mode_agrees_with_sender_side(backend, tmp_path):
    pfx = topology.prefix()
    settings = [(ImpairmentConfig(), [0]), (ImpairmentConfig(loss=0.1, delay=0.005), [0, 1])]
    pids = []
    for imp, seeds in settings:
        tot = {"netns": [0, 0.0], "sender": [0, 0.0]}
        for seed in seeds:
            k, s = _pair(imp, seed, tmp_path)
            for r in (k, s):
                assert not r.get("failure"), r.get("failure")
                pids += list((r.get("pids") or {}).values())
            assert k["netns"]["left"] == [] and k["netns"]["backend"] == backend
            # formation error and MDBA: the same flight within real-time noise
            assert abs(k["mdba"] - s["mdba"]) < 0.5, (k["mdba"], s["mdba"])
            for ek, es in zip(k["final_error"], s["final_error"]):
                assert abs(ek - es) < 1.0, (k["final_error"], s["final_error"])
            for name, r in (("netns", k), ("sender", s)):
                pl = r["peer_loss"]
                tot[name][0] += pl["submitted"]
                tot[name][1] += pl["at_receivers"] * pl["submitted"]
        for name, (n, lost) in tot.items():
            ok, tol = _binomial_ok(lost / n, imp.loss, n)
            assert ok, f"{name}: measured peer loss {lost / n:.4f} vs {imp.loss} (+-{tol:.4f}, {n} packets)"
    assert topology.list_namespaces(pfx) == []
    assert not [p for p in pids if procs.alive(p)]
