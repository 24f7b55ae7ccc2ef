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

import numpy as np

LATERAL_TIE = 1e-6   # m


def turn_direction(pos, psi, peer_pos, member) -> np.ndarray:
    """+1 (right, omega > 0) or -1 (left) per agent: away from the nearest member of N_i.

    ``member (B, M)`` marks N_i; agents with an empty N_i get +1 (unused: z = 7 there).
    """
    pos = np.asarray(pos, float)
    peer_pos = np.asarray(peer_pos, float).reshape(pos.shape[0], -1, 3)
    member = np.asarray(member, bool).reshape(peer_pos.shape[:2])
    rel = peer_pos[..., :2] - pos[:, None, :2]
    d = np.where(member, np.hypot(rel[..., 0], rel[..., 1]), np.inf)
    out = np.ones(pos.shape[0], dtype=np.int64)
    if rel.shape[1] == 0:
        return out
    k = np.argmin(d, axis=1)
    r = rel[np.arange(pos.shape[0]), k]
    c, s = np.cos(psi), np.sin(psi)
    lateral = -s * r[:, 0] + c * r[:, 1]        # component along the agent's right axis
    ahead = c * r[:, 0] + s * r[:, 1]
    out = np.where(lateral > LATERAL_TIE, -1, np.where(lateral < -LATERAL_TIE, 1, np.where(ahead >= 0, 1, -1)))
    return np.where(np.isfinite(d[np.arange(pos.shape[0]), k]), out, 1).astype(np.int64)


def heuristic_command(v_r, direction, omega_h: float, dv: float, lo, hi) -> np.ndarray:
    """Sec. 5.3: ``(v_r - dv, direction * omega_h)`` clipped to the airframe limits, (B, 2)."""
    cmd = np.stack([np.asarray(v_r, float) - dv, np.asarray(direction, float) * omega_h], axis=-1)
    return np.clip(cmd, lo, hi)
