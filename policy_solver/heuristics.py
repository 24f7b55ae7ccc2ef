"""Admissible heuristics for finite-horizon Dec-POMDPs: Q_MDP, Q_POMDP and Q_BG.

Definitions follow Oliehoek, Spaan & Vlassis, "Optimal and approximate Q-value functions for
Dec-POMDPs" (JAIR 2008, Section 4) and their use in GMAA*-ICE (Oliehoek et al., JAIR 2013,
Section 2.4). For a joint belief ``b`` at stage ``t`` and joint action ``a``:

* Q_MDP:   ``Q_t(s, a) = R(s, a) + gamma sum_s' T(s'|s,a) max_a' Q_{t+1}(s', a')``, used as
  ``b . Q_t(., a)`` (the state becomes known after one step);
* Q_POMDP: ``Q_t(b, a) = R(b, a) + gamma sum_o P(o|b,a) max_a' Q_{t+1}(b^{ao}, a')`` (joint
  observations are shared at once);
* Q_BG:    ``Q_t(b, a) = R(b, a) + gamma max_beta sum_o P(o|b,a) Q_{t+1}(b^{ao}, beta(o))`` with
  ``beta_i: o_i -> a_i`` (one-step delayed communication; a collaborative BG per (b, a)).

Each upper-bounds the optimal Dec-POMDP Q-value and ``Q_MDP >= Q_POMDP >= Q_BG`` (JAIR 2008,
Theorem 4.1). Q_POMDP and Q_BG are functions of the joint belief, so they are tabulated over the
*distinct* beliefs reachable from ``b0`` (deduplicated per stage), not over joint histories.

**Last decision stage.** With an action-dependent reward the last stage ``L = h-1`` pays
``R(b, a)``. With a state-only reward (``R.shape[0] == 1``) the actions of stage ``h-1`` change
nothing, so ``L = h-2`` and its exact payoff is ``R(b) + gamma R . (b T_a)``. At ``L`` all three
heuristics are exact, and its beliefs never need tabulating: ``P(o|b,a) Q_L(b^{ao}, a')`` is the
linear form ``sum_s' P(s', o | b, a) Qlast[s', a']``.

**Exact reductions** (the values are unchanged; tests compare them with the plain recursion):

* *lumped observations* (Q_POMDP): joint observations whose columns ``O[a, :, o]`` are equal for
  every joint action lead to the same successor belief, so they are one observation with the
  summed probability (the paper's count-based Table 2: 120 classes instead of 8^3 = 512 joint
  observations at N = 3, 792 instead of 32768 at N = 5);
* *Pareto columns* (Q_POMDP, last linear stage): ``max_a' y . Qlast[:, a']`` with ``y >= 0`` needs
  only the columns of ``Qlast`` that no other column dominates (N = 3: 121 of 729);
* *pruned actions* (``prune=True``, used for bounds): ``Q_t(b, a)`` is evaluated exactly in the
  order of its Q_MDP bound ``b . Qm_t[:, a]`` until that bound is no better than the best exact
  value; the other entries keep the Q_MDP value, which is >= the exact one, so every entry stays
  an upper bound and the maximum of each row is exact.

Tables are refused before they exceed the memory budget (:class:`~policy_solver.budget.OverBudget`)
and the construction stops at the budget's deadline (:class:`~policy_solver.budget.OutOfTime`).
"""
from __future__ import annotations

import time

import numpy as np
from scipy.spatial import cKDTree

from .bayesian_game import BGTooLarge, solve_best_batch
from .budget import Budget, OutOfTime
from .model import DecPOMDP

KINDS = ("qmdp", "qpomdp", "qbg")
#: Refuse to tabulate more reachable beliefs than this in one stage.
MAX_BELIEFS = 2_000_000
_CHUNK = 4_000_000
#: Two beliefs closer than this (max norm after rounding) are one table entry.
ROUND = 11
#: A looked-up belief must be this close (Euclidean) to a tabulated one, else Q_MDP is used.
MATCH_TOL = 1e-7
#: Joint types lighter than this use the stage's largest Q value (sound, no lookup).
MIN_MASS = 1e-13


def as_dense(model) -> DecPOMDP:
    return model if isinstance(model, DecPOMDP) else model.dense()


def last_decision_stage(model: DecPOMDP, horizon: int) -> int:
    """``h-2`` for a state-only reward (the last actions change nothing), else ``h-1``."""
    return horizon - 2 if (horizon >= 2 and not model.reward_depends_on_action) else horizon - 1


def last_stage_payoff(model: DecPOMDP, horizon: int) -> np.ndarray:
    """``Qlast[s, a]``: exact payoff of joint action ``a`` in state ``s`` at the last decision stage."""
    if last_decision_stage(model, horizon) == horizon - 1:
        return np.ascontiguousarray(model.R_full.T)
    R0 = model.R[0]
    return R0[:, None] + model.discount * (model.T @ R0).T


