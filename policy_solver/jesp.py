"""JESP: Joint Equilibrium-based Search for Policies (Nair, Tambe, Yokoo, Pynadath, Marsella, IJCAI 2003).

The paper under reproduction solved its Dec-POMDP with MADP's JESP (Section 5.1).  Algorithm
(Nair et al. Fig. 1, "Exhaustive-JESP", with the best response of Fig. 3 for DP-JESP):

1. draw a random joint policy (restart ``r`` uses ``numpy.random.default_rng([seed, r])``,
   drawing agent 0's tree level by level, then agent 1's, ...; see :func:`initial_policy`);
2. for agent ``i = 0, 1, ..., N-1`` in turn: fix the others, compute agent ``i``'s best
   response; adopt it only if it improves the joint value by more than ``IMPROVE_TOL``;
3. a *round* is one pass over all agents; stop after a full round with no improvement
   (a Nash equilibrium in the space of policy trees), or after ``max_rounds``;
4. keep the best joint policy over all restarts (ties: the earliest restart).

Best responses (``best_response=``):

* ``'dp'``: DP over the agent's extended beliefs (:mod:`policy_solver.extended_belief`),
  exploiting state-only reward, action-independent and count-based observations.
* ``'exhaustive'``: enumerate every tree of the agent over the decided levels (the rest filled
  by the documented rule) and evaluate each with :func:`policy_solver.evaluate.evaluate` on the
  dense model; refused with :class:`JespError` above ``MAX_EXHAUSTIVE`` candidates.

Anytime: with a :class:`~policy_solver.budget.Budget` (or ``time_limit``) the search stops at the
deadline -- between two best responses, so a running restart is cut short -- or when a best
response would not fit the memory budget, and returns the best joint policy found so far with
its exact value and ``stopped = "time" | "memory"``. Only when not even the first random policy
can be evaluated within the budget is the call refused (:class:`JespError`).

Undecided actions (state-only reward): level ``h-1`` copies its parent's action and a horizon-1
tree plays action 0 (:func:`~policy_solver.extended_belief.fill_last_level`).  Every policy
JESP returns, including the random starts, follows that rule.
"""
from __future__ import annotations

import itertools
import time
from typing import Callable

import numpy as np

from .budget import Budget, OutOfTime
from .extended_belief import View, fill_last_level, policy_value, solve_agent
from .policy import JointPolicy, PolicyTree
from .result import SolveResult

#: A best response is adopted only if it improves the joint value by more than this.
IMPROVE_TOL = 1e-12
#: The exhaustive best response refuses to enumerate more trees than this.
MAX_EXHAUSTIVE = 200_000


class JespError(ValueError):
    """Bad JESP arguments or a best response that cannot be computed; one-line message."""


def initial_policy(view: View, horizon: int, rng: np.random.Generator) -> JointPolicy:
    """Random joint policy: agent by agent, ``PolicyTree.random`` then the last-level rule."""
    trees = [fill_last_level(PolicyTree.random(view.n_obs[k], horizon, view.n_actions[k], rng), view.state_only)
             for k in range(view.N)]
    return JointPolicy(trees)


def restart_rng(seed: int, restart: int) -> np.random.Generator:
    """The generator of restart ``restart``: ``default_rng([seed, restart])`` (SeedSequence)."""
    return np.random.default_rng([int(seed), int(restart)])


def n_exhaustive_candidates(view: View, agent: int, horizon: int) -> int:
    """|A_i| ** (number of decided nodes of agent i's tree)."""
    L = view.last_decided_level(horizon)
    nodes = sum(view.n_obs[agent] ** t for t in range(L + 1))
    return view.n_actions[agent] ** nodes


