"""Best responses and exact evaluation over one agent's *extended beliefs* (Nair et al. 2003, Sec. 4).

With the other agents' trees fixed, agent ``i`` faces a single-agent POMDP whose state is
``(s_t, q_{-i})`` -- the world state and the other agents' observation histories (the
"extended belief state" of DP-JESP, Nair et al. Eq. 3-4).  For a node of agent ``i``'s own
action-observation history we keep the *unnormalised* joint probability
``B[s, q_{-i}] = P(s_t, q_{-i}, own history)``; every quantity below is linear in it:

* update (Nair Eq. 4):  ``B'[s', (q, z_{-i})] = sum_s B[s, q] T(a, a_{-i}(q))[s, s'] O(a, a_{-i}(q); s', z_i, z_{-i})``
* immediate reward:     ``r = sum_{s,q} B[s, q] R(s, a, a_{-i}(q))``
* DP (Nair Eq. 5):      ``V_t(B) = max_a r(B, a) + gamma sum_{z_i} V_{t+1}(B'_{a, z_i})``.

Structure exploited (paper Sections 3 and 4.1):

1. **State-only reward** R(s): the last level's action cannot change the value, so the last
   level that is decided is ``L = h - 2`` and its value carries the terminal term
   ``gamma * E[R(s_{h-1})]``.  The undecided last level is filled by the *parent rule*
   (:func:`fill_last_level`): the action at history ``q`` of length ``h-1`` is the action at
   its parent ``q // |Z_i|``.  For ``h = 1`` nothing matters and the root gets action 0.
2. **Linear last stage.**  At level ``L`` the value of action ``b`` is ``B . G_L[b]``.  One level
   up, ``sum_{s',q,z_-i} P[s',q] O[s',z_i,z_-i] G_L[b][s',(q,z_-i)] = P . K[z_i, b]`` with
   ``K = sum_{z_-i} O G_L`` computed once per best response, so beliefs are only ever built
   down to level ``L - 1`` (the paper's model at h = 4 needs 72 beliefs of 8 x 64 entries).
3. **Action-independent, count-based observations**: for :class:`~policy_solver.formation.FormationModel`
   the observation law comes from its factored ``obs_prob`` (Table 2, Eq. 5) and transitions
   from ``transition`` (Eq. 4) on the distinct joint actions only; no dense 9^N table is built.
   Where ``L = 1`` (h = 3) the sum over the others' joint observation ``m`` is a sum over the
   number ``c`` of them that observe ``s'`` (``P(z | s')`` depends on the count only), so the
   8^(N-1) joint observations are only counted, never multiplied (:func:`_counted_payoff`).
4. **Distinct joint actions.**  Transitions and rewards are computed for the distinct joint
   actions ``(a_i, a_{-i}(q))`` only (:mod:`policy_solver.model_view`) and gathered; the level-``L``
   term needs only ``T_a R`` (a vector per joint action), never the ``(.., S, S)`` matrices.
5. **Two linear levels** (a best response with ``L >= 2``).  The values at level ``L - 1`` are
   linear in that level's belief: ``r = B . F_r[c]`` and ``Kval[c, z, b] = B . F[c, z, b]`` with
   ``F[c, z, b][s, q] = sum_s' T_(c, a_-i(q))[s, s'] K[z, b][s', q]``.  Since
   ``B_{L-1}[(n, c', z)][s, (q, m)] = P_{L-2}[n, c'][s, q] O[s, z, m]``, the others' last
   observation ``m`` is summed into ``H[z] = sum_m O[., z, m] F[.., (q, m)]`` once, and beliefs
   are built only down to level ``L - 2``: the paper's model at h = 5 needs 72 beliefs of
   8 x 64 entries instead of 5184 of 8 x 4096 (12 GB of successors). An evaluation
   (``fixed``) has one candidate per node and keeps the beliefs of item 2.

Every table above the budget's memory (:class:`~policy_solver.budget.Budget` of the view) is
refused *before* it is allocated with :class:`~policy_solver.budget.OverBudget`.

Other agents' histories are indexed internally "joint observation by joint observation":
``q_t = q_{t-1} |Z_{-i}| + z_{-i}`` with ``z_{-i}`` in mixed radix over the other agents
(last fastest); :func:`_other_histories` maps that index to each agent's own history index.
"""
from __future__ import annotations

import numpy as np

from .model import mixed_radix_decode
from .model_view import View
from .policy import JointPolicy, PolicyTree

__all__ = ["View", "fill_last_level", "solve_agent", "policy_value", "history_probabilities"]


