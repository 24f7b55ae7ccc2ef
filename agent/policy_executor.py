"""Policy block of Fig. 5: executes each agent's Dec-POMDP policy tree in flight, batched.

Trees are ``policy_solver.policy.PolicyTree`` (level ``t`` holds ``|Z|**t`` actions, history
index first-observation-most-significant, child ``q * |Z| + z``). One tree step lasts
``decision_period`` seconds (a scenario parameter, docs/guidance.md). Rules:

- **Entry** (the agent was not in policy mode at the previous step) and the very first call:
  start at the root (depth 0, q 0) and take the root action, which the planner chose for b0.
- **Each decision instant** (``decision_period`` after the previous one): read the current
  observation ``z``; if ``depth + 1 < horizon`` descend, ``q <- q |Z| + z``, ``depth += 1``,
  and take ``actions[depth][q]`` (at the last level this is the tree's own stored action);
  otherwise the horizon has run out while still in policy mode: **restart at the root**.
- Between decision instants the action in force is held (Eq. 2: constant over a time step).
- Agents not in policy mode are inactive and report action -1.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from policy_solver.policy import JointPolicy

from .jit import njit
from .records import STATE, Policy, empty

EPS_T = 1e-9


@dataclass(frozen=True)
class PolicyTable:
    """A JointPolicy flattened for batched lookup: ``flat[agent, offsets[depth] + q]``."""
    flat: np.ndarray      # (N, n_nodes) int
    offsets: np.ndarray   # (h,) start of each level
    n_obs: int
    horizon: int

    @property
    def n_agents(self) -> int:
        """Number of trees (agents) in the policy."""
        return int(self.flat.shape[0])

    @cached_property
    def n_actions(self) -> int:
        """Number of actions the trees use: ``1 + `` the largest action index (0 if empty)."""
        return int(self.flat.max()) + 1 if self.flat.size else 0

    def lookup(self, agent, depth, q) -> np.ndarray:
        """``actions[depth][q]`` of each agent's tree (policy.py layout), batched."""
        return self.flat[agent, self.offsets[depth] + q]


def compile_policy(policy) -> PolicyTable:
    """Flatten a :class:`JointPolicy` (a :class:`PolicyTable` is returned unchanged)."""
    if isinstance(policy, PolicyTable):
        return policy
    if not isinstance(policy, JointPolicy):
        raise TypeError(f"expected a JointPolicy or PolicyTable, got {type(policy).__name__}")
    n_obs = {t.n_obs for t in policy.trees}
    if len(n_obs) != 1:
        raise ValueError(f"policy trees have different observation counts {sorted(n_obs)}")
    flat = np.stack([np.concatenate(t.actions) for t in policy.trees]).astype(np.int64)
    if flat.size and flat.min() < 0:
        raise ValueError(f"policy has a negative action {int(flat.min())} (Table 4 actions are 0..8)")
    sizes = [len(a) for a in policy.trees[0].actions]
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    return PolicyTable(flat, offsets, n_obs.pop(), policy.horizon)


@dataclass
class ExecutorState:
    """Per-agent position in its tree (module docstring rules)."""
    active: np.ndarray    # (B,) bool, in policy mode at the previous step
    depth: np.ndarray     # (B,) int, tree level of the action in force
    q: np.ndarray         # (B,) int, history index at that level
    action: np.ndarray    # (B,) int, action in force (-1 when inactive)
    elapsed: np.ndarray   # (B,) s since the action in force was taken


def init_executor(batch: int) -> ExecutorState:
    """All agents inactive: the first step in policy mode starts at the root."""
    return ExecutorState(np.zeros(batch, bool), np.zeros(batch, np.int64), np.zeros(batch, np.int64),
                         np.full(batch, -1, np.int64), np.zeros(batch))


@njit
def tree_step(pol, tree, enter, depth, q, action, elapsed, z, dt, decision_period):
    """One guidance step of a policy tree (module docstring rules) for tree ``tree`` of ``pol``
    (:class:`agent.records.Policy`): ``enter`` starts at the root; else at each decision instant
    descend with the observation ``z`` (or restart at the root when the horizon has run out).
    Returns the new ``(depth, q, action, elapsed)``; the action is held for this step of ``dt``."""
    decide = not enter and elapsed >= decision_period - EPS_T
    can_descend = depth + 1 < pol.horizon
    if decide and can_descend:                        # descend: q <- q |Z| + z
        depth, q = depth + 1, q * pol.n_obs + z
        action = pol.flat[tree, pol.offsets[depth] + q]
        elapsed = elapsed - decision_period
    elif enter or decide:                             # entry, or the horizon ran out: root
        depth, q = 0, 0
        action = pol.flat[tree, pol.offsets[0]]
        elapsed = 0.0 if enter else elapsed - decision_period
    return depth, q, action, elapsed + dt


@njit
def executor_row(pol, st, z, on, dt, decision_period) -> int:
    """One guidance step of the policy block for one agent (module docstring rules): its
    position in its tree is ``st.ex_*`` (:data:`agent.records.STATE`), updated in place; the
    tree is row ``st.agent`` of ``pol`` (:class:`agent.records.Policy`). Returns the action in
    force, held for this step of ``dt`` (then ``ex_elapsed`` advances by ``dt``); inactive
    (``on`` False): -1, and the executor is reset.
    """
    if not on:
        st.ex_active, st.ex_depth, st.ex_q, st.ex_action, st.ex_elapsed = False, 0, 0, -1, 0.0
        return -1
    st.ex_depth, st.ex_q, st.ex_action, st.ex_elapsed = tree_step(
        pol, st.agent, not st.ex_active, st.ex_depth, st.ex_q, st.ex_action, st.ex_elapsed, z, dt, decision_period)
    st.ex_active = True
    return st.ex_action


@njit
def _executor_all(pol, state, z, on, dt, decision_period):
    for b in range(state.shape[0]):
        executor_row(pol, state[b], z[b], on[b], dt, decision_period)


def policy_record(table: PolicyTable, acc=None) -> Policy:
    """The :class:`agent.records.Policy` of a compiled table (``acc``: Eq. 2 accelerations,
    default none)."""
    return Policy(np.ascontiguousarray(table.flat, dtype=np.int64), np.ascontiguousarray(table.offsets, dtype=np.int64),
                  int(table.n_obs), int(table.horizon), np.zeros((1, 2)) if acc is None else acc)


def executor_step(table: PolicyTable, state: ExecutorState, agent_index, z, in_policy, dt: float,
                  decision_period: float) -> tuple[ExecutorState, np.ndarray]:
    """:func:`executor_row` for a batch; returns the new state and the action (B,) (-1 where
    not in policy mode). ``state`` is not modified."""
    agent = np.asarray(agent_index, dtype=np.int64).reshape(-1)
    B = agent.shape[0]
    z = np.ascontiguousarray(np.broadcast_to(np.asarray(z, dtype=np.int64), (B,)))
    on = np.ascontiguousarray(np.broadcast_to(np.asarray(in_policy, dtype=bool), (B,)))
    st = empty(STATE, B)
    st["agent"] = agent
    st["ex_active"], st["ex_depth"], st["ex_q"] = state.active, state.depth, state.q
    st["ex_action"], st["ex_elapsed"] = state.action, state.elapsed
    _executor_all(policy_record(table), st, z, on, float(dt), float(decision_period))
    new = ExecutorState(np.array(st["ex_active"]), np.array(st["ex_depth"]), np.array(st["ex_q"]),
                        np.array(st["ex_action"]), np.array(st["ex_elapsed"]))
    return new, new.action.copy()
