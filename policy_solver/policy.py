"""Deterministic policy trees (paper Section 3: pi_i maps an agent's observation history to an action).

An agent's tree for horizon h is stored level by level: ``actions[t]`` is an integer array of
length ``|Z_i| ** t`` and ``actions[t][q]`` is the action taken after the observation history
``q`` of length ``t``. A history ``(z_1, ..., z_t)`` has index ``q = sum_k z_k |Z_i|**(t-k)``
(first observation most significant), so the child of ``q`` after observing ``z`` is
``q * |Z_i| + z``. Level 0 holds the single root action.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np


def history_index(history: Sequence[int], n_obs: int) -> int:
    """Index of an observation history (first observation most significant)."""
    q = 0
    for z in history:
        z = int(z)
        if not 0 <= z < n_obs:
            raise ValueError(f"observation {z} out of range 0..{n_obs - 1}")
        q = q * n_obs + z
    return q


def history_of(index: int, length: int, n_obs: int) -> tuple[int, ...]:
    """Inverse of :func:`history_index`."""
    out = []
    for _ in range(length):
        out.append(index % n_obs)
        index //= n_obs
    return tuple(reversed(out))


@dataclass
class PolicyTree:
    """One agent's deterministic policy tree, stored level by level."""

    n_obs: int
    actions: list[np.ndarray]

    def __post_init__(self) -> None:
        self.actions = [np.asarray(a, dtype=np.int64).reshape(-1) for a in self.actions]
        for t, a in enumerate(self.actions):
            if a.shape != (self.n_obs ** t,):
                raise ValueError(f"policy tree level {t}: expected {self.n_obs ** t} actions, got {a.shape[0]}")

    @property
    def horizon(self) -> int:
        return len(self.actions)

    def action(self, history: Sequence[int]) -> int:
        """The action after ``history`` (a sequence of observation indices, length < horizon)."""
        t = len(history)
        if t >= self.horizon:
            raise ValueError(f"history of length {t} is beyond the tree's horizon {self.horizon}")
        return int(self.actions[t][history_index(history, self.n_obs)])

    def n_nodes(self) -> int:
        return sum(len(a) for a in self.actions)

    def copy(self) -> "PolicyTree":
        return PolicyTree(self.n_obs, [a.copy() for a in self.actions])

    @classmethod
    def constant(cls, n_obs: int, horizon: int, action: int = 0) -> "PolicyTree":
        return cls(n_obs, [np.full(n_obs ** t, action, dtype=np.int64) for t in range(horizon)])

    @classmethod
    def random(cls, n_obs: int, horizon: int, n_actions: int, rng: np.random.Generator) -> "PolicyTree":
        return cls(n_obs, [rng.integers(0, n_actions, n_obs ** t) for t in range(horizon)])

    def __eq__(self, other: object) -> bool:
        return (isinstance(other, PolicyTree) and self.n_obs == other.n_obs
                and self.horizon == other.horizon
                and all(np.array_equal(a, b) for a, b in zip(self.actions, other.actions)))


@dataclass
class JointPolicy:
    """One tree per agent, all of the same horizon."""

    trees: list[PolicyTree]

    def __post_init__(self) -> None:
        hs = {t.horizon for t in self.trees}
        if len(hs) != 1:
            raise ValueError(f"joint policy: trees have different horizons {sorted(hs)}")

    @property
    def horizon(self) -> int:
        return self.trees[0].horizon

    @property
    def n_agents(self) -> int:
        return len(self.trees)

    def copy(self) -> "JointPolicy":
        return JointPolicy([t.copy() for t in self.trees])

    def __eq__(self, other: object) -> bool:
        return isinstance(other, JointPolicy) and self.trees == other.trees
