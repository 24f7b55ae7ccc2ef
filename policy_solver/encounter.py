"""The pairwise encounter Dec-POMDP: who yields when two aircraft of the fleet conflict
(docs/safety.md; the agent flies it with agent/safe/encounter.py).

Two agents, roles by fleet index. States, observations and actions are those of
agent/safe/encounter.py (9 geometry classes seen from role 0; each agent observes its own class
estimate and the peer's last broadcast advisory; 5 advisories: clear, ahead, behind, right,
layer). The model:

- **Transitions** ``T[a, s, s']``: estimated by Monte Carlo in the compiled simulator with the
  barrier filter on (``tools/encounter_model.py``: pairs started in each class, each joint
  advisory flown for one decision period); ``clear`` and ``nmac`` are absorbing. The counts are
  stored with the policy so the model can be rebuilt and checked.
- **Observations** ``O[a, s', z]``: each agent's class is right with probability ``p_class``
  (else one of the other classes, uniformly), the peer's advisory (its action ``a_j``) arrives
  with probability ``p_link`` (else "none") — Sec. 5.6's 10 % loss by default.
- **Rewards** ``R[a, s]``: a near mid-air collision (``nmac``) costs ``nmac``; every step in an
  encounter costs ``step``, more when the barrier blocks the pair (``blocked``: side by side or
  in trail, each pulled beyond the other, a barrier alone never resolves it: Grover et al.) and
  when level (``level``: the symmetric geometry in which nobody yields); an advisory costs ``maneuver`` (an
  altitude change ``vertical`` more); advisories that are incompatible for the pair (both ahead,
  both behind: the symmetric choices that resolve nothing) cost
  ``incompatible`` (``layer`` is compatible with itself: the higher climbs, the lower descends).
- ``b0``: uniform over the six encounter classes (the situation at the onset of an alert).
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from .model import DecPOMDP

STATES = ("clear", "level", "ahead", "behind", "level-blocked", "ahead-blocked", "behind-blocked",
          "vertical", "nmac")
ACTIONS = ("clear", "ahead", "behind", "right", "layer")
SYMBOLS = ("none",) + ACTIONS
CLEAR, NMAC, VERTICAL = 0, 8, 7
ENCOUNTER = (1, 2, 3, 4, 5, 6)
BLOCKED = (4, 5, 6)
LEVEL = (1, 4)
INCOMPATIBLE = {("ahead", "ahead"), ("behind", "behind")}
SHIPPED = "encounter.json"


@dataclass(frozen=True)
class EncounterParams:
    """Rewards and sensing of the encounter model (module docstring)."""
    nmac: float = -1000.0
    step: float = -1.0
    level: float = -2.0
    blocked: float = -2.0
    vertical_state: float = -0.5
    maneuver: float = -0.2
    vertical: float = -0.5
    incompatible: float = -10.0
    p_class: float = 0.95
    p_link: float = 0.9
    discount: float = 0.95


def transitions_from_counts(counts: np.ndarray) -> np.ndarray:
    """``T (25, 9, 9)`` from Monte Carlo counts ``(25, 9, 9)``: rows normalised; a row with no
    samples stays where it is; ``clear`` and ``nmac`` absorbing."""
    c = np.asarray(counts, dtype=float)
    n = c.sum(axis=2, keepdims=True)
    T = np.where(n > 0, c / np.where(n > 0, n, 1.0), 0.0)
    for s in range(len(STATES)):
        empty = n[:, s, 0] == 0
        T[empty, s, :] = 0.0
        T[empty, s, s] = 1.0
    for s in (CLEAR, NMAC):
        T[:, s, :] = 0.0
        T[:, s, s] = 1.0
    return T


def encounter_model(counts, params: EncounterParams = EncounterParams()) -> DecPOMDP:
    """The encounter Dec-POMDP (module docstring) from Monte Carlo transition counts."""
    nS, nA = len(STATES), len(ACTIONS)
    T = transitions_from_counts(counts)
    # per agent: P(z_i | a_other, s') = P(class | s') P(symbol | a_other)
    cls = np.full((nS, nS), (1.0 - params.p_class) / (nS - 1))
    np.fill_diagonal(cls, params.p_class)                      # cls[s', class]
    sym = np.zeros((nA, len(SYMBOLS)))
    sym[:, 0] = 1.0 - params.p_link
    sym[np.arange(nA), 1 + np.arange(nA)] = params.p_link      # sym[a_other, symbol]
    zi = (cls[None, :, :, None] * sym[:, None, None, :]).reshape(nA, nS, nS * len(SYMBOLS))   # [a_other, s', z_i]
    # O[a0 nA + a1, s', z0 |Z| + z1] = P(z0 | a1, s') P(z1 | a0, s'): each agent hears the other's advisory
    O = np.einsum("bsz,asy->abszy", zi, zi).reshape(nA * nA, nS, -1)
    R = np.zeros((nA * nA, nS))
    for a0 in range(nA):
        for a1 in range(nA):
            a = a0 * nA + a1
            r = np.zeros(nS)
            r[NMAC] = params.nmac
            r[list(ENCOUNTER)] += params.step
            r[list(BLOCKED)] += params.blocked
            r[list(LEVEL)] += params.level
            r[VERTICAL] += params.vertical_state
            for ak in (ACTIONS[a0], ACTIONS[a1]):
                if ak != "clear":
                    r += params.maneuver + (params.vertical if ak == "layer" else 0.0)
            if (ACTIONS[a0], ACTIONS[a1]) in INCOMPATIBLE:
                r[list(ENCOUNTER)] += params.incompatible
            R[a] = r
    b0 = np.zeros(nS)
    b0[list(ENCOUNTER)] = 1.0 / len(ENCOUNTER)
    obs = tuple(f"{s}/{y}" for s in STATES for y in SYMBOLS)
    return DecPOMDP(2, STATES, (ACTIONS, ACTIONS), (obs, obs), T, O, R, b0, discount=params.discount,
                    name="encounter", meta={"kind": "encounter", "params": asdict(params),
                                            "counts": np.asarray(counts, dtype=np.int64).tolist()})


def shipped_path() -> Path:
    return Path(str(resources.files("policy_solver") / "data" / SHIPPED))


def load_encounter_policy(path=None):
    """The encounter policy (``JointPolicy``) of a policy file (default: the shipped one),
    checked against the model rebuilt from the counts and parameters the file carries."""
    from .policy_file import PolicyFileError, load_policy

    p = Path(path) if path is not None else shipped_path()
    try:
        doc = json.loads(p.read_text())
        enc = doc["settings"]["encounter"]
        model = encounter_model(np.asarray(enc["counts"]), EncounterParams(**enc["params"]))
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise PolicyFileError(f"encounter policy {str(p)!r}: {type(e).__name__}: {e}") from None
    policy, _ = load_policy(p, model)
    return policy
