"""Safety filter between the multiplexer and the flight controller: a 3-D separation set kept
by two braking-distance barriers on every pair, enforced by changing the command minimally
(docs/safety.md, "The barrier filter").

**The safe set.** A pair is separated when it is horizontally at least ``D`` apart *or*
vertically at least ``V`` apart (a cylinder around each aircraft; ``D = d_safe``, ``V =
v_sep``; both exceed r_p, so a separated pair is beyond r_p in 3-D). Each side has its barrier:

- horizontal (Wang, Ames & Egerstedt 2017, braking-distance form): with ``dp = p_i - p_j``
  (predicted ``t_pred`` ahead over the roll lag), distance ``d``, ``e = dp / d``, relative
  velocity ``dv`` and range rate ``r' = e . dv``: ``h_H = sqrt(2 A (d - D)) + r'`` (negative
  inside D), ``A = A_i(e) + A_j(-e)`` the pair's authority along ``e``: each agent's ``|e.t|
  (a_acc or a_dec, what the speed limits leave) + |e.n| a_lat``. Enforced as
  ``e . (a_i - a_j) >= -gamma h_H - A r' / sqrt(2 A |d - D|) - (|dv|^2 - r'^2) / d`` on the
  along-track and lateral accelerations ``(a_t, a_n)``;
- vertical: with ``g = |z_i - z_j|`` (altitudes, up) and ``s`` the sign of ``z_i - z_j`` (the
  lower fleet index above on an exact tie): ``h_V = sqrt(2 A_V (g - V)) + g'``, ``A_V`` each
  agent's guaranteed vertical acceleration (``a_vert``, what the climb-rate box leaves) summed.
  Enforced as ``s (a_zi - a_zj) >= -gamma h_V - A_V g' / sqrt(2 A_V |g - V|)`` on the vertical
  accelerations ``a_z``.

``max(h_H, h_V) >= 0`` is the pair's certificate: it is forward invariant when, at every step,
the larger barrier is enforced (the upper Dini derivative of a max is the max over its active
components). **Hand-over**: each agent enforces ``h_H`` while ``h_H >= h_V - handover`` and
``h_V`` while ``h_V >= h_H - handover``, so in the band both are enforced; the two agents of a
pair compute the same values from the same data, and a switch of what is enforced needs the
difference to cross the whole band (no chatter). A barrier is also enforced while the pair is
inside the *other* side's distance (``h_V`` while horizontally within ``D``, ``h_H`` while
vertically within ``V``): ``h_H >= 0`` holds for a pair inside ``D`` that opens fast enough, so
without this rule the vertical separation could be released before the pair is horizontally
clear and the pair would cross the cylinder opening. Horizontal and vertical accelerations are
separate inputs, so the enforced set splits into the 2-variable QP of :func:`agent.safe.qp2.solve`
(box: the airframe's acceleration and speed limits and the bank-limited lateral acceleration)
and an interval for ``a_z`` (box: the climb-rate limit ``climb_rate`` through the altitude
hold's lag ``tau_h``). The vertical command is an altitude: ``alt = z + w_c / k_h`` gives the
hold's climb-rate command ``w_c = w + tau_h a_z`` (``hdot' = (w_c - hdot) / tau_h``).

Responsibility: agent i takes the share ``A_i / A`` of each right-hand side when the peer's
report is fresh (``fresh_age``; the peer runs the same filter), the whole when stale, whose
reachable set then grows (``D`` and ``V`` by ``a_peer age^2 / 2`` and ``a_vert age^2 / 2``) with
the peer dead reckoned to now.

**Silent peers.** A report older than ``max_age`` (or none yet) is not used; the peer is then
predicted where the plan, common knowledge, holds it (agent/safe/reconfig.py ``settled``): on its
place in force, at the formation's altitude, moving with the formation, with ``D = d_safe +
silent_radius`` (how far from its place a partitioned agent flying its plan may be) and the
whole responsibility. A silent mover of the change in force is predicted by the plan's phases:
before the transits may start (``t_go``) it climbs on its old place, so that column is kept
``d_safe + silent_radius`` clear horizontally at any altitude (:func:`climbing`); after, where
along its transit it is nobody knows, so its layer is kept ``v_sep`` clear everywhere
(:func:`layer_row`) and an aircraft squeezed off its own layer stops short of it. So a partitioned agent and its peers still keep each other's places clear.
A report that is still usable but stale is replaced by the same prediction once its reachable set
has grown past ``silent_radius`` and the peer was last heard on the place (or the old column) the
plan holds it on (``stale_plan``, :func:`by_plan`): both bound where a peer flying its plan is, and
the grown one (``D`` up to 22.6 m at ``max_age``, about places 20 m apart) made a partitioned
stayer's program infeasible and its least violation push it off its place. When no command
meets every enforced constraint the filter falls back to the least violation and says so
(OUTPUT ``feasible``, ``violation``); with aircraft outside the fleet among the pairs
(``traffic_last``) it keeps the fleet's pairs first when it can and violates the traffic's least
(:func:`fleet_first`).

**Traffic** (an aircraft outside the fleet, ADS-B only; whole responsibility): its pair's
horizontal barrier is the larger of the braking one and a collision cone, a turning one is
predicted on its turn, an encounter with it also enforces a latched vertical step, and an
infeasible program keeps the fleet's pairs first (agent/safe/traffic.py).
"""
from __future__ import annotations

