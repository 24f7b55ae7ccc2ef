"""Navigation system (paper Sec. 4.3, Algorithm 1 as repaired in PAPER_NOTES §2), batched.

Given the agent's own estimate, its neighbours' estimates and the virtual leader, it returns
the Dec-POMDP observation ``z`` (Table 1 numbering), the selecting signal ``s_s`` and the PID
errors ``(e_d, e_psi)``. Conventions (docs/interfaces.md): NED metres, headings from North,
clockwise positive, wrapped to (-pi, pi]; leading batch axis ``B``; peers ``(B, M, 3)``.

Choices (docs/guidance.md): the formation errors ``f_d``, ``f'_d``, ``d_r`` are horizontal
(North-East; the target is at the reference's altitude and the autopilot holds altitude);
distances to neighbours are 3-D (physical separation). State 7 is "N_i is empty"
(Algorithm 1 line 4) unless ``comm_loss_rule = "any_missing"``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * np.pi


def wrap_angle(a) -> np.ndarray:
    """Wrap angles to (-pi, pi] (every angle difference of Algorithm 1, PAPER_NOTES §2)."""
    a = np.asarray(a, dtype=float)
    w = np.pi - np.mod(np.pi - a, TWO_PI)
    return np.where(w <= -np.pi, w + TWO_PI, w)


def formation_offsets(thetas, psi_r, r_r) -> np.ndarray:
    """f_i = r_r (cos theta_i * right + sin theta_i * fwd) in North-East (PAPER_NOTES §2), (B, 2).

    ``fwd = (cos psi_r, sin psi_r)``, ``right = (-sin psi_r, cos psi_r)``: theta is measured
    from the East axis when the formation points North, and the formation turns with the
    reference. The South formation (Table 1's x̄'_i) is ``-f``.
    """
    th = np.asarray(thetas, dtype=float)
    ps = np.asarray(psi_r, dtype=float)
    c, s = np.cos(th), np.sin(th)
    cp, sp = np.cos(ps), np.sin(ps)
    north = c * (-sp) + s * cp
    east = c * cp + s * sp
    return np.asarray(r_r, dtype=float)[..., None] * np.stack([north, east], axis=-1)


@dataclass
class NavInput:
    """Inputs of Algorithm 1 for a batch: own and peers' estimates, the leader, the offset f_i.

    ``r_c`` (default inf) additionally drops valid peers estimated beyond communication range
    from N_i; ``comm_loss_rule`` is ``"none_heard"`` (z = 7 iff N_i is empty, Algorithm 1) or
    ``"any_missing"`` (z = 7 iff some peer is not in N_i, the observable form of Table 1).
    """
    pos: np.ndarray          # (B, 3) own position estimate x̂_i
    psi: np.ndarray          # (B,) own heading estimate ψ̂_i
    peer_pos: np.ndarray     # (B, M, 3) neighbours' estimates x̂_j
    peer_valid: np.ndarray   # (B, M) bool, j in N_i
    ref_pos: np.ndarray      # (B, 3) x_r
    ref_psi: np.ndarray      # (B,) ψ_r
    f: np.ndarray            # (B, 2) f_i, NE, already rotated by ψ_r
    r_r: float
    r_d: float
    r_p: float
    r_c: float = np.inf
    comm_loss_rule: str = "none_heard"


@dataclass
class NavOutput:
    """Algorithm 1 line 35 outputs (``s_s, z_i, e_d, e_psi``) plus ``f_d`` and ``psi_e``."""
    z: np.ndarray       # (B,) int, Dec-POMDP observation (Table 1 numbering)
    s_s: np.ndarray     # (B,) int, -1 = Dec-POMDP acts, +1 = PID acts (lines 30-34)
    e_d: np.ndarray     # (B,) line 24
    e_psi: np.ndarray   # (B,) lines 25-29, wrapped form
    f_d: np.ndarray     # (B, 2) line 1, North-East
    psi_e: np.ndarray   # (B,) line 23, atan2(East, North)


def neighbour_distances(pos, peer_pos, peer_valid, r_c=np.inf) -> tuple[np.ndarray, np.ndarray]:
    """3-D distances to peers (inf where not in N_i) and the membership mask of N_i (Sec. 2)."""
    pos = np.asarray(pos, dtype=float)
    peer_pos = np.asarray(peer_pos, dtype=float).reshape(pos.shape[0], -1, 3)
    valid = np.asarray(peer_valid, dtype=bool).reshape(peer_pos.shape[:2])
    d = np.sqrt(np.sum((peer_pos - pos[:, None, :]) ** 2, axis=-1))
    member = valid & (d < r_c)
    return np.where(member, d, np.inf), member


def classify(member, d_peer, fd_norm, fdp_norm, d_r, r_r, r_d, r_p, comm_loss_rule="none_heard") -> np.ndarray:
    """Algorithm 1 lines 4-22: the observation z_i, first matching branch wins.

    Line 4 ``N_i = ∅`` -> 7; 6 ``min ||x̂_i - x̂_j|| <= r_p`` -> 0; 8 ``||f_d|| <= r_d`` -> 3;
    10 ``||f'_d|| <= r_d`` -> 4; 12 ``d_r > r_r & ||f_d|| <= ||f'_d||`` -> 5; 14 ``d_r > r_r &
    ||f_d|| > ||f'_d||`` -> 6; 16 ``d_r < r_r & ||f_d|| <= ||f'_d||`` -> 1; 18 ``d_r < r_r &
    ||f_d|| > ||f'_d||`` -> 2; 20 else -> 0 (reached only for d_r == r_r or NaN input).
    """
    if comm_loss_rule == "none_heard":
        lost = ~member.any(axis=1)
    elif comm_loss_rule == "any_missing":
        lost = ~member.all(axis=1) if member.shape[1] else np.ones(member.shape[0], bool)
    else:
        raise ValueError(f"comm_loss_rule must be 'none_heard' or 'any_missing', got {comm_loss_rule!r}")
    dmin = d_peer.min(axis=1, initial=np.inf)
    north = fd_norm <= fdp_norm
    # The if / else-if chain read bottom-up (each np.where overrides the lower-priority
    # branches below it), which equals "first matching branch wins" and is cheaper than np.select.
    z = np.where(d_r < r_r, np.where(north, 1, 2), 0)          # lines 16-18, else line 20
    z = np.where(d_r > r_r, np.where(north, 5, 6), z)          # lines 12-14
    z = np.where(fdp_norm <= r_d, 4, z)                        # line 10
    z = np.where(fd_norm <= r_d, 3, z)                         # line 8
    z = np.where(dmin <= r_p, 0, z)                            # line 6
    return np.where(lost, 7, z).astype(np.int64, copy=False)   # line 4


def tracking_errors(f_d, psi, psi_r) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Algorithm 1 lines 23-29 (PAPER_NOTES §2): psi_e, e_d, e_psi.

    ``psi_e = atan2(f_dE, f_dN)``; ``e_d = ||f_d|| cos(psi_e - psi)``, computed as the equal
    projection ``f_dN cos psi + f_dE sin psi``; ``e_psi = wrap(psi_r - psi)`` if ``e_d <= 0``
    else ``0.25 wrap(psi_e - psi) + wrap(psi_r - psi)``; so ``|e_psi| <= 1.25 pi``.
    """
    psi = np.asarray(psi, dtype=float)
    psi_e = np.arctan2(f_d[:, 1], f_d[:, 0])
    e_d = f_d[:, 0] * np.cos(psi) + f_d[:, 1] * np.sin(psi)
    track = wrap_angle(np.asarray(psi_r, dtype=float) - psi)
    e_psi = np.where(e_d <= 0, track, 0.25 * wrap_angle(psi_e - psi) + track)
    return psi_e, e_d, e_psi


