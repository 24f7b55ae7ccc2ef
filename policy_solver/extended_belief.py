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

Other agents' histories are indexed internally "joint observation by joint observation":
``q_t = q_{t-1} |Z_{-i}| + z_{-i}`` with ``z_{-i}`` in mixed radix over the other agents
(last fastest); :func:`_other_histories` maps that index to each agent's own history index.
"""
from __future__ import annotations

import numpy as np

from .model import mixed_radix_decode, mixed_radix_encode
from .policy import JointPolicy, PolicyTree


class View:
    """Uniform access to a dense :class:`DecPOMDP` or a factored ``FormationModel``."""

    def __init__(self, model):
        self.model = model
        self.N = int(model.n_agents)
        self.S = int(model.n_states)
        self.n_actions = tuple(int(a) for a in model.n_actions)
        self.n_obs = tuple(int(z) for z in model.n_obs)
        self.b0 = np.asarray(model.b0, dtype=float)
        self.gamma = float(model.discount)
        self.state_only = not model.reward_depends_on_action
        self.obs_dep = bool(model.obs_depends_on_action)
        self.factored = not hasattr(model, "T")
        if self.state_only:
            self.R_state = np.asarray(model.R_state if self.factored else model.R[0], dtype=float)
        self._obs_cache: dict[int, np.ndarray] = {}

    def last_decided_level(self, horizon: int) -> int:
        """L: the deepest level whose action can change the value (h-2 for R(s), else h-1)."""
        return horizon - 2 if self.state_only else horizon - 1

    def trans(self, parts: np.ndarray) -> np.ndarray:
        """T(a) for joint actions ``parts`` (B, N) -> (B, S, S); computed once per distinct action."""
        ja = mixed_radix_encode(parts, self.n_actions)
        uniq, inv = np.unique(ja, return_inverse=True)
        if self.factored:
            Tu = self.model.transition(mixed_radix_decode(uniq, self.n_actions))
        else:
            Tu = self.model.T[uniq]
        return Tu[inv.reshape(-1)]

    def reward(self, parts: np.ndarray) -> np.ndarray:
        """R(a, s) for joint actions ``parts`` (B, N) -> (B, S)."""
        if self.state_only:
            return np.broadcast_to(self.R_state, (parts.shape[0], self.S))
        return self.model.R[mixed_radix_encode(parts, self.n_actions)]

    def _split_obs(self, O: np.ndarray, i: int) -> np.ndarray:
        """(..., S', Z_joint) -> (..., S', Z_i, Z_{-i}) with the others in mixed radix."""
        lead = O.shape[:-1]
        O = O.reshape(lead + self.n_obs)
        O = np.moveaxis(O, len(lead) + i, len(lead))
        return O.reshape(lead + (self.n_obs[i], -1))

    def obs(self, i: int, parts: np.ndarray | None = None) -> np.ndarray:
        """O split for agent i: (S', Z_i, Z_-i) if action-independent, else (B, S', Z_i, Z_-i)."""
        if not self.obs_dep:
            if i not in self._obs_cache:
                if self.factored:
                    Zj = int(np.prod(self.n_obs))
                    Oz = self.model.obs_prob(mixed_radix_decode(np.arange(Zj), self.n_obs)).T
                else:
                    Oz = self.model.O[0]
                self._obs_cache[i] = self._split_obs(np.ascontiguousarray(Oz), i)
            return self._obs_cache[i]
        return self._split_obs(self.model.O[mixed_radix_encode(parts, self.n_actions)], i)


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
    """For t = 0..depth: (Q_t, N-1) array of each other agent's history index (internal order)."""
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
    """
    N, S, gamma = view.N, view.S, view.gamma
    A, Z = view.n_actions[i], view.n_obs[i]
    L = view.last_decided_level(horizon)
    if L < 0:                                            # h = 1 and R(s): nothing to decide
        tree = fill_last_level(PolicyTree.constant(Z, horizon), True) if fixed is None else fixed
        return tree, float(view.b0 @ view.R_state)
    hist, Zm, others = _other_histories(view, i, L)
    allA = np.arange(A)

    def parts(t: int) -> np.ndarray:
        """(A * Q_t, N): every own action with the others' actions after each q_{-i}."""
        Q = len(hist[t])
        out = np.empty((A, Q, N), dtype=np.int64)
        out[:, :, i] = allA[:, None]
        for k, j in enumerate(others):
            out[:, :, j] = trees[j].actions[t][hist[t][:, k]][None, :]
        return out.reshape(A * Q, N)

    # G_L[b][s, q]: value of own action b at level L (Eq. 1 tail; R(s) case adds gamma E R(s_{h-1}))
    QL = len(hist[L])
    pL = parts(L)
    G = view.reward(pL).reshape(A, QL, S).transpose(0, 2, 1)
    if view.state_only:
        G = G + gamma * np.einsum("aqst,t->asq", view.trans(pL).reshape(A, QL, S, S), view.R_state)
    if L == 0:
        vals = view.b0 @ G[:, :, 0].T
        a0 = int(fixed.actions[0][0]) if fixed is not None else int(np.argmax(vals))
        tree = fixed if fixed is not None else _assemble(view, Z, horizon, [np.array([a0])])
        return tree, float(vals[a0])

    B = view.b0[None, :, None]                            # level-0 belief, (n=1, S, Q=1)
    cand = allA[None, :] if fixed is None else np.array([[fixed.actions[0][0]]])
    stages = []                                           # (reward r (n, C), cand) per level
    for t in range(L):
        n, C = cand.shape
        Q = len(hist[t])
        pt = parts(t)
        Rt = view.reward(pt).reshape(A, Q, S)
        r = np.einsum("nsq,aqs->na", B, Rt)[np.arange(n)[:, None], cand]
        Pall = np.einsum("nsq,aqst->natq", B, view.trans(pt).reshape(A, Q, S, S))   # (n, A, S', Q)
        P = Pall[np.arange(n)[:, None], cand]                                       # (n, C, S', Q)
        Oa = view.obs(i) if not view.obs_dep else view.obs(i, pt).reshape(A, Q, S, Z, Zm)
        stages.append((r, cand))
        if t == L - 1:                                    # linear last stage (docstring, item 2)
            Gr = G.reshape(A, S, Q, Zm)
            if not view.obs_dep:
                K = np.einsum("szm,bsqm->zbsq", Oa, Gr)
                Kval = (P.reshape(n * C, S * Q) @ K.reshape(Z * A, S * Q).T).reshape(n, C, Z, A)
            else:
                K = np.einsum("aqszm,bsqm->azbsq", Oa, Gr)
                Kall = np.einsum("nasq,azbsq->nazb", Pall, K)
                Kval = Kall[np.arange(n)[:, None], cand]
            if fixed is None:
                best_L = Kval.argmax(axis=3)                                         # (n, C, Z)
                V = r + gamma * Kval.max(axis=3).sum(axis=2)
            else:
                bL = fixed.actions[L].reshape(n, 1, Z)
                V = r + gamma * np.take_along_axis(Kval, bL[..., None], axis=3)[..., 0].sum(axis=2)
            break
        if not view.obs_dep:
            child = np.einsum("ncsq,szm->nczsqm", P, Oa)
        else:
            child = np.einsum("ncsq,ncqszm->nczsqm", P, Oa[cand])
        B = child.reshape(n * C * Z, S, Q * Zm)
        cand = (np.tile(allA[None, :], (n * C * Z, 1)) if fixed is None
                else fixed.actions[t + 1].reshape(-1, 1))

    # backward pass over the explicit levels (Nair Eq. 5)
    choices = [None] * L
    for t in range(L - 2, -1, -1):
        r, cnd = stages[t]
        n, C = cnd.shape
        choices[t + 1] = V.argmax(axis=1)
        V = r + gamma * V.max(axis=1).reshape(n, C, Z).sum(axis=2)
    if fixed is not None:
        return fixed, float(V[0, 0])
    choices[0] = V.argmax(axis=1)
    # forward extraction: node of own history q at level t -> chosen candidate
    levels, node = [], np.zeros(1, dtype=np.int64)
    for t in range(L):
        c = choices[t][node]
        levels.append(c.astype(np.int64))                 # candidates are the actions 0..A-1
        base = node * A + c
        if t == L - 1:
            levels.append(best_L[node, c].reshape(-1).astype(np.int64))
        node = (base[:, None] * Z + np.arange(Z)).reshape(-1)
    return _assemble(view, Z, horizon, levels), float(V[0].max())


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