def lumped_observations(model: DecPOMDP):
    """``(O_l, classes)``: joint observations with equal columns ``O[a, :, o]`` for every ``a`` merged
    (columns summed); ``classes[o]`` is the class of joint observation ``o``. Exact for Q_POMDP."""
    O = model.O
    cols = np.ascontiguousarray(np.round(O.transpose(2, 0, 1).reshape(O.shape[2], -1), 15) + 0.0)
    v = cols.view(np.dtype((np.void, cols.dtype.itemsize * cols.shape[1]))).ravel()
    _, first, inv = np.unique(v, return_index=True, return_inverse=True)
    inv = inv.ravel()
    Ol = np.zeros(O.shape[:2] + (len(first),))
    np.add.at(Ol.transpose(2, 0, 1), inv, O.transpose(2, 0, 1))
    return Ol, inv


def pareto_columns(Q: np.ndarray, budget: Budget | None = None) -> np.ndarray:
    """Indices of the columns of ``Q (S, A)`` that no other column weakly dominates (duplicates: the
    first): enough for ``max_a y . Q[:, a]`` with ``y >= 0``."""
    C = np.ascontiguousarray(Q.T)
    _, first = np.unique(C.view(np.dtype((np.void, C.itemsize * C.shape[1]))).ravel(), return_index=True)
    order = first[np.argsort(-C[first].sum(axis=1), kind="stable")]   # a dominating column comes first
    front = np.zeros(0, dtype=np.int64)
    for lo in range(0, len(order), 512):
        if budget is not None:
            budget.check_time("pareto columns of the last stage")
        blk = order[lo:lo + 512]
        X = C[blk]
        inner = np.tril(np.all(X[None, :, :] >= X[:, None, :], axis=2), -1).any(axis=1)
        if len(front):
            inner |= np.all(C[front][None] >= X[:, None], axis=2).any(axis=1)
        front = np.concatenate([front, blk[~inner]])
    return np.sort(front)


def _unique_rows(b: np.ndarray):
    r = np.ascontiguousarray(np.round(b, ROUND) + 0.0)
    v = r.view(np.dtype((np.void, r.dtype.itemsize * r.shape[1]))).ravel()
    _, first, inv = np.unique(v, return_index=True, return_inverse=True)
    return b[first], inv.ravel()


