"""The pairwise encounter Dec-POMDP as the agent flies it: who yields, decided by a policy
(docs/safety.md, policy_solver/encounter.py builds and solves the model).

Roles by fleet index: in a pair, the lower index plays role 0, the higher role 1, so both
agents know which tree each flies. The joint state is a class of the pair's relative geometry
seen from role 0, in the formation's frame (its along-track axis is the virtual leader's
course, common knowledge):

=====  ===========  ==========================================================
state  name         condition (first match)
=====  ===========  ==========================================================
8      nmac         3-D distance < r_p
7      vertical     vertical separation >= v_sep (the pair is layered)
0      clear        no encounter declared (agent/safe/sense.py ``alerting``)
1-3    level/ahead/behind        along-track offset of role 0: |a| < a_level / a >= / a <=
4-6    .../blocked               the same while the barrier blocks the pair (agent/safe/barrier.py:
                                 the command pushed into its barrier; side by side or in trail,
                                 each pulled toward a place beyond the other)
=====  ===========  ==========================================================

An agent observes its own estimate of that class and the last advisory its peer broadcast
(none when lost): ``z = class * 6 + symbol`` with symbol 0 = none, 1 + k = the peer's action k.
Actions (advisories, agent/safe/sense.py codes): clear, ahead, behind, right, layer.
"""
from __future__ import annotations

import math

from ..jit import njit
from ..policy_executor import tree_step
from ..geometry import is_fresh, relative
from .sense import AHEAD, BEHIND, CLEAR, LAYER, RIGHT, latch_row
from policy_solver.encounter import ACTIONS as ACTION_NAMES, STATES  # the vocabulary, written once

CLEAR_S, LEVEL, AHEAD_S, BEHIND_S, LEVEL_BLOCKED, AHEAD_BLOCKED, BEHIND_BLOCKED, VERTICAL, NMAC = range(len(STATES))
#: the policy's actions (policy_solver.encounter.ACTIONS, by name), as advisory codes
ACTIONS = tuple({"clear": CLEAR, "ahead": AHEAD, "behind": BEHIND, "right": RIGHT, "layer": LAYER}[a]
                for a in ACTION_NAMES)
N_SYMBOLS = 1 + len(ACTIONS)          # none + the peer's five advisories
N_OBS = len(STATES) * N_SYMBOLS
A_LEVEL = 3.0                          # m: along-track offsets below this are "level"
PERIOD = 3.0                           # s: one decision of the encounter policy


@njit
def action_index(code):
    """The policy's action index of an advisory code (-1: not one of its actions)."""
    for k in range(len(ACTIONS)):
        if ACTIONS[k] == code:
            return k
    return -1


@njit
def geometry_class(c, dpn, dpe, dz, d3, role0, alert, blocked, psi_r):
    """The encounter state (module docstring) from agent i's relative ``dp = p_i - p_j`` (NE),
    vertical ``dz`` and 3-D distance; ``role0``: agent i plays role 0; ``blocked``: the
    barrier blocks the pair."""
    if d3 < c.r_p:
        return NMAC
    if abs(dz) >= c.v_sep:
        return VERTICAL
    if not alert:
        return CLEAR_S
    sg = 1.0 if role0 else -1.0                       # dp from role 0's side
    a = sg * (dpn * math.cos(psi_r) + dpe * math.sin(psi_r))
    k = 0 if abs(a) < A_LEVEL else (1 if a > 0 else 2)
    return 1 + k + (3 if blocked else 0)


@njit
def observation(c, inp, peer, role0, alert, blocked):
    """Agent i's observation of the pair: its own class estimate and the peer's last advisory
    against it (PEER ``advisory``, agent/safe/sense.py; none when the report is not fresh)."""
    dpn, dpe, _, _, _ = relative(inp, peer)
    dz = inp.pos[2] - peer.pos[2]
    d3 = math.sqrt(dpn * dpn + dpe * dpe + dz * dz)
    cls = geometry_class(c, dpn, dpe, dz, d3, role0, alert, blocked, inp.ref_psi)
    sym = 0
    if is_fresh(c, inp.t, peer.stamp):
        k = action_index(peer.advisory)
        sym = 0 if k < 0 else 1 + k
    return cls * N_SYMBOLS + sym


@njit
def policy_row(c, enc, inp, peer, pair, i, j, dt):
    """One step of the encounter policy of agent ``i`` against peer ``j`` (module docstring):
    the latch of agent/safe/sense.py decides when an encounter starts and ends; at its onset the
    agent takes its role's root advisory, then every :data:`PERIOD` it descends its tree with
    its observation (restarting at the root when the horizon runs out). Returns the advisory
    code in force (``CLEAR`` outside encounters)."""
    state = latch_row(c, inp, peer, pair, dt)
    if state == 0:
        return CLEAR
    role0 = i < j
    z = observation(c, inp, peer, role0, True, pair.blocked) if state == 2 else 0
    pair.ex_depth, pair.ex_q, k, pair.ex_elapsed = tree_step(
        enc, 0 if role0 else 1, state == 1, pair.ex_depth, pair.ex_q, action_index(pair.advisory), pair.ex_elapsed,
        z, dt, PERIOD)
    pair.advisory = ACTIONS[k]
    return pair.advisory