def fill_last_level(tree: PolicyTree, state_only: bool) -> PolicyTree:
    """The documented rule for undecided actions (state-only reward): copy the parent's action.

    Level ``h-1`` entry ``q`` becomes level ``h-2`` entry ``q // |Z_i|``; a horizon-1 tree gets
    action 0.  Models whose reward depends on the action are returned unchanged.
    """
    if not state_only:
        return tree
    acts = [a.copy() for a in tree.actions]
    h = len(acts)
    if h == 1:
        acts[0][:] = 0
    elif h >= 2:
        acts[h - 1] = np.repeat(acts[h - 2], tree.n_obs)
    return PolicyTree(tree.n_obs, acts)


def _other_histories(view: View, i: int, depth: int) -> tuple[list[np.ndarray], int, list[int]]:
    """For t = 0..depth: (Q_t, N-1) array of each other agent's history index (internal order).
    Cached on the view (it depends on the agent and the depth only)."""
    cache = view.__dict__.setdefault("_hist_cache", {})
    if (i, depth) not in cache:
        cache.clear()                                    # one entry: the tables can be large
        cache[(i, depth)] = _make_other_histories(view, i, depth)
    return cache[(i, depth)]


def _make_other_histories(view: View, i: int, depth: int):
    others = [j for j in range(view.N) if j != i]
    oZ = tuple(view.n_obs[j] for j in others)
    Zm = int(np.prod(oZ)) if others else 1
    hist = [np.zeros((1, len(others)), dtype=np.int64)]
    if depth <= 0:          # only the root: the others' joint observations are never listed
        return hist, Zm, others  # (h = 2 under R(s): N = 10 would need a 9 GiB table here)
    zparts = mixed_radix_decode(np.arange(Zm), oZ) if others else np.zeros((1, 0), dtype=np.int64)
    for _ in range(depth):
        prev = hist[-1]
        hist.append(np.repeat(prev, Zm, axis=0) * np.asarray(oZ, dtype=np.int64)
                    + np.tile(zparts, (len(prev), 1)))
    return hist, Zm, others


