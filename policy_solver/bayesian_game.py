"""Collaborative Bayesian games (CBGs): exact best solution, and solutions in decreasing value.

A CBG (Oliehoek et al., JAIR 2013, Section 2.3) has per-agent types ``theta_i`` (``n_i`` of
them), actions ``a_i`` and a weighted payoff ``W[theta, a] = P(theta) u(theta, a)`` over joint
types and joint actions; a joint BG policy ``beta = (beta_1..beta_N)``, ``beta_i: theta_i -> a_i``,
has value ``V(beta) = sum_theta W[theta, beta(theta)]``.

Solution method used here (exact): enumerate the policies of all agents but one ("outer"
agents) and give the remaining agent its best response, which decomposes over its types:
``V*(beta_outer) = sum_{theta_N} max_{a_N} C[beta_outer, theta_N, a_N]`` with
``C = sum_{theta_outer} W[theta_outer, theta_N, beta_outer(theta_outer), a_N]`` (vectorised
over all outer policies; the agent with the largest policy space is the best responder).

For GMAA*-ICE's incremental expansion (JAIR 2013, Section 4: the BG solver must deliver the
children of a node best first) :class:`OrderedBG` yields *every* joint BG policy in
nonincreasing value: a heap over outer policies, each carrying a lazy k-best enumeration of the
best responder's separable choice (per-type action lists sorted by value; state = rank vector,
successors raise one rank at or after the last raised position, so every vector appears once and
no successor is better than its parent). Solutions at or below a threshold (the incumbent's
value) are dropped for good: the threshold only rises during the A* search.
"""
from __future__ import annotations

import heapq
import time

import numpy as np

from .model import mixed_radix_decode

#: Refuse to enumerate more outer policies than this (clear error instead of a hang).
MAX_OUTER = 3_000_000
#: Above this many outer policies :func:`solve_best` switches to branch and bound.
EXHAUSTIVE_OUTER = 200_000
#: Floats per vectorised chunk.
CHUNK_FLOATS = 6_000_000


class BGTooLarge(ValueError):
    """The Bayesian game's outer policy space exceeds :data:`MAX_OUTER`."""


def _log_policies(n_types, n_actions, k) -> float:
    return n_types[k] * np.log(max(n_actions[k], 1))


def n_outer_policies(n_types, n_actions, br: int) -> int:
    out = 1
    for k in range(len(n_types)):
        if k != br:
            out *= n_actions[k] ** n_types[k]
    return out


def best_responder(n_types, n_actions) -> int:
    """The agent whose policy space is largest: it is the one not enumerated."""
    return int(np.argmax([_log_policies(n_types, n_actions, k) for k in range(len(n_types))]))