def exhaustive_best_response(view: View, policy: JointPolicy, agent: int,
                             limit: int = MAX_EXHAUSTIVE) -> tuple[PolicyTree, float]:
    """Best tree of ``agent`` by enumeration (first best in lexicographic order of the levels)."""
    from .evaluate import evaluate

    h = policy.horizon
    count = n_exhaustive_candidates(view, agent, h)
    if count > limit:
        raise JespError(f"exhaustive best response: agent {agent} has {count:.3g} candidate trees at "
                        f"horizon {h} (limit {limit}); use best_response='dp'")
    dense = view.model.dense()
    Z, A = view.n_obs[agent], view.n_actions[agent]
    L = view.last_decided_level(h)
    sizes = [Z ** t for t in range(max(L, 0) + 1)] if L >= 0 else []
    trees = list(policy.trees)
    best, best_v = None, -np.inf
    for flat in itertools.product(range(A), repeat=sum(sizes)):
        flat = np.asarray(flat, dtype=np.int64)
        levels, k = [], 0
        for n in sizes:
            levels.append(flat[k:k + n])
            k += n
        levels += [np.zeros(Z ** t, dtype=np.int64) for t in range(len(levels), h)]
        tree = fill_last_level(PolicyTree(Z, levels), view.state_only)
        trees[agent] = tree
        v = evaluate(dense, JointPolicy(trees))
        if v > best_v + IMPROVE_TOL:
            best, best_v = tree, v
    return best, float(best_v)


def best_response(model, policy: JointPolicy, agent: int, method: str = "dp") -> tuple[PolicyTree, float]:
    """Agent ``agent``'s best response to the others' trees in ``policy``: (tree, joint value)."""
    view = model if isinstance(model, View) else View(model)
    if method == "dp":
        return solve_agent(view, policy.trees, agent, policy.horizon)
    if method == "exhaustive":
        return exhaustive_best_response(view, policy, agent)
    raise JespError(f"best_response: unknown method {method!r} (expected 'dp' or 'exhaustive')")


def informed_policy(view: View, horizon: int, budget: Budget) -> tuple[JointPolicy, dict]:
    """The open-loop start of ``informed=True``: every agent plays, at every node, its part of the
    joint action that maximises Q_MDP at b0 (:func:`policy_solver.bounds.qmdp_root`)."""
    from .bounds import qmdp_root
    from .model import mixed_radix_decode

    qv, ja = qmdp_root(view.model, horizon, budget)
    parts = mixed_radix_decode(ja, view.n_actions).tolist()
    trees = [fill_last_level(PolicyTree.constant(view.n_obs[k], horizon, int(parts[k])), view.state_only)
             for k in range(view.N)]
    return JointPolicy(trees), {"joint_action": [int(x) for x in parts], "qmdp_bound": float(qv)}


