"""The barrier filter's rules for traffic, an aircraft outside the fleet heard by ADS-B only, whose
pair the filter keeps with the whole responsibility (docs/safety.md, "Traffic outside the fleet";
agent/safe/barrier.py ``pair_row`` and ``filter_row`` call them).

Braking cannot remove the closing speed of an aircraft that does not brake: head-on at 78 m/s the braking
barrier binds 2 km out (along the line its only authority is ``a_dec``) and the whole fleet
brakes into itself. So a traffic pair's horizontal barrier is the larger of the braking one
and a **collision cone** (:func:`cone_row`; Chakravarthy & Ghose 1998, as a barrier function:
Tayal et al. 2024): with ``r = p_i - p_j``, ``w = v_i - v_j``, ``rho = |r|`` and ``L =
sqrt(rho^2 - D^2)``, ``h_C = e . w + |w| L / rho`` is >= 0 exactly when the straight relative
line misses the disk of radius ``D``; ``dh_C/dt = (e + w_hat L / rho) . a + (|w|^2 - r'^2) /
rho + |w| D^2 r' / (rho^2 L)`` gives the half-plane on ``a``. Its disk is moved ``cone_bias``
away from agent i (and widened by as much), on the side of the relative line agent i is on,
latched (PAIR ``side``), so a head-on intruder is passed on one side, never braked for.
A **turning** aircraft (its ADS-B heading changing: PEER ``turn``) is dead reckoned on its turn
and replaced by the tangent of its turn at the predicted closest approach
(:func:`turning_relative`). An **encounter** with traffic (closing on a miss below
``alert_miss`` within ``alert_time``, as agent/safe/sense.py declares one between fleet
members) also enforces the pair's vertical barrier, on a sense latched at its onset (PAIR
``vsense``: above it when at or above its altitude): the aircraft near its path step
``v_sep`` over or under it, out of reach of the fleet's horizontal conflicts. A fleet member
flying another method (``fleet.methods``; CONFIG ``uncoop``) is kept with the whole
responsibility and no advisory.
"""
from __future__ import annotations

import math

import numpy as np

from ..geometry import relative_vec
from ..jit import njit
from ..traffic import turn_arc
from .qp2 import solve
from .sense import alerting

W_CONE = 5.0   # m/s: below this relative speed a traffic pair keeps the braking-distance barrier alone
T_TURN = 60.0  # s: how far ahead a turning aircraft outside the fleet is predicted on its turn


@njit
def turning_relative(inp, peer):
    """Agent i relative to a turning aircraft outside the fleet (``peer.turn``, from its ADS-B
    reports): the traffic dead reckoned on its turn to now and replaced by the tangent of its
    turn at the predicted closest approach (three fixed-point steps on that time, at most half
    a turn and :data:`T_TURN` ahead), so both barriers see the line it will be on when it
    passes. Returns ``(dpn, dpe, dvn, dve)`` as ``relative_vec``."""
    w = peer.turn
    qn, qe, un, ue = turn_arc(peer.pos[0], peer.pos[1], peer.vel[0], peer.vel[1], w, inp.t - peer.stamp)
    t_max = min(T_TURN, math.pi / abs(w))
    tau = 0.0
    rn, re, wn, we = inp.pos[0] - qn, inp.pos[1] - qe, inp.vel[0] - un, inp.vel[1] - ue
    for _ in range(3):
        an, ae, vn, ve = turn_arc(qn, qe, un, ue, w, tau)
        rn, re = inp.pos[0] - (an - vn * tau), inp.pos[1] - (ae - ve * tau)
        wn, we = inp.vel[0] - vn, inp.vel[1] - ve
        w2 = wn * wn + we * we
        tau = 0.0 if w2 <= 0.0 else min(max(-(rn * wn + re * we) / w2, 0.0), t_max)
    return rn, re, wn, we


