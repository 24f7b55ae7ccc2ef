"""The upper bound ``policy-solve`` reports: the strongest that fits the memory budget and the time.

Tried in order (each is a sound upper bound on the optimal value; the first that succeeds wins):

1. ``qbg``: Q_BG (:mod:`policy_solver.heuristics`); skipped at once when the per-belief Bayesian
   game is too large (its outer policies are counted, nothing is allocated) or the dense model
   would exceed its limit, and given at most five times Q_POMDP's time (at least 5 s);
2. ``qpomdp``: Q_POMDP, with lumped observations, Pareto columns and pruned actions;
3. ``qmdp``: Q_MDP by :func:`qmdp_bound`, streamed over the joint actions through
   ``model.expectations`` (no dense table: the paper's model at N = 7 in 3 s);
4. ``reach``: :func:`reach_bound`, ``sum_t gamma^t max R`` over the states reachable at ``t``
   (always available, loose).

A kind that does not fit is skipped with a note saying why (``Bound.notes``): a table over the
memory budget (:class:`~policy_solver.budget.OverBudget`), the deadline
(:class:`~policy_solver.budget.OutOfTime`), a Bayesian game or a dense table over its limit.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .budget import Budget, OutOfTime

ORDER = ("qbg", "qpomdp", "qmdp", "reach")
#: Q_BG and Q_POMDP together get at most this many seconds (policy-solve passes its own figure).
STRONG_SECONDS = 120.0


@dataclass
class Bound:
    value: float | None
    kind: str | None
    notes: list[str] = field(default_factory=list)
    seconds: float = 0.0

    def note(self) -> str | None:
        return "; ".join(self.notes) if self.notes else None


def _state_only(model) -> bool:
    return not model.reward_depends_on_action


def _reward_table(model) -> np.ndarray | None:
    """``R (A, S)`` for an action-dependent reward (dense models only), else None."""
    return None if _state_only(model) else np.asarray(model.R_full)


def _r_state(model) -> np.ndarray:
    return np.asarray(model.R_state if not hasattr(model, "R") else model.R[0], dtype=float)


def qmdp_root(model, horizon: int, budget: Budget | None = None) -> tuple[float, int]:
    """``(max_a b0 . Q_0^MDP(., a), argmax joint action)`` by backward induction over stages, one
    streamed pass over all joint actions per stage (``model.expectations``)."""
    budget = Budget.of(budget)
    g = float(model.discount)
    b0 = np.asarray(model.b0, dtype=float)
    rows = np.flatnonzero(b0 > 0)
    state_only = _state_only(model)
    L = horizon - 2 if (state_only and horizon >= 2) else horizon - 1
    if L < 0:                                            # h = 1, R(s): every action is the same
        return float(b0 @ _r_state(model)), 0
    Rsa = _reward_table(model)

    def stage(V, root: bool):
        """max over joint actions of R(s, a) + gamma (T_a V)(s): per state, or of b0 . (.) at the root."""
        best = (-np.inf, 0) if root else np.full(model.n_states, -np.inf)
        sel = rows if root else slice(None)
        for lo, hi, E in model.expectations(V, rows=rows if root else None):
            budget.check_time("qmdp bound")
            R = _r_state(model)[sel][None] if Rsa is None else Rsa[lo:hi][:, sel]
            Q = R + g * E[:, :, 0]
            if root:
                v = Q @ b0[rows]
                j = int(np.argmax(v))
                if v[j] > best[0]:
                    best = (float(v[j]), lo + j)
            else:
                best = np.maximum(best, Q.max(axis=0))
        return best

    V = _r_state(model) if state_only else np.zeros(model.n_states)   # stage L: R(s) + g T_a R | R(s, a)
    for t in range(L, 0, -1):
        V = stage(V, root=False)
    return stage(V, root=True)


def qmdp_bound(model, horizon: int, budget: Budget | None = None) -> float:
    """Q_MDP's bound (:func:`qmdp_root`); equals ``upper_bound(model, h, 'qmdp')`` without its tables."""
    return qmdp_root(model, horizon, budget)[0]


def _support(model) -> np.ndarray:
    """``M[s, s']``: some joint action moves s to s' with positive probability."""
    if hasattr(model, "factors"):                        # product of per-agent factors (Eq. 3-4)
        return np.all((model.factors > 0).any(axis=1), axis=0)
    M = np.zeros((model.n_states, model.n_states), dtype=bool)
    for lo in range(0, model.n_joint_actions, 4096):
        M |= (model.T[lo:lo + 4096] > 0).any(axis=0)
    return M