class Heuristic:
    """A tabulated heuristic ``Q_t(b, a)`` for stages ``0..L`` of a horizon-``h`` problem.

    ``prune`` (module docstring) evaluates only the actions that can be a row's maximum: Q_POMDP at
    every stage, Q_BG at the root (its BGs read every entry of the next stage); ``reduce=False``
    turns off the lumped observations and Pareto columns (for tests). ``budget`` bounds
    memory and time (:class:`~policy_solver.budget.OverBudget`, :class:`~policy_solver.budget.OutOfTime`).
    """

    def __init__(self, model, horizon: int, kind: str = "qbg", max_beliefs: int = MAX_BELIEFS,
                 budget: Budget | None = None, prune: bool = False, reduce: bool = True):
        if kind not in KINDS:
            raise ValueError(f"unknown heuristic {kind!r}; choose one of {', '.join(KINDS)}")
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        self.budget = Budget.of(budget)
        self.model = m = as_dense(model)
        self.kind, self.horizon, self.prune = kind, horizon, bool(prune)
        self.L = last_decision_stage(m, horizon)
        A, S = m.n_joint_actions, m.n_states
        self.budget.need_floats(A * S * (self.L + 3), f"{kind}: Q_MDP tables ({A} joint actions)")
        self.Qlast = last_stage_payoff(m, horizon)
        self.max_beliefs = max_beliefs
        self.misses = 0
        # Q_MDP is always built: it is the heuristic itself for kind 'qmdp' and the sound fallback.
        self.Qm = [None] * (self.L + 1)
        self.Qm[self.L] = self.Qlast
        for t in range(self.L - 1, -1, -1):
            V = self.Qm[t + 1].max(axis=1)
            self.Qm[t] = m.R_full.T + m.discount * (m.T @ V).T
        self.beliefs: list[np.ndarray] = []
        self.Q: list[np.ndarray] = []
        self.trees: list[cKDTree] = []
        self.stats = {"observations": m.n_joint_obs, "pareto_actions": A, "pairs": 0}
        if kind != "qmdp" and self.L > 0:
            if kind == "qpomdp" and reduce:              # reduce=False: the plain recursion (tests)
                self.O, _ = lumped_observations(m)
                self.cols = pareto_columns(self.Qlast, self.budget)
            else:
                self.O, self.cols = m.O, np.arange(A)
            self.stats.update(observations=self.O.shape[2], pareto_actions=len(self.cols))
            self._tabulate()

    # ------------------------------------------------------------------ tables
    def _X(self, B: np.ndarray, a: np.ndarray) -> np.ndarray:
        """``X[p, s'] = sum_s B[p, s] T[a_p, s, s']``."""
        return np.einsum("ps,pst->pt", B, self.model.T[a])

    def _Y(self, B: np.ndarray, a: np.ndarray) -> np.ndarray:
        """``Y[p, s', o] = P(s', o | b_p, a_p)`` over the (possibly lumped) observations."""
        X = self._X(B, a)
        return X[:, :, None] * (self.O[a] if self.O.shape[0] > 1 else self.O[0][None])

    def _tabulate(self) -> None:
        m, A, S = self.model, self.model.n_joint_actions, self.model.n_states
        Z = self.O.shape[2]
        Bs, succ, prob = [m.b0[None].copy()], [], []
        for t in range(self.L - 1):                       # beliefs of stages 1..L-1
            B = Bs[t]
            n = len(B)
            self.budget.need_floats(2 * n * A * Z, f"{self.kind}: stage-{t + 1} successors of {n} beliefs "
                                                   f"x {A} joint actions x {Z} observations")
            p = np.empty((n, A, Z))
            idx = np.full((n, A, Z), -1, dtype=np.int64)      # first: position in the chunks' uniques
            flat = idx.reshape(-1)
            parts, total, checked = [], 0, 0
            c = max(1, _CHUNK // (A * Z * S))
            t0 = time.perf_counter()
            for i0 in range(0, n, c):
                self.budget.check_time(f"{self.kind}: stage-{t + 1} beliefs")
                if i0 == c:
                    self._project(time.perf_counter() - t0, n / c, f"stage-{t + 1} beliefs")
                bi = np.repeat(np.arange(i0, min(n, i0 + c)), A)
                ai = np.tile(np.arange(A), len(bi) // A)
                Y = self._Y(B[bi], ai)                              # (c*A, S', Z)
                pc = Y.sum(axis=1)
                p[i0:i0 + c] = pc.reshape(-1, A, Z)
                pos = np.flatnonzero(pc.reshape(-1) > 0)
                nb = np.moveaxis(Y, 1, 2).reshape(-1, S)[pos] / pc.reshape(-1)[pos, None]
                u, inv = _unique_rows(nb)
                flat[i0 * A * Z + pos] = total + inv
                parts.append(u)
                total += len(u)
                if total > 50 * self.max_beliefs:
                    raise MemoryError(f"{self.kind}: stage {t + 1} has over {total:.3g} successor beliefs "
                                      f"(limit {50 * self.max_beliefs:.3g})")
                if total * A * 24 > self.budget.memory and total > 2 * checked:   # would its table fit?
                    checked = total
                    count = len(_unique_rows(np.concatenate(parts))[0])
                    self.budget.need_floats(3 * count * A, f"{self.kind}: stage-{t + 1} table of over {count} "
                                                           f"beliefs x {A} joint actions")
            uniq, inv2 = _unique_rows(np.concatenate(parts))
            del parts
            if len(uniq) > self.max_beliefs:
                raise MemoryError(f"{self.kind}: stage {t + 1} has {len(uniq)} distinct beliefs "
                                  f"(limit {self.max_beliefs})")
            ok = flat >= 0
            flat[ok] = inv2[flat[ok]]
            Bs.append(uniq)
            succ.append(idx)
            prob.append(p)
        Q = [None] * self.L
        for t in range(self.L - 1, -1, -1):
            Q[t] = self._backup(t, Bs[t], Q[t + 1] if t + 1 < self.L else None,
                                succ[t] if t < len(succ) else None, prob[t] if t < len(prob) else None)
        self.beliefs, self.Q = Bs, Q
        self.trees = [cKDTree(B) for B in Bs]
        self.Qmax = [float(q.max()) for q in Q]

    def _future(self, B, bi, ai, Qnext, succ, prob) -> np.ndarray:
        """``sum_o P(o|b,a) [max_a' | BG] Q_{t+1}(b^{ao}, a')`` for the pairs ``(B[bi], ai)``."""
        m = self.model
        Z = self.O.shape[2]
        if Qnext is None:                             # next stage is L: exact linear payoff
            Y = self._Y(B[bi], ai)                                          # (P, S', Z)
            Ql = self.Qlast[:, self.cols]
            U = np.swapaxes(Y, 1, 2) @ Ql                                   # (P, Z, A'), BLAS
        else:
            s, p = succ[bi, ai], prob[bi, ai]                               # (P, Z)
            U = p[..., None] * Qnext[np.maximum(s, 0)]
            U[s < 0] = 0.0
        if self.kind == "qpomdp":
            return U.max(axis=2).sum(axis=1)
        try:
            return solve_best_batch(U.reshape(-1, Z, U.shape[2]), m.n_obs, m.n_actions)
        except BGTooLarge as e:
            raise ValueError(f"qbg: the per-belief Bayesian game is too large ({e}); "
                             f"use heuristic='qpomdp'") from None

    def _pairs(self, t, B, bi, ai, Qnext, succ, prob) -> np.ndarray:
        """Exact ``Q_t(b, a)`` for the pairs, in chunks that fit ``_CHUNK`` floats."""
        m = self.model
        width = self.O.shape[2] * max(len(self.cols), m.n_states)
        c = max(1, _CHUNK // width)
        out = np.empty(len(bi))
        t0 = time.perf_counter()
        for p0 in range(0, len(bi), c):
            self.budget.check_time(f"{self.kind}: stage-{t} values")
            sl = slice(p0, p0 + c)
            out[sl] = (np.einsum("ps,ps->p", B[bi[sl]], m.R_full[ai[sl]])
                       + m.discount * self._future(B, bi[sl], ai[sl], Qnext, succ, prob))
            if p0 == 0:
                self._project(time.perf_counter() - t0, len(bi) / c, f"stage-{t} values of {len(bi)} "
                                                                    f"belief-action pairs")
        self.stats["pairs"] += len(bi)
        return out

    def _project(self, first_seconds: float, chunks: float, what: str) -> None:
        """Fail fast: raise OutOfTime when the first chunk's time projects past the deadline."""
        need, left = first_seconds * chunks, self.budget.seconds_left()
        if chunks > 1 and need > left:
            raise OutOfTime(f"{self.kind}: the {what} would take about {need:.3g} s (time left {max(left, 0):.3g} s)")

    def _backup(self, t, B, Qnext, succ, prob) -> np.ndarray:
        """One stage of the Q_POMDP / Q_BG recursion (module docstring) for beliefs ``B``."""
        A = self.model.n_joint_actions
        n = len(B)
        self.budget.need_floats(3 * n * A, f"{self.kind}: stage-{t} table of {n} beliefs x {A} joint actions")
        if not (self.prune and (self.kind == "qpomdp" or t == 0)):
            bi, ai = np.repeat(np.arange(n), A), np.tile(np.arange(A), n)
            return self._pairs(t, B, bi, ai, Qnext, succ, prob).reshape(n, A)
        out = B @ self.Qm[t]                          # Q_MDP: an upper bound of every entry
        order = np.argsort(-out, axis=1, kind="stable")
        best = np.full(n, -np.inf)
        rows = np.arange(n)
        step = 8
        for r0 in range(0, A, step):
            cand = order[:, r0:r0 + step]
            with np.errstate(invalid="ignore"):
                thr = np.where(np.isfinite(best), best + 1e-12 * (1 + np.abs(best)), -np.inf)
            live = out[rows, cand[:, 0]] > thr
            if not live.any():
                break
            lb = np.repeat(rows[live], cand.shape[1])
            la = cand[live].reshape(-1)
            vals = self._pairs(t, B, lb, la, Qnext, succ, prob)
            out[lb, la] = vals
            np.maximum.at(best, lb, vals)
            step = min(2 * step, 256)
        return out

    # ----------------------------------------------------------------- lookup
    def weighted(self, t: int, P: np.ndarray) -> np.ndarray:
        """``P(theta) Q_t(b^theta, a)`` for unnormalised joint type-state rows ``P (m, S)``."""
        if t == self.L:
            return P @ self.Qlast
        if self.kind == "qmdp":
            return P @ self.Qm[t]
        mass = P.sum(axis=1)
        W = mass[:, None] * np.full(self.model.n_joint_actions, self.Qmax[t])[None]
        big = np.nonzero(mass > MIN_MASS)[0]
        if len(big):
            b = P[big] / mass[big, None]
            d, j = self.trees[t].query(b)
            ok = d < MATCH_TOL
            W[big[ok]] = mass[big[ok], None] * self.Q[t][j[ok]]
            if not ok.all():                              # not tabulated: fall back to Q_MDP
                self.misses += int((~ok).sum())
                W[big[~ok]] = P[big[~ok]] @ self.Qm[t]
        return W

    def root_values(self) -> np.ndarray:
        """``Q_0(b0, a)`` for every joint action."""
        return self.weighted(0, self.model.b0[None])[0]

    def n_beliefs(self) -> list[int]:
        return [len(B) for B in self.beliefs]


def upper_bound(model, horizon: int, kind: str = "qbg", budget: Budget | None = None) -> float:
    """``max_a Q_0(b0, a)``: a sound upper bound on the optimal value of the horizon-h problem
    (computed with ``prune=True``: the same value, fewer entries evaluated)."""
    return float(Heuristic(model, horizon, kind, budget=budget, prune=True).root_values().max())
