"""Coordinated sense of avoidance: who yields, decided consistently by both agents of a pair
(docs/safety.md).

The paper's swap is a mirror-symmetric encounter: a symmetric rule maps it to a symmetric
command and nobody yields (docs/findings.md §3a). This block declares an *encounter* with a
peer when the pair is closing with a predicted horizontal miss below ``alert_miss`` within
``alert_time`` (ACAS X's alerting, in the formation's horizontal plane), latches an
*advisory* against that peer until the pair is opening again, and turns the advisory into a
small acceleration bias on the command the barrier filter (agent/safe/barrier.py) then makes
safe. The filter guarantees the separation whatever the advisory; the advisory breaks the
symmetry so that the pair passes instead of blocking.

Advisories (codes 0-7):
``CLEAR`` 0, ``ROT_POS`` 1 / ``ROT_NEG`` 2 (rotate the relative position: pass the peer on the
side the sign says), ``AHEAD`` 3, ``BEHIND`` 4, ``RIGHT`` 5, ``LAYER`` 6 (move away
vertically: the higher climbs, the lower descends, on a tie the lower fleet index climbs, so
both agents taking it separate them).

**Rules of the air** (``sense = 1``). With ``dp = p_i - p_j`` and ``dv = v_i - v_j`` (NE), the
relative angular momentum ``L = dp_N dv_E - dp_E dv_N`` is the same number for both agents
(exchanging i and j negates both vectors), so its sign is a decision both take from their own
data. ICAO Annex 2's rules — head-on: both alter to the right; converging: the aircraft that
has the other on its right gives way; overtaking: the overtaking one alters to the right —
all mean ``L < 0`` (each keeps the other on its left). So the rule is: keep the natural sense
when it is clear (``L > sense_tie``: the pair already passes the other way), otherwise ``L <
0`` (``ROT_NEG``), which includes the exact tie of the mirror swap. The agent on the left
then slows and falls behind, the one on the right passes ahead.

**Coordination** (TCAS / ACAS X coordination messages, RVO2's shared tie rule): every agent
broadcasts its advisories in force with its position report, each addressed to the peer it is
against (OUTPUT ``adv_slot``, ``adv_code``; on the radio one NAMED_VALUE_INT "ADVTO" per advisory,
docs/interfaces.md), so each agent reads the one advisory its peer holds against it (PEER
``advisory``), whatever the fleet's size; an agent that alerts after its peer adopts the peer's
sense, and a disagreement while both are latched (both alerted in the same instant from
slightly different data) goes to the lower fleet index, as TCAS gives it to the lower address.
A lost advisory reads "none": then each agent's own evaluation stands, which agrees with the peer's
except within ``sense_tie`` of a tie, where both choose ``ROT_NEG`` anyway.
"""
from __future__ import annotations

import numpy as np

from ..geometry import course, is_fresh, is_usable, peer_agent, relative, relative_vec  # noqa: F401 (peer_agent re-exported)
from ..jit import njit

CLEAR, ROT_POS, ROT_NEG, AHEAD, BEHIND, RIGHT, LAYER = range(7)
CODES = ("clear", "rot+", "rot-", "ahead", "behind", "right", "layer", "(reserved)")
#: what the peer must fly for an advisory of mine to be compatible (7: reserved, read as none)
COMPLEMENT = (CLEAR, ROT_POS, ROT_NEG, BEHIND, AHEAD, RIGHT, LAYER, CLEAR)
Z_TIE = 0.5   # m: vertical offsets below this are a tie for LAYER
PSI_BIAS = 0.35  # rad: heading offset of a fully lateral advisory against a blocking peer (20 deg)
V_MIN_CLOSE = 0.5   # m/s: relative speeds below this never alert (noise, formation flight)


@njit
def alerting(c, dpn, dpe, dvn, dve):
    """Closing with a predicted miss below ``alert_miss`` within ``alert_time``."""
    w2 = dvn * dvn + dve * dve
    closing = dpn * dvn + dpe * dve
    if w2 < V_MIN_CLOSE * V_MIN_CLOSE or closing >= 0.0 or -closing > c.alert_time * w2:
        return False
    t_cpa = -closing / w2
    mn, me = dpn + dvn * t_cpa, dpe + dve * t_cpa
    return mn * mn + me * me < c.alert_miss * c.alert_miss


@njit
def rule_code(c, dpn, dpe, dvn, dve):
    """Rules of the air (module docstring): ``ROT_POS`` when ``L > sense_tie``, else ``ROT_NEG``."""
    L = dpn * dve - dpe * dvn
    return ROT_POS if L > c.sense_tie else ROT_NEG


@njit
def latch_row(c, inp, peer, pair, dt):
    """The encounter latch of one pair (module docstring), ``pair`` updated in place:
    returns 1 at the onset of an encounter, 2 while it lasts, 0 when there is none. An
    encounter starts when the pair is closing on a predicted miss (:func:`alerting`) or when
    the barrier blocks it (``pair.blocked``: the upstream command pushed into this pair's
    barrier at the last step, within ``clear_range``: two aircraft side by side, each pulled
    toward a place beyond the other, which no barrier alone resolves); it clears when the pair
    is no longer blocked and opens beyond ``clear_range`` or stops closing, when the report is
    too old, or when the pair is vertically separated. It also clears, unblocked, beyond
    ``clear_range`` once the pair no longer alerts (the conflict is resolved): latched until
    opening, an alert that noise raised in formation flight (5 m position noise: 13 % of steps)
    kept its advisory pushing both aircraft off their places, which raised more alerts."""
    usable = is_usable(c, inp.t, peer.stamp) and abs(peer.pos[2] - inp.pos[2]) < c.v_sep
    dpn, dpe, dvn, dve = relative_vec(inp, peer)
    d2 = dpn * dpn + dpe * dpe
    blocked = pair.blocked and d2 < c.clear_range * c.clear_range
    if not pair.alert:
        if usable and (alerting(c, dpn, dpe, dvn, dve) or blocked):
            pair.alert = True
            pair.t_alert = 0.0
            return 1
        return 0
    pair.t_alert += dt
    opening = dpn * dvn + dpe * dve >= 0.0
    if not usable or (not blocked and ((opening and (d2 > c.clear_range * c.clear_range
                                                   or dvn * dvn + dve * dve < V_MIN_CLOSE ** 2))
                                       or (d2 > c.clear_range * c.clear_range and not alerting(c, dpn, dpe, dvn, dve)))):
        pair.alert = False
        pair.advisory = CLEAR
        return 0
    return 2


