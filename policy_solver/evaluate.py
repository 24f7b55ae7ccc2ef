"""Exact evaluation of a joint policy: V(pi) = E[sum_{t=0}^{h-1} gamma^t R(s_t, a_t) | b0, pi] (Eq. 1).

Forward recursion over joint observation histories. ``alpha[q_1, ..., q_N, s]`` is the joint
probability of the state ``s`` and of every agent ``k`` having seen history ``q_k``; one step
multiplies by ``T[a(q), s, s']`` and ``O[a(q), s', z]``. Where the reward depends on the state
only (the paper's R(s)), the actions of the last level cannot change the value, so the
recursion stops one level early and only the state marginal is pushed through the last action:
that is what makes the paper's model at h = 4 evaluable (512**2 joint histories, not 512**3).
"""
from __future__ import annotations

import numpy as np

from .model import DecPOMDP
from .policy import JointPolicy

#: Refuse to build more than this many (joint history, state) entries at once.
MAX_ENTRIES = 60_000_000


def _joint_action_grid(model: DecPOMDP, policy: JointPolicy, t: int) -> np.ndarray:
    """Joint action index for every joint history of length t, flattened (C order over agents)."""
    ja = np.zeros((), dtype=np.int64)
    for k, tree in enumerate(policy.trees):
        ja = ja[..., None] * model.n_actions[k] + tree.actions[t]
    return ja.reshape(-1)


def step_distribution(model: DecPOMDP, alpha: np.ndarray, ja: np.ndarray) -> np.ndarray:
    """Push ``alpha`` (H, S) through the joint actions ``ja`` (H,): returns P(h, s') as (H, S)."""
    out = np.empty_like(alpha)
    # group by joint action to use one matrix product per distinct action
    uniq, inv = np.unique(ja, return_inverse=True)
    for n, a in enumerate(uniq):
        rows = inv == n
        out[rows] = alpha[rows] @ model.T[a]
    return out


def expected_reward(model: DecPOMDP, alpha: np.ndarray, ja: np.ndarray) -> float:
    """sum_h sum_s alpha[h, s] R(a(h), s)."""
    if not model.reward_depends_on_action:
        return float(alpha.sum(axis=0) @ model.R[0])
    return float(np.einsum("hs,hs->", alpha, model.R[ja]))


def evaluate(model: DecPOMDP, policy: JointPolicy, horizon: int | None = None) -> float:
    """Exact expected discounted return of ``policy`` from ``model.b0`` over ``horizon`` steps."""
    h = policy.horizon if horizon is None else horizon
    if h > policy.horizon:
        raise ValueError(f"horizon {h} exceeds the policy's horizon {policy.horizon}")
    if policy.n_agents != model.n_agents:
        raise ValueError(f"policy has {policy.n_agents} trees, model has {model.n_agents} agents")
    S = model.n_states
    alpha = model.b0[None, :].copy()          # one joint history (the empty one)
    shape = [1] * model.n_agents               # history counts per agent
    value = 0.0
    for t in range(h):
        ja = _joint_action_grid(model, policy, t)
        value += model.discount ** t * expected_reward(model, alpha, ja)
        if t == h - 1:
            break
        nxt = step_distribution(model, alpha, ja)            # (H, S')
        if t == h - 2 and not model.reward_depends_on_action:
            # last reward needs only the state marginal: no further branching
            value += model.discount ** (t + 1) * float(nxt.sum(axis=0) @ model.R[0])
            break
        H = nxt.shape[0]
        if H * S * model.n_joint_obs > MAX_ENTRIES:
            raise MemoryError(f"exact evaluation at depth {t + 1} needs {H * S * model.n_joint_obs:.3g} "
                              f"entries (limit {MAX_ENTRIES:.3g})")
        if model.obs_depends_on_action:
            Oq = model.O[ja]                                  # (H, S', Z)
            joint = nxt[:, :, None] * Oq
        else:
            joint = nxt[:, :, None] * model.O[0][None]        # (H, S', Z)
        # reshape (q_1..q_N, s', z_1..z_N) -> (q_1 z_1, ..., q_N z_N, s')
        N = model.n_agents
        joint = joint.reshape(tuple(shape) + (S,) + model.n_obs)
        order = []
        for k in range(N):
            order += [k, N + 1 + k]
        order.append(N)
        joint = joint.transpose(order)
        shape = [shape[k] * model.n_obs[k] for k in range(N)]
        alpha = joint.reshape(-1, S)
    return value