def navigate(inp: NavInput) -> NavOutput:
    """Algorithm 1 (repaired, PAPER_NOTES §2) on a batch.

    Lines 1-3: ``f_d = x_r + f_i - x̂_i``, ``f'_d = x_r - f_i - x̂_i`` (South formation),
    ``d_r = ||x̂_i - x_r||`` (horizontal); lines 4-22 :func:`classify`; lines 23-29
    :func:`tracking_errors`; lines 30-34 ``s_s = -1`` iff ``z <= 2``, else ``+1``.
    """
    pos = np.asarray(inp.pos, dtype=float).reshape(-1, 3)
    ref = np.asarray(inp.ref_pos, dtype=float).reshape(-1, 3)
    f = np.asarray(inp.f, dtype=float).reshape(-1, 2)
    rel = ref[:, :2] - pos[:, :2]
    f_d = rel + f
    f_dp = rel - f
    d_r = np.hypot(rel[:, 0], rel[:, 1])
    d_peer, member = neighbour_distances(pos, inp.peer_pos, inp.peer_valid, inp.r_c)
    z = classify(member, d_peer, np.hypot(f_d[:, 0], f_d[:, 1]), np.hypot(f_dp[:, 0], f_dp[:, 1]),
                 d_r, inp.r_r, inp.r_d, inp.r_p, inp.comm_loss_rule)
    psi_e, e_d, e_psi = tracking_errors(f_d, np.asarray(inp.psi, dtype=float).reshape(-1),
                                        np.asarray(inp.ref_psi, dtype=float).reshape(-1))
    s_s = np.where(z <= 2, -1, 1).astype(np.int64, copy=False)
    return NavOutput(z=z, s_s=s_s, e_d=e_d, e_psi=e_psi, f_d=f_d, psi_e=psi_e)