import math

import numpy as np

from ..geometry import course, is_fresh, is_usable, peer_agent, relative, relative_vec  # noqa: F401 (re-exported)
from ..jit import njit
from .qp2 import solve
from .reconfig import off_place
from .traffic import cone_row, fleet_first, traffic_sense, turning_relative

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
def cooperative(c, t, peer):
    """The peer shares the responsibility for the pair: a fleet member whose radio report is
    fresh (it runs this filter on data as fresh as ours). An ADS-B report or a non-fleet
    aircraft (``traffic``) leaves the whole responsibility to us."""
    return is_fresh(c, t, peer.stamp) and peer.valid and not peer.adsb and not peer.traffic


@njit
def planned(c, peer):
    """The filter predicts a peer whose report is too old (or that was never heard) on the
    place the plan holds it on (module docstring, "Silent peers")."""
    return c.predict_silent and peer.plan_on and not peer.traffic


@njit
def grown(c, age):
    """How far a peer's reachable set has grown past ``d_safe`` for a report ``age`` old: it
    may have accelerated at ``a_peer`` since the report went stale (``fresh_age``)."""
    return 0.5 * c.a_peer * max(age - c.fresh_age, 0.0) ** 2


@njit
def by_plan(c, inp, peer):
    """A usable but stale report that the plan's prediction replaces (``stale_plan``; module
    docstring, "Silent peers"): its reachable set has grown past ``silent_radius`` and the plan
    holds the peer on a place it was last heard on (:func:`planned`, not
    :func:`agent.safe.reconfig.off_place`), or it is a mover of the change in force before
    ``t_go`` last heard on its old column. Both predictions bound where a peer flying its plan
    is; this one is the smaller, and the one the filter falls to at ``max_age`` anyway."""
    if not c.stale_plan or peer.traffic or peer.adsb or not is_usable(c, inp.t, peer.stamp):
        return False
    age = inp.t - peer.stamp
    if grown(c, age) <= c.silent_radius:
        return False
    if planned(c, peer):
        return not off_place(c, inp, peer)
    if c.layer_keep and c.plan and peer.plan_layer != 0.0 and inp.t < inp.t_go:
        dn = peer.pos[0] + peer.plan_old_vel[0] * age - peer.plan_old[0]
        de = peer.pos[1] + peer.plan_old_vel[1] * age - peer.plan_old[1]
        return dn * dn + de * de <= c.silent_radius * c.silent_radius
    return False


