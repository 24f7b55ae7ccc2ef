"""The paper's formation Dec-POMDP (Section 4.1, Tables 1, 2, 4, Eqs. 2-5, Appendix A.1).

Kept factored: per-agent transition factors ``T_i(a_i)`` (Eq. 3) and the count-based
observation law (Table 2, Eq. 5); dense joint tables (Eq. 4) are built on demand by
:meth:`FormationModel.dense` for the solvers that need them.

Repairs of the printed Appendix A.1 follow docs/paper.md §1 (docs/model.md gives the reasons):
``Tw1(-1)`` row 6 is the mirror of row 5, ``Tw2(-1)`` drops the repeated row and the extra
leading zeros.

Generalisation to N != 3 (documented in docs/model.md):

* **Roles.** The paper defines transition factors for three roles: 1 = left wing, 2 = centre
  (in front of the reference), 3 = right wing. An agent's role comes from its formation
  place ``theta`` (measured from the East/right axis when the formation points North):
  ``cos(theta) < -eps`` -> 1, ``cos(theta) > eps`` -> 3, otherwise 2. For the paper's
  theta = (5pi/4, pi/2, -pi/4) this gives (1, 2, 3).
* **Table 2 rows.** Row ``n = N`` keeps the paper's value ``q_N`` (the probability that all
  agents see the true state); the remaining mass ``1 - q_N`` is spread over n = 1..N-1
  geometrically, ``q_n ∝ rho**(n-1)``, with the ratio ``rho`` of the paper's two lower rows
  (9, 3, 2, 2 for the four state classes). For N = 3 this reproduces Table 2 exactly, and
  for every N each column sums to one by construction (a test checks it).
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from functools import cached_property
from math import comb

import numpy as np

from .model import DecPOMDP, ModelError, ModelTooLarge, mixed_radix_decode

N_STATES = 8
N_ACTIONS = 9
STATE_NAMES = ("danger", "inside_N", "inside_S", "target_N", "target_S", "outside_N", "outside_S", "comm_loss")
#: Table 1 rewards R(s).
PAPER_REWARDS = (-100.0, 50.0, 20.0, 100.0, 40.0, 80.0, 20.0, -80.0)
#: Table 2, row n = N (probability all agents observe s'), per state class (0 | 1-4 | 5-6 | 7).
PAPER_Q_ALL = (0.9, 0.8, 0.7, 0.85)
#: Table 2, rows n = 1 and n = 2 (before division by D_n), N = 3.
PAPER_Q_LOWER = ((0.01, 0.09), (0.05, 0.15), (0.1, 0.2), (0.05, 0.1))
STATE_CLASS = np.array([0, 1, 1, 1, 1, 2, 2, 3])

#: Most agents the model holds: joint actions are numbered 0..9**N - 1 in 64-bit integers.
MAX_AGENTS = 19

ALPHA_VB = 1.0                 # m/s^2, Section 5.2
ALPHA_WB = 2 * np.pi / 100     # rad/s^2, Section 5.2


def action_betas(a) -> tuple[np.ndarray, np.ndarray]:
    """Table 4: action a <-> (beta_v, beta_w) = (a mod 3 - 1, a div 3 - 1)."""
    a = np.asarray(a)
    return a % 3 - 1, a // 3 - 1


def action_acceleration(a) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 2: (alpha_v, alpha_w) = (beta_v * alpha_vb, beta_w * alpha_wb)."""
    bv, bw = action_betas(a)
    return bv * ALPHA_VB, bw * ALPHA_WB


def _m(rows) -> np.ndarray:
    return np.array(rows, dtype=float)


_NOOP = 0.8 * np.eye(8) + (0.2 / 7) * (np.ones((8, 8)) - np.eye(8))

_TV1_NEG = _m([
    [0.2, 0.7, 0, 0.05, 0, 0.05, 0, 0],
    [0.1, 0.2, 0, 0.6, 0, 0.1, 0, 0],
    [0.6, 0.1, 0.2, 0, 0, 0, 0.1, 0],
    [0.2, 0, 0, 0.1, 0, 0.6, 0, 0.1],
    [0.1, 0.05, 0.6, 0, 0.1, 0, 0.1, 0.05],
    [0.05, 0, 0, 0, 0, 0.2, 0, 0.75],
    [0.05, 0, 0.05, 0, 0.6, 0.05, 0.2, 0.05],
    [0, 0, 0, 0, 0, 0.3, 0.3, 0.4]])
