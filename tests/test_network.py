"""The in-process peer link (tools/sim/network.py) against a plain FIFO model of its contract:
every step each agent broadcasts; a packet from j to i is kept when j is within r_c of i (true
positions) and survives the loss draw; it is applied ``lag`` steps later, and i keeps the newest
estimate of each peer; a peer older than ``stale_after`` is not in N_i."""
from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from simplant.sensors import RunStreams
from tools.sim.network import PeerNetwork, peer_index


def fifo_model(R, n, r_c, gdt, loss, delay, stale_after, steps, est, true, u):
    """The contract, written as a list of packets in flight (the oracle)."""
    lag = max(1, math.ceil(delay / gdt - 1e-9))
    peers = peer_index(n)
    M = n - 1
    pos = np.zeros((R, n, M, 3))
    stamp = np.full((R, n, M), -np.inf)
    queue, views, delivered = [], [], 0
    for k in range(steps):
        t = k * gdt
        while queue and queue[0][0] <= k:
            _, src, mask, ts = queue.pop(0)
            for r in range(R):
                for i in range(n):
                    for m in range(M):
                        if mask[r, i, m] and ts > stamp[r, i, m]:
                            pos[r, i, m] = src[r, peers[i, m]]
                            stamp[r, i, m] = ts
                            delivered += 1
        views.append((pos.copy(), (t - stamp) <= stale_after + 1e-9))
        mask = np.zeros((R, n, M), bool)
        for r in range(R):
            for i in range(n):
                for m in range(M):
                    d = np.linalg.norm(true[k, r, peers[i, m]] - true[k, r, i])
                    mask[r, i, m] = d <= r_c and not (loss > 0 and u[r, k, i * M + m] < loss)
        queue.append((k + lag, est[k].copy(), mask, t))
    return views, delivered


@settings(max_examples=40, deadline=None)
@given(R=st.integers(1, 3), n=st.integers(2, 4), lag_steps=st.integers(0, 4), loss=st.sampled_from([0.0, 0.3, 1.0]),
       r_c=st.sampled_from([15.0, 40.0, math.inf]), stale=st.sampled_from([0.03, 0.2]), seed=st.integers(0, 10**6))
def test_ring_network_is_the_fifo_contract(R, n, lag_steps, loss, r_c, stale, seed):
    gdt, steps = 0.02, 14
    delay = lag_steps * gdt - 0.004 if lag_steps else 0.0          # lag = max(1, ceil(delay / gdt))
    rng = np.random.default_rng(seed)
    true = rng.uniform(-30, 30, (steps, R, n, 3))
    est = true + rng.normal(0, 1, true.shape)
    gens = [np.random.default_rng([seed, r]) for r in range(R)]
    u = np.stack([np.random.default_rng([seed, r]).random((steps, n * (n - 1))) for r in range(R)])
    net = PeerNetwork(R, n, r_c, gdt, loss, delay, stale, RunStreams(gens, n) if loss > 0 else None)
    views, delivered = fifo_model(R, n, r_c, gdt, loss, delay, stale, steps, est, true, u)
    for k in range(steps):
        net.deliver(k)
        pp, valid = net.view(k * gdt)
        want_pos, want_valid = views[k]
        np.testing.assert_array_equal(valid, want_valid.reshape(R * n, -1), err_msg=f"step {k}")
        np.testing.assert_array_equal(pp, want_pos.reshape(R * n, -1, 3), err_msg=f"step {k}")
        net.send(k, k * gdt, est[k].reshape(R * n, 3), true[k].reshape(R * n, 3))
    assert net.delivered == delivered
    assert net.sent == steps * R * n * (n - 1)
