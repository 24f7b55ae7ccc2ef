"""Types of the stage Bayesian games of GMAA*-ICE and their lossless clustering.

The stage-``t`` BG of a partial joint policy ``phi^t`` (Oliehoek et al., JAIR 2013, Section 3)
is described here by one array ``P[theta_1, ..., theta_N, s] = P(theta, s | b0, phi^t)``: the
joint probability of every agent ``i`` holding type ``theta_i`` and of the state being ``s``.
Since policies are deterministic, a type is an observation history (actions are implied), or,
after clustering, a set of them.

:func:`extend` implements the type update of JAIR 2013 Eq. (5.1): a type at ``t + 1`` is a type at
``t`` followed by one individual observation,
``P'[(theta, o), s'] = sum_s P[theta, s] T(s' | s, delta(theta)) O(o | delta(theta), s')``.

:func:`cluster` implements lossless clustering (JAIR 2013, Section 5, Definition 5.1 and
Theorem 5.1): two types ``theta_i, theta_i'`` of agent ``i`` are probabilistically equivalent when
``P(theta_-i, s | theta_i) = P(theta_-i, s | theta_i')`` for all ``theta_-i, s``; such types can
share every future decision without loss, so they are merged (their rows of ``P`` summed).
Equality is tested after rounding the conditional rows to ``DECIMALS`` digits (rounding can only
fail to merge, never merge rows further apart than ``10**-DECIMALS``). Types of probability zero
are dropped (their actions cannot change the value). Clustering one agent can create new
equivalences for another, so agents are revisited until nothing changes.
"""
from __future__ import annotations

import numpy as np

from .model import DecPOMDP

DECIMALS = 9


def joint_actions_of(model: DecPOMDP, rule: list[np.ndarray]) -> np.ndarray:
    """Flat joint action at every joint type (C order over agents) for per-agent rules."""
    N = model.n_agents
    ja = np.zeros((1,) * N, dtype=np.int64)
    for k in range(N):
        view = [1] * N
        view[k] = len(rule[k])
        ja = ja * model.n_actions[k] + np.asarray(rule[k], dtype=np.int64).reshape(view)
    return ja.reshape(-1)


def immediate_reward(model: DecPOMDP, P: np.ndarray, rule: list[np.ndarray]) -> float:
    """``sum_theta sum_s P[theta, s] R(s, delta(theta))``: the stage's expected reward."""
    Pf = P.reshape(-1, model.n_states)
    if not model.reward_depends_on_action:
        return float(Pf.sum(axis=0) @ model.R[0])
    return float(np.einsum("js,js->", Pf, model.R[joint_actions_of(model, rule)]))


def extend(model: DecPOMDP, P: np.ndarray, rule: list[np.ndarray]) -> np.ndarray:
    """Types of stage ``t + 1``: index ``theta_i * |Z_i| + o_i`` per agent (JAIR 2013 Eq. 5.1)."""
    N, S = model.n_agents, model.n_states
    n = P.shape[:-1]
    Pf = P.reshape(-1, S)
    ja = joint_actions_of(model, rule)
    X = np.einsum("js,jst->jt", Pf, model.T[ja])
    O = model.O[ja] if model.obs_depends_on_action else model.O[0][None]
    Y = (X[:, :, None] * O).reshape(n + (S,) + model.n_obs)
    order = []
    for k in range(N):
        order += [k, N + 1 + k]
    order.append(N)
    return Y.transpose(order).reshape(tuple(n[k] * model.n_obs[k] for k in range(N)) + (S,))


def _group(rows: np.ndarray):
    """Group rows with equal conditional distribution: returns (n_groups, inverse)."""
    mass = rows.sum(axis=1)
    cond = np.round(rows / mass[:, None], DECIMALS) + 0.0
    cond = np.ascontiguousarray(cond)
    v = cond.view(np.dtype((np.void, cond.dtype.itemsize * cond.shape[1]))).ravel()
    _, first, inv = np.unique(v, return_index=True, return_inverse=True)
    # keep groups in order of first appearance (stable, readable type numbering)
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))
    return len(first), rank[inv.ravel()]


def cluster(P: np.ndarray, enabled: bool = True):
    """Drop zero-probability types and merge probabilistically equivalent ones.

    Returns ``(P_clustered, maps)``; ``maps[i][theta_i]`` is the cluster of original type
    ``theta_i`` of agent ``i`` or -1 when the type has probability zero.
    """
    N = P.ndim - 1
    maps = []
    for k in range(N):
        other = tuple(j for j in range(P.ndim) if j != k)
        keep = np.nonzero(P.sum(axis=other) > 0)[0]
        mp = np.full(P.shape[k], -1, dtype=np.int64)
        mp[keep] = np.arange(len(keep))
        maps.append(mp)
        P = np.take(P, keep, axis=k)
    changed = enabled
    while changed:
        changed = False
        for k in range(N):
            if P.shape[k] <= 1:
                continue
            rows = np.moveaxis(P, k, 0)
            shape = rows.shape
            rows = rows.reshape(shape[0], -1)
            n_groups, inv = _group(rows)
            if n_groups == shape[0]:
                continue
            merged = np.zeros((n_groups, rows.shape[1]))
            np.add.at(merged, inv, rows)
            P = np.moveaxis(merged.reshape((n_groups,) + shape[1:]), 0, k)
            maps[k] = np.where(maps[k] >= 0, inv[np.maximum(maps[k], 0)], -1)
            changed = True
    return np.ascontiguousarray(P), maps