_TV1_POS = _m([
    [0.2, 0, 0.7, 0, 0.05, 0, 0.05, 0],
    [0.6, 0.2, 0.1, 0, 0, 0.1, 0, 0],
    [0.1, 0, 0.2, 0, 0.6, 0, 0.1, 0],
    [0.1, 0.6, 0.05, 0.1, 0, 0.1, 0, 0.05],
    [0.2, 0, 0, 0, 0.1, 0, 0.6, 0.1],
    [0.05, 0.05, 0, 0.6, 0.05, 0.2, 0, 0.05],
    [0.05, 0, 0, 0, 0, 0, 0.2, 0.75],
    [0, 0, 0, 0, 0, 0.3, 0.3, 0.4]])
_TW1_NEG = _m([  # row 6 repaired: mirror of row 5 (docs/paper.md §1)
    [0.2, 0.2, 0.2, 0.1, 0.1, 0.1, 0.1, 0],
    [0, 0.2, 0.1, 0.3, 0, 0.4, 0, 0],
    [0, 0.1, 0.2, 0, 0.3, 0, 0.4, 0],
    [0, 0, 0, 0.1, 0, 0.4, 0.2, 0.3],
    [0, 0, 0, 0, 0.1, 0.2, 0.4, 0.3],
    [0, 0, 0, 0, 0, 0.2, 0.1, 0.7],
    [0, 0, 0, 0, 0, 0.1, 0.2, 0.7],
    [0, 0, 0, 0, 0, 0.3, 0.3, 0.4]])
_TW1_POS = _m([
    [1, 0, 0, 0, 0, 0, 0, 0],
    [0.8, 0.1, 0, 0, 0, 0.1, 0, 0],
    [0.8, 0, 0.1, 0, 0, 0, 0.1, 0],
    [0.5, 0.3, 0, 0, 0, 0.2, 0, 0],
    [0.5, 0, 0.3, 0, 0, 0, 0.2, 0],
    [0.1, 0.5, 0, 0.1, 0, 0.2, 0, 0.1],
    [0.1, 0, 0.5, 0, 0.1, 0, 0.2, 0.1],
    [0, 0, 0, 0, 0, 0.3, 0.3, 0.4]])
_TW2_NEG = _m([  # printed row 5 (a repeat of row 4) dropped, extra leading zeros dropped
    [0.1, 0.45, 0.45, 0, 0, 0, 0, 0],
    [0, 0.2, 0, 0, 0, 0.8, 0, 0],
    [0, 0, 0.2, 0, 0, 0, 0.8, 0],
    [0, 0, 0, 0.2, 0, 0.8, 0, 0],
    [0, 0, 0, 0, 0.2, 0, 0.8, 0],
    [0, 0, 0, 0, 0, 0.3, 0, 0.7],
    [0, 0, 0, 0, 0, 0, 0.3, 0.7],
    [0, 0, 0, 0, 0, 0.3, 0.3, 0.4]])


def appendix_matrices() -> dict[tuple[str, int, int], np.ndarray]:
    """Every matrix of Appendix A.1 after repair: key (kind 'v'|'w', role 1..3, beta -1|0|1)."""
    m = {
        ("v", 1, -1): _TV1_NEG, ("v", 1, 0): _NOOP, ("v", 1, 1): _TV1_POS,
        ("v", 2, -1): _TV1_POS, ("v", 2, 0): _NOOP, ("v", 2, 1): _TV1_NEG,
        ("w", 1, -1): _TW1_NEG, ("w", 1, 0): _NOOP, ("w", 1, 1): _TW1_POS,
        ("w", 2, -1): _TW2_NEG, ("w", 2, 0): _NOOP, ("w", 2, 1): _TW2_NEG,
        ("w", 3, -1): _TW1_POS, ("w", 3, 0): _NOOP, ("w", 3, 1): _TW1_NEG,
    }
    for b in (-1, 0, 1):
        m[("v", 3, b)] = m[("v", 1, b)]
    return {k: v.copy() for k, v in m.items()}


def _normalise_rows(x: np.ndarray, what: str) -> np.ndarray:
    s = x.sum(axis=-1, keepdims=True)
    if np.any(s <= 0):
        idx = tuple(int(i) for i in np.argwhere(s[..., 0] <= 0)[0])
        raise ModelError(f"{what}: the product of factors is all-zero in row {idx}; it cannot be normalised")
    return x / s