def solve_jesp(model, horizon: int, *, best_response: str = "dp", restarts: int = 10, seed: int = 0,
               progress: Callable[[int, int], None] | None = None, time_limit: float | None = None,
               max_rounds: int = 1000, budget: Budget | None = None, informed: bool = False) -> SolveResult:
    """Run JESP (module docstring) and return the best joint policy over ``restarts`` restarts.

    ``progress(done, total)`` is called after each restart.  ``time_limit`` (seconds, or the
    deadline of ``budget``) ends the search at the next best response; ``budget`` also bounds the
    memory of every best response.  ``informed`` adds one start before the random ones: the
    Q_MDP-greedy open-loop policy (:func:`informed_policy`); a random restart that ties it wins, so
    the random restarts' result is unchanged unless the informed start is strictly better.
    ``stats``: ``values`` and ``initial_values`` per random restart (an interrupted restart counts
    with the value it had), ``rounds`` per restart, ``best_restart`` (-1: the informed start),
    ``best_responses`` (number computed), ``restart_seconds``, ``restarts_done``, ``informed``,
    ``stop_reason``.
    """
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
        raise JespError(f"horizon must be an integer >= 1, got {horizon!r}")
    if best_response not in ("dp", "exhaustive"):
        raise JespError(f"best_response: unknown method {best_response!r} (expected 'dp' or 'exhaustive')")
    if isinstance(restarts, bool) or not isinstance(restarts, (int, np.integer)) or restarts < 1:
        raise JespError(f"restarts must be an integer >= 1, got {restarts!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise JespError(f"seed must be an integer >= 0, got {seed!r}")
    horizon = int(horizon)
    budget = Budget.of(budget, time_limit)
    view = View(model, budget)
    if best_response == "exhaustive":
        for k in range(view.N):
            n = n_exhaustive_candidates(view, k, horizon)
            if n > MAX_EXHAUSTIVE:
                raise JespError(f"exhaustive best response: agent {k} has {n:.3g} candidate trees at horizon "
                                f"{horizon} (limit {MAX_EXHAUSTIVE}); use best_response='dp'")

    def br(policy: JointPolicy, i: int) -> tuple[PolicyTree, float]:
        if best_response == "dp":
            return solve_agent(view, policy.trees, i, horizon)
        return exhaustive_best_response(view, policy, i)

    t_start = time.perf_counter()
    state = {"stopped": None, "reason": None, "n_br": 0}

    def climb(policy: JointPolicy, label: str):
        """Best responses in turn until a round without improvement: (policy, value, rounds, initial)
        or None when not even the start can be evaluated within the memory budget."""
        try:
            value = policy_value(view, policy)
        except MemoryError as e:
            state["stopped"], state["reason"] = "memory", str(e)
            return None
        initial, rounds = value, 0
        while rounds < max_rounds and state["stopped"] is None:
            rounds += 1
            improved = False
            for i in range(view.N):
                if budget.expired():
                    state["stopped"], state["reason"] = "time", f"time limit reached in {label}, round {rounds}"
                    break
                try:
                    tree, v = br(policy, i)
                except MemoryError as e:
                    state["stopped"], state["reason"] = "memory", str(e)
                    break
                state["n_br"] += 1
                if v > value + IMPROVE_TOL:
                    policy = JointPolicy([tree if k == i else t for k, t in enumerate(policy.trees)])
                    value = v
                    improved = True
            if not improved:
                break
        return policy, value, rounds, initial

    values, initial_values, rounds_list, secs = [], [], [], []
    best_policy, best_value, best_restart = None, -np.inf, -1
    info = None
    if informed:
        t0 = time.perf_counter()
        try:
            start, info = informed_policy(view, horizon, budget)
        except (MemoryError, OutOfTime) as e:
            info = {"skipped": " ".join(str(e).split())}
        else:
            got = climb(start, "the informed start")
            if got is not None:
                best_policy, best_value = got[0], got[1]
                info.update(value=got[1], initial_value=got[3], rounds=got[2], seconds=time.perf_counter() - t0)
    for r in range(int(restarts)):
        if state["stopped"] is not None:
            break
        if (r > 0 or informed) and budget.expired():
            state["stopped"], state["reason"] = "time", f"time limit reached after {r} restarts"
            break
        t0 = time.perf_counter()
        got = climb(initial_policy(view, horizon, restart_rng(seed, r)), f"restart {r}")
        if got is None:
            break
        policy, value, rounds, initial = got
        initial_values.append(initial)
        values.append(value)
        rounds_list.append(rounds)
        secs.append(time.perf_counter() - t0)
        tie_beats_informed = best_restart == -1 and value >= best_value - IMPROVE_TOL
        if value > best_value + IMPROVE_TOL or tie_beats_informed:
            best_policy, best_value, best_restart = policy, value, r
        if progress is not None:
            progress(r + 1, int(restarts))
    if best_policy is None:
        raise JespError(f"cannot evaluate a joint policy within the memory budget ({state['reason']})")
    seconds = time.perf_counter() - t_start
    stats = {"values": values, "initial_values": initial_values, "rounds": rounds_list,
             "best_restart": best_restart, "best_responses": state["n_br"], "restart_seconds": secs,
             "restarts": int(restarts), "restarts_done": len(values), "best_response": best_response,
             "seed_derivation": "numpy.random.default_rng([seed, restart])",
             "last_level_rule": "parent" if view.state_only else "none", "informed": info,
             "stop_reason": state["reason"]}
    return SolveResult(policy=best_policy, value=float(best_value),
                       solver="jesp" if best_response == "dp" else "jesp-exhaustive",
                       horizon=horizon, seconds=seconds, upper_bound=None, seed=int(seed),
                       optimal=False, stats=stats, stopped=state["stopped"])
