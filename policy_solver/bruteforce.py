"""Exhaustive search over all deterministic joint policies (ground truth for small problems).

The value of every joint policy (paper Eq. 1) is computed by the same forward recursion as
:func:`policy_solver.evaluate.evaluate`, vectorised over a batch of joint policies: for a batch of
``B`` choices of the upper levels the array ``alpha[b, q_1..q_N, s]`` is pushed through ``T`` and
``O`` one level at a time; the last enumerated level's contribution is linear in the per-history
joint action, ``M[b, h, a]``, so every choice of that level is scored by one gather-and-sum.
Every joint policy is still scored, one by one; nothing is pruned.

**State-only reward.** When ``R`` depends on the state only (``model.R.shape[0] == 1``, the
paper's R(s)), the action of the last level ``h - 1`` of every tree influences no reward of stages
``0..h-1``: the reward at ``h - 1`` is a function of the state distribution, which the actions of
levels ``0..h-2`` fix. Only levels ``0..h-2`` are enumerated; the last level is filled with action
0, and the value includes ``gamma**(h-1) * R . P(s_{h-1})``. This divides the number of joint
policies by ``prod_i |A_i| ** (|Z_i| ** (h-1))``.
"""
from __future__ import annotations

import time

import numpy as np

from .evaluate import evaluate
from .model import DecPOMDP, mixed_radix_decode
from .policy import JointPolicy, PolicyTree
from .result import SolveResult

#: Default refusal limit on the number of joint policies enumerated.
MAX_POLICIES = 5_000_000
#: Floats held at once by one batch (alpha over joint histories, times |S| |S| or |S| |Z|).
_BATCH_FLOATS = 4_000_000


def _as_dense(model) -> DecPOMDP:
    return model if isinstance(model, DecPOMDP) else model.dense()


def _enumerated_levels(model: DecPOMDP, horizon: int) -> int:
    """Number of tree levels whose actions can change the value (see the module docstring)."""
    if horizon >= 2 and not model.reward_depends_on_action:
        return horizon - 1
    return horizon


def count_policies(model, horizon: int) -> int:
    """Joint policies :func:`solve_bruteforce` enumerates (exact integer)."""
    model = _as_dense(model)
    levels = _enumerated_levels(model, horizon)
    total = 1
    for a, z in zip(model.n_actions, model.n_obs):
        total *= a ** sum(z ** t for t in range(levels))
    return total


def _agent_policies(n_actions: int, n_obs: int, levels: range) -> np.ndarray:
    """All assignments of actions to the nodes of ``levels`` of one agent's tree (rows)."""
    n_nodes = sum(n_obs ** t for t in levels)
    return mixed_radix_decode(np.arange(n_actions ** n_nodes), (n_actions,) * n_nodes)


def _upper_values(model: DecPOMDP, levels: int, pols: list[np.ndarray], idx: np.ndarray):
    """Forward recursion (Eq. 1) through levels ``0..levels-2`` for the upper parts ``idx`` (B, N).

    Returns the value of those levels ``(B,)`` and ``M (B, H, |A|)``: the contribution of joint
    action ``a`` taken at joint history ``h`` of the last enumerated level ``levels - 1``.
    """
    N, S = model.n_agents, model.n_states
    B = idx.shape[0]
    alpha = np.broadcast_to(model.b0, (B, 1, S)).copy()
    values = np.zeros(B)
    shape, offsets = [1] * N, [0] * N
    for t in range(levels - 1):
        ja = np.zeros((B,) + (1,) * N, dtype=np.int64)
        for k in range(N):
            acts = pols[k][idx[:, k], offsets[k]:offsets[k] + model.n_obs[k] ** t]   # (B, Z_k^t)
            view = [B] + [1] * N
            view[k + 1] = acts.shape[1]
            ja = ja * model.n_actions[k] + acts.reshape(view)
        ja = ja.reshape(B, -1)                                                       # (B, H)
        if model.reward_depends_on_action:
            values += model.discount ** t * np.einsum("bhs,bhs->b", alpha, model.R[ja])
        else:
            values += model.discount ** t * (alpha.sum(axis=1) @ model.R[0])
        nxt = np.einsum("bhs,bhst->bht", alpha, model.T[ja])
        O = model.O[ja] if model.obs_depends_on_action else model.O[0][None, None]
        joint = (nxt[..., None] * O).reshape([B] + shape + [S] + list(model.n_obs))
        order = [0]
        for k in range(N):
            order += [1 + k, N + 2 + k]
        order.append(N + 1)
        shape = [shape[k] * model.n_obs[k] for k in range(N)]
        alpha = joint.transpose(order).reshape(B, -1, S)
        offsets = [offsets[k] + model.n_obs[k] ** t for k in range(N)]
    t = levels - 1
    if model.reward_depends_on_action:                 # R(s, a) at the last enumerated level
        M = model.discount ** t * alpha @ model.R.T
    else:                                              # R(s) now and R(s') after the last action
        values += model.discount ** t * (alpha.sum(axis=1) @ model.R[0])
        M = model.discount ** (t + 1) * alpha @ (model.T @ model.R[0]).T
    return values, M