def agent_transition_factor(role: int) -> np.ndarray:
    """Eq. 3: T_i(a_i)[s, s'] = Tv(beta_v)[s, s'] Tw(beta_w)[s, s'], rows normalised. Shape (9, 8, 8)."""
    if role not in (1, 2, 3):
        raise ModelError(f"role must be 1, 2 or 3, got {role}")
    mats = appendix_matrices()
    out = np.empty((N_ACTIONS, N_STATES, N_STATES))
    for a in range(N_ACTIONS):
        bv, bw = (int(x) for x in action_betas(a))
        out[a] = mats[("v", role, bv)] * mats[("w", role, bw)]
    return _normalise_rows(out, f"T_i for role {role}")


def role_from_theta(theta: float, eps: float = 1e-6) -> int:
    """Role of a formation place: 1 left wing, 2 centre, 3 right wing (module docstring)."""
    c = float(np.cos(theta))
    return 1 if c < -eps else (3 if c > eps else 2)


def paper_thetas() -> tuple[float, ...]:
    """Formation places of Section 5.2: (5pi/4, pi/2, -pi/4)."""
    return (5 * np.pi / 4, np.pi / 2, -np.pi / 4)


def default_thetas(n_agents: int) -> tuple[float, ...]:
    """The paper's places for N = 3; otherwise N places evenly spread, the first in front."""
    if n_agents == 3:
        return paper_thetas()
    return tuple(float(np.pi / 2 + 2 * np.pi * k / n_agents) for k in range(n_agents))


def observation_rows(n_agents: int, q_all=PAPER_Q_ALL, q_lower=PAPER_Q_LOWER) -> np.ndarray:
    """Table 2 generalised: q[n, c] for n = 0..N and state class c; row 0 is zero.

    ``q[n, c]`` is the total probability of all joint observations in which exactly ``n``
    agents see the true next state; each such joint observation has ``q[n, c] / D_n``.
    """
    if n_agents < 2:
        raise ModelError(f"n_agents must be >= 2 for the formation model, got {n_agents}")
    if n_agents > MAX_AGENTS:
        raise ModelTooLarge(_too_many(n_agents))
    q = np.zeros((n_agents + 1, 4))
    for c in range(4):
        q[n_agents, c] = q_all[c]
        lo1, lo2 = q_lower[c]
        rho = lo2 / lo1
        w = rho ** np.arange(n_agents - 1)
        q[1:n_agents, c] = (1.0 - q_all[c]) * w / w.sum()
    return q


def _too_many(n_agents: int) -> str:
    return (f"the formation model holds at most {MAX_AGENTS} agents (its 9**N joint actions are numbered "
            f"in 64-bit integers), got {n_agents}")


def d_count(n_agents: int, n: int, n_obs: int = N_STATES) -> int:
    """Eq. 5: D_n = C(N, n) (|Z| - 1)**(N - n), the number of joint observations with count n."""
    return comb(n_agents, n) * (n_obs - 1) ** (n_agents - n)


@dataclass(frozen=True)
class FormationParams:
    """Everything that defines the formation Dec-POMDP (stored in policy files)."""

    n_agents: int = 3
    roles: tuple[int, ...] = (1, 2, 3)
    discount: float = 0.9
    rewards: tuple[float, ...] = PAPER_REWARDS
    q_all: tuple[float, ...] = PAPER_Q_ALL
    q_lower: tuple[tuple[float, float], ...] = PAPER_Q_LOWER
    start_state: int = 0

    @classmethod
    def for_agents(cls, n_agents: int, thetas=None, **kw) -> "FormationParams":
        thetas = default_thetas(n_agents) if thetas is None else tuple(thetas)
        if len(thetas) != n_agents:
            raise ModelError(f"thetas: expected {n_agents} formation places, got {len(thetas)}")
        return cls(n_agents=n_agents, roles=tuple(role_from_theta(t) for t in thetas), **kw)

    def to_json(self) -> dict:
        d = asdict(self)
        d["roles"] = list(self.roles)
        d["rewards"] = list(self.rewards)
        d["q_all"] = list(self.q_all)
        d["q_lower"] = [list(x) for x in self.q_lower]
        return d

    @classmethod
    def from_json(cls, d: dict) -> "FormationParams":
        try:
            return cls(n_agents=int(d["n_agents"]), roles=tuple(int(r) for r in d["roles"]),
                       discount=float(d["discount"]), rewards=tuple(float(r) for r in d["rewards"]),
                       q_all=tuple(float(x) for x in d["q_all"]),
                       q_lower=tuple((float(a), float(b)) for a, b in d["q_lower"]),
                       start_state=int(d["start_state"]))
        except (KeyError, TypeError, ValueError) as e:
            raise ModelError(f"formation model parameters: bad or missing field ({e})") from None


