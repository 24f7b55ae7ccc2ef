"""Planned reconfigurations: every agent computes the same plan from common knowledge
(docs/safety.md).

A scenario changes places at known times: the paper's pair swaps (``formation.swaps``) or any
permutation (``formation.changes``: from ``t`` on agent i takes place ``places[i]``). The plan
of a change is a function of the scenario alone, so every agent computes it identically and no
message is needed (NASA's implicitly coordinated recovery needs all agents to use the same
data; here the data is the scenario file):

- In the formation's frame each mover goes from its old place to its new one along a straight
  segment. Two movers *conflict* when their segments come within ``d_conflict``; a mover
  conflicts with an agent that stays when its segment passes within ``d_conflict`` of that
  agent's place.
- Movers get altitude layers (``layer_h`` steps: +1, -1, +2, -2, ... x ``layer_h``) by greedy
  colouring in fleet order: conflicting movers never share a layer; a mover that conflicts
  with nobody keeps the formation's altitude (layer 0) and moves at once; stayers keep layer 0.
- A layered mover climbs on its old place, moves only after its climb *and* after ``t_go``
  (the change time plus the time the highest layer of the change takes to climb to, so no
  transit crosses an agent still climbing through its level), and returns to the formation's
  altitude on arrival (agent/guidance.py, the plan phases).

This is how ACAS II resolves encounters (vertically) and what the assignment literature
(Turpin, Michael & Kumar's CAPT) does for interchangeable robots: give crossing transits
separate spaces and synchronise them.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import math

import numpy as np

from ..geometry import is_usable
from ..jit import njit
from ..navigation import formation_offsets


@dataclass(frozen=True)
class Transit:
    """The plan of one change of places."""
    t: float              # s, the change
    old: np.ndarray       # (N,) place index of each agent before (into formation.thetas)
    new: np.ndarray       # (N,) after
    layer: np.ndarray     # (N,) m, altitude offset of each agent's transit (0: stays level)
    t_go: float           # s, when layered movers may start their transits

    @property
    def movers(self) -> np.ndarray:
        return self.old != self.new


class PlanRows(NamedTuple):
    """The plan on a time grid (``T`` times, ``N`` agents), as the guidance reads it."""
    f: np.ndarray         # (T, N, 2) offset of the place in force (NE, rotated by psi_r)
    f_old: np.ndarray     # (T, N, 2) offset of the place before the last change
    layer: np.ndarray     # (T, N) m
    change: np.ndarray    # (T,) int: index of the last change (-1: none yet)
    t_go: np.ndarray      # (T,) s


def _segment_distance(a0, a1, b0, b1) -> float:
    """Smallest distance between two segments in the plane (points when degenerate)."""
    def point_seg(p, s0, s1):
        d = s1 - s0
        L = float(d @ d)
        u = 0.0 if L == 0 else min(max(float((p - s0) @ d) / L, 0.0), 1.0)
        return float(np.linalg.norm(p - (s0 + u * d)))

    def cross(o, p, q):
        return (p[0] - o[0]) * (q[1] - o[1]) - (p[1] - o[1]) * (q[0] - o[0])

    d1, d2 = cross(b0, b1, a0), cross(b0, b1, a1)
    d3, d4 = cross(a0, a1, b0), cross(a0, a1, b1)
    if d1 * d2 < 0 and d3 * d4 < 0:
        return 0.0
    return min(point_seg(a0, b0, b1), point_seg(a1, b0, b1), point_seg(b0, a0, a1), point_seg(b1, a0, a1))


def layer_sequence(k: int, layer_h: float) -> float:
    """The k-th layer offset: 0, +h, -h, +2h, -2h, ..."""
    if k == 0:
        return 0.0
    m = (k + 1) // 2
    return float(m * layer_h if k % 2 else -m * layer_h)


def plan_change(t: float, old: np.ndarray, new: np.ndarray, places: np.ndarray, safety) -> Transit:
    """The plan of one change (module docstring); ``places (P, 2)``: the formation places in
    the formation's frame (right, forward), ``safety``: the scenario's ``SafetySpec``."""
    n = old.shape[0]
    movers = [i for i in range(n) if old[i] != new[i]]
    stay = [i for i in range(n) if old[i] == new[i]]
    seg = {i: (places[old[i]], places[new[i]]) for i in movers}
    dc = safety.d_conflict
    layer = np.zeros(n)
    given: dict[int, int] = {}
    for i in movers:
        with_movers = {j for j in movers if j != i and _segment_distance(*seg[i], *seg[j]) < dc}
        with_stayer = any(_segment_distance(*seg[i], places[old[s]], places[old[s]]) < dc for s in stay)
        taken = {given[j] for j in with_movers if j in given}
        k = 0 if not (with_movers or with_stayer) else 1
        while k in taken:
            k += 1
        given[i] = k
        layer[i] = layer_sequence(k, safety.layer_h)
    h_max = float(np.max(np.abs(layer))) if n else 0.0
    t_go = t + (safety.climb_margin + h_max / safety.climb_rate if h_max > 0 else 0.0)
    return Transit(float(t), old.copy(), new.copy(), layer, float(t_go))


def plan(scn) -> list[Transit]:
    """The plan of every change of the scenario, in time order."""
    fm = scn.formation
    places = np.stack([fm.r_r * np.cos(fm.thetas), fm.r_r * np.sin(fm.thetas)], axis=1)   # (right, fwd)
    out = []
    cur = np.arange(fm.thetas.shape[0])
    for t, nxt in fm.assignments():
        out.append(plan_change(t, cur, nxt, places, scn.safety))
        cur = nxt
    return out


def plan_rows(scn, t, psi_r) -> PlanRows:
    """The plan on the grid ``t (T,)`` with the reference heading ``psi_r (T,)``."""
    fm = scn.formation
    n = fm.thetas.shape[0]
    t = np.asarray(t, dtype=float)
    tr = plan(scn)
    r = np.full((t.size, n), fm.r_r)
    f = formation_offsets(scn.thetas_at(t), psi_r[:, None], r)
    if not tr:
        return PlanRows(f, f.copy(), np.zeros((t.size, n)), np.full(t.size, -1, np.int64), np.zeros(t.size))
    times = np.array([x.t for x in tr])
    change = np.searchsorted(times, t, side="right") - 1          # last change at or before t
    olds = np.stack([fm.thetas[x.old] for x in tr])                # (C, N) theta before each change
    th_old = np.where((change >= 0)[:, None], olds[np.maximum(change, 0)], fm.thetas[None, :])
    f_old = formation_offsets(th_old, psi_r[:, None], r)
    layers = np.stack([x.layer for x in tr])
    layer = np.where((change >= 0)[:, None], layers[np.maximum(change, 0)], 0.0)
    t_go = np.where(change >= 0, np.array([x.t_go for x in tr])[np.maximum(change, 0)], 0.0)
    return PlanRows(f, f_old, layer, change.astype(np.int64), t_go)


SETTLED, CLIMBING, TRANSIT = 0, 1, 2   #: plan phases (STATE.plan_phase)
PLACE_SPACING = 20.0   #: m: neighbouring places the safe guidance wants (> 2 D_s: formation flight raises no alert)


def formation_radius(n: int, spacing: float = PLACE_SPACING, r_min: float = 15.0) -> float:
    """The radius of N places evenly on a circle at least ``spacing`` apart (and ``r_min``)."""
    return max(r_min, spacing / (2.0 * math.sin(math.pi / n))) if n > 1 else r_min


@njit
def plan_row(c, st, inp, peers):
    """The plan phase of one agent (module docstring), ``st`` updated in place: returns the
    place to fly to ``(f_N, f_E)`` and the altitude offset (m, up positive).

    A new change (``inp.change`` differs from ``st.plan_id``): a layered mover starts
    CLIMBING (it holds its old place at its layer), a level mover or a stayer is SETTLED on
    its new place. CLIMBING -> TRANSIT once ``t >= t_go`` and it is within ``alt_tol`` of its
    layer. TRANSIT -> SETTLED (descend) once within ``r_d`` of its new place with no peer within
    ``2 d_safe`` horizontally of it."""
    if inp.change != st.plan_id:
        st.plan_id = inp.change
        st.plan_phase = CLIMBING if inp.layer != 0.0 else SETTLED
    if st.plan_phase == CLIMBING:
        if inp.t >= inp.t_go - 1e-9 and abs(-inp.pos[2] - (-inp.ref_pos[2] + inp.layer)) <= c.alt_tol:
            st.plan_phase = TRANSIT
        else:
            return inp.f_old[0], inp.f_old[1], inp.layer
    if st.plan_phase == TRANSIT:
        fdn = inp.ref_pos[0] + inp.f[0] - inp.pos[0]
        fde = inp.ref_pos[1] + inp.f[1] - inp.pos[1]
        if math.hypot(fdn, fde) <= c.r_d:
            clear = True
            for j in range(peers.shape[0]):
                p = peers[j]
                if (is_usable(c, inp.t, p.stamp) and (p.pos[2] - inp.pos[2]) * inp.layer > 0.0
                        and math.hypot(p.pos[0] - inp.pos[0], p.pos[1] - inp.pos[1]) < c.d_safe):
                    clear = False                        # a peer between me and the formation's level
            if clear:
                st.plan_phase = SETTLED
        if st.plan_phase == TRANSIT:
            return inp.f[0], inp.f[1], inp.layer
    return inp.f[0], inp.f[1], 0.0