def _last_level_actions(model: DecPOMDP, pols_last: list[np.ndarray]) -> np.ndarray:
    """Joint action at every joint history of the last level for every last-level choice."""
    N = model.n_agents
    ja = np.zeros((1,) * (2 * N), dtype=np.int64)
    for k in range(N):
        view = [1] * (2 * N)
        view[k], view[N + k] = pols_last[k].shape
        ja = ja * model.n_actions[k] + pols_last[k].reshape(view)
    L = int(np.prod([p.shape[0] for p in pols_last]))
    return ja.reshape(L, -1)                                                         # (L, H)


def solve_bruteforce(model, horizon: int, max_policies: int = MAX_POLICIES) -> SolveResult:
    """Best joint policy by enumerating all of them; refuses (ValueError) above ``max_policies``."""
    start = time.perf_counter()
    model = _as_dense(model)
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    n = count_policies(model, horizon)
    if n > max_policies:
        raise ValueError(f"brute force at horizon {horizon} would enumerate {n:.4g} joint policies "
                         f"(limit max_policies={max_policies:.4g})")
    levels = _enumerated_levels(model, horizon)
    zs = model.n_obs
    pols = [_agent_policies(a, z, range(levels - 1)) for a, z in zip(model.n_actions, zs)]
    last = [_agent_policies(a, z, range(levels - 1, levels)) for a, z in zip(model.n_actions, zs)]
    counts = tuple(p.shape[0] for p in pols)
    n_upper = int(np.prod(counts))
    ja_last = _last_level_actions(model, last)                                       # (L, H)
    L, H = ja_last.shape
    batch = max(1, _BATCH_FLOATS // (L * H + H * model.n_states * max(model.n_states, model.n_joint_obs)))
    best_val, best_u, best_l = -np.inf, 0, 0
    hist = np.arange(H)[None, :]
    for lo in range(0, n_upper, batch):
        flat = np.arange(lo, min(n_upper, lo + batch))
        up, M = _upper_values(model, levels, pols, mixed_radix_decode(flat, counts))
        for b in range(len(flat)):      # every last-level choice of every upper part: L values
            vals = up[b] + M[b][hist, ja_last].sum(axis=1)
            j = int(np.argmax(vals))
            if vals[j] > best_val + 1e-12:
                best_val, best_u, best_l = float(vals[j]), int(flat[b]), j
    choice = mixed_radix_decode(best_u, counts)
    choice_last = mixed_radix_decode(best_l, tuple(p.shape[0] for p in last))
    trees = []
    for k in range(model.n_agents):
        row = np.concatenate([pols[k][choice[k]], last[k][choice_last[k]]])
        z, lv = model.n_obs[k], []
        off = 0
        for t in range(horizon):
            if t < levels:
                lv.append(row[off:off + z ** t])
                off += z ** t
            else:
                lv.append(np.zeros(z ** t, dtype=np.int64))
        trees.append(PolicyTree(z, lv))
    policy = JointPolicy(trees)
    value = evaluate(model, policy, horizon)
    return SolveResult(policy, value, "bruteforce", horizon, time.perf_counter() - start,
                       upper_bound=value, optimal=True,
                       stats={"n_policies": n, "levels_enumerated": levels, "batch_best": best_val})
