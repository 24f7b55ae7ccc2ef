"""The safety layer after the multiplexer, composed (docs/safety.md): the encounter latches and
advisories of every peer (agent/safe/sense.py: the rules of the air; agent/safe/encounter.py:
the encounter policy), then the 3-D barrier filter (agent/safe/barrier.py). agent/guidance.py
calls :func:`safety_row` as the last block of Fig. 5 when ``CONFIG.filter`` is set."""
from __future__ import annotations

from ..geometry import relative_vec
from ..jit import njit
from .barrier import filter_row
from .encounter import policy_row
from .sense import CLEAR, encounter_row, peer_agent, rule_code


@njit(inline="always")
def safety_row(c, enc, st, pairs, inp, peers, out, dt, v_cmd, w_cmd, alt_cmd, bt, bn):
    """The safety layer after the multiplexer (docs/safety.md): the encounter latches and
    advisories (agent/safe/sense.py: the rules of the air; agent/safe/encounter.py: the encounter policy
    ``enc``) updated for the next step, and the 3-D barrier filter (agent/safe/barrier.py) on the
    command plus the advisory's acceleration bias ``(bt, bn)`` and on the altitude command.
    Returns the command in force ``(v, omega, alt)`` and fills the outputs' ``filtered,
    feasible, violation, n_alert, h_min`` and the advisories to broadcast (``n_adv, adv_slot,
    adv_code``)."""
    i = st.agent
    n_adv = 0
    n_alert = 0
    if c.sense > 0:
        for m in range(peers.shape[0]):
            j = peer_agent(i, m)
            if peers[m].traffic or (j < 63 and (c.uncoop >> j) & 1 == 1):
                continue                      # no coordination with an aircraft outside the fleet, or flying no filter
            if c.sense == 1:
                dpn, dpe, dvn, dve = relative_vec(inp, peers[m])
                code = encounter_row(c, inp, peers[m], pairs[m], i, j, dt, rule_code(c, dpn, dpe, dvn, dve))
            else:
                code = policy_row(c, enc, inp, peers[m], pairs[m], i, j, dt)
            if pairs[m].alert:
                n_alert += 1
            if code != CLEAR and n_adv < out.adv_slot.shape[0]:   # broadcast: (peer slot, code), slot order
                out.adv_slot[n_adv], out.adv_code[n_adv] = m, code
                n_adv += 1
    v, w, alt, changed, h_min, feasible, violation = filter_row(c, inp, peers, pairs, v_cmd, w_cmd, alt_cmd, bt,
                                                                bn, i)
    out.filtered, out.n_alert, out.h_min, out.n_adv = changed, n_alert, h_min, n_adv
    out.feasible, out.violation = feasible, violation
    return v, w, alt