@njit
def pair_row(c, inp, peer, tn, te, v, side=0.0, alone=False, stale=-1):
    """The horizontal barrier constraint of one pair on agent i's ``(a_t, a_n)``: returns
    ``(use, ct, cn, b, h, inside, lat)`` with the half-plane ``ct a_t + cn a_n >= b``, the
    barrier value ``h`` (module docstring) and whether the pair is (predicted) horizontally
    inside ``D``; ``use`` False when the report is too old and the plan does not hold the peer
    on a place. With traffic (``traffic_cone``), the larger of the braking-distance and the
    collision-cone barrier (:func:`cone_row`, ``side`` its latched side): ``lat`` the cone's
    side when it is the one returned, else 0. ``alone``: the peer flies no filter of ours (a
    fleet member of another method): the whole responsibility. ``stale``: :func:`by_plan`'s
    verdict when the caller has it (1 / 0), else (-1) it is computed here."""
    age = inp.t - peer.stamp
    stale = by_plan(c, inp, peer) if stale < 0 else stale == 1
    if is_usable(c, inp.t, peer.stamp) and not stale:
        if peer.traffic and c.predict_turn and peer.turn != 0.0:
            dpn, dpe, dvn, dve = turning_relative(inp, peer)          # on the line it will pass on
        else:
            dpn, dpe, dvn, dve = relative_vec(inp, peer)              # the peer dead-reckoned to now
        D = c.d_safe + grown(c, age)
        fresh = cooperative(c, inp.t, peer) and not alone
    elif planned(c, peer):
        dpn, dpe = inp.pos[0] - peer.plan_pos[0], inp.pos[1] - peer.plan_pos[1]   # on its place, as planned
        dvn, dve = inp.vel[0] - peer.plan_vel[0], inp.vel[1] - peer.plan_vel[1]
        D, fresh = c.d_safe + c.silent_radius, False
    elif climbing(c, inp, peer) or stale:
        dpn, dpe = inp.pos[0] - peer.plan_old[0], inp.pos[1] - peer.plan_old[1]   # climbing on its old place
        dvn, dve = inp.vel[0] - peer.plan_old_vel[0], inp.vel[1] - peer.plan_old_vel[1]
        D, fresh = c.d_safe + c.silent_radius, False
    else:
        return False, 0.0, 0.0, 0.0, np.inf, False, 0.0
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
    if fresh:
        ptn, pte, pv = course(peer.vel[0] - inp.wind[0], peer.vel[1] - inp.wind[1], 0.0)   # its air velocity
        a_j = authority(c, -(en * ptn + ee * pte), -(-en * pte + ee * ptn), pv)
        A = a_i + a_j
        share = a_i / A if A > 0.0 else 0.5
    else:
        A, share = a_i, 1.0
    h, rhs = braking(c, d, rdot, max(A, 1e-3), D)      # inside D: negative, the way out is opening
    tang = max(dvn * dvn + dve * dve - rdot * rdot, 0.0) / d
    if peer.traffic and c.traffic_cone:
        ok, kt, kn, kb, hc, lat = cone_row(c, dpn, dpe, dvn, dve, D, side, tn, te)
        if ok and hc > h:
            return True, kt, kn, kb, hc, d < D, lat
    return True, ct, cn, share * (rhs - tang), h, d < D, 0.0


@njit
def braking(c, g, gdot, A, D):
    """The braking-distance barrier of one side of a pair (module docstring): with separation
    ``g``, its rate ``gdot``, the pair's authority ``A`` and the distance to keep ``D``, the value
    ``h = +-sqrt(2 A |g - D|) + gdot`` (negative inside ``D``) and the right-hand side
    ``-gamma h - A gdot / sqrt(2 A |g - D|)`` of its constraint (the horizontal one adds its
    tangential term)."""
    s = math.sqrt(2.0 * A * abs(g - D))
    h = (s if g >= D else -s) + gdot
    return h, -c.gamma * h - A * gdot / max(s, S_MIN)


