"""Navigation system (paper Sec. 4.3, Algorithm 1 as repaired in docs/paper.md §2), batched.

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

import math
from dataclasses import dataclass

import numpy as np

from .jit import njit

TWO_PI = 2.0 * np.pi


@njit
def wrap(a: float) -> float:
    """Wrap one angle to (-pi, pi] (every angle difference of Algorithm 1, docs/paper.md §2)."""
    w = math.pi - np.mod(math.pi - a, TWO_PI)
    return w + TWO_PI if w <= -math.pi else w


@njit
def _wrap_all(a, out):
    for i in range(a.size):
        out[i] = wrap(a[i])


def wrap_angle(a) -> np.ndarray:
    """:func:`wrap` element-wise on an array of any shape (a float array back)."""
    a = np.asarray(a, dtype=float)
    out = np.empty(a.size)
    _wrap_all(np.ascontiguousarray(a).reshape(-1), out)
    return out.reshape(a.shape)


def formation_offsets(thetas, psi_r, r_r) -> np.ndarray:
    """f_i = r_r (cos theta_i * right + sin theta_i * fwd) in North-East (docs/paper.md §2), (B, 2).

    ``fwd = (cos psi_r, sin psi_r)``, ``right = (-sin psi_r, cos psi_r)``: theta is measured
    from the East axis when the formation points North, and the formation turns with the
    reference. The South formation (Table 1's x̄'_i) is ``-f``.
    """
    th = np.asarray(thetas, dtype=float)
    return _ring_offsets(np.cos(th), np.sin(th), np.asarray(psi_r, dtype=float), r_r)


def _ring_offsets(c, s, psi_r, r_r) -> np.ndarray:
    """:func:`formation_offsets` from ``cos theta``, ``sin theta`` (``c``, ``s``)."""
    cp, sp = np.cos(psi_r), np.sin(psi_r)
    north = c * (-sp) + s * cp
    east = c * cp + s * sp
    return np.asarray(r_r, dtype=float)[..., None] * np.stack([north, east], axis=-1)


def frame_offsets(rf: np.ndarray, psi_r: np.ndarray) -> np.ndarray:
    """Offsets ``rf (..., 2)`` given in the formation's frame (right, fwd) in North-East, with
    the formation turned by ``psi_r`` (as agent.navigation.formation_offsets turns its places)."""
    cp, sp = np.cos(psi_r), np.sin(psi_r)
    return np.stack([rf[..., 0] * (-sp) + rf[..., 1] * cp, rf[..., 0] * cp + rf[..., 1] * sp], axis=-1)


def formation_places(fm, t, psi_r) -> np.ndarray:
    """The places in force at times ``t (T,)`` in North-East offsets from the leader, ``(T, N, 2)``,
    the formation turned by ``psi_r (T,)``: the paper's ring (:func:`formation_offsets` of
    ``thetas_at``) or the scenario's own places (``FormationSpec.offsets``, agent/shapes.py).
    The safe guidance's plan may bring a change into force later (agent.safe.reconfig.places_in_force)."""
    t = np.asarray(t, dtype=float)
    return place_offsets(fm, fm.place_index_at(t), np.asarray(psi_r, dtype=float))


def place_offsets(fm, idx, psi_r) -> np.ndarray:
    """The places of index ``idx (..., N)`` in North-East offsets from the leader, the formation
    turned by ``psi_r (...)`` (:func:`formation_places`)."""
    if fm.offsets is None:                      # formation_offsets of thetas[idx], the trig taken once per place
        return _ring_offsets(np.cos(fm.thetas)[idx], np.sin(fm.thetas)[idx], psi_r[..., None], fm.r_r)
    return frame_offsets(fm.places()[idx], psi_r[..., None])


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


@njit
def member_row(pos, peer, r_c):
    """``(in N_i, 3-D distance)`` of one peer report (Sec. 2): a peer is a neighbour when its
    report is fresh (``peer.valid``) and it is estimated inside ``r_c``."""
    d = math.sqrt((peer.pos[0] - pos[0]) ** 2 + (peer.pos[1] - pos[1]) ** 2 + (peer.pos[2] - pos[2]) ** 2)
    return peer.valid and not peer.traffic and d < r_c, d