class _Outer:
    """Outer policies of a BG with the best responder moved last (joint axes permuted)."""

    def __init__(self, n_types, n_actions, br: int, max_outer: int):
        N = len(n_types)
        self.N, self.br = N, br
        self.others = [k for k in range(N) if k != br]
        self.n_types, self.n_actions = tuple(n_types), tuple(n_actions)
        self.n_outer = n_outer_policies(n_types, n_actions, br)
        if self.n_outer > max_outer:
            raise BGTooLarge(f"Bayesian game with {list(n_types)} types and {list(n_actions)} actions has "
                             f"{self.n_outer:.3g} outer policies (limit {max_outer:.3g})")
        self.counts = tuple(n_actions[k] ** n_types[k] for k in self.others)
        self.zo = int(np.prod([n_types[k] for k in self.others]))      # joint outer types
        self.ao = int(np.prod([n_actions[k] for k in self.others]))    # joint outer actions

    def permute(self, W: np.ndarray) -> np.ndarray:
        """W (..., J, A) flat joint types/actions -> (..., Zo, n_br, Ao, A_br)."""
        lead = W.shape[:-2]
        N = self.N
        Wf = W.reshape(lead + self.n_types + self.n_actions)
        nl = len(lead)
        order = list(range(nl)) + [nl + k for k in self.others] + [nl + self.br] \
            + [nl + N + k for k in self.others] + [nl + N + self.br]
        Wf = Wf.transpose(order)
        return Wf.reshape(lead + (self.zo, self.n_types[self.br], self.ao, self.n_actions[self.br]))

    def policies(self, lo: int, hi: int) -> list[np.ndarray]:
        """Per outer agent, its individual policy (rows over its types) for outer indices lo..hi."""
        parts = mixed_radix_decode(np.arange(lo, hi), self.counts)        # (B, N-1)
        return [mixed_radix_decode(parts[:, j], (self.n_actions[k],) * self.n_types[k])
                for j, k in enumerate(self.others)]

    def joint_outer_action(self, pols: list[np.ndarray]) -> np.ndarray:
        """(B, Zo): joint outer action at every joint outer type."""
        B = pols[0].shape[0] if pols else 1
        ja = np.zeros((B,) + (1,) * len(self.others), dtype=np.int64)
        for j, k in enumerate(self.others):
            view = [B] + [1] * len(self.others)
            view[j + 1] = self.n_types[k]
            ja = ja * self.n_actions[k] + pols[j].reshape(view)
        return ja.reshape(B, -1) if self.others else np.zeros((1, 1), dtype=np.int64)

    def contributions(self, Wp: np.ndarray, lo: int, hi: int) -> np.ndarray:
        """C[..., o, theta_br, a_br] for outer policies lo..hi (Wp from :meth:`permute`)."""
        idx = self.joint_outer_action(self.policies(lo, hi))              # (B, Zo)
        C = 0.0
        for z in range(self.zo):
            C = C + np.take(Wp[..., z, :, :, :], idx[:, z], axis=-2)      # (..., n_br, B, A_br)
        return np.swapaxes(C, -2, -3)

    def chunk(self, lead: int = 1) -> int:
        per = max(1, self.n_types[self.br] * self.n_actions[self.br] * (self.zo + 1) * lead)
        return max(1, CHUNK_FLOATS // per)

    def rule(self, o: int, br_actions: np.ndarray) -> list[np.ndarray]:
        """Per-agent decision rule (action per type) for outer index ``o`` and br actions."""
        pols = self.policies(o, o + 1)
        out: list[np.ndarray] = [None] * self.N
        for j, k in enumerate(self.others):
            out[k] = pols[j][0].astype(np.int64)
        out[self.br] = np.asarray(br_actions, dtype=np.int64)
        return out


def solve_best(W: np.ndarray, n_types, n_actions, max_outer: int = MAX_OUTER,
               threshold: float = -np.inf, deadline: float | None = None):
    """Optimal solution of one CBG: ``(value, rule, complete)``.

    ``rule[i]`` is the action per type of agent ``i``. Small games are enumerated (vectorised);
    above :data:`EXHAUSTIVE_OUTER` outer policies :func:`solve_best_bnb` is used, which may return
    ``(-inf, None, True)`` when no solution beats ``threshold`` and ``complete=False`` when the
    ``deadline`` (a ``time.perf_counter()`` value) stopped it with the best found so far.
    """
    n_types, n_actions = tuple(n_types), tuple(n_actions)
    br = best_responder(n_types, n_actions)
    if n_outer_policies(n_types, n_actions, br) > min(max_outer, EXHAUSTIVE_OUTER):
        return solve_best_bnb(W, n_types, n_actions, threshold, deadline)
    out = _Outer(n_types, n_actions, br, max_outer)
    Wp = out.permute(W)
    step = out.chunk()
    best, arg = -np.inf, None
    for lo in range(0, out.n_outer, step):
        hi = min(out.n_outer, lo + step)
        C = out.contributions(Wp, lo, hi)                                 # (B, n_br, A_br)
        vals = C.max(axis=2).sum(axis=1)
        j = int(np.argmax(vals))
        if vals[j] > best:
            best, arg = float(vals[j]), (lo + j, C[j].argmax(axis=1))
    return best, out.rule(*arg), True


def solve_best_bnb(W: np.ndarray, n_types, n_actions, threshold: float = -np.inf,
                   deadline: float | None = None):
    """Depth-first branch and bound for one CBG (in the spirit of BaGaBaB, Oliehoek et al.,
    AAMAS 2010; JAIR 2013 Section 4.3), returning ``(value, rule, complete)``.

    The outer agents' types are assigned one agent at a time, largest payoff spread first; a
    finished agent is summed out of ``W`` (its actions are fixed). The bound of a partial
    assignment replaces every unassigned action by its maximum and gives the best responder its
    best response: ``sum_{theta_N} max_{a_N} sum_{theta_-N} max_{unassigned} W``, which is >= the
    value of every completion. Children are visited best bound first; bounds <= the incumbent
    (initially ``threshold``) are pruned.
    """
    n_types, n_actions = tuple(n_types), tuple(n_actions)
    N = len(n_types)
    br = best_responder(n_types, n_actions)
    order = [k for k in range(N) if k != br] + [br]
    Wf = W.reshape(n_types + n_actions).transpose(order + [N + k for k in order])
    nt = [n_types[k] for k in order]
    na = [n_actions[k] for k in order]
    best = [float(threshold), None]
    rules = [np.zeros(nt[j], dtype=np.int64) for j in range(N - 1)]
    state = {"complete": True, "nodes": 0}

    def agent(j: int, Wj: np.ndarray) -> None:
        if j == N - 1:
            Wj = Wj.reshape(nt[j], na[j])
            v = float(Wj.max(axis=1).sum())
            if v > best[0]:
                best[0], best[1] = v, [r.copy() for r in rules] + [Wj.argmax(axis=1)]
            return
        nj, aj, nN, aN = nt[j], na[j], nt[-1], na[-1]
        R = int(np.prod(nt[j + 1:-1]))
        Am = int(np.prod(na[j + 1:-1]))
        Wr = Wj.reshape(nj, R * nN, aj, Am * aN)
        Wm = Wr.reshape(nj, R, nN, aj, Am, aN).max(axis=4).transpose(0, 3, 1, 2, 4)   # (nj, aj, R, nN, aN)
        relax = Wm.max(axis=1)
        tord = np.argsort(-(Wm.max(axis=(1, 2, 3, 4)) - Wm.min(axis=(1, 2, 3, 4))), kind="stable")
        suf = np.zeros((nj + 1, R, nN, aN))
        for i in range(nj - 1, -1, -1):
            suf[i] = suf[i + 1] + relax[tord[i]]

        def rec(i: int, S: np.ndarray) -> None:
            if not state["complete"]:
                return
            state["nodes"] += 1
            if deadline is not None and state["nodes"] % 256 == 0 and time.perf_counter() > deadline:
                state["complete"] = False
                return
            if i == nj:
                Wn = Wr[np.arange(nj), :, rules[j], :].sum(axis=0)
                agent(j + 1, Wn)
                return
            th = tord[i]
            cand = S[None] + Wm[th] + suf[i + 1][None]                 # (aj, R, nN, aN)
            bounds = cand.sum(axis=1).max(axis=-1).sum(axis=-1)
            for a in np.argsort(-bounds, kind="stable"):
                if bounds[a] <= best[0] or not state["complete"]:
                    break
                rules[j][th] = a
                rec(i + 1, S + Wm[th, a])

        rec(0, np.zeros((R, nN, aN)))

    agent(0, Wf)
    if best[1] is None:
        return -np.inf, None, state["complete"]
    rule: list = [None] * N
    for j, k in enumerate(order):
        rule[k] = np.asarray(best[1][j], dtype=np.int64)
    return best[0], rule, state["complete"]


def solve_best_batch(W: np.ndarray, n_types, n_actions, max_outer: int = MAX_OUTER) -> np.ndarray:
    """Optimal values of a batch of CBGs sharing types/actions: W (m, J, A) -> (m,)."""
    n_types, n_actions = tuple(n_types), tuple(n_actions)
    out = _Outer(n_types, n_actions, best_responder(n_types, n_actions), max_outer)
    m = W.shape[0]
    best = np.full(m, -np.inf)
    rows = max(1, min(m, out.chunk() // max(1, min(out.n_outer, out.chunk()))))
    for r0 in range(0, m, rows):
        Wp = out.permute(W[r0:r0 + rows])                                 # (r, Zo, n_br, Ao, A_br)
        step = max(1, out.chunk(Wp.shape[0]))
        for lo in range(0, out.n_outer, step):
            hi = min(out.n_outer, lo + step)
            C = out.contributions(Wp, lo, hi)                             # (r, B, n_br, A_br)
            best[r0:r0 + rows] = np.maximum(best[r0:r0 + rows], C.max(axis=3).sum(axis=2).max(axis=1))
    return best


class OrderedBG:
    """All joint policies of one CBG in nonincreasing value, lazily (see the module docstring)."""

    def __init__(self, W: np.ndarray, n_types, n_actions, threshold: float = -np.inf,
                 max_outer: int = MAX_OUTER):
        n_types, n_actions = tuple(n_types), tuple(n_actions)
        self.out = _Outer(n_types, n_actions, best_responder(n_types, n_actions), max_outer)
        Wp = self.out.permute(W)
        step = self.out.chunk()
        keep_C, keep_o, keep_v = [], [], []
        for lo in range(0, self.out.n_outer, step):
            hi = min(self.out.n_outer, lo + step)
            C = self.out.contributions(Wp, lo, hi)
            C = -np.sort(-C, axis=2)                                      # per type, best first
            v = C[:, :, 0].sum(axis=1)
            ok = v > threshold
            keep_C.append(C[ok]), keep_o.append(np.arange(lo, hi)[ok]), keep_v.append(v[ok])
        self.sC = np.concatenate(keep_C) if keep_C else np.zeros((0, 1, 1))
        self.o = np.concatenate(keep_o) if keep_o else np.zeros(0, dtype=np.int64)
        best = np.concatenate(keep_v) if keep_v else np.zeros(0)
        self.order = np.argsort(-best, kind="stable")
        self.best = best[self.order]
        self.ptr = 0
        self.heap: list = []
        self.Wp = Wp
        self.n_br = self.out.n_types[self.out.br]
        self.popped = 0

    def _activate(self) -> None:
        if self.ptr < len(self.best) and (not self.heap or self.best[self.ptr] > -self.heap[0][0]):
            j = int(self.order[self.ptr])
            heapq.heappush(self.heap, (-float(self.best[self.ptr]), j, (0,) * self.n_br, 0))
            self.ptr += 1

    def peek(self, threshold: float = -np.inf) -> float | None:
        """Value of the next solution, or None when none exceeds ``threshold``."""
        self._activate()
        if not self.heap or -self.heap[0][0] <= threshold:
            return None
        return -self.heap[0][0]

    def pop(self, threshold: float = -np.inf):
        """Next best ``(value, rule)``, or None when none exceeds ``threshold``."""
        if self.peek(threshold) is None:
            return None
        negv, j, ranks, p = heapq.heappop(self.heap)
        v = -negv
        row = self.sC[j]
        A = row.shape[1]
        for i in range(p, self.n_br):
            r = ranks[i]
            if r + 1 < A:
                nv = v - row[i, r] + row[i, r + 1]
                if nv > threshold:
                    nr = ranks[:i] + (r + 1,) + ranks[i + 1:]
                    heapq.heappush(self.heap, (-nv, j, nr, i))
        self.popped += 1
        o = int(self.o[j])
        # recover the best responder's actions: rank r of type i in the sorted list of C[o, i]
        C = self.out.contributions(self.Wp, o, o + 1)[0]                  # (n_br, A_br)
        order = np.argsort(-C, axis=1, kind="stable")
        br_actions = order[np.arange(self.n_br), np.asarray(ranks)]
        return v, self.out.rule(o, br_actions)
