"""The "simple heuristics" baseline of Sec. 5.3, batched.

"When the vehicles achieve the states s <= 2 ... one agent turns left, and the other turns
right with an angular velocity of omega_i = 0.9 rad/s. Also, they reduce their linear velocity
by 10 m/s." The paper does not say who turns which way. Our decentralised rule (each agent
uses only its own estimate and its neighbours' positions, docs/guidance.md): **turn away
from the nearest neighbour in N_i** -- if it is on the right (positive lateral offset in the
agent's own frame) turn left, otherwise right. Two agents flying side by side therefore turn
opposite ways. If the neighbour is dead ahead (|lateral| <= 1e-6 m) turn right, dead behind
turn left: head-on both turn right (the rule of the air) and in trail the pair splits. The
direction is latched when the heuristic takes over and kept until it hands back.
"""
from __future__ import annotations

import math

import numpy as np

from .jit import njit
from .navigation import member_row, peer_records
from .pid import clip
from .records import INPUT, empty

LATERAL_TIE = 1e-6   # m


@njit
def turn_row(inp, peers, r_c) -> int:
    """+1 (right, omega > 0) or -1 (left) for one agent (:data:`agent.records.INPUT`, its
    ``(M,)`` :data:`~agent.records.PEER` reports): away from the nearest member of N_i
    (:func:`agent.navigation.member_row`; horizontal distance; module docstring). An empty
    N_i gives +1 (unused: z = 7 there)."""
    pos = inp.pos
    k = -1
    best = np.inf
    for j in range(peers.shape[0]):
        if member_row(pos, peers[j], r_c)[0]:
            d = math.hypot(peers[j].pos[0] - pos[0], peers[j].pos[1] - pos[1])
            if d < best:
                k, best = j, d
    if k < 0:
        return 1
    rn, re = peers[k].pos[0] - pos[0], peers[k].pos[1] - pos[1]
    c, s = math.cos(inp.psi), math.sin(inp.psi)
    lateral = -s * rn + c * re        # component along the agent's right axis
    if lateral > LATERAL_TIE:
        return -1
    if lateral < -LATERAL_TIE:
        return 1
    return 1 if c * rn + s * re >= 0 else -1


@njit
def _turn_all(inp, peers, out):
    for b in range(inp.shape[0]):
        out[b] = turn_row(inp[b], peers[b], np.inf)


def turn_direction(pos, psi, peer_pos, member) -> np.ndarray:
    """:func:`turn_row` per agent; ``member (B, M)`` marks N_i."""
    pos = np.asarray(pos, float).reshape(-1, 3)
    B = pos.shape[0]
    rows = empty(INPUT, B)
    rows["pos"] = pos
    rows["psi"] = np.broadcast_to(np.asarray(psi, float), (B,))
    out = np.empty(B, np.int64)
    _turn_all(rows, peer_records(peer_pos, member, B), out)
    return out


@njit
def heuristic_row(v_r, direction, omega_h, dv, lo_v, lo_w, hi_v, hi_w):
    """Sec. 5.3 for one agent: ``(v_r - dv, direction * omega_h)`` clipped to the limits."""
    return clip(v_r - dv, lo_v, hi_v), clip(direction * omega_h, lo_w, hi_w)


def heuristic_command(v_r, direction, omega_h: float, dv: float, lo, hi) -> np.ndarray:
    """:func:`heuristic_row` per agent, ``(B, 2)``."""
    v_r = np.asarray(v_r, float).reshape(-1)
    d = np.broadcast_to(np.asarray(direction, float), v_r.shape)
    lo = np.broadcast_to(np.asarray(lo, float), v_r.shape + (2,))
    hi = np.broadcast_to(np.asarray(hi, float), v_r.shape + (2,))
    out = np.empty(v_r.shape + (2,))
    for b in range(v_r.size):
        out[b] = heuristic_row(v_r[b], d[b], float(omega_h), float(dv), lo[b, 0], lo[b, 1], hi[b, 0], hi[b, 1])
    return out