def solve_agent(view: View, trees: list[PolicyTree], i: int, horizon: int,
                fixed: PolicyTree | None = None) -> tuple[PolicyTree, float]:
    """DP-JESP best response of agent ``i`` (Nair et al. Fig. 3 / Eq. 5), or, with ``fixed``,
    the exact value of the joint policy in which agent ``i`` plays ``fixed``.

    Returns ``(tree, value)``; ``value`` is Eq. 1 of the paper for the resulting joint policy.
    Raises :class:`~policy_solver.budget.OverBudget` before a table would exceed the view's budget.
    """
    S, gamma = view.S, view.gamma
    A, Z = view.n_actions[i], view.n_obs[i]
    L = view.last_decided_level(horizon)
    if L < 0:                                            # h = 1 and R(s): nothing to decide
        tree = fill_last_level(PolicyTree.constant(Z, horizon), True) if fixed is None else fixed
        return tree, float(view.b0 @ view.R_state)
    hist, Zm, others = _other_histories(view, i, L)
    allA = np.arange(A)
    what = f"JESP {'best response' if fixed is None else 'evaluation'} (agent {i}, h = {horizon})"

    def need(n_floats: float, table: str) -> None:
        view.budget.need_floats(n_floats, f"{what}: {table}")

    def joint(t: int):
        """Distinct joint actions at level t: ``ja (A, U)`` for own action x distinct others' part,
        and ``inv (Q_t,)`` mapping each history of the others to its column."""
        o = np.zeros(len(hist[t]), dtype=np.int64)
        for k, j in enumerate(others):
            o += trees[j].actions[t][hist[t][:, k]] * view.strides[j]
        uo, inv = np.unique(o, return_inverse=True)
        return allA[:, None] * view.strides[i] + uo[None, :], inv.reshape(-1)

    # G[b][s, q]: value of own action b at level L (Eq. 1 tail; R(s) case adds gamma E R(s_{h-1}))
    QL = len(hist[L])
    ja, inv = joint(L)
    need(3 * A * S * QL, f"level-{L} values over {QL} histories of the other agents")
    g = view.R_state[None] + gamma * view.TR_of(ja.ravel()) if view.state_only else view.R_of(ja.ravel())
    gs = np.ascontiguousarray(g.reshape(A, -1, S).transpose(2, 0, 1))                   # (S, A, U)
    del g
    counted = L == 1 and view.count_law is not None     # docstring, item 3: a sum over counts, not m
    G = None if counted else gs[:, :, inv]                                              # (S, A, QL)
    if L == 0:
        vals = view.b0 @ G[:, :, 0]
        a0 = int(fixed.actions[0][0]) if fixed is not None else int(_first_best(vals, 0))
        tree = fixed if fixed is not None else _assemble(view, Z, horizon, [np.array([a0])])
        return tree, float(vals[a0])

    # K[z, b][s', q]: sum over the others' observation m of level L (docstring, item 2)
    Q1 = QL // Zm
    if counted:
        K = _counted_payoff(view, gs, inv)[..., None]                                   # (Z, A, S, 1)
    elif not view.obs_dep:
        Oa = view.obs(i)                                                               # (S, Z, Zm)
        need(2 * Z * A * S * Q1, f"level-{L - 1} payoff tensor")
        K = np.matmul(G.reshape(S, A * Q1, Zm), Oa.transpose(0, 2, 1))                 # (S, A*Q1, Z)
        K = np.ascontiguousarray(K.reshape(S, A, Q1, Z).transpose(3, 1, 0, 2))        # (Z, A, S, Q1)
    else:
        ja1, inv1 = joint(L - 1)
        need(A * Q1 * S * Z * Zm + 2 * A * Z * A * S * Q1, f"level-{L - 1} payoff tensor")
        Oq = view.O_of(i, ja1.ravel()).reshape(A, -1, S, Z, Zm)[:, inv1]               # (A, Q1, S, Z, Zm)
        K = np.einsum("aqszm,sbqm->azbsq", Oq, G.reshape(S, A, Q1, Zm))                # (A, Z, A, S, Q1)
        del Oq
    del G, gs
    two = fixed is None and L >= 2                       # docstring, item 5
    H = _tail_tensor(view, i, L, K, joint, need, len(hist[L - 2])) if two else None
    J = A + A * Z * A

    B = view.b0[None, :, None]                            # level-0 belief, (n=1, S, Q=1)
    cand = allA[None, :] if fixed is None else np.array([[fixed.actions[0][0]]])
    stages = []                                           # (reward r (n, C), cand) per level
    last = L - 2 if two else L - 1
    for t in range(last + 1):
        n, C = cand.shape
        Q = len(hist[t])
        ja, inv = joint(t)
        need(A * Q * S * (S + 1) + 2 * n * A * S * Q, f"level-{t} beliefs ({n} x {S} x {Q})")
        Tt = view.T_of(ja.ravel()).reshape(A, -1, S, S)[:, inv]                        # (A, Q, S, S)
        Rt = view.R_of(ja.ravel()).reshape(A, -1, S)[:, inv]                           # (A, Q, S)
        rows = np.arange(n)[:, None]
        r = np.einsum("nsq,aqs->na", B, Rt)[rows, cand]
        Pall = np.matmul(B.transpose(2, 0, 1)[:, None], Tt.transpose(1, 0, 2, 3))      # (Q, A, n, S)
        Pall = Pall.transpose(2, 1, 3, 0)                                              # (n, A, S', Q)
        P = Pall[rows, cand]                                                           # (n, C, S', Q)
        stages.append((r, cand))
        if t == last:
            if two:                                   # level L-1 from H (docstring, item 5)
                need(2 * n * C * Z * J, f"level-{L - 1} values")
                if not view.obs_dep:
                    X = np.matmul(P.reshape(1, n * C, S * Q), H.reshape(Z, J, S * Q).transpose(0, 2, 1))
                    X = X.reshape(Z, n, C, J).transpose(1, 2, 0, 3)                    # (n, C, Z, J)
                else:
                    X = np.einsum("nasq,azjsq->nazj", Pall, H)[rows, cand]
                n1 = n * C * Z
                X = X.reshape(n1, J)
                cand = allA[None, :].repeat(n1, axis=0)
                stages.append((X[:, :A], cand))
                Kval = X[:, A:].reshape(n1, A, Z, A)
                r, n = X[:, :A], n1
            elif not view.obs_dep:                    # linear last stage (docstring, item 2)
                Kval = (P.reshape(n * C, S * Q) @ K.reshape(Z * A, S * Q).T).reshape(n, C, Z, A)
            else:
                Kval = np.einsum("nasq,azbsq->nazb", Pall, K)[rows, cand]
            if fixed is None:
                best_L = _first_best(Kval, 3)                                          # (n, C, Z)
                V = r + gamma * np.take_along_axis(Kval, best_L[..., None], axis=3)[..., 0].sum(axis=2)
            else:
                bL = fixed.actions[L].reshape(n, 1, Z)
                V = r + gamma * np.take_along_axis(Kval, bL[..., None], axis=3)[..., 0].sum(axis=2)
            break
        need(2 * n * C * Z * S * Q * Zm, f"level-{t + 1} beliefs ({n * C * Z} x {S} x {Q * Zm})")
        if not view.obs_dep:
            child = np.einsum("ncsq,szm->nczsqm", P, view.obs(i))
        else:
            Ot = view.O_of(i, ja.ravel()).reshape(A, -1, S, Z, Zm)[:, inv]             # (A, Q, S, Z, Zm)
            child = np.einsum("ncsq,ncqszm->nczsqm", P, Ot[cand])
        B = child.reshape(n * C * Z, S, Q * Zm)
        cand = (np.tile(allA[None, :], (n * C * Z, 1)) if fixed is None
                else fixed.actions[t + 1].reshape(-1, 1))

    # backward pass over the explicit levels (Nair Eq. 5)
    choices = [None] * L
    for t in range(L - 2, -1, -1):
        r, cnd = stages[t]
        n, C = cnd.shape
        choices[t + 1] = _first_best(V, 1)
        V = r + gamma * np.take_along_axis(V, choices[t + 1][:, None], axis=1)[:, 0].reshape(n, C, Z).sum(axis=2)
    if fixed is not None:
        return fixed, float(V[0, 0])
    choices[0] = _first_best(V, 1)
    # forward extraction: node of own history q at level t -> chosen candidate
    levels, node = [], np.zeros(1, dtype=np.int64)
    for t in range(L):
        c = choices[t][node]
        levels.append(c.astype(np.int64))                 # candidates are the actions 0..A-1
        base = node * A + c
        if t == L - 1:
            levels.append(best_L[node, c].reshape(-1).astype(np.int64))
        node = (base[:, None] * Z + np.arange(Z)).reshape(-1)
    return _assemble(view, Z, horizon, levels), float(V[0, choices[0][0]])