@njit
def vertical_room(c, w, up):
    """The vertical acceleration an agent climbing at ``w`` (m/s, up) can give itself upward
    (``up``) or downward, within ``a_vert`` and the climb-rate box through the hold's lag."""
    room = (c.climb_rate - w) / c.tau_h if up else (c.climb_rate + w) / c.tau_h
    return min(c.a_vert, max(room, 0.0))


@njit
def vertical_row(c, inp, peer, i_low, alone=False, sense=0.0, stale=-1):
    """The vertical barrier constraint of one pair on agent i's ``a_z`` (up): returns ``(cz,
    bz, hv, inside)`` with the half-line ``cz a_z >= bz``, the barrier value ``hv`` (module
    docstring) and whether the pair is vertically inside ``V``; ``i_low``: agent i has the
    lower fleet index (above on an exact tie); ``alone`` as :func:`pair_row`; ``sense`` (+1 /
    -1) the side to keep, latched for an encounter with traffic (0: the side agent i is on;
    kept on the other, the separation ``g`` counts negative); ``stale`` as :func:`pair_row`'s."""
    age = max(inp.t - peer.stamp, 0.0)
    z_i = -inp.pos[2]
    stale = by_plan(c, inp, peer) if stale < 0 else stale == 1
    if (is_usable(c, inp.t, peer.stamp) and not stale) or not planned(c, peer):
        z_j = -(peer.pos[2] + peer.vel[2] * age)                 # the peer dead-reckoned
        w_i, w_j = -inp.vel[2], -peer.vel[2]
        V = c.v_sep + 0.5 * c.a_vert * max(age - c.fresh_age, 0.0) ** 2
    else:
        z_j, w_i, w_j, V = -peer.plan_pos[2], -inp.vel[2], -peer.plan_vel[2], c.v_sep   # on its place, as planned
    dz = z_i - z_j
    if sense != 0.0:
        sg = sense
    else:
        sg = 1.0 if (dz > 0.0 or (dz == 0.0 and i_low)) else -1.0  # +1: I am above
    g, gdot = sg * dz, sg * (w_i - w_j)
    a_i = vertical_room(c, w_i, sg > 0.0)
    if cooperative(c, inp.t, peer) and not alone:
        A = a_i + vertical_room(c, w_j, sg < 0.0)
        share = a_i / A if A > 0.0 else 0.5
    else:
        A, share = a_i, 1.0
    hv, rhs = braking(c, g, gdot, max(A, 1e-3), V)
    return sg, share * rhs, hv, abs(dz) < V


@njit
def silent_mover(c, inp, peer):
    """A fleet member unheard past ``max_age`` (or never heard) that the plan does not hold on a
    place: a mover of the change in force, on a layer of its own (module docstring, "Silent
    peers")."""
    return (c.layer_keep and c.plan and not peer.traffic and not peer.plan_on and peer.plan_layer != 0.0
            and not is_usable(c, inp.t, peer.stamp))


@njit
def climbing(c, inp, peer):
    """A silent mover (:func:`silent_mover`) before the change's transits may start (``t_go``):
    it climbs to its layer on its old place, so that column is taken at any altitude."""
    return inp.t < inp.t_go and silent_mover(c, inp, peer)


@njit
def layer_row(c, inp, peer):
    """The vertical barrier of agent i against the layer of a silent mover (:func:`silent_mover`):
    ``(cz, bz, hv)`` as :func:`vertical_row`'s, against a level slab at that layer (the
    formation's altitude plus ``plan_layer``) over the whole plane, with the whole
    responsibility. Where the mover is along its transit nobody knows, so its layer stays
    ``v_sep`` clear everywhere: an aircraft the filter pushes off its own layer stops short of it."""
    z_i, w_i = -inp.pos[2], -inp.vel[2]
    dz = z_i - (-peer.plan_pos[2] + peer.plan_layer)
    sg = 1.0 if dz >= 0.0 else -1.0
    g, gdot = sg * dz, sg * w_i
    hv, rhs = braking(c, g, gdot, max(vertical_room(c, w_i, sg > 0.0), 1e-3), c.v_sep)
    return sg, rhs, hv


