"""Uniform access by joint-action index to a dense :class:`~policy_solver.model.DecPOMDP` or the
factored :class:`~policy_solver.formation.FormationModel` (used by the JESP best response).

Joint actions are numbered in mixed radix, last agent fastest, so agent ``k``'s action adds
``a_k * stride[k]``. Tables are computed for the *distinct* joint actions a caller asks for and
gathered; for a factored model ``T_a R`` (the last decided level's value under a state-only
reward) is tabulated once for every joint action when that table fits a quarter of the memory
budget (N = 7: 4.8e6 x 8 floats, 2.6 s), and otherwise computed per request in blocks.
"""
from __future__ import annotations

import numpy as np

from .budget import Budget
from .model import mixed_radix_decode, mixed_radix_encode

#: Joint actions per block when transitions of a factored model are computed on request.
_BLOCK = 1 << 15


class View:
    """Sizes, rewards, transitions and observations of ``model`` by joint-action index."""

    def __init__(self, model, budget: Budget | None = None):
        self.model = model
        self.budget = Budget.of(budget)
        self.N = int(model.n_agents)
        self.S = int(model.n_states)
        self.n_actions = tuple(int(a) for a in model.n_actions)
        self.n_obs = tuple(int(z) for z in model.n_obs)
        self.b0 = np.asarray(model.b0, dtype=float)
        self.gamma = float(model.discount)
        self.state_only = not model.reward_depends_on_action
        self.obs_dep = bool(model.obs_depends_on_action)
        self.factored = not hasattr(model, "T")
        self.exchangeable = bool(getattr(model, "obs_exchangeable", False)) and len(set(self.n_obs)) == 1
        strides, acc = [0] * self.N, 1
        for k in range(self.N - 1, -1, -1):
            strides[k] = acc
            acc *= self.n_actions[k]
        self.strides = tuple(strides)
        self.n_joint_actions = acc
        if self.state_only:
            self.R_state = np.asarray(model.R_state if self.factored else model.R[0], dtype=float)
        self._obs_cache: dict[int, np.ndarray] = {}
        self._tr_table = None
        #: ``P(z | s') = count_law[n, s']`` with n the number of agents that observe s' (FormationModel)
        self.count_law = np.asarray(model.obs_by_count) if (self.exchangeable and self.factored
                                                            and hasattr(model, "obs_by_count")) else None
        self._counts = None

    def last_decided_level(self, horizon: int) -> int:
        """L: the deepest level whose action can change the value (h-2 for R(s), else h-1)."""
        return horizon - 2 if self.state_only else horizon - 1

    # ------------------------------------------------------------ by index
    def T_of(self, ja: np.ndarray) -> np.ndarray:
        """T(a) for joint action indices ``ja`` (B,) -> (B, S, S)."""
        ja = np.asarray(ja, dtype=np.int64)
        if not self.factored:
            return self.model.T[ja]
        self.budget.need_floats(len(ja) * self.S * self.S, "JESP: transition matrices")
        return self.model.transition(mixed_radix_decode(ja, self.n_actions))

    def R_of(self, ja: np.ndarray) -> np.ndarray:
        """R(a, s) for joint action indices ``ja`` (B,) -> (B, S)."""
        if self.state_only:
            return np.broadcast_to(self.R_state, (len(ja), self.S))
        return self.model.R[np.asarray(ja, dtype=np.int64)]

    def TR_of(self, ja: np.ndarray) -> np.ndarray:
        """``T(a) R`` (expected next reward, state-only reward) for indices ``ja`` (B,) -> (B, S)."""
        ja = np.asarray(ja, dtype=np.int64)
        if not self.factored:
            return self.model.T[ja] @ self.R_state
        table = self._table()
        if table is not None:
            return table[ja]
        out = np.empty((len(ja), self.S))
        for lo in range(0, len(ja), _BLOCK):
            out[lo:lo + _BLOCK] = self.T_of(ja[lo:lo + _BLOCK]) @ self.R_state
        return out

    def _table(self):
        if self._tr_table is None:
            nbytes = 8.0 * self.n_joint_actions * self.S
            if 4 * nbytes > self.budget.memory or not self.budget.fits(2 * nbytes):
                self._tr_table = False
            else:
                t = np.empty((self.n_joint_actions, self.S))
                for lo, hi, E in self.model.expectations(self.R_state):
                    t[lo:hi] = E[:, :, 0]
                self._tr_table = t
        return self._tr_table if self._tr_table is not False else None

    def O_of(self, i: int, ja: np.ndarray) -> np.ndarray:
        """Action-dependent observations split for agent i: (B,) -> (B, S', Z_i, Z_-i)."""
        return self._split_obs(self.model.O[np.asarray(ja, dtype=np.int64)], i)

    # ------------------------------------------------------------ by parts
    def trans(self, parts: np.ndarray) -> np.ndarray:
        """T(a) for joint actions ``parts`` (B, N) -> (B, S, S); computed once per distinct action."""
        ja = mixed_radix_encode(parts, self.n_actions)
        uniq, inv = np.unique(ja, return_inverse=True)
        return self.T_of(uniq)[inv.reshape(-1)]

    def reward(self, parts: np.ndarray) -> np.ndarray:
        """R(a, s) for joint actions ``parts`` (B, N) -> (B, S)."""
        return self.R_of(mixed_radix_encode(parts, self.n_actions))

    # -------------------------------------------------------- observations
    def others_counts(self) -> np.ndarray:
        """``c[s, m]``: how many of the other N-1 agents observe s in their joint observation m."""
        if self._counts is None:
            Zm = self.n_obs[0] ** (self.N - 1)
            self.budget.need_floats(2 * Zm * (self.S + self.N), "JESP: observation counts")
            parts = mixed_radix_decode(np.arange(Zm), self.n_obs[1:])
            c = np.zeros((self.S, Zm), dtype=np.int64)
            for k in range(self.N - 1):
                c[parts[:, k], np.arange(Zm)] += 1
            self._counts = c
        return self._counts

    def _split_obs(self, O: np.ndarray, i: int) -> np.ndarray:
        """(..., S', Z_joint) -> (..., S', Z_i, Z_{-i}) with the others in mixed radix."""
        lead = O.shape[:-1]
        O = O.reshape(lead + self.n_obs)
        O = np.moveaxis(O, len(lead) + i, len(lead))
        return O.reshape(lead + (self.n_obs[i], -1))

    def obs(self, i: int, parts: np.ndarray | None = None) -> np.ndarray:
        """O split for agent i: (S', Z_i, Z_-i) if action-independent, else (B, S', Z_i, Z_-i)."""
        if self.obs_dep:
            return self.O_of(i, mixed_radix_encode(parts, self.n_actions))
        key = 0 if self.exchangeable else i
        if key not in self._obs_cache:
            Zj = int(np.prod(self.n_obs))
            self.budget.need_floats(2 * Zj * self.S, "JESP: the joint observation law")
            if self.factored:
                Oz = self.model.obs_prob(mixed_radix_decode(np.arange(Zj), self.n_obs)).T
            else:
                Oz = self.model.O[0]
            self._obs_cache[key] = np.ascontiguousarray(self._split_obs(np.ascontiguousarray(Oz), key))
        return self._obs_cache[key]