@njit
def classify_row(n_member, n_peers, dmin, fd_norm, fdp_norm, d_r, r_r, r_d, r_p, any_missing) -> int:
    """Algorithm 1 lines 4-22 for one agent: the observation z_i, first matching branch wins.

    Line 4 ``N_i = ∅`` -> 7 (``any_missing``: some peer not in N_i -> 7); 6 ``min ||x̂_i - x̂_j||
    <= r_p`` -> 0; 8 ``||f_d|| <= r_d`` -> 3; 10 ``||f'_d|| <= r_d`` -> 4; 12 ``d_r > r_r &
    ||f_d|| <= ||f'_d||`` -> 5; 14 ``d_r > r_r & ||f_d|| > ||f'_d||`` -> 6; 16 ``d_r < r_r &
    ||f_d|| <= ||f'_d||`` -> 1; 18 ``d_r < r_r & ||f_d|| > ||f'_d||`` -> 2; 20 else -> 0
    (reached only for d_r == r_r or NaN input).
    """
    lost = (n_member < n_peers or n_peers == 0) if any_missing else n_member == 0
    north = fd_norm <= fdp_norm
    if lost:                       # line 4
        return 7
    if dmin <= r_p:                # line 6
        return 0
    if fd_norm <= r_d:             # line 8
        return 3
    if fdp_norm <= r_d:            # line 10
        return 4
    if d_r > r_r:                  # lines 12-14
        return 5 if north else 6
    if d_r < r_r:                  # lines 16-18
        return 1 if north else 2
    return 0                       # line 20


@njit
def tracking_row(fdn, fde, psi, psi_r):
    """Algorithm 1 lines 23-29 (docs/paper.md §2) for one agent: ``(psi_e, e_d, e_psi)``.

    ``psi_e = atan2(f_dE, f_dN)``; ``e_d = ||f_d|| cos(psi_e - psi)``, computed as the equal
    projection ``f_dN cos psi + f_dE sin psi``; ``e_psi = wrap(psi_r - psi)`` if ``e_d <= 0``
    else ``0.25 wrap(psi_e - psi) + wrap(psi_r - psi)``; so ``|e_psi| <= 1.25 pi``.
    """
    psi_e = math.atan2(fde, fdn)
    e_d = fdn * math.cos(psi) + fde * math.sin(psi)
    track = wrap(psi_r - psi)
    e_psi = track if e_d <= 0 else 0.25 * wrap(psi_e - psi) + track
    return psi_e, e_d, e_psi


@njit(inline="always")
def navigate_row(c, inp, peers, fn, fe):
    """Algorithm 1 (repaired, docs/paper.md §2) for one agent: configuration ``c``
    (:data:`agent.records.CONFIG`: r_r, r_d, r_p, r_c, any_missing), its inputs ``inp``
    (:data:`~agent.records.INPUT`), its peer reports ``peers`` (``(M,)``
    :data:`~agent.records.PEER`) and the offset of the place it flies to, ``f_i = (fn, fe)``
    (``inp.f``, or the plan's, agent/safe/reconfig.py).

    Lines 1-3: ``f_d = x_r + f_i - x̂_i``, ``f'_d = x_r - f_i - x̂_i`` (South formation),
    ``d_r = ||x̂_i - x_r||`` (horizontal); lines 4-22 :func:`classify_row` with N_i from
    :func:`member_row`; lines 23-29 :func:`tracking_row`; lines 30-34 ``s_s = -1`` iff
    ``z <= 2``, else ``+1``. Returns ``(z, s_s, e_d, e_psi, f_dN, f_dE, psi_e)``.
    """
    pos, ref_pos = inp.pos, inp.ref_pos
    reln = ref_pos[0] - pos[0]
    rele = ref_pos[1] - pos[1]
    fdn, fde = reln + fn, rele + fe
    fpn, fpe = reln - fn, rele - fe
    d_r = math.hypot(reln, rele)
    n_member = 0
    n_fleet = 0
    dmin = np.inf
    for j in range(peers.shape[0]):
        n_fleet += 0 if peers[j].traffic else 1
        inside, d = member_row(pos, peers[j], c.r_c)
        if inside:
            n_member += 1
            if d < dmin:
                dmin = d
    z = classify_row(n_member, n_fleet, dmin, math.hypot(fdn, fde), math.hypot(fpn, fpe),
                     d_r, c.r_r, c.r_d, c.r_p, c.any_missing)
    psi_e, e_d, e_psi = tracking_row(fdn, fde, inp.psi, inp.ref_psi)
    return z, (-1 if z <= 2 else 1), e_d, e_psi, fdn, fde, psi_e