class FormationModel:
    """The paper's Dec-POMDP, factored. Agent k of the model is UAV k + 1."""

    #: Refuse to build dense tables larger than this many entries.
    MAX_DENSE = 40_000_000

    def __init__(self, params: FormationParams | None = None):
        self.params = params or FormationParams()
        p = self.params
        if p.n_agents < 2:
            raise ModelError(f"n_agents must be >= 2, got {p.n_agents}")
        if p.n_agents > MAX_AGENTS:
            raise ModelTooLarge(_too_many(p.n_agents))
        if len(p.roles) != p.n_agents:
            raise ModelError(f"roles: expected {p.n_agents} roles, got {len(p.roles)}")
        if len(p.rewards) != N_STATES:
            raise ModelError(f"rewards: expected {N_STATES} values, got {len(p.rewards)}")
        if not 0 <= p.start_state < N_STATES:
            raise ModelError(f"start_state must be in 0..7, got {p.start_state}")
        if not 0 < p.discount <= 1:
            raise ModelError(f"discount must be in (0, 1], got {p.discount}")
        self.n_agents = p.n_agents
        self.discount = p.discount
        self.factors = np.stack([agent_transition_factor(r) for r in p.roles])   # (N, 9, 8, 8)
        self.q = observation_rows(p.n_agents, p.q_all, p.q_lower)               # (N+1, 4)
        self.R_state = np.asarray(p.rewards, dtype=float)
        self.b0 = np.zeros(N_STATES)
        self.b0[p.start_state] = 1.0
        self.states = STATE_NAMES
        self.name = f"formation-N{p.n_agents}"

    # sizes, same names as DecPOMDP
    n_states = N_STATES
    reward_depends_on_action = False
    obs_depends_on_action = False
    #: P(z | s') depends on the joint observation through its counts only (Table 2, Eq. 5), so it is
    #: the same for every order of the agents: one split of the observation law serves every agent.
    obs_exchangeable = True

    @property
    def n_actions(self) -> tuple[int, ...]:
        return (N_ACTIONS,) * self.n_agents

    @property
    def n_obs(self) -> tuple[int, ...]:
        return (N_STATES,) * self.n_agents

    @property
    def n_joint_actions(self) -> int:
        return N_ACTIONS ** self.n_agents

    @property
    def n_joint_obs(self) -> int:
        return N_STATES ** self.n_agents

    # -------------------------------------------------------------- factored
    def transition(self, joint_actions: np.ndarray) -> np.ndarray:
        """Eq. 4 for a batch of joint actions ``(B, N)`` -> ``(B, 8, 8)``, rows normalised."""
        ja = np.asarray(joint_actions, dtype=np.int64)
        if ja.ndim == 1:
            ja = ja[None]
        prod = np.ones((ja.shape[0], N_STATES, N_STATES))
        for k in range(self.n_agents):
            prod = prod * self.factors[k][ja[:, k]]
        return _normalise_rows(prod, "joint transition (Eq. 4)")

    def obs_prob(self, joint_obs: np.ndarray) -> np.ndarray:
        """Table 2 / Eq. 5 for a batch of joint observations ``(B, N)`` -> ``(B, 8)`` over s'."""
        z = np.asarray(joint_obs, dtype=np.int64)
        if z.ndim == 1:
            z = z[None]
        counts = (z[:, :, None] == np.arange(N_STATES)[None, None, :]).sum(axis=1)   # (B, 8)
        return self.obs_by_count[counts, np.arange(N_STATES)[None, :]]

    @cached_property
    def obs_by_count(self) -> np.ndarray:
        """``P(z | s')`` of one joint observation with ``n`` agents seeing s': shape (N+1, 8)."""
        N = self.n_agents
        out = np.zeros((N + 1, N_STATES))
        for n in range(1, N + 1):
            out[n] = self.q[n, STATE_CLASS] / d_count(N, n)
        return out

    def individual_obs_marginal(self) -> np.ndarray:
        """P(z_i | s') for one agent, shape (8 s', 8 z): the same for every agent by symmetry."""
        N = self.n_agents
        p_right = sum(n / N * self.q[n, STATE_CLASS] for n in range(1, N + 1))
        out = np.tile(((1 - p_right) / (N_STATES - 1))[:, None], (1, N_STATES))
        out[np.arange(N_STATES), np.arange(N_STATES)] = p_right
        return out

    # ----------------------------------------------------------------- dense
    @cached_property
    def _dense(self) -> DecPOMDP:
        N = self.n_agents
        A, Z = self.n_joint_actions, self.n_joint_obs
        size = A * N_STATES * N_STATES + Z * N_STATES
        if size > self.MAX_DENSE:
            raise ModelTooLarge(f"dense tables of the formation model with N = {N} agents need {size:.3g} "
                                f"entries (limit {self.MAX_DENSE:.3g}, N <= 6); JESP works on the factored model")
        T = self.factors[0]
        for k in range(1, N):
            T = (T[:, None] * self.factors[k][None]).reshape(-1, N_STATES, N_STATES)
        T = _normalise_rows(T, "joint transition (Eq. 4)")
        jo = mixed_radix_decode(np.arange(Z), self.n_obs)
        O = self.obs_prob(jo).T[None]                        # (1, S', Z)
        acts = tuple(tuple(f"a{a}" for a in range(N_ACTIONS)) for _ in range(N))
        obs = tuple(tuple(f"z{s}" for s in range(N_STATES)) for _ in range(N))
        return DecPOMDP(N, STATE_NAMES, acts, obs, T, O, self.R_state[None], self.b0, self.discount,
                        name=self.name, meta={"formation": self.params.to_json()})

    def dense(self) -> DecPOMDP:
        """The joint tables of Eqs. 4-5 as a :class:`DecPOMDP` (cached)."""
        return self._dense

    def expectations(self, V: np.ndarray, rows=None, suffix_agents: int = 5):
        """Yield ``(lo, hi, E)`` with ``E[j, s, k] = sum_s' T_{lo+j}(s, s') V[s', k]`` (Eq. 4) for every
        joint action ``lo..hi-1`` (last agent fastest), without the dense table.

        The product of the last ``m`` agents' factors is tabulated once (``9**m`` matrices); each block
        multiplies it by one prefix product of the first ``N - m`` agents, normalises the rows and
        applies ``V``. ``rows`` restricts ``s`` to those states (e.g. the support of b0).
        """
        V = np.asarray(V, dtype=float).reshape(N_STATES, -1)
        rows = np.arange(N_STATES) if rows is None else np.asarray(rows, dtype=np.int64)
        N = self.n_agents
        m = min(N, suffix_agents)
        suffix = np.ones((1, len(rows), N_STATES))
        for k in range(N - m, N):
            suffix = (suffix[:, None] * self.factors[k][None, :, rows]).reshape(-1, len(rows), N_STATES)
        block = N_ACTIONS ** m
        for p in range(N_ACTIONS ** (N - m)):
            prefix = np.ones((len(rows), N_STATES))
            for k, a in enumerate(mixed_radix_decode(p, (N_ACTIONS,) * (N - m)).tolist()):
                prefix = prefix * self.factors[k][a][rows]
            prod = suffix * prefix[None]
            tot = prod.sum(axis=2)
            if np.any(tot <= 0):
                raise ModelError("joint transition (Eq. 4): the product of factors is all-zero in a row")
            yield p * block, (p + 1) * block, (prod @ V) / tot[:, :, None]

    def fingerprint(self) -> str:
        """SHA-256 over the parameters and the factors that determine the model."""
        h = hashlib.sha256(json.dumps(self.params.to_json(), sort_keys=True).encode())
        h.update(np.round(self.factors, 12).tobytes())
        h.update(np.round(self.q, 12).tobytes())
        return h.hexdigest()


def paper_model(n_agents: int = 3, discount: float = 0.9, thetas=None) -> FormationModel:
    """The paper's model (N = 3: roles 1, 2, 3) or its documented generalisation."""
    return FormationModel(FormationParams.for_agents(n_agents, thetas, discount=discount))
