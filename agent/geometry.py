"""Relative motion of a pair and the freshness of a peer's report: one owner for both
(docs/interfaces.md "Records").

Every block that looks at a peer -- Algorithm 1's neighbourhood N_i, the barrier filter, the
encounter latch, the advisories, the plan -- reads the peer's report (a
:data:`agent.records.PEER` row: position, velocity, the advisory it holds against us, and the ``stamp`` of the time
it refers to) through these functions, so "how old is it", "is it in N_i", "may the filter use
it" and "where is it now" are each written once.

Freshness, by age ``t - stamp`` (s):

- :func:`in_neighbourhood`: within ``stale_after`` (the scenario's ``network.stale_after``; a
  1e-9 s tolerance so that a report exactly that old still counts): the peer is in N_i
  (``PEER.valid``, Sec. 2).
- :func:`is_fresh`: within ``fresh_age``: the peer shares the responsibility for the pair (it
  runs the same filter on data as fresh as ours) and its advisory is read.
- :func:`is_usable`: within ``max_age``: the filter still uses the report (dead reckoned).
"""
from __future__ import annotations

import math

from .jit import njit

STALE_TOL = 1e-9   #: s: a report exactly ``stale_after`` old is still in N_i


@njit
def peer_agent(i, m):
    """Fleet index of peer slot ``m`` of agent ``i`` (slots are the other agents in index order)."""
    return m if m < i else m + 1


@njit
def report_age(t, stamp):
    """Age (s) at time ``t`` of a report that refers to time ``stamp`` (inf when never heard)."""
    return t - stamp


@njit
def in_neighbourhood(t, stamp, stale_after):
    """The report is recent enough for the peer to be in N_i (module docstring)."""
    return t - stamp <= stale_after + STALE_TOL


@njit
def is_fresh(c, t, stamp):
    """The report is younger than ``c.fresh_age``: the peer shares responsibility."""
    return t - stamp <= c.fresh_age


@njit
def is_usable(c, t, stamp):
    """The report is younger than ``c.max_age``: the filter uses it, dead reckoned."""
    return t - stamp <= c.max_age


@njit
def course(vn, ve, psi):
    """Unit course ``(t_N, t_E)`` and speed from a velocity (the heading ``psi`` when nearly still)."""
    v = math.hypot(vn, ve)
    if v > 1.0:
        return vn / v, ve / v, v
    return math.cos(psi), math.sin(psi), v


@njit
def relative_vec(inp, peer):
    """Horizontal ``(dp_N, dp_E, dv_N, dv_E)`` of agent i (``inp``, an INPUT row) against a
    peer's report dead-reckoned to ``inp.t``: ``dp = p_i - p_j``, ``dv = v_i - v_j``."""
    age = max(inp.t - peer.stamp, 0.0)
    dpn = inp.pos[0] - peer.pos[0] - peer.vel[0] * age
    dpe = inp.pos[1] - peer.pos[1] - peer.vel[1] * age
    return dpn, dpe, inp.vel[0] - peer.vel[0], inp.vel[1] - peer.vel[1]


@njit
def relative(inp, peer):
    """:func:`relative_vec` and the horizontal distance ``d``."""
    dpn, dpe, dvn, dve = relative_vec(inp, peer)
    return dpn, dpe, dvn, dve, math.hypot(dpn, dpe)
