"""Optimal finite-horizon planning: GMAA*-ICE (Oliehoek, Spaan, Amato, Messias & Whiteson,
"Incremental clustering and expansion for faster optimal planning in Dec-POMDPs", JAIR 46, 2013).

A* over partial joint policies ``phi^t = (delta^0, ..., delta^{t-1})`` (JAIR 2013 Algorithm 1):

* a node holds ``phi^t``, its exact value ``g = V^{0..t-1}(phi^t)`` and an upper bound ``f``;
* the children of ``phi^t`` are the solutions ``delta^t`` of the collaborative Bayesian game
  ``B(b0, phi^t)`` whose types are the agents' (clustered) histories and whose payoff is the
  heuristic ``Q_t(b^theta, a)`` (:mod:`policy_solver.heuristics`), so
  ``f(phi^t, delta^t) = g + gamma^t V_BG(delta^t)`` (JAIR 2013 Eq. 2.6);
* **incremental expansion** (JAIR 2013 Section 4, Algorithm 3): a node generates only its best
  not-yet-generated child and goes back on the open list with the value of the next one, taken
  from a BG solver that lists solutions best first (:class:`~policy_solver.bayesian_game.OrderedBG`);
  solutions no better than the incumbent are never generated;
* **incremental clustering** (JAIR 2013 Section 5): a child's types are its parent's clustered
  types extended by one observation, then clustered losslessly (:mod:`policy_solver.clustering`);
* at the last decision stage ``L`` the BG payoff is exact, so its best solution completes the
  policy and only that one is computed (JAIR 2013 Section 4.2: last-stage nodes are not stored).

**State-only reward** (``R(s)``, the paper's model): the actions of stage ``h-1`` change nothing,
so ``L = h-2`` with the exact payoff ``R(b) + gamma R . (b T_a)``; the last level of every tree is
filled with action 0. Action-independent observations need no special case: types are
observation histories because policies are deterministic.

The search stops when the best open bound is at most the incumbent's value, which is then
optimal (every open ``f`` is admissible). With ``time_limit`` it may stop earlier and return the
incumbent with ``optimal=False`` and ``upper_bound`` = the best open bound.

**Anytime within a budget.** ``incumbent`` (e.g. JESP's best policy) is the first lower bound, so
the search has a policy to return from the start and never generates children below it. A node
whose tables would not fit the memory budget ends the search (``stopped = "memory"``); a node
whose Bayesian game has more than ``max_outer`` outer policies cannot be expanded and is set
aside -- its ``f`` stays part of the reported bound -- while the rest of the search goes on
(``stopped = "memory"`` when such nodes are left); the deadline gives ``stopped = "time"``.
The returned value is always the exact value of the returned policy
(:func:`~policy_solver.extended_belief.policy_value`, which also works where the joint-history
evaluation would not fit).
"""
from __future__ import annotations

import heapq
import itertools
import time

import numpy as np

from .bayesian_game import MAX_OUTER, BGTooLarge, OrderedBG, best_responder, n_outer_policies, solve_best
from .budget import Budget, OutOfTime
from .clustering import cluster, extend, immediate_reward
from .extended_belief import View, policy_value
from .heuristics import Heuristic, as_dense
from .policy import JointPolicy, PolicyTree
from .result import SolveResult

_TIE = 1e-9


class _Node:
    """A partial joint policy: ``rule`` is its last decision rule (over the parent's types)."""

    __slots__ = ("stage", "g", "f", "parent", "rule", "P", "maps", "bg")

    def __init__(self, stage, g, f, parent, rule):
        self.stage, self.g, self.f, self.parent, self.rule = stage, g, f, parent, rule
        self.P = self.maps = self.bg = None


def _tol(x: float) -> float:
    return _TIE * (1.0 + abs(x))


def _extract(model, horizon: int, node: _Node, last_rule) -> JointPolicy:
    """Policy trees from the chain of nodes: map every observation history to its cluster."""
    chain = []
    while node is not None:
        chain.append(node)
        node = node.parent
    chain.reverse()                                   # chain[t] is the node of stage t
    rules = [chain[t + 1].rule for t in range(len(chain) - 1)] + [last_rule]
    trees = []
    for k in range(model.n_agents):
        Z = model.n_obs[k]
        h2t = np.zeros(1, dtype=np.int64)
        levels = []
        for t in range(horizon):
            if t >= len(chain):
                levels.append(np.zeros(Z ** t, dtype=np.int64))
                continue
            if t > 0:
                mp = chain[t].maps[k]
                child = (np.maximum(h2t, 0)[:, None] * Z + np.arange(Z)[None]).reshape(-1)
                h2t = np.where(np.repeat(h2t, Z) >= 0, mp[child], -1)
            rk = np.asarray(rules[t][k], dtype=np.int64)
            levels.append(np.where(h2t >= 0, rk[np.maximum(h2t, 0)], 0))
        trees.append(PolicyTree(Z, levels))
    return JointPolicy(trees)