@njit
def vertical_filter(c, inp, pairs, alt_cmd):
    """The altitude command made to meet the enforced vertical half-lines of ``pairs``:
    ``(alt, binding, feasible, violation)``. The upstream command becomes a climb-rate command
    through the altitude hold (``w_c = sat(k_h (alt - z), +-climb_rate)``), an acceleration
    ``a_z = (w_c - w) / tau_h``; it is clipped into the interval every half-line and the box
    leave, or, when that is empty, set halfway between the tightest upward and downward bounds
    (the least violation). Unchanged (bit for bit) when no half-line binds."""
    z, w = -inp.pos[2], -inp.vel[2]
    box_lo, box_hi = (-c.climb_rate - w) / c.tau_h, (c.climb_rate - w) / c.tau_h
    lo, hi = -np.inf, np.inf
    for k in range(pairs.shape[0]):
        p = pairs[k]
        if p.enforce & 2:
            if p.cz > 0.0:
                lo = max(lo, p.bz)
            else:
                hi = min(hi, -p.bz)
    if lo == -np.inf and hi == np.inf:
        return alt_cmd, False, True, 0.0
    w_c0 = min(max(c.k_h * (alt_cmd - z), -c.climb_rate), c.climb_rate)
    az0 = (w_c0 - w) / c.tau_h
    if lo <= az0 <= hi:
        return alt_cmd, False, True, 0.0
    feasible = max(lo, box_lo) <= min(hi, box_hi)
    if feasible:
        az = min(max(az0, max(lo, box_lo)), min(hi, box_hi))
        violation = 0.0
    else:
        az = min(max(0.5 * (lo + hi), box_lo), box_hi)      # one side unbounded: the box edge toward it
        violation = max(lo - az, az - hi, 0.0)
    w_c = w + c.tau_h * az
    return z + w_c / c.k_h, True, feasible, violation


@njit(inline="always")
def filter_row(c, inp, peers, pairs, v_cmd, omega_cmd, alt_cmd, bias_t, bias_n, i):
    """The filtered command of agent ``i`` (fleet index): ``(v, omega, alt, binding, h_min,
    feasible, violation)`` (module docstring). The upstream ``(v_cmd, omega_cmd)`` as
    accelerations, plus the advisory's ``(bias_t, bias_n)`` (agent/safe/sense.py), projected on
    the enforced horizontal constraints, the altitude command on the vertical ones (each pair's
    constraints written to ``pairs[m]``: ``ct, cn, b, h``, ``cz, bz, hv``, ``enforce``);
    ``binding``: some barrier constraint was active; ``h_min`` the smallest ``max(h_H, h_V)``.
    Unchanged (bit for bit) when nothing binds and no advisory is in force."""
    tn, te, v = course(inp.vel[0] - inp.wind[0], inp.vel[1] - inp.wind[1], inp.psi)   # in the air: heading, airspeed
    v = max(v, c.v_min)
    n = peers.shape[0]
    h_min = np.inf
    for m in range(n):
        p = pairs[m]
        j = peer_agent(i, m)
        alone = j < 63 and (c.uncoop >> j) & 1 == 1      # a fleet member flying no filter of ours
        stale = 1 if by_plan(c, inp, peers[m]) else 0  # once per pair: both rows and the column rule read it
        use, ct, cn, bj, h, in_h, lat = pair_row(c, inp, peers[m], tn, te, v, p.side, alone, stale)
        p.side = lat                                   # the cone's side, kept while the cone is in force
        silent = silent_mover(c, inp, peers[m])
        column = silent or (stale == 1 and not planned(c, peers[m]))   # a mover before t_go, unheard or stale
        if use and inp.t < inp.t_go and column:        # climbing on its old column, at any altitude up to its layer: horizontal only
            p.ct, p.cn, p.h, p.cz, p.bz, p.hv, p.enforce = ct, cn, h, 0.0, 0.0, np.inf, 1
            p.b = bj
            h_min = min(h_min, h)
        elif use:
            if peers[m].traffic and c.traffic_vertical:
                p.vsense = traffic_sense(c, inp, peers[m], p.vsense, in_h)
            cz, bz, hv, in_v = vertical_row(c, inp, peers[m], i < j, alone, p.vsense, stale)
            hand = c.handover
            p.enforce = (1 if (h >= hv - hand or in_v) else 0) | (2 if (hv >= h - hand or in_h or p.vsense != 0.0) else 0)
            p.ct, p.cn, p.h, p.cz, p.bz, p.hv = ct, cn, h, cz, bz, hv
            p.b = bj if p.enforce & 1 else -np.inf
            h_min = min(h_min, max(h, hv))
        else:
            p.ct, p.cn, p.b, p.h, p.cz, p.bz, p.hv, p.enforce = 0.0, 0.0, -np.inf, np.inf, 0.0, 0.0, np.inf, 0
            if silent:                                 # unheard in its transit (after t_go): its layer is taken
                p.cz, p.bz, p.hv = layer_row(c, inp, peers[m])
                p.enforce = 2
                h_min = min(h_min, p.hv)
    alt, v_bind, feasible, violation = vertical_filter(c, inp, pairs, alt_cmd)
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
            return v_cmd, omega_cmd, alt, v_bind, h_min, feasible, violation   # the command as it came
        at, an = min(max(at0, lo_t), hi_t), min(max(an0, -a_lat), a_lat)
    else:
        at, an, ok = solve(at0, an0, lo_t, -a_lat, hi_t, a_lat, ax, ay, b, n)
        if not ok and c.traffic_last:
            at, an = fleet_first(peers, at0, an0, lo_t, -a_lat, hi_t, a_lat, ax, ay, b, n, at, an, pairs.b_relaxed)
        if not ok:
            feasible = False
            for k in range(n):
                nrm = math.hypot(ax[k], ay[k])
                if nrm > 0.0:
                    violation = max(violation, (b[k] - ax[k] * at - ay[k] * an) / nrm)
    return v + c.tau_v * at, an / v, alt, binding or v_bind, h_min, feasible, violation


