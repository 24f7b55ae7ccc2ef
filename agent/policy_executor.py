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


def executor_step(table: PolicyTable, state: ExecutorState, agent_index, z, in_policy, dt: float,
                  decision_period: float) -> tuple[ExecutorState, np.ndarray]:
    """One guidance step of the policy block (module docstring rules); returns the action (B,).

    The returned action is held for this step of ``dt``; ``elapsed`` then advances by ``dt``.
    """
    agent = np.asarray(agent_index, dtype=np.int64)
    z = np.asarray(z, dtype=np.int64)
    on = np.asarray(in_policy, dtype=bool)
    enter = on & ~state.active
    decide = on & state.active & (state.elapsed >= decision_period - EPS_T)
    can_descend = state.depth + 1 < table.horizon
    descend = decide & can_descend
    restart = enter | (decide & ~can_descend)
    depth = np.where(descend, state.depth + 1, np.where(restart, 0, state.depth))
    q = np.where(descend, state.q * table.n_obs + z, np.where(restart, 0, state.q))
    fresh = descend | restart
    action = np.where(fresh, table.lookup(agent, depth, q), state.action)
    elapsed = np.where(fresh, np.where(enter, 0.0, state.elapsed - decision_period), state.elapsed) + dt
    action = np.where(on, action, -1)
    new = ExecutorState(active=on, depth=np.where(on, depth, 0), q=np.where(on, q, 0), action=action,
                        elapsed=np.where(on, elapsed, 0.0))
    return new, action
