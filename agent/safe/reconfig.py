"""Planned reconfigurations: every agent computes the same plan from common knowledge
(docs/safety.md, "Planned reconfigurations").

A scenario changes places at known times: the paper's pair swaps (``formation.swaps``) or any
permutation (``formation.changes``: from ``t`` on agent i takes place ``places[i]``); the
fleet's start is a change too (the *join-up*, at t = 0, from the ``[fleet]`` positions to the
first places). The plan of a change is a function of the scenario alone, so every agent
computes it identically and no message is needed (NASA's implicitly coordinated recovery needs
all agents to use the same data; here the data is the scenario file):

- A *mover* is an agent whose place changes (for the join-up: which starts farther than
  ``arrive_tol`` from its place). Every mover gets an altitude *layer* of its own (``layer_h``
  steps: +1, -1, +2, -2, ... x ``layer_h`` in fleet order); agents that stay keep the formation's
  altitude. So no two transits, and no transit and a stayer, are ever at one altitude: the plan is
  separated by construction, whatever path the tracking law flies between the places (layers
  shared by movers whose straight paths are apart were measured unsafe: the look-ahead law
  overshoots a large cross-track move by tens of metres, docs/safety.md).
- Phases, in time: every layered mover climbs on its old position; transits start only after
  ``t_go`` (the change time plus the time the highest layer takes to climb to, so no transit
  crosses an agent still climbing) and once the mover is at its layer; a mover descends on
  arrival (within ``arrive_tol`` of its new place, 20 m from any other place) once the predicted
  closest approach over its descent to every peer in its descent column is beyond ``d_safe +
  arrive_tol`` (agent/guidance.py, the plan phases). Its *blockers* are the movers on the same
  side on a lower layer (their transits may cross its column): while a blocker is not heard, the
  mover holds its layer. A partitioned agent therefore follows its plan and stays on its layer;
  its peers, knowing the plan, never share its altitude in transit and never descend through it
  unheard.
- The altitude band of a change of M movers is +-ceil(M / 2) layer_h.
- One change at a time (``safety.defer``): a change's plan starts every agent from its place,
  which is where the plan holds a mover of the previous change only once that change has
  settled (``t_go + settle_after``). A change ordered earlier comes into force then; changes
  ordered at one time are one change.

This is how ACAS II resolves encounters (vertically) and what the assignment literature
(Turpin, Michael & Kumar's CAPT) does for interchangeable robots: give crossing transits
separate spaces and synchronise them.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import math

import numpy as np

from ..geometry import is_usable, peer_agent, relative_vec
from ..jit import njit
from ..navigation import frame_offsets, place_offsets
from .rough_air import filters


@dataclass(frozen=True)
class Transit:
    """The plan of one change of places (or of the join-up)."""
    t: float              # s, the change comes into force
    old: np.ndarray       # (N, 2) each agent's position before, in the formation's frame (right, fwd)
    new: np.ndarray       # (N, 2) its place after
    layer: np.ndarray     # (N,) m, altitude offset of each agent's transit (0: stays level)
    t_go: float           # s, when layered movers may start their transits
    blockers: np.ndarray  # (N,) int: bit j set when agent j may be in this agent's descent column
    movers: np.ndarray    # (N,) bool: the agents whose place changes
    idx: np.ndarray | None = None   # (N,) int: the place index of each agent after (None: not a formation change)
    ordered: float | None = None    # s, the scenario's time of the change (``t`` is when it comes into force)


class PlanRows(NamedTuple):
    """The plan on a time grid (``T`` times, ``N`` agents), as the guidance reads it."""
    f: np.ndarray         # (T, N, 2) offset of the place in force (NE, rotated by psi_r)
    f_old: np.ndarray     # (T, N, 2) offset of the place before the last change
    layer: np.ndarray     # (T, N) m
    change: np.ndarray    # (T,) int: index of the last change (-1: none yet)
    t_go: np.ndarray      # (T,) s
    blockers: np.ndarray  # (T, N) int: the movers that may be in each agent's descent column (bit j)
    settled: np.ndarray   # (T, N) bool: the plan holds the agent on its place (f) at the formation's altitude


def layer_sequence(k: int, layer_h: float) -> float:
    """The k-th layer offset: 0, +h, -h, +2h, -2h, ..."""
    if k == 0:
        return 0.0
    m = (k + 1) // 2
    return float(m * layer_h if k % 2 else -m * layer_h)


def plan_change(t: float, old: np.ndarray, new: np.ndarray, safety, movers=None, idx=None, ordered=None) -> Transit:
    """The plan of one change (module docstring): ``old``, ``new (N, 2)`` each agent's position
    before and its place after, in the formation's frame (right, fwd); ``safety``: the
    scenario's ``SafetySpec``; ``movers``: which agents move (default: those whose place changes
    by more than ``arrive_tol``). Every mover gets a layer of its own, in fleet order; its
    blockers are the movers on the same side on a lower layer."""
    old, new = np.asarray(old, float).reshape(-1, 2), np.asarray(new, float).reshape(-1, 2)
    n = old.shape[0]
    mv = (np.hypot(*(new - old).T) > safety.arrive_tol) if movers is None else np.asarray(movers, bool)
    layer = np.zeros(n)
    k = 0
    for i in range(n):
        if mv[i]:
            k += 1
            layer[i] = layer_sequence(k, safety.layer_h)
    blockers = np.zeros(n, np.int64)
    for i in range(n):
        for j in range(n):
            if j != i and mv[i] and mv[j] and layer[j] * layer[i] > 0.0 and abs(layer[j]) < abs(layer[i]):
                blockers[i] |= 1 << j
    h_max = float(np.max(np.abs(layer))) if n else 0.0
    t_go = t + (safety.climb_margin + h_max / safety.climb_rate if h_max > 0 else 0.0)
    return Transit(float(t), old.copy(), new.copy(), layer, float(t_go), blockers, mv.copy(),
                   None if idx is None else np.asarray(idx, int).copy(), None if ordered is None else float(ordered))


def start_points(scn) -> np.ndarray:
    """The fleet's start positions ``(N, 2)`` in the formation's frame at t = 0 (right, fwd)."""
    d = np.asarray(scn.fleet.positions, float)[:, :2] - np.asarray(scn.reference.pos0, float)[:2]
    c, s_ = math.cos(scn.reference.psi0), math.sin(scn.reference.psi0)
    return np.stack([-d[:, 0] * s_ + d[:, 1] * c, d[:, 0] * c + d[:, 1] * s_], axis=1)


def plans(scn) -> bool:
    """Does some aircraft of the fleet fly the plan (the safety layer with ``safety.layers``)?"""
    return bool(scn.safety.layers) and any(filters(m, scn.safety) for m in scn.methods)


def settles_at(tr: Transit, safety) -> float:
    """When the plan holds every mover of ``tr`` back on its place (``t_go + settle_after``;
    the change time when nothing moves): :func:`plan_rows` ``settled``."""
    return tr.t_go + safety.settle_after if tr.movers.any() else tr.t


def plan(scn) -> list[Transit]:
    """The plan of every change of the scenario in time order, the join-up first (when some
    agent starts away from its place). Changes ordered at one time are one change. When the
    fleet flies the plan (:func:`plans`) and ``safety.defer`` is on, a change comes into force
    only once the plan holds every mover of the previous one settled (:func:`settles_at`): its
    plan starts each agent from its place, which is where the plan holds it only then
    (``Transit.ordered`` keeps the scenario's time)."""
    fm = scn.formation
    places = fm.places()
    out = []
    cur = np.arange(fm.thetas.shape[0])
    start = start_points(scn)
    if np.any(np.hypot(*(places[cur] - start).T) > scn.safety.arrive_tol):
        out.append(plan_change(0.0, start, places[cur], scn.safety, idx=cur))
    merged: list[tuple[float, np.ndarray]] = []
    for t, nxt in fm.assignments():
        if merged and merged[-1][0] == t:
            merged[-1] = (t, nxt)
        else:
            merged.append((t, nxt))
    defer = scn.safety.defer and plans(scn)
    for t, nxt in merged:
        t_in = max(t, settles_at(out[-1], scn.safety)) if defer and out else t
        out.append(plan_change(t_in, places[cur], places[nxt], scn.safety, movers=cur != nxt, idx=nxt, ordered=t))
        cur = nxt
    return out


def place_index(scn, t, transits=None) -> np.ndarray:
    """The place each agent holds at times ``t (T,)`` by the plan, ``(T, N)``: the formation's
    (``FormationSpec.place_index_at``) with every change at the time it comes into force
    (``transits``: :func:`plan`, computed when not given)."""
    t = np.asarray(t, dtype=float)
    idx = np.broadcast_to(np.arange(scn.n_agents), t.shape + (scn.n_agents,)).copy()
    for x in plan(scn) if transits is None else transits:
        if x.idx is not None:
            idx = np.where((t >= x.t)[..., None], x.idx, idx)
    return idx


def places_in_force(scn, t, psi_r, transits=None) -> np.ndarray:
    """The places in force by the plan at times ``t (T,)`` in North-East offsets from the leader,
    ``(T, N, 2)`` (agent.navigation.formation_places with the plan's times, :func:`place_index`)."""
    return place_offsets(scn.formation, place_index(scn, t, transits), np.asarray(psi_r, dtype=float))


def change_times(scn) -> list[tuple[float, float]]:
    """``(ordered, in force)`` times of each change of places (:func:`plan`; changes ordered at
    one time are one)."""
    return [(x.ordered, x.t) for x in plan(scn) if x.ordered is not None]


def change_delays(scn) -> list[tuple[float, float]]:
    """``(ordered, in force)`` times of each change the plan defers (:func:`plan`)."""
    return [(a, b) for a, b in change_times(scn) if b > a]


def plan_rows(scn, t, psi_r) -> PlanRows:
    """The plan on the grid ``t (T,)`` with the reference heading ``psi_r (T,)``. An agent is
    ``settled`` (on its place at the formation's altitude) unless it is a mover of the change in
    force and less than ``settle_after`` has passed since that change's ``t_go``: the peers of
    an agent they cannot hear predict it there (agent/safe/barrier.py)."""
    fm = scn.formation
    n = fm.thetas.shape[0]
    t = np.asarray(t, dtype=float)
    tr = plan(scn)
    f = places_in_force(scn, t, psi_r, tr)
    if not tr:
        return PlanRows(f, f.copy(), np.zeros((t.size, n)), np.full(t.size, -1, np.int64), np.zeros(t.size),
                        np.zeros((t.size, n), np.int64), np.ones((t.size, n), bool))
    times = np.array([x.t for x in tr])
    change = np.searchsorted(times, t, side="right") - 1          # last change at or before t
    c = np.maximum(change, 0)
    on = (change >= 0)[:, None]
    olds = np.stack([x.old for x in tr])                           # (C, N, 2) positions before each change
    f_old = np.where(on[..., None], frame_offsets(olds[c], psi_r[:, None]), f)
    layer = np.where(on, np.stack([x.layer for x in tr])[c], 0.0)
    blockers = np.where(on, np.stack([x.blockers for x in tr])[c], 0)
    t_go = np.where(change >= 0, np.array([x.t_go for x in tr])[c], 0.0)
    moving = np.where(on, np.stack([x.movers for x in tr])[c], False)
    settled = ~moving | (t >= t_go + scn.safety.settle_after)[:, None]
    return PlanRows(f, f_old, layer, change.astype(np.int64), t_go, blockers.astype(np.int64), settled)


SETTLED, CLIMBING, TRANSIT = 0, 1, 2   #: plan phases (STATE.plan_phase)


@njit
def off_place(c, inp, p):
    """Was peer ``p`` (unheard now) last heard more than ``silent_radius`` off the place the plan
    holds it on? Its last report carried on with the formation's velocity (``plan_vel``: a peer
    flying its plan keeps station) against that place now. The barrier may have moved it off (a
    neighbour's gust, an encounter), and a peer not heard since cannot be taken to be back."""
    age = inp.t - p.stamp
    dn = p.pos[0] + p.plan_vel[0] * age - p.plan_pos[0]
    de = p.pos[1] + p.plan_vel[1] * age - p.plan_pos[1]
    return dn * dn + de * de > c.silent_radius * c.silent_radius


@njit(inline="always")
def descent_clear(c, inp, peers, i):
    """May agent ``i`` leave its layer for the formation's altitude now (module docstring)?
    Every blocker of its plan (``inp.blockers``) must be heard, no unheard peer may have been
    last heard off its place (:func:`off_place`), and every usable peer must be out
    of its descent column: not vertically between its altitude and the formation's (within
    ``v_sep``), or predicted (dead reckoned, constant velocity) beyond ``d_safe + arrive_tol``
    horizontally over the descent (``|layer| / climb_rate + climb_margin``)."""
    z, z0 = -inp.pos[2], -inp.ref_pos[2]
    lo, hi = min(z, z0) - c.v_sep, max(z, z0) + c.v_sep
    t_d = abs(inp.layer) / c.climb_rate + c.alt_tol / c.climb_rate + 1.0
    reach = c.d_safe + c.arrive_tol
    for m in range(peers.shape[0]):
        p = peers[m]
        j = peer_agent(i, m)
        if not is_usable(c, inp.t, p.stamp):
            if (inp.blockers >> j) & 1:
                return False                             # a blocker unheard: hold the layer
            if c.predict_silent and p.plan_on and p.stamp > -np.inf and off_place(c, inp, p):
                return False                             # last heard off its place: it may be in my column
            continue
        dpn, dpe, dvn, dve = relative_vec(inp, p)
        zp = -p.pos[2]
        if zp < lo or zp > hi:
            continue                                     # not in the column
        w2 = dvn * dvn + dve * dve
        tc = 0.0 if w2 <= 0.0 else min(max(-(dpn * dvn + dpe * dve) / w2, 0.0), t_d)
        mn, me = dpn + dvn * tc, dpe + dve * tc
        if mn * mn + me * me < reach * reach:
            return False
    return True


@njit(inline="always")
def plan_row(c, st, inp, peers):
    """The plan phase of one agent (module docstring), ``st`` updated in place: returns the
    place to fly to ``(f_N, f_E)`` and the altitude offset (m, up positive).

    A new change (``inp.change`` differs from ``st.plan_id``): a layered mover starts
    CLIMBING (it holds its old position at its layer), a level mover or a stayer is SETTLED on
    its new place. CLIMBING -> TRANSIT once ``t >= t_go`` and it is within ``alt_tol`` of its
    layer. TRANSIT -> SETTLED (descend) once within ``arrive_tol`` of its new place and
    :func:`descent_clear`."""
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
        if math.hypot(fdn, fde) <= c.arrive_tol and descent_clear(c, inp, peers, st.agent):
            st.plan_phase = SETTLED
        if st.plan_phase == TRANSIT:
            return inp.f[0], inp.f[1], inp.layer
    return inp.f[0], inp.f[1], 0.0