@njit
def _pairs_all(cfg, inp, peers, out):
    c = cfg[0]
    for b in range(inp.shape[0]):
        tn, te, v = course(inp[b].vel[0] - inp[b].wind[0], inp[b].vel[1] - inp[b].wind[1], inp[b].psi)
        v = max(v, c.v_min)
        use, ct, cn, rhs, h, _, _ = pair_row(c, inp[b], peers[b, 0], tn, te, v)
        cz, bz, hv, _ = vertical_row(c, inp[b], peers[b, 0], True)
        out[b, 0], out[b, 1], out[b, 2], out[b, 3] = ct, cn, rhs, h if use else np.inf
        out[b, 4], out[b, 5], out[b, 6] = cz, bz, hv if use else np.inf


def barrier_values(cfg, pos, vel, peer_pos, peer_vel) -> np.ndarray:
    """``(B, 7)`` = ``(ct, cn, b, h, cz, bz, hv)`` of agent i's horizontal and vertical barrier
    constraints against one peer each (:func:`pair_row`, :func:`vertical_row`; fresh exact
    reports, agent i the lower index): for tests and diagnostics. ``cfg`` is a ``GuidanceConfig``; arrays ``(B, 3)``."""
    from ..records import INPUT, PEER, empty

    pos = np.asarray(pos, float).reshape(-1, 3)
    B = pos.shape[0]
    inp, peers = empty(INPUT, B), empty(PEER, (B, 1))
    inp["pos"], inp["vel"] = pos, np.asarray(vel, float).reshape(B, 3)
    inp["psi"] = np.arctan2(inp["vel"][:, 1], inp["vel"][:, 0])
    peers["pos"][:, 0], peers["vel"][:, 0] = np.asarray(peer_pos, float).reshape(B, 3), \
        np.asarray(peer_vel, float).reshape(B, 3)
    peers["valid"] = True
    out = np.empty((B, 7))
    _pairs_all(cfg.record, inp, peers, out)
    return out
