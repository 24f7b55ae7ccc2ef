"""In-process peer network for R runs of N agents (docs/interfaces.md, docs/sitl.md "Peer link").

Each guidance step k (time t_k) every agent broadcasts its own position estimate x̂_j(t_k).
A packet from j to i is delivered when the true distance ||x_i - x_j|| <= r_c at t_k (Sec. 2:
beyond r_c UAVs "can no longer communicate") and it survives an independent Bernoulli loss
with probability ``loss``. It arrives ``L = max(1, ceil(delay / guidance_dt))`` guidance
steps later: as in the lockstep SITL, the peers' packets of step k are relayed before step
k+1, so the guidance at step k sees its peers' estimates of step k-1 at the freshest.
Receiver i keeps the freshest estimate per peer; a peer whose estimate is older than
``stale_after`` (by the time it refers to) is not in N_i (``peer_valid`` False).

Loss draws come from each run's own stream (:class:`simplant.sensors.RunStreams`), N(N-1)
uniforms per run per step, only when ``loss > 0``: a batch equals its runs one by one.
Jitter, duplication, reordering and bursts of :mod:`agent.impairment` are not modelled here.
"""
from __future__ import annotations

import math

import numpy as np

from simplant.sensors import RunStreams, draw_uniform


def peer_index(n: int) -> np.ndarray:
    """(N, N-1): the agents that are peer slots 0..N-2 of agent i (all j != i, in order)."""
    return np.array([[j for j in range(n) if j != i] for i in range(n)], dtype=int).reshape(n, n - 1)


class PeerNetwork:
    """Broadcast peer link with range r_c, loss, fixed delay and staleness (module docstring)."""

    def __init__(self, runs: int, n: int, r_c: float, guidance_dt: float, loss: float = 0.0,
                 delay: float = 0.0, stale_after: float = 0.2, rng: RunStreams | None = None):
        if not 0.0 <= loss <= 1.0:
            raise ValueError(f"network loss = {loss} must lie in [0, 1]")
        if delay < 0 or stale_after <= 0:
            raise ValueError(f"network delay = {delay} must be >= 0 and stale_after = {stale_after} > 0")
        if loss > 0 and rng is None:
            raise ValueError("network loss > 0 needs a random stream")
        self.R, self.n, self.r_c = runs, n, float(r_c)
        self.loss, self.stale_after, self.rng = float(loss), float(stale_after), rng
        self.lag = max(1, math.ceil(delay / guidance_dt - 1e-9))
        self.peers = peer_index(n)                       # (N, M)
        M = max(n - 1, 0)
        self.pos = np.zeros((runs, n, M, 3))             # freshest received estimate
        self.stamp = np.full((runs, n, M), -np.inf)      # time it refers to
        self._queue: list[tuple[int, np.ndarray, np.ndarray, float]] = []  # (due step, pos, mask, t)
        self.sent = 0
        self.delivered = 0

    def deliver(self, k: int) -> None:
        """Apply the packets due at guidance step ``k`` (sent at step k - lag or earlier)."""
        while self._queue and self._queue[0][0] <= k:
            _, pos_sent, mask, t_sent = self._queue.pop(0)
            src = pos_sent[:, self.peers]                # (R, N, M, 3) sender j's estimate
            newer = mask & (t_sent > self.stamp)
            self.pos = np.where(newer[..., None], src, self.pos)
            self.stamp = np.where(newer, t_sent, self.stamp)
            self.delivered += int(newer.sum())

    def view(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(peer_pos (B, M, 3), peer_valid (B, M)) for the guidance at time ``t``; B = R * N."""
        B = self.R * self.n
        valid = (t - self.stamp) <= self.stale_after + 1e-9
        return self.pos.reshape(B, -1, 3), valid.reshape(B, -1)

    def send(self, k: int, t: float, pos_hat: np.ndarray, pos_true: np.ndarray) -> None:
        """Broadcast step k's estimates ``pos_hat`` (B, 3); range from ``pos_true`` (B, 3)."""
        R, n = self.R, self.n
        if n < 2:
            return
        ph = np.asarray(pos_hat, dtype=float).reshape(R, n, 3).copy()
        pt = np.asarray(pos_true, dtype=float).reshape(R, n, 3)
        rel = pt[:, self.peers] - pt[:, :, None, :]      # (R, N, M, 3) receiver i, sender j
        mask = np.einsum("rimk,rimk->rim", rel, rel) <= self.r_c * self.r_c
        if self.loss > 0:
            u = draw_uniform(self.rng, R * n, n - 1).reshape(R, n, n - 1)
            mask &= u >= self.loss
        self.sent += R * n * (n - 1)
        self._queue.append((k + self.lag, ph, mask, float(t)))