def reach_bound(model, horizon: int) -> float:
    """``sum_t gamma^t max_{s reachable at t, a} R(s, a)``: a sound, loose bound for every model size."""
    g = float(model.discount)
    reach = np.asarray(model.b0) > 0
    M = _support(model)
    Rmax = _r_state(model) if _state_only(model) else np.asarray(model.R).max(axis=0)
    total = 0.0
    for t in range(horizon):
        total += g ** t * float(Rmax[reach].max())
        reach = M[reach].any(axis=0)
    return total


def _dense_or_note(model):
    try:
        return model.dense(), None
    except MemoryError as e:                             # ModelTooLarge
        return None, str(e)


def _qbg_note(dense, horizon) -> str | None:
    """Why Q_BG cannot be had without trying (per-belief BG over the individual observations)."""
    from .bayesian_game import MAX_OUTER, best_responder, n_outer_policies
    from .heuristics import last_decision_stage

    if last_decision_stage(dense, horizon) <= 0:
        return None
    n_types, n_actions = dense.n_obs, dense.n_actions
    n = n_outer_policies(n_types, n_actions, best_responder(n_types, n_actions))
    if n > MAX_OUTER:
        return f"qbg: its Bayesian games have {n:.3g} outer policies (limit {MAX_OUTER:.3g})"
    return None


def _attempt(kind, model, horizon, budget, state) -> float:
    from .heuristics import upper_bound

    if kind == "qmdp":
        return state["qmdp"] if "qmdp" in state else qmdp_bound(model, horizon, budget)
    if kind == "reach":
        return reach_bound(model, horizon)
    if kind not in ("qbg", "qpomdp"):
        raise KeyError(kind)
    if "dense" not in state:
        state["dense"], state["dense_note"] = _dense_or_note(model)
    if state["dense"] is None:
        raise _Skip(None if state.pop("noted", False) else f"qbg, qpomdp: {state['dense_note'].split(';')[0]}")
    why = _qbg_note(state["dense"], horizon) if kind == "qbg" else None
    if why:
        raise _Skip(why)
    return upper_bound(state["dense"], horizon, kind, budget=budget)


class _Skip(Exception):
    pass


def best_bound(model, horizon: int, budget: Budget | None = None, kinds=ORDER,
               strong_seconds: float = STRONG_SECONDS, qmdp: float | None = None) -> Bound:
    """The first of ``kinds`` (module docstring) that fits ``budget``; notes say why others did not.

    Tried cheapest first: Q_MDP (the safety net; ``qmdp`` passes a value already computed), then
    Q_POMDP and Q_BG within ``strong_seconds`` (and the budget's deadline); Q_BG, often far costlier
    than Q_POMDP for a small gain, gets at most five times Q_POMDP's time (at least 5 s). A build
    projected past its allowance stops after its first chunk.
    """
    t0 = time.perf_counter()
    budget = Budget.of(budget)
    strong = budget.until(t0 + strong_seconds)
    got, notes, state = {}, {}, ({} if qmdp is None else {"qmdp": float(qmdp)})
    attempts = [k for k in ("qmdp", "qpomdp", "qbg", "reach") if k in kinds]
    for kind in attempts:
        if kind == "reach" and got:
            continue
        b = budget
        if kind == "qpomdp":
            b = strong
        elif kind == "qbg":
            spent = state.get("qpomdp_seconds")
            b = strong if spent is None else strong.until(time.perf_counter() + max(5.0, 5 * spent))
        t1 = time.perf_counter()
        try:
            got[kind] = float(_attempt(kind, model, horizon, b, state))
        except _Skip as e:
            if e.args[0]:
                notes[kind] = e.args[0]
            state["noted"] = True
        except (MemoryError, OutOfTime, ValueError) as e:
            msg = " ".join(str(e).split())
            notes[kind] = msg if msg.startswith(kind) else f"{kind}: {msg}"
        if kind == "qpomdp" and kind in got:
            state["qpomdp_seconds"] = time.perf_counter() - t1
    out = Bound(None, None)
    for kind in kinds:
        if kind in got:
            out.value, out.kind = got[kind], kind
            break
    stronger = kinds[:kinds.index(out.kind)] if out.kind else kinds
    out.notes = [notes[k] for k in stronger if k in notes]
    out.seconds = time.perf_counter() - t0
    return out