@njit
def cone_row(c, dpn, dpe, dvn, dve, D, side, tn, te):
    """The collision-cone barrier of a pair with an aircraft outside the fleet (module
    docstring, "Traffic"): ``(ok, ct, cn, b, h, lat)`` with the half-plane ``ct a_t + cn a_n >=
    b`` on agent i's accelerations, the value ``h`` (m/s) and the side ``lat`` (+1 / -1) of the
    relative line agent i is on; ``ok`` False when the relative speed is below ``W_CONE`` or the
    pair is inside the (widened) disk. ``dp, dv``: agent i relative to the traffic (NE);
    ``side``: the latched side (0: none yet, taken from the geometry)."""
    w = math.hypot(dvn, dve)
    if w < W_CONE:
        return False, 0.0, 0.0, 0.0, np.inf, 0.0
    wn, we = dvn / w, dve / w
    lat = -dpn * we + dpe * wn                            # agent i's offset to the right of the relative line
    sd = side if side != 0.0 else (1.0 if lat >= 0.0 else -1.0)
    rn, re = dpn - sd * c.cone_bias * we, dpe + sd * c.cone_bias * wn   # the disk's centre moved away from agent i
    Dc = D + c.cone_bias                                  # and widened to hold the true disk
    rho = math.hypot(rn, re)
    if rho <= Dc:
        return False, 0.0, 0.0, 0.0, np.inf, sd
    en, ee = rn / rho, re / rho
    L = math.sqrt(rho * rho - Dc * Dc)
    rdot = en * dvn + ee * dve
    h = rdot + w * L / rho                                # >= 0: the relative velocity outside the cone
    gn, ge = en + wn * L / rho, ee + we * L / rho         # dh/da (module docstring)
    ct, cn = gn * tn + ge * te, -gn * te + ge * tn
    rhs = -c.gamma * h - max(w * w - rdot * rdot, 0.0) / rho - w * Dc * Dc * rdot / (rho * rho * max(L, 1e-3))
    return True, ct, cn, rhs, h, sd


@njit
def traffic_sense(c, inp, peer, sense, inside):
    """The vertical sense of an encounter with an aircraft outside the fleet (module docstring,
    "Traffic"): set when the pair starts alerting (closing on a predicted miss below
    ``alert_miss`` within ``alert_time``, agent/safe/sense.py ``alerting``; the turn-aware
    relative state of :func:`turning_relative`): +1 (stay above it) when agent i is at or above
    its altitude, else -1; kept while it alerts or is horizontally inside ``D`` (``inside``),
    then 0."""
    if peer.turn != 0.0 and c.predict_turn:
        dpn, dpe, dvn, dve = turning_relative(inp, peer)
    else:
        dpn, dpe, dvn, dve = relative_vec(inp, peer)
    if alerting(c, dpn, dpe, dvn, dve):
        if sense == 0.0:
            age = max(inp.t - peer.stamp, 0.0)
            dz = -inp.pos[2] + (peer.pos[2] + peer.vel[2] * age)
            return 1.0 if dz >= 0.0 else -1.0
        return sense
    return sense if inside else 0.0


@njit
def fleet_first(peers, at0, an0, lo0, lo1, hi0, hi1, ax, ay, b, n, at, an, bf):
    """No command meets every pair's constraint: when one meets the fleet's pairs (the traffic
    rows relaxed), fly the one that also violates the traffic's constraints least, every one
    relaxed by the same normalised slack (bisection on the slack, 16 solves); else the least
    violation of all (``(at, an)`` as given). ``bf (>= n,)``: scratch for the relaxed rows."""
    has = False
    for k in range(n):
        has = has or peers[k].traffic
    if not has:
        return at, an
    for k in range(n):
        bf[k] = b[k]
    for k in range(n):
        if peers[k].traffic:
            bf[k] = -np.inf
    x, y, ok = solve(at0, an0, lo0, lo1, hi0, hi1, ax, ay, bf, n)
    if not ok:
        return at, an
    hi = 0.0                                        # the slack the fleet-only point needs
    for k in range(n):
        if peers[k].traffic:
            nrm = math.hypot(ax[k], ay[k])
            if nrm > 0.0:
                hi = max(hi, (b[k] - ax[k] * x - ay[k] * y) / nrm)
    lo = 0.0
    for _ in range(16):
        mid = 0.5 * (lo + hi)
        for k in range(n):
            if peers[k].traffic:
                bf[k] = b[k] - mid * math.hypot(ax[k], ay[k])
        xm, ym, okm = solve(at0, an0, lo0, lo1, hi0, hi1, ax, ay, bf, n)
        if okm:
            hi, x, y = mid, xm, ym
        else:
            lo = mid
    return x, y
