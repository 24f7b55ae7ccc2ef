"""A general finite-horizon Dec-POMDP (paper Section 3, the tuple {N, S, A_i, T, R, Z_i, O, h, gamma}).

Conventions used by every solver in this package:

* Joint actions and joint observations are indexed in mixed radix with the **last agent's
  index varying fastest** (the MADP Toolbox convention), see :meth:`DecPOMDP.joint_action`.
* ``T`` has shape ``(|A|, |S|, |S|)``: ``T[a, s, s'] = P(s' | s, a)``.
* ``O`` has shape ``(|A| or 1, |S|, |Z|)``: ``O[a, s', z] = P(z | a, s')``. A leading axis of
  length 1 means the observation law does not depend on the action (true of the paper's model).
* ``R`` has shape ``(|A| or 1, |S|)``: ``R[a, s]`` is the reward of taking ``a`` in ``s``.
  A leading axis of length 1 means the reward depends on the state only (the paper's R(s)).
* ``b0`` is the start distribution, ``discount`` is gamma. The horizon is a solver argument.

The object validates itself on construction and raises :class:`ModelError` with a message that
names the offending array, index and value.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

ATOL = 1e-6


class ModelError(ValueError):
    """A Dec-POMDP that is not well formed; the message names what is wrong."""


class ModelTooLarge(ModelError, MemoryError):
    """A table the model refuses to build (its size is over a documented limit); one-line message."""


def mixed_radix_decode(index: np.ndarray | int, radices: tuple[int, ...]) -> np.ndarray:
    """Joint index -> per-agent indices, last agent fastest. Returns shape ``(..., N)``."""
    index = np.asarray(index, dtype=np.int64)
    out = np.empty(index.shape + (len(radices),), dtype=np.int64)
    rem = index.copy()
    for k in range(len(radices) - 1, -1, -1):
        out[..., k] = rem % radices[k]
        rem = rem // radices[k]
    return out


def mixed_radix_encode(parts: np.ndarray, radices: tuple[int, ...]) -> np.ndarray:
    """Per-agent indices ``(..., N)`` -> joint index, last agent fastest."""
    parts = np.asarray(parts, dtype=np.int64)
    idx = np.zeros(parts.shape[:-1], dtype=np.int64)
    for k, r in enumerate(radices):
        idx = idx * r + parts[..., k]
    return idx


@dataclass
class DecPOMDP:
    """A finite Dec-POMDP with dense tables (see the module docstring for shapes)."""

    n_agents: int
    states: tuple[str, ...]
    actions: tuple[tuple[str, ...], ...]
    observations: tuple[tuple[str, ...], ...]
    T: np.ndarray
    O: np.ndarray
    R: np.ndarray
    b0: np.ndarray
    discount: float = 1.0
    name: str = "dec-pomdp"
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.states = tuple(str(s) for s in self.states)
        self.actions = tuple(tuple(str(a) for a in ai) for ai in self.actions)
        self.observations = tuple(tuple(str(o) for o in oi) for oi in self.observations)
        self.T = np.asarray(self.T, dtype=float)
        self.O = np.asarray(self.O, dtype=float)
        self.R = np.asarray(self.R, dtype=float)
        self.b0 = np.asarray(self.b0, dtype=float)
        self.discount = float(self.discount)
        self.validate()

    # ----------------------------------------------------------------- sizes
    @property
    def n_states(self) -> int:
        return len(self.states)

    @property
    def n_actions(self) -> tuple[int, ...]:
        return tuple(len(a) for a in self.actions)

    @property
    def n_obs(self) -> tuple[int, ...]:
        return tuple(len(o) for o in self.observations)

    @property
    def n_joint_actions(self) -> int:
        return int(np.prod(self.n_actions))

    @property
    def n_joint_obs(self) -> int:
        return int(np.prod(self.n_obs))

    @property
    def reward_depends_on_action(self) -> bool:
        return self.R.shape[0] != 1

    @property
    def obs_depends_on_action(self) -> bool:
        return self.O.shape[0] != 1

    # ------------------------------------------------------------- indexing
    def joint_action(self, parts) -> np.ndarray:
        """Per-agent action indices ``(..., N)`` -> joint action index."""
        return mixed_radix_encode(parts, self.n_actions)

    def individual_actions(self, ja) -> np.ndarray:
        """Joint action index -> per-agent indices ``(..., N)``."""
        return mixed_radix_decode(ja, self.n_actions)

    def joint_obs(self, parts) -> np.ndarray:
        return mixed_radix_encode(parts, self.n_obs)

    def individual_obs(self, jo) -> np.ndarray:
        return mixed_radix_decode(jo, self.n_obs)

    def obs_matrix(self, ja: int) -> np.ndarray:
        """``P(z | a, s')`` for joint action ``ja`` as an ``(|S|, |Z|)`` array."""
        return self.O[ja if self.obs_depends_on_action else 0]

    def reward_vector(self, ja: int) -> np.ndarray:
        return self.R[ja if self.reward_depends_on_action else 0]

    @cached_property
    def R_full(self) -> np.ndarray:
        """Reward broadcast to ``(|A|, |S|)``."""
        return np.broadcast_to(self.R, (self.n_joint_actions, self.n_states))

    # ----------------------------------------------------------- validation
    def validate(self) -> None:
        """Check shapes and stochasticity; raise ModelError naming the first problem."""
        if self.n_agents < 1:
            raise ModelError(f"n_agents must be >= 1, got {self.n_agents}")
        if len(self.actions) != self.n_agents:
            raise ModelError(f"actions: expected one list per agent ({self.n_agents}), got {len(self.actions)}")
        if len(self.observations) != self.n_agents:
            raise ModelError(
                f"observations: expected one list per agent ({self.n_agents}), got {len(self.observations)}")
        for k, a in enumerate(self.actions):
            if len(a) == 0:
                raise ModelError(f"actions: agent {k} has no actions")
        for k, o in enumerate(self.observations):
            if len(o) == 0:
                raise ModelError(f"observations: agent {k} has no observations")
        S, A, Z = self.n_states, self.n_joint_actions, self.n_joint_obs
        if S == 0:
            raise ModelError("states: the model has no states")
        if self.T.shape != (A, S, S):
            raise ModelError(f"T: expected shape {(A, S, S)}, got {self.T.shape}")
        if self.O.shape not in ((A, S, Z), (1, S, Z)):
            raise ModelError(f"O: expected shape {(A, S, Z)} or {(1, S, Z)}, got {self.O.shape}")
        if self.R.shape not in ((A, S), (1, S)):
            raise ModelError(f"R: expected shape {(A, S)} or {(1, S)}, got {self.R.shape}")
        if self.b0.shape != (S,):
            raise ModelError(f"start: expected {S} probabilities, got shape {self.b0.shape}")
        if not (0.0 < self.discount <= 1.0):
            raise ModelError(f"discount must be in (0, 1], got {self.discount}")
        for arr, label in ((self.T, "T"), (self.O, "O"), (self.R, "R"), (self.b0, "start")):
            if not np.all(np.isfinite(arr)):
                bad = np.argwhere(~np.isfinite(arr))[0]
                raise ModelError(f"{label}: non-finite entry at index {tuple(int(i) for i in bad)}")
        for arr, label in ((self.T, "T"), (self.O, "O"), (self.b0, "start")):
            if np.any(arr < -ATOL):
                bad = np.argwhere(arr < -ATOL)[0]
                raise ModelError(f"{label}: negative probability {arr[tuple(bad)]:.6g} at index "
                                 f"{tuple(int(i) for i in bad)}")
        if abs(self.b0.sum() - 1.0) > ATOL:
            raise ModelError(f"start: probabilities sum to {self.b0.sum():.6g}, not 1")
        for table, sums, what in ((self.T, "T", "row for joint action {a} {joint}, state {s} ({name})"),
                                  (self.O, "O", "distribution for joint action {a}, next state {s} ({name})")):
            total = table.sum(axis=2)
            bad = np.argwhere(np.abs(total - 1.0) > ATOL)
            if len(bad):
                a, s = (int(x) for x in bad[0])
                where = what.format(a=a, s=s, name=self.states[s],
                                    joint=self.describe_joint_action(a) if sums == "T" else "")
                raise ModelError(f"{sums}: {where} sums to {total[a, s]:.6g}, not 1")

    def describe_joint_action(self, ja: int) -> str:
        parts = self.individual_actions(ja)
        return "(" + ", ".join(self.actions[k][int(p)] for k, p in enumerate(parts)) + ")"

    # --------------------------------------------------------------- identity
    def fingerprint(self) -> str:
        """SHA-256 over sizes, names and tables: two models with equal fingerprints are equal."""
        h = hashlib.sha256()
        head = {"n_agents": self.n_agents, "states": self.states, "actions": self.actions,
                "observations": self.observations, "discount": round(self.discount, 12)}
        h.update(json.dumps(head, sort_keys=True).encode())
        for arr in (self.T, self.O, self.R, self.b0):
            h.update(str(arr.shape).encode())
            h.update(np.ascontiguousarray(np.round(arr, 10)).tobytes())
        return h.hexdigest()

    def with_discount(self, discount: float) -> "DecPOMDP":
        """A copy with another discount (the published optima use discount 1)."""
        return DecPOMDP(self.n_agents, self.states, self.actions, self.observations, self.T, self.O,
                        self.R, self.b0, discount, self.name, dict(self.meta))

    def dense(self) -> "DecPOMDP":
        """This model with dense tables (identity for a dense model; factored models override)."""
        return self

    def expectations(self, V: np.ndarray, rows=None, block: int = 1 << 16):
        """Yield ``(lo, hi, E)`` with ``E[j, s, k] = sum_s' T[lo + j, s, s'] V[s', k]`` for every joint
        action in blocks (``rows``: only those states ``s``); the factored model streams the same."""
        V = np.asarray(V, dtype=float).reshape(self.n_states, -1)
        T = self.T if rows is None else self.T[:, rows]
        for lo in range(0, self.n_joint_actions, block):
            hi = min(self.n_joint_actions, lo + block)
            yield lo, hi, T[lo:hi] @ V

    def n_joint_policies(self, horizon: int) -> float:
        """prod_i |A_i| ** ((|Z_i|**h - 1) / (|Z_i| - 1)) (paper Eq. 7, exact form), as a float."""
        total = 0.0
        for a, z in zip(self.n_actions, self.n_obs):
            nodes = horizon if z == 1 else (z ** horizon - 1) // (z - 1)
            total += nodes * np.log10(a)
        return float(10.0 ** total) if total < 308 else float("inf")