@njit
def encounter_row(c, inp, peer, pair, i, j, dt, code_new):
    """One step of the advisory latch of agent ``i`` against peer ``j`` by the rules of the
    air (module docstring), ``pair`` (:data:`agent.records.PAIR`) updated in place. ``code_new``
    is the advisory a new encounter takes when the peer advertises none (:func:`rule_code`).
    Returns the code in force (``CLEAR`` when none)."""
    state = latch_row(c, inp, peer, pair, dt)
    if state == 0:
        return CLEAR
    theirs = peer.advisory if is_fresh(c, inp.t, peer.stamp) else CLEAR
    if state == 1:
        pair.advisory = COMPLEMENT[theirs] if theirs != CLEAR else code_new
    elif theirs != CLEAR and COMPLEMENT[theirs] != pair.advisory and j < i:
        pair.advisory = COMPLEMENT[theirs]               # the lower index decides
    return pair.advisory


@njit
def bias_row(c, code, dpn, dpe, d, tn, te, dz, role0):
    """The advisory as ``(a_t, a_n, d_psi, d_alt)``: an along-track and a lateral acceleration
    bias (m/s^2) on the command, a heading offset (rad) of the tracking law's desired heading
    (its heading loop is stiff: a lateral acceleration bias alone would move the agent by
    centimetres, the offset makes the loop itself turn), and an altitude offset (m, up
    positive). ``dp = p_i - p_j``; ``(tn, te)`` the agent's course; ``dz``: own NED down less
    the peer's (negative: I am above); ``role0``: I have the lower fleet index."""
    bn_, be_ = 0.0, 0.0
    if code == ROT_POS or code == ROT_NEG:
        sg = 1.0 if code == ROT_POS else -1.0
        bn_, be_ = sg * (-dpe) / d, sg * dpn / d          # perpendicular to dp: dL/dt has sign sg
    elif code == AHEAD:
        bn_, be_ = tn, te
    elif code == BEHIND:
        bn_, be_ = -tn, -te
    elif code == RIGHT:
        bn_, be_ = -te, tn
    elif code == LAYER:
        above = dz < -Z_TIE or (abs(dz) <= Z_TIE and role0)
        return 0.0, 0.0, 0.0, c.layer_h if above else -c.layer_h
    lat = -bn_ * te + be_ * tn                            # the bias's part to my right
    return c.kappa * (bn_ * tn + be_ * te), c.kappa * lat, PSI_BIAS * lat, 0.0


@njit(inline="always")
def advisory_row(c, i, pairs, inp, peers):
    """The advisories latched against the peers, composed: ``(a_t, a_n, d_psi, d_alt)``
    (:func:`bias_row`). The accelerations add up; the heading offset counts only against a peer
    whose barrier blocks the command and is clipped to +-PSI_BIAS. The altitude offset is the
    one of the *most constraining* peer (the smallest 3-D barrier value ``max(h_H, h_V)`` of the
    last step, ties to the lower fleet index: every agent composes alike), and it is dropped when
    it would move the agent toward another peer's altitude band (a usable peer within
    ``clear_range`` horizontally whose altitude lies on that side within ``layer_h + v_sep``):
    then the vertical barrier arbitrates (agent/safe/barrier.py)."""
    tn, te, _ = course(inp.vel[0] - inp.wind[0], inp.vel[1] - inp.wind[1], inp.psi)   # in the air
    bt, bn, dpsi, dalt = 0.0, 0.0, 0.0, 0.0
    worst = np.inf
    for m in range(peers.shape[0]):
        code = pairs[m].advisory if pairs[m].alert else CLEAR
        if code == CLEAR:
            continue
        j = peer_agent(i, m)
        dpn, dpe, _, _, d = relative(inp, peers[m])
        t_, n_, p_, a_ = bias_row(c, code, dpn, dpe, max(d, 1e-6), tn, te, inp.pos[2] - peers[m].pos[2], i < j)
        bt, bn = bt + t_, bn + n_
        if pairs[m].blocked:                          # side by side or in trail, held by the barrier
            dpsi += p_
        if a_ != 0.0:
            hb = max(pairs[m].h, pairs[m].hv)
            if hb < worst:                            # slots run in fleet order: a tie keeps the lower index
                worst, dalt = hb, a_
    if dalt != 0.0:
        z = -inp.pos[2]
        for m in range(peers.shape[0]):
            p = peers[m]
            if not is_usable(c, inp.t, p.stamp):
                continue
            dpn, dpe, _, _, d = relative(inp, p)
            dzp = -p.pos[2] - z                       # the peer's altitude above mine
            if d < c.clear_range and dzp * dalt > 0.0 and abs(dzp) < abs(dalt) + c.v_sep:
                dalt = 0.0                            # toward another peer's band: the filter decides
                break
    return bt, bn, min(max(dpsi, -PSI_BIAS), PSI_BIAS), dalt