def _counted_payoff(view: View, gs: np.ndarray, inv: np.ndarray) -> np.ndarray:
    """``K[z, b, s] = sum_m O[s, z, m] gs[s, b, inv[m]]`` for a count-based observation law
    ``O[s, z, m] = count_law[[z == s] + c[s, m], s]`` (:attr:`View.count_law`): the sum over the
    others' joint observations ``m`` is a sum over their count ``c`` of agents that observe s."""
    S, A, U = gs.shape
    N = view.N
    c = view.others_counts()                                                  # (S, Zm)
    cnt = np.empty((S, U, N))
    for s in range(S):
        cnt[s] = np.bincount(inv * N + c[s], minlength=U * N).reshape(U, N)
    Gc = np.matmul(gs, cnt)                                                   # (S, A, N): by count 0..N-1
    Z = view.n_obs[0]
    law = view.count_law                                                      # (N+1, S)
    own = (np.arange(Z)[:, None] == np.arange(S)[None, :]).astype(np.int64)   # [z == s]  (Z, S)
    W = law[own[:, :, None] + np.arange(N)[None, None, :], np.arange(S)[None, :, None]]   # (Z, S, N)
    return np.einsum("zsc,sbc->zbs", W, Gc)                                   # (Z, A, S)


#: Values this close (relative) to the best count as ties; ties go to the lowest action index, so
#: the choice does not depend on the rounding of the sums that gave the values.
TIE_RTOL = 1e-10


def _first_best(x: np.ndarray, axis: int) -> np.ndarray:
    """Index of the first entry along ``axis`` within ``TIE_RTOL`` of the maximum."""
    m = x.max(axis=axis, keepdims=True)
    return np.argmax(x >= m - TIE_RTOL * (1.0 + np.abs(m)), axis=axis)


