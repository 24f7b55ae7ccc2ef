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
from .pid import clip

LATERAL_TIE = 1e-6   # m


@njit
def turn_row(pos, psi, peer_pos, member) -> int:
    """+1 (right, omega > 0) or -1 (left) for one agent: away from the nearest member of N_i
    (horizontal distance; module docstring). An empty N_i gives +1 (unused: z = 7 there)."""
    k = -1
    best = np.inf
    for j in range(peer_pos.shape[0]):
        if member[j]:
            d = math.hypot(peer_pos[j, 0] - pos[0], peer_pos[j, 1] - pos[1])
            if d < best:
                k, best = j, d
    if k < 0:
        return 1
    rn, re = peer_pos[k, 0] - pos[0], peer_pos[k, 1] - pos[1]
    c, s = math.cos(psi), math.sin(psi)
    lateral = -s * rn + c * re        # component along the agent's right axis
    if lateral > LATERAL_TIE:
        return -1
    if lateral < -LATERAL_TIE:
        return 1
    return 1 if c * rn + s * re >= 0 else -1


@njit
def _turn_all(pos, psi, peer_pos, member, out):
    for b in range(pos.shape[0]):
        out[b] = turn_row(pos[b], psi[b], peer_pos[b], member[b])


def turn_direction(pos, psi, peer_pos, member) -> np.ndarray:
    """:func:`turn_row` per agent; ``member (B, M)`` marks N_i."""
    pos = np.ascontiguousarray(np.asarray(pos, float).reshape(-1, 3))
    B = pos.shape[0]
    peer_pos = np.ascontiguousarray(np.asarray(peer_pos, float).reshape(B, -1, 3))
    member = np.ascontiguousarray(np.asarray(member, bool).reshape(peer_pos.shape[:2]))
    out = np.empty(B, np.int64)
    _turn_all(pos, np.ascontiguousarray(np.broadcast_to(np.asarray(psi, float), (B,))), peer_pos, member, out)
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
