"""Safety filter between the multiplexer and the flight controller: a braking-distance barrier
on every pair, enforced by changing the command minimally (docs/safety.md).

Each agent flies as a unicycle whose inputs the filter may change are its along-track
acceleration ``a_t`` (the airspeed hold turns a speed command ``V + tau_v a_t`` into exactly
that acceleration) and its lateral acceleration ``a_n = V omega`` (a coordinated turn). Its
acceleration vector is ``a = a_t t + a_n n`` (``t`` the course, ``n`` its right normal).

For a pair ``(i, j)`` with horizontal relative position ``dp = p_i - p_j`` (predicted ``t_pred``
ahead over the roll lag: ``dp + dv t_pred``), distance ``d``, unit vector ``e = dp / d``,
relative velocity ``dv`` and range rate ``r' = e . dv``, the barrier (Wang, Ames & Egerstedt
2017, braking distance form) is

    h = sqrt(2 A (d - D)) + r'      (d >= D;   - sqrt(2 A (D - d)) + r' inside D)

``h >= 0`` says the closing speed can still be stopped before the pair is ``D`` apart with the
relative acceleration ``A`` the pair can produce along ``e``: ``A = A_i(e) + A_j(-e)``, each
agent's directional authority ``A_i(e) = |e.t| (a_acc or a_dec, what the speed limits leave) +
|e.n| a_lat``. The filter enforces ``dh/dt >= -gamma h``:

    e . (a_i - a_j) >= -gamma h - A r' / sqrt(2 A |d - D|) - (|dv|^2 - r'^2) / d

and splits it: agent i takes the share ``A_i / A`` of the right-hand side when the peer's
report is fresh (``fresh_age``; the peer runs the same filter), the whole of it when the report
is stale, whose reachable set then grows: ``D = D_s + a_peer age^2 / 2`` with the peer dead
reckoned to now; reports older than ``max_age`` are not used. Pairs vertically separated by at
least ``v_sep`` are exempt (altitude layers, agent/safe/reconfig.py). The QP is
:func:`agent.safe.qp2.solve`; the box is the airframe's acceleration and speed limits and the
bank-limited lateral acceleration.
"""
from __future__ import annotations

import math

import numpy as np

from ..geometry import course, is_fresh, is_usable, relative, relative_vec  # noqa: F401 (re-exported)
from ..jit import njit
from .qp2 import solve

G = 9.80665
S_MIN = 0.05   # m/s: floor of sqrt(2 A (d - D)) (the barrier's slope at the boundary stays finite)


@njit
def authority(c, ct, cn, v):
    """A_i(e): the acceleration an agent at speed ``v`` can give itself along a direction
    with components ``ct`` (along its course) and ``cn`` (to its right)."""
    room_acc = min(c.a_acc, max((c.v_max - v) / c.tau_v, 0.0))
    room_dec = min(c.a_dec, max((v - c.v_min) / c.tau_v, 0.0))
    return abs(ct) * (room_acc if ct > 0.0 else room_dec) + abs(cn) * c.a_lat


@njit
def pair_row(c, inp, peer, tn, te, v):
    """The barrier constraint of one pair on agent i's ``(a_t, a_n)``: returns ``(use, ct, cn,
    b, h)`` with the half-plane ``ct a_t + cn a_n >= b`` and the barrier value ``h`` (module
    docstring); ``use`` False when the pair is exempt or the report too old."""
    age = inp.t - peer.stamp
    if not is_usable(c, inp.t, peer.stamp) or abs(peer.pos[2] - inp.pos[2]) >= c.v_sep:
        return False, 0.0, 0.0, 0.0, np.inf
    dpn, dpe, dvn, dve = relative_vec(inp, peer)                      # the peer dead-reckoned to now
    w2 = dvn * dvn + dve * dve
    closing = dpn * dvn + dpe * dve
    tp = c.t_pred if closing >= 0.0 or w2 <= 0.0 else min(c.t_pred, -closing / w2)   # never past the CPA
    dpn, dpe = dpn + dvn * tp, dpe + dve * tp
    d = math.hypot(dpn, dpe)
    if d < 1e-6:
        dpn, dpe, d = -tn * 1e-6, -te * 1e-6, 1e-6      # coincident: treat the peer as dead ahead
    en, ee = dpn / d, dpe / d
    rdot = en * dvn + ee * dve
    ct, cn = en * tn + ee * te, -en * te + ee * tn       # e along my course / to my right
    a_i = authority(c, ct, cn, v)
    fresh = is_fresh(c, inp.t, peer.stamp) and peer.valid
    D = c.d_safe + 0.5 * c.a_peer * max(age - c.fresh_age, 0.0) ** 2
    if fresh:
        ptn, pte, pv = course(peer.vel[0], peer.vel[1], 0.0)
        a_j = authority(c, -(en * ptn + ee * pte), -(-en * pte + ee * ptn), pv)
        A = a_i + a_j
        share = a_i / A if A > 0.0 else 0.5
    else:
        A, share = a_i, 1.0
    A = max(A, 1e-3)
    s = math.sqrt(2.0 * A * abs(d - D))
    h = (s if d >= D else -s) + rdot                    # inside D: negative, the way out is opening
    tang = max(dvn * dvn + dve * dve - rdot * rdot, 0.0) / d
    rhs = -c.gamma * h - A * rdot / max(s, S_MIN) - tang
    return True, ct, cn, share * rhs, h


