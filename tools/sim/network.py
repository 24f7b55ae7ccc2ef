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

from agent.jit import njit
from simplant.sensors import RunStreams, draw_uniform


def peer_index(n: int) -> np.ndarray:
    """(N, N-1): the agents that are peer slots 0..N-2 of agent i (all j != i, in order)."""
    return np.array([[j for j in range(n) if j != i] for i in range(n)], dtype=int).reshape(n, n - 1)


@njit
def deliver(k, lag, q_pos, q_mask, q_t, q_due, peers, pos, stamp) -> int:
    """Apply the packets due at step ``k`` (ring slot ``k % lag``, sent ``lag`` steps before),
    in place: receiver i keeps sender j's estimate when it is newer than the one it holds.
    Returns how many."""
    slot = k % lag
    if q_due[slot] < 0 or q_due[slot] > k:
        return 0
    q_due[slot] = -1
    t_sent = q_t[slot]
    n = 0
    R, N, M = stamp.shape
    for r in range(R):
        for i in range(N):
            for m in range(M):
                if q_mask[slot, r, i, m] and t_sent > stamp[r, i, m]:
                    j = peers[i, m]
                    pos[r, i, m, 0] = q_pos[slot, r, j, 0]
                    pos[r, i, m, 1] = q_pos[slot, r, j, 1]
                    pos[r, i, m, 2] = q_pos[slot, r, j, 2]
                    stamp[r, i, m] = t_sent
                    n += 1
    return n


@njit
def view(t, stamp, stale_after, valid):
    """``valid (R, N, M)``: the estimate held of each peer refers to at most ``stale_after``
    before ``t`` (1e-9 s tolerance), i.e. the peer is in N_i."""
    R, N, M = stamp.shape
    for r in range(R):
        for i in range(N):
            for m in range(M):
                valid[r, i, m] = (t - stamp[r, i, m]) <= stale_after + 1e-9


@njit
def send(k, lag, t, pos_hat, pos_true, peers, r_c, loss, u, u_cursor, q_pos, q_mask, q_t, q_due):
    """Queue step k's broadcast in ring slot ``k % lag``, due at step ``k + lag``: every agent's estimate ``pos_hat
    (R, N, 3)``; receiver i hears sender j when their true distance is <= r_c and, with
    ``loss > 0``, its uniform ``u[r, u_cursor, i * M + m] >= loss``. Returns the uniform calls
    used (0 or 1)."""
    slot = k % lag
    R, N, M = q_mask.shape[1], q_mask.shape[2], q_mask.shape[3]
    rc2 = r_c * r_c
    for r in range(R):
        for i in range(N):
            q_pos[slot, r, i, 0] = pos_hat[r, i, 0]
            q_pos[slot, r, i, 1] = pos_hat[r, i, 1]
            q_pos[slot, r, i, 2] = pos_hat[r, i, 2]
            for m in range(M):
                j = peers[i, m]
                dn = pos_true[r, j, 0] - pos_true[r, i, 0]
                de = pos_true[r, j, 1] - pos_true[r, i, 1]
                dd = pos_true[r, j, 2] - pos_true[r, i, 2]
                ok = dn * dn + de * de + dd * dd <= rc2
                if loss > 0 and u[r, u_cursor, i * M + m] < loss:
                    ok = False
                q_mask[slot, r, i, m] = ok
    q_t[slot] = t
    q_due[slot] = k + lag
    return 1 if loss > 0 else 0


class PeerNetwork:
    """Broadcast peer link with range r_c, loss, fixed delay and staleness (module docstring).

    The packets in flight sit in a ring of ``lag`` slots (one broadcast per step, each due
    ``lag`` steps later); :func:`deliver`, :func:`view` and :func:`send` are the compiled
    laws, which the simulator's compiled loop calls on the same arrays.
    """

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
        self.peers = peer_index(n).astype(np.int64)      # (N, M)
        M = max(n - 1, 0)
        self.pos = np.zeros((runs, n, M, 3))             # freshest received estimate
        self.stamp = np.full((runs, n, M), -np.inf)      # time it refers to
        L = self.lag
        self.q_pos = np.zeros((L, runs, n, 3))           # packets in flight, slot = step % lag
        self.q_mask = np.zeros((L, runs, n, M), bool)
        self.q_t = np.zeros(L)
        self.q_due = np.full(L, -1, np.int64)          # step a slot's packets are due, -1 empty
        self.valid = np.zeros((runs, n, M), bool)
        self.sent = 0
        self.delivered = 0

    def deliver(self, k: int) -> None:
        """Apply the packets due at guidance step ``k`` (sent at step k - lag)."""
        self.delivered += deliver(int(k), self.lag, self.q_pos, self.q_mask, self.q_t, self.q_due, self.peers,
                                  self.pos, self.stamp)

    def view(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(peer_pos (B, M, 3), peer_valid (B, M)) for the guidance at time ``t``; B = R * N."""
        B = self.R * self.n
        view(float(t), self.stamp, self.stale_after, self.valid)
        return self.pos.reshape(B, -1, 3), self.valid.reshape(B, -1)

    def uniforms(self, calls: int) -> np.ndarray:
        """The loss draws of the next ``calls`` steps, ``(R, >= calls, N (N - 1))`` (a zero
        array without loss)."""
        if self.loss > 0 and self.n >= 2:
            if isinstance(self.rng, RunStreams):
                return self.rng.window("uniform", self.n - 1, calls)
            return draw_uniform(self.rng, self.R * self.n, self.n - 1).reshape(1, 1, -1)
        return np.zeros((self.R, 1, 1))

    def send(self, k: int, t: float, pos_hat: np.ndarray, pos_true: np.ndarray) -> None:
        """Broadcast step k's estimates ``pos_hat`` (B, 3); range from ``pos_true`` (B, 3)."""
        R, n = self.R, self.n
        if n < 2:
            return
        u = self.uniforms(1)
        used = send(int(k), self.lag, float(t), np.ascontiguousarray(np.asarray(pos_hat, float).reshape(R, n, 3)),
                    np.ascontiguousarray(np.asarray(pos_true, float).reshape(R, n, 3)), self.peers, self.r_c,
                    self.loss, u, 0, self.q_pos, self.q_mask, self.q_t, self.q_due)
        if used and isinstance(self.rng, RunStreams):
            self.rng.advance("uniform", n - 1, used)
        self.sent += R * n * (n - 1)