#: Without a deadline, ``heuristic='auto'`` gives Q_BG and Q_POMDP at most this many seconds.
AUTO_SECONDS = 120.0


def _build_heuristic(model, horizon: int, heuristic: str, budget: Budget) -> "Heuristic":
    """The requested heuristic, or for ``auto``: Q_POMDP, then Q_BG (tighter, often far costlier)
    only if it builds within five times Q_POMDP's time (at least 5 s), else Q_MDP. Q_POMDP and
    Q_BG share a quarter of the remaining time, or ``AUTO_SECONDS``; a build projected past its
    allowance stops after its first chunk."""
    if heuristic != "auto":
        return Heuristic(model, horizon, heuristic, budget=budget)
    from .bounds import _qbg_note

    t0 = time.perf_counter()
    left = budget.seconds_left()
    share = budget.until(t0 + (AUTO_SECONDS if not np.isfinite(left) else max(0.0, left) / 4))
    best, err = None, None
    try:
        best = Heuristic(model, horizon, "qpomdp", budget=share)
    except (ValueError, MemoryError, OutOfTime) as e:
        err = e
    if not _qbg_note(model, horizon):
        allow = max(5.0, 5 * (time.perf_counter() - t0)) if best is not None else None
        try:
            return Heuristic(model, horizon, "qbg", budget=share.until(None if allow is None else
                                                                       time.perf_counter() + allow))
        except (ValueError, MemoryError, OutOfTime) as e:
            err = e
    if best is not None:
        return best
    try:
        return Heuristic(model, horizon, "qmdp", budget=budget)
    except (ValueError, MemoryError) as e:
        raise e from err


def _node_floats(model, P_parent: np.ndarray) -> float:
    """Floats of a child's type array before clustering (parent's types x observations x states)."""
    n = float(np.prod(P_parent.shape[:-1]))
    return n * float(np.prod(model.n_obs)) * model.n_states