@njit
def filter_row(c, inp, peers, pairs, v_cmd, omega_cmd, bias_t, bias_n):
    """The filtered command ``(v, omega, binding, h_min)`` of one agent (module docstring):
    the upstream ``(v_cmd, omega_cmd)`` as accelerations, plus the advisory's ``(bias_t,
    bias_n)`` (agent/safe/sense.py), projected on the barrier constraints of its peers (written to
    ``pairs[m].ct, cn, b, h``; an unconstrained pair gets ``0 >= -inf``); ``binding``: some
    barrier constraint was active. Unchanged (bit for bit) when nothing binds and no advisory
    is in force."""
    tn, te, v = course(inp.vel[0], inp.vel[1], inp.psi)
    v = max(v, c.v_min)
    n = peers.shape[0]
    h_min = np.inf
    for j in range(n):
        use, ct, cn, bj, h = pair_row(c, inp, peers[j], tn, te, v)
        p = pairs[j]
        if use:
            p.ct, p.cn, p.b, p.h = ct, cn, bj, h
            h_min = min(h_min, h)
        else:
            p.ct, p.cn, p.b, p.h = 0.0, 0.0, -np.inf, np.inf
    ax, ay, b = pairs.ct, pairs.cn, pairs.b
    a_lat = min(G * math.tan(c.bank_max), v * c.omega_max)     # the box: the physical limit
    lo_t = max(-c.a_dec, (c.v_min - v) / c.tau_v)
    hi_t = min(c.a_acc, (c.v_max - v) / c.tau_v)
    at0 = min(max((v_cmd - v) / c.tau_v, lo_t), hi_t) + bias_t
    an0 = min(max(omega_cmd * v, -a_lat), a_lat) + bias_n
    binding = False
    for k in range(n):
        pairs[k].blocked = ax[k] * at0 + ay[k] * an0 < b[k]
        binding = binding or pairs[k].blocked
    if not binding:
        if bias_t == 0.0 and bias_n == 0.0:
            return v_cmd, omega_cmd, False, h_min                  # nothing to do: the command as it came
        at, an = min(max(at0, lo_t), hi_t), min(max(an0, -a_lat), a_lat)
    else:
        at, an, _ = solve(at0, an0, lo_t, -a_lat, hi_t, a_lat, ax, ay, b, n)
    return v + c.tau_v * at, an / v, binding, h_min


@njit
def _pairs_all(cfg, inp, peers, out):
    c = cfg[0]
    for b in range(inp.shape[0]):
        tn, te, v = course(inp[b].vel[0], inp[b].vel[1], inp[b].psi)
        v = max(v, c.v_min)
        use, ct, cn, rhs, h = pair_row(c, inp[b], peers[b, 0], tn, te, v)
        out[b, 0], out[b, 1], out[b, 2], out[b, 3] = ct, cn, rhs, h if use else np.inf


def barrier_values(cfg, pos, vel, peer_pos, peer_vel) -> np.ndarray:
    """``(B, 4)`` = ``(ct, cn, b, h)`` of agent i's barrier constraint against one peer each
    (:func:`pair_row`, fresh exact reports; ``h = inf`` when exempt): for tests and
    diagnostics. ``cfg`` is a ``GuidanceConfig``; arrays ``(B, 3)``."""
    from ..records import INPUT, PEER, empty

    pos = np.asarray(pos, float).reshape(-1, 3)
    B = pos.shape[0]
    inp, peers = empty(INPUT, B), empty(PEER, (B, 1))
    inp["pos"], inp["vel"] = pos, np.asarray(vel, float).reshape(B, 3)
    inp["psi"] = np.arctan2(inp["vel"][:, 1], inp["vel"][:, 0])
    peers["pos"][:, 0], peers["vel"][:, 0] = np.asarray(peer_pos, float).reshape(B, 3), \
        np.asarray(peer_vel, float).reshape(B, 3)
    peers["valid"] = True
    out = np.empty((B, 4))
    _pairs_all(cfg.record, inp, peers, out)
    return out


Z_GUARD = 4.0   # m: a vertically converging pair is held this far beyond v_sep (the altitude hold's overshoot)


@njit
def vertical_guard(c, inp, peers, alt_cmd):
    """The filter's vertical half: the altitude command, held at the present altitude when it
    would bring the agent vertically closer than ``v_sep + Z_GUARD`` to a peer that is
    horizontally within ``D_s + Z_GUARD`` (or within ``D_s`` two seconds ahead). The horizontal
    barrier exempts pairs ``v_sep`` apart vertically; this keeps such a pair from closing
    vertically while they overlap horizontally (an agent leaving its layer onto another)."""
    z = -inp.pos[2]
    for j in range(peers.shape[0]):
        p = peers[j]
        if not is_usable(c, inp.t, p.stamp):
            continue
        zp = -p.pos[2]
        if abs(z - zp) >= c.v_sep + Z_GUARD or abs(alt_cmd - zp) >= abs(z - zp):
            continue                                     # far apart vertically, or not closing
        dn, de = inp.pos[0] - p.pos[0], inp.pos[1] - p.pos[1]
        vn, ve = inp.vel[0] - p.vel[0], inp.vel[1] - p.vel[1]
        fn, fe = dn + 2.0 * vn, de + 2.0 * ve
        if dn * dn + de * de < (c.d_safe + Z_GUARD) ** 2 or fn * fn + fe * fe < c.d_safe * c.d_safe:
            return z
    return alt_cmd