def _tail_tensor(view: View, i: int, L: int, K: np.ndarray, joint, need, Q2: int) -> np.ndarray:
    """``H[z, j, s, q]`` (or ``H[c', z, j, s, q]`` for action-dependent observations) over the
    histories ``q`` of level ``L - 2``: the level-(L-1) functionals ``F[j]`` (``j < A``: reward of own
    action ``j``; then ``(c, z, b)``: ``Kval``) with the others' observation of level L-1 summed in."""
    S, A, Z = view.S, view.n_actions[i], view.n_obs[i]
    ja1, inv1 = joint(L - 1)
    Q1 = len(inv1)
    Zm = Q1 // Q2
    J = A + A * Z * A
    need(A * Q1 * S * (S + 1) + 2 * A * Q1 * S * Z * A + 2 * J * S * Q1, f"level-{L - 1} functionals")
    Tg = view.T_of(ja1.ravel()).reshape(A, -1, S, S)[:, inv1]                           # (A, Q1, S, S)
    if not view.obs_dep:
        Kq = K.transpose(3, 2, 0, 1).reshape(Q1, S, Z * A)                              # [q, s', (z, b)]
        M = np.matmul(Tg, Kq[None])                                                     # (A, Q1, S, Z*A)
    else:
        M = np.matmul(Tg, K.transpose(0, 4, 3, 1, 2).reshape(A, Q1, S, Z * A))
    del Tg
    F = np.empty((S, J, Q1))                          # laid out for the sum over m below (no copy)
    F[:, :A] = view.R_of(ja1.ravel()).reshape(A, -1, S)[:, inv1].transpose(2, 0, 1)
    F[:, A:].reshape(S, A, Z * A, Q1)[...] = M.transpose(2, 0, 3, 1)
    del M
    F4 = F.reshape(S, J, Q2, Zm)
    if not view.obs_dep:
        Oa = view.obs(i)
        need(2 * Z * J * S * Q2, f"level-{L - 2} functionals")
        H = np.matmul(F.reshape(S, J * Q2, Zm), Oa.transpose(0, 2, 1))                 # (S, J*Q2, Z)
        return np.ascontiguousarray(H.reshape(S, J, Q2, Z).transpose(3, 1, 0, 2))      # (Z, J, S, Q2)
    ja2, inv2 = joint(L - 2)
    need(A * Q2 * S * Z * Zm + A * Z * J * S * Q2, f"level-{L - 2} functionals")
    Oq = view.O_of(i, ja2.ravel()).reshape(A, -1, S, Z, Zm)[:, inv2]                   # (A, Q2, S, Z, Zm)
    return np.einsum("aqszm,sjqm->azjsq", Oq, F4)                                      # (A, Z, J, S, Q2)


def _assemble(view: View, Z: int, horizon: int, decided: list[np.ndarray]) -> PolicyTree:
    """Decided levels 0..L plus the rule-filled rest (:func:`fill_last_level`)."""
    acts = list(decided) + [np.zeros(Z ** t, dtype=np.int64) for t in range(len(decided), horizon)]
    return fill_last_level(PolicyTree(Z, acts), view.state_only)


def policy_value(model_or_view, policy: JointPolicy) -> float:
    """Exact value (Eq. 1) of ``policy``, computed over agent 0's extended beliefs.

    Works on the factored formation model (no dense tables); equals
    :func:`policy_solver.evaluate.evaluate` on the dense model (tests check it).
    """
    view = model_or_view if isinstance(model_or_view, View) else View(model_or_view)
    return solve_agent(view, policy.trees, 0, policy.horizon, fixed=policy.trees[0])[1]


#: history_probabilities stops before building a belief array larger than this.
MAX_BELIEF_ENTRIES = 20_000_000


def history_probabilities(model_or_view, policy: JointPolicy, agent: int, depth: int) -> list[np.ndarray]:
    """``P(q)`` of each own observation history ``q`` of ``agent`` of length ``t = 0..depth``
    under ``policy`` from b0 (forward update of Nair Eq. 4 with every tree fixed).

    Returns fewer levels than asked when the next belief array would exceed ``MAX_BELIEF_ENTRIES``.
    """
    view = model_or_view if isinstance(model_or_view, View) else View(model_or_view)
    depth = min(depth, policy.horizon - 1)
    i, N, S, Z = agent, view.N, view.S, view.n_obs[agent]
    hist, Zm, others = _other_histories(view, i, depth)
    B = view.b0[None, :, None]
    out = [np.ones(1)]
    for t in range(depth):
        n, Q = B.shape[0], len(hist[t])
        if n * Z * S * Q * Zm > MAX_BELIEF_ENTRIES:
            break
        parts = np.empty((n, Q, N), dtype=np.int64)
        parts[:, :, i] = policy.trees[i].actions[t][:, None]
        for k, j in enumerate(others):
            parts[:, :, j] = policy.trees[j].actions[t][hist[t][:, k]][None, :]
        flat = parts.reshape(-1, N)
        P = np.einsum("nsq,nqst->ntq", B, view.trans(flat).reshape(n, Q, S, S))
        if not view.obs_dep:
            child = np.einsum("nsq,szm->nzsqm", P, view.obs(i))
        else:
            child = np.einsum("nsq,nqszm->nzsqm", P, view.obs(i, flat).reshape(n, Q, S, Z, Zm))
        B = child.reshape(n * Z, S, Q * Zm)
        out.append(B.sum(axis=(1, 2)))
    return out
