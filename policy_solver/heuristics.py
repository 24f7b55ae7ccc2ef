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
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .bayesian_game import BGTooLarge, solve_best_batch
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


def _successors(model: DecPOMDP, B: np.ndarray, a0: int, a1: int) -> np.ndarray:
    """``Y[i, a, s', o] = P(s', o | b_i, a)`` for joint actions ``a0..a1``."""
    X = np.einsum("is,ast->iat", B, model.T[a0:a1])
    O = model.O[0][None, None] if not model.obs_depends_on_action else model.O[a0:a1][None]
    return X[..., None] * O


def _unique_rows(b: np.ndarray):
    r = np.ascontiguousarray(np.round(b, ROUND) + 0.0)
    v = r.view(np.dtype((np.void, r.dtype.itemsize * r.shape[1]))).ravel()
    _, first, inv = np.unique(v, return_index=True, return_inverse=True)
    return b[first], inv.ravel()


class Heuristic:
    """A tabulated heuristic ``Q_t(b, a)`` for stages ``0..L`` of a horizon-``h`` problem."""

    def __init__(self, model, horizon: int, kind: str = "qbg", max_beliefs: int = MAX_BELIEFS):
        if kind not in KINDS:
            raise ValueError(f"unknown heuristic {kind!r}; choose one of {', '.join(KINDS)}")
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        self.model = m = as_dense(model)
        self.kind, self.horizon = kind, horizon
        self.L = last_decision_stage(m, horizon)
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
        if kind != "qmdp" and self.L > 0:
            self._tabulate()

    # ------------------------------------------------------------------ tables
    def _tabulate(self) -> None:
        m, A = self.model, self.model.n_joint_actions
        Bs, succ, prob = [m.b0[None].copy()], [], []
        for t in range(self.L - 1):                       # beliefs of stages 1..L-1
            B = Bs[t]
            per = A * m.n_states * m.n_joint_obs
            c = max(1, _CHUNK // per)
            news, ps = [], []
            for i0 in range(0, len(B), c):
                Y = _successors(m, B[i0:i0 + c], 0, A)              # (c, A, S', Z)
                p = Y.sum(axis=2)
                ps.append(p)
                news.append(np.moveaxis(Y, 2, 3).reshape(-1, m.n_states))
            p = np.concatenate(ps)
            flatp = p.reshape(-1)
            pos = flatp > 0
            if pos.sum() > 50 * self.max_beliefs:
                raise MemoryError(f"{self.kind}: stage {t + 1} has {pos.sum():.3g} successor beliefs "
                                  f"before deduplication (limit {50 * self.max_beliefs:.3g})")
            nb = np.concatenate(news)[pos] / flatp[pos, None]
            uniq, inv = _unique_rows(nb)
            if len(uniq) > self.max_beliefs:
                raise MemoryError(f"{self.kind}: stage {t + 1} has {len(uniq)} distinct beliefs "
                                  f"(limit {self.max_beliefs})")
            idx = np.full(flatp.shape, -1, dtype=np.int64)
            idx[pos] = inv
            Bs.append(uniq)
            succ.append(idx.reshape(p.shape))
            prob.append(p)
        Q = [None] * self.L
        for t in range(self.L - 1, -1, -1):
            Q[t] = self._backup(t, Bs[t], Q[t + 1] if t + 1 < self.L else None,
                                succ[t] if t < len(succ) else None, prob[t] if t < len(prob) else None)
        self.beliefs, self.Q = Bs, Q
        self.trees = [cKDTree(B) for B in Bs]
        self.Qmax = [float(q.max()) for q in Q]

    def _backup(self, t, B, Qnext, succ, prob) -> np.ndarray:
        """One stage of the Q_POMDP / Q_BG recursion (module docstring) for beliefs ``B``."""
        m = self.model
        A, Z = m.n_joint_actions, m.n_joint_obs
        out = np.empty((len(B), A))
        Rb = B @ m.R_full.T
        ac = max(1, min(A, _CHUNK // (Z * max(A, m.n_states))))
        c = max(1, _CHUNK // (ac * Z * max(A, m.n_states)))
        for i0 in range(0, len(B), c):
            i1 = min(len(B), i0 + c)
            for a0 in range(0, A, ac):
                a1 = min(A, a0 + ac)
                if Qnext is None:                         # next stage is L: exact linear payoff
                    Y = _successors(m, B[i0:i1], a0, a1)                 # (c, ac, S', Z)
                    U = np.swapaxes(Y, 2, 3) @ self.Qlast                  # (c, ac, Z, A), BLAS
                else:
                    s, p = succ[i0:i1, a0:a1], prob[i0:i1, a0:a1]
                    U = p[..., None] * Qnext[np.maximum(s, 0)]
                    U[s < 0] = 0.0
                if self.kind == "qpomdp":
                    fut = U.max(axis=3).sum(axis=2)
                else:
                    try:
                        fut = solve_best_batch(U.reshape(-1, Z, A), m.n_obs, m.n_actions)
                    except BGTooLarge as e:
                        raise ValueError(f"qbg: the per-belief Bayesian game is too large ({e}); "
                                         f"use heuristic='qpomdp'") from None
                    fut = fut.reshape(i1 - i0, a1 - a0)
                out[i0:i1, a0:a1] = Rb[i0:i1, a0:a1] + m.discount * fut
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


def upper_bound(model, horizon: int, kind: str = "qbg") -> float:
    """``max_a Q_0(b0, a)``: a sound upper bound on the optimal value of the horizon-h problem."""
    return float(Heuristic(model, horizon, kind).root_values().max())