COMM_LOSS_RULES = ("none_heard", "any_missing")


def comm_loss_code(rule: str) -> bool:
    """``True`` for ``"any_missing"``, ``False`` for ``"none_heard"`` (anything else refused)."""
    if rule not in COMM_LOSS_RULES:
        raise ValueError(f"comm_loss_rule must be 'none_heard' or 'any_missing', got {rule!r}")
    return rule == "any_missing"


@njit
def _navigate_all(cfg, inp, peers, zi, ff):
    c = cfg[0]
    for b in range(inp.shape[0]):
        z, s, e_d, e_psi, fdn, fde, psi_e = navigate_row(c, inp[b], peers[b], inp[b].f[0], inp[b].f[1])
        zi[b, 0], zi[b, 1] = z, s
        ff[b, 0], ff[b, 1], ff[b, 2], ff[b, 3], ff[b, 4] = e_d, e_psi, fdn, fde, psi_e


def as_rows(a, B: int, shape: tuple) -> np.ndarray:
    """``a`` as a contiguous float array ``(B, *shape)``: reshaped when it holds B rows' worth,
    else broadcast (one value for every row)."""
    x = np.asarray(a, dtype=float)
    if x.size == B * math.prod(shape):
        x = x.reshape((B,) + shape)
    return np.ascontiguousarray(np.broadcast_to(x, (B,) + shape))


def peer_records(peer_pos, peer_valid, B: int) -> np.ndarray:
    """``(B, M)`` :data:`agent.records.PEER` reports from arrays ``(B, M, 3)`` and ``(B, M)``."""
    from .records import PEER, empty

    pp = np.asarray(peer_pos, dtype=float).reshape(B, -1, 3)
    peers = empty(PEER, pp.shape[:2])
    peers["pos"] = pp
    peers["valid"] = np.asarray(peer_valid, dtype=bool).reshape(pp.shape[:2])
    return peers


def navigate(inp: NavInput) -> NavOutput:
    """Algorithm 1 (repaired, docs/paper.md §2) on a batch: :func:`navigate_row` per agent."""
    from .records import CONFIG, INPUT, empty

    pos = np.asarray(inp.pos, dtype=float).reshape(-1, 3)
    B = pos.shape[0]
    rows = empty(INPUT, B)
    rows["pos"], rows["psi"] = pos, as_rows(inp.psi, B, ())
    rows["ref_pos"], rows["ref_psi"] = as_rows(inp.ref_pos, B, (3,)), as_rows(inp.ref_psi, B, ())
    rows["f"] = as_rows(inp.f, B, (2,))
    cfg = empty(CONFIG, 1)
    cfg["r_r"], cfg["r_d"], cfg["r_p"], cfg["r_c"] = inp.r_r, inp.r_d, inp.r_p, inp.r_c
    cfg["any_missing"] = comm_loss_code(inp.comm_loss_rule)
    zi = np.empty((B, 2), np.int64)
    ff = np.empty((B, 5))
    _navigate_all(cfg, rows, peer_records(inp.peer_pos, inp.peer_valid, B), zi, ff)
    return NavOutput(z=zi[:, 0].copy(), s_s=zi[:, 1].copy(), e_d=ff[:, 0].copy(), e_psi=ff[:, 1].copy(),
                     f_d=ff[:, 2:4].copy(), psi_e=ff[:, 4].copy())
