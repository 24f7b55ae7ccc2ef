"""The one writer of a guidance step's inputs (:data:`agent.records.INPUT`).

The virtual leader and the plan of places are functions of the scenario alone, laid out once
on the plant grid as a :class:`Leader`; :func:`fill_input` writes one agent's INPUT row of a
plant step from it and the agent's own estimate. The simulator's loop (tools/sim/loop.py, every
row of a batch) and the agent process (agent/runner.py, a batch of one) call this same
function, so both hand the guidance the same inputs.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .geometry import peer_agent
from .jit import njit


class Leader(NamedTuple):
    """The virtual leader and the formation's plan on the plant grid (agent/safe/reconfig.py)."""
    t: np.ndarray         # (T,) plant times
    pos: np.ndarray       # (T, 3)
    psi: np.ndarray       # (T,)
    v: np.ndarray         # (T,)
    omega: np.ndarray     # (T,)
    f: np.ndarray         # (T, N, 2) offsets f_i of the places in force
    f_old: np.ndarray     # (T, N, 2) offsets before the last change
    layer: np.ndarray     # (T, N) m, each agent's layer for it
    change: np.ndarray    # (T,) int, the last change (-1: none)
    t_go: np.ndarray      # (T,) s
    blockers: np.ndarray  # (T, N) int, the plan's blockers of each agent's descent (bit j)
    settled: np.ndarray   # (T, N) bool, the plan holds the agent on its place f


def leader(scn, t) -> Leader:
    """The :class:`Leader` of a scenario on the plant times ``t (T,)``: the reference
    (agent/reference.py) and the plan of places (agent/safe/reconfig.py), read-only."""
    from .reference import reference_trajectory
    from .safe.reconfig import plan_rows

    t = np.ascontiguousarray(t, dtype=float)
    ref = reference_trajectory(scn, t)
    plan = plan_rows(scn, t, ref.psi)
    parts = [t] + [np.ascontiguousarray(a, dtype=float) for a in (ref.pos, ref.psi, ref.v, ref.omega)] + \
        [np.ascontiguousarray(a) for a in plan]
    for a in parts:
        a.flags.writeable = False
    return Leader(*parts)


@njit(borrowed=True)
def fill_input(inp, peers, lead, i0, agent, t, pos, vel, psi):
    """Agent ``agent``'s INPUT row ``inp`` at guidance time ``t`` (plant step ``i0``, the grid
    time nearest to it): its estimate (``pos (3,)``, ``vel (3,)``, ``psi``), the leader and its
    place from ``lead`` (every field written); and in its PEER rows ``peers (M,)`` the plan's
    prediction of each peer (``plan_pos``, ``plan_vel``, ``plan_on``: the peer's place in force,
    at the formation's altitude, moving with the formation; ``plan_layer`` its layer,
    ``plan_old``, ``plan_old_vel`` its old place, written while it is a mover of the change in
    force, the only time they are read; the received fields are the peer table's)."""
    inp.t = t
    for a in range(3):
        inp.pos[a] = pos[a]
        inp.vel[a] = vel[a]
        inp.ref_pos[a] = lead.pos[i0, a]
    inp.psi = psi
    inp.ref_psi = lead.psi[i0]
    inp.v_r = lead.v[i0]
    inp.omega_r = lead.omega[i0]
    inp.f[0], inp.f[1] = lead.f[i0, agent, 0], lead.f[i0, agent, 1]
    inp.f_old[0], inp.f_old[1] = lead.f_old[i0, agent, 0], lead.f_old[i0, agent, 1]
    inp.layer = lead.layer[i0, agent]
    inp.change = lead.change[i0]
    inp.t_go = lead.t_go[i0]
    inp.blockers = lead.blockers[i0, agent]
    vn, ve, w = lead.v[i0] * math.cos(lead.psi[i0]), lead.v[i0] * math.sin(lead.psi[i0]), lead.omega[i0]
    for m in range(peers.shape[0]):
        p = peers[m]
        if p.traffic:
            p.plan_on = False                           # no plan of ours holds it anywhere
            continue
        j = peer_agent(agent, m)
        fn, fe = lead.f[i0, j, 0], lead.f[i0, j, 1]
        p.plan_pos[0], p.plan_pos[1], p.plan_pos[2] = lead.pos[i0, 0] + fn, lead.pos[i0, 1] + fe, lead.pos[i0, 2]
        p.plan_vel[0], p.plan_vel[1], p.plan_vel[2] = vn - w * fe, ve + w * fn, 0.0   # d f / dt = omega x f
        p.plan_on = lead.settled[i0, j]
        p.plan_layer = lead.layer[i0, j]
        if p.plan_layer != 0.0 and not p.plan_on:          # a mover in its change: where it climbs (read only then)
            gn, ge = lead.f_old[i0, j, 0], lead.f_old[i0, j, 1]
            p.plan_old[0], p.plan_old[1], p.plan_old[2] = lead.pos[i0, 0] + gn, lead.pos[i0, 1] + ge, lead.pos[i0, 2]
            p.plan_old_vel[0], p.plan_old_vel[1], p.plan_old_vel[2] = vn - w * ge, ve + w * gn, 0.0