def solve_optimal(model, horizon: int, *, heuristic: str = "auto", time_limit: float | None = None,
                  progress=None, cluster_types: bool = True, max_outer: int = MAX_OUTER,
                  budget: Budget | None = None, incumbent: JointPolicy | None = None) -> SolveResult:
    """Optimal joint policy by GMAA*-ICE (module docstring); ``progress(dict)`` is called now and then."""
    start = time.perf_counter()
    budget = Budget.of(budget, time_limit)
    model = as_dense(model)
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    N, S, gamma = model.n_agents, model.n_states, model.discount
    view = View(model, budget)
    H = _build_heuristic(model, horizon, heuristic, budget)
    heuristic = H.kind
    L = H.L
    t_heur = time.perf_counter() - start
    stats = {"heuristic": heuristic, "heuristic_seconds": t_heur, "heuristic_beliefs": H.n_beliefs(),
             "last_decision_stage": L, "nodes_expanded": 0, "nodes_generated": 1, "bg_solutions": 0,
             "last_stage_bgs": 0, "max_types": [[0] * N for _ in range(L + 1)],
             "max_histories": [[0] * N for _ in range(L + 1)], "set_aside": 0}
    root_f = float(H.root_values().max())
    root = _Node(0, 0.0, root_f, None, None)
    counter = itertools.count()
    open_list = [(-root_f, 0, next(counter), root)]
    lb, best = -np.inf, None
    if incumbent is not None:
        lb = policy_value(view, incumbent)
        best = ("given", incumbent)
        stats["incumbent_given"] = lb
    finished, last_report = False, 0.0
    stopped, reason, aside_f = None, None, -np.inf

    def report(node_f):
        if progress is not None:
            progress({"seconds": time.perf_counter() - start, "expanded": stats["nodes_expanded"],
                      "open": len(open_list), "lower": lb, "upper": node_f})

    def set_aside(node, f, why):
        nonlocal aside_f, reason
        aside_f = max(aside_f, f)
        stats["set_aside"] += 1
        reason = reason or why

    while open_list:
        negf, _, _, node = open_list[0]
        if -negf <= lb + _tol(lb):
            finished = True
            break
        if budget.expired():
            stopped, reason = "time", "time limit reached"
            break
        heapq.heappop(open_list)
        stats["nodes_expanded"] += 1
        now = time.perf_counter()
        if progress is not None and now - last_report > 0.5:
            last_report = now
            report(-negf)
        t = node.stage
        try:
            if node.P is None:                        # materialise: types of stage t, clustered
                if node.parent is None:
                    P = model.b0.reshape((1,) * N + (S,)).copy()
                    maps = None
                else:
                    budget.need_floats(3 * _node_floats(model, node.parent.P), f"GMAA*-ICE: stage-{t} types")
                    P = extend(model, node.parent.P, node.rule)
                    hist = P.shape[:-1]
                    P, maps = cluster(P, cluster_types)
                    mh = stats["max_histories"][t]
                    for k in range(N):
                        mh[k] = max(mh[k], int(hist[k]))
                node.P, node.maps = P, maps
                mt = stats["max_types"][t]
                for k in range(N):
                    mt[k] = max(mt[k], int(node.P.shape[k]))
            n_types = node.P.shape[:-1]
            disc = gamma ** t
            budget.need_floats(2 * float(np.prod(n_types)) * model.n_joint_actions, f"GMAA*-ICE: stage-{t} payoffs")
            if t == L:                                # exact payoff: only the best completion
                W = H.weighted(t, node.P.reshape(-1, S))
                deadline = budget.deadline
                v, rule, complete = solve_best(W, n_types, model.n_actions, max_outer,
                                               threshold=(lb - node.g) / disc, deadline=deadline)
                stats["last_stage_bgs"] += 1
                value = node.g + disc * v
                if rule is not None and value > lb:
                    lb, best = value, (node, rule)
                if not complete:                      # deadline inside the BG: bound stays f
                    heapq.heappush(open_list, (negf, -t, next(counter), node))
                    stopped, reason = "time", "time limit reached in a last-stage Bayesian game"
                    break
                continue
            if node.bg is None:
                nt = tuple(int(x) for x in n_types)
                br = best_responder(nt, model.n_actions)
                n_out = n_outer_policies(nt, model.n_actions, br)
                if n_out > max_outer:
                    raise BGTooLarge(f"a stage-{t} Bayesian game has {n_out:.3g} outer policies "
                                     f"(limit {max_outer:.3g})")
                budget.need_floats(3 * n_out * nt[br] * model.n_actions[br] + 2 * float(np.prod(nt)) * model.n_joint_actions,
                                   f"GMAA*-ICE: a stage-{t} Bayesian game")
                W = H.weighted(t, node.P.reshape(-1, S))
                node.bg = OrderedBG(W, n_types, model.n_actions, (lb - node.g) / disc, max_outer)
        except BGTooLarge as e:
            set_aside(node, -negf, str(e))
            node.P = node.bg = None
            continue
        except MemoryError as e:                      # OverBudget (or numpy's own)
            heapq.heappush(open_list, (negf, -t, next(counter), node))
            stopped, reason = "memory", " ".join(str(e).split())
            break
        thr = (lb - node.g) / disc
        sol = node.bg.pop(thr)
        if sol is None:
            node.bg = None
            continue
        v, rule = sol
        stats["bg_solutions"] += 1
        child_f = node.g + disc * v
        child_g = node.g + disc * immediate_reward(model, node.P, rule)
        child = _Node(t + 1, child_g, child_f, node, rule)
        stats["nodes_generated"] += 1
        heapq.heappush(open_list, (-child_f, -(t + 1), next(counter), child))
        nxt = node.bg.peek(thr)
        if nxt is None:
            node.bg = None                            # fully expanded w.r.t. the incumbent
        else:
            node.f = node.g + disc * nxt
            heapq.heappush(open_list, (-node.f, -t, next(counter), node))

    open_ub = -open_list[0][0] if open_list and not finished else -np.inf
    upper = max(lb, open_ub, aside_f)
    proven = (finished or not open_list) and aside_f <= lb + _tol(lb)
    if proven:
        stopped, reason = None, None
    elif stopped is None:
        stopped = "memory"                            # only set-aside nodes were left
    if best is None:
        policy = JointPolicy([PolicyTree.constant(z, horizon) for z in model.n_obs])
    elif best[0] == "given":
        policy = best[1]
    else:
        policy = _extract(model, horizon, *best)
    value = policy_value(view, policy)
    stats.update(open_left=len(open_list), heuristic_misses=H.misses, incumbent_value=lb, stop_reason=reason)
    report(upper)
    return SolveResult(policy, value, f"gmaa-ice-{heuristic}", horizon, time.perf_counter() - start,
                       upper_bound=float(value if proven else (upper if np.isfinite(upper) else value)),
                       optimal=bool(proven), stats=stats, stopped=stopped)
