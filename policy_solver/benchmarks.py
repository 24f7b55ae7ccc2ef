"""Standard Dec-POMDP benchmarks built from their published descriptions.

* :func:`dectiger` -- the decentralized tiger problem of Nair, Tambe, Yokoo, Pynadath and
  Marsella, "Taming Decentralized POMDPs", IJCAI 2003, Section 3.
* :func:`broadcast_channel` -- the two-node broadcast channel of Hansen, Bernstein and
  Zilberstein, "Dynamic Programming for Partially Observable Stochastic Games", AAAI 2004,
  Section 5 (with the arrival probabilities, observation noise and names of the MADP Toolbox
  file ``broadcastChannel.dpomdp``).

Both use the names and orderings of the MADP Toolbox ``.dpomdp`` files, so that a model built
here and the same problem read from MADP's file have equal :meth:`DecPOMDP.fingerprint`
(``tests/test_dpomdp_io.py`` checks it when ``../shared/dpomdp`` is present). The same models
are shipped as ``policy_solver/problems/*.dpomdp`` and loaded by :func:`load_problem`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .model import DecPOMDP

PROBLEM_DIR = Path(__file__).resolve().parent / "problems"
#: Shipped problem names -> file names in :data:`PROBLEM_DIR`.
SHIPPED = {"dectiger": "dectiger.dpomdp", "broadcastChannel": "broadcastChannel.dpomdp"}


def dectiger(discount: float = 1.0) -> DecPOMDP:
    """Dec-Tiger (Nair et al. 2003).

    Two agents face two doors; a tiger is behind one (state ``tiger-left`` / ``tiger-right``,
    uniform start). Actions ``listen``, ``open-left``, ``open-right``.

    * If both listen the state is unchanged and each agent independently hears the tiger on
      the correct side with probability 0.85 (so the joint observation has probability
      0.85^2 = 0.7225, 0.85 * 0.15 = 0.1275 or 0.15^2 = 0.0225).
    * If any agent opens a door the problem resets: the next state is uniform and the
      observations are uninformative (each joint observation 0.25).
    * Rewards: both listen -2; both open the tiger's door -50; both open the other door +20;
      they open different doors -100; one opens the tiger's door while the other listens -101;
      one opens the other door while the other listens +9.
    """
    states = ("tiger-left", "tiger-right")
    acts = ("listen", "open-left", "open-right")
    obs = ("hear-left", "hear-right")
    LISTEN = 0
    n_a = len(acts)
    A = n_a * n_a
    T = np.full((A, 2, 2), 0.5)
    T[LISTEN * n_a + LISTEN] = np.eye(2)
    O = np.full((A, 2, 4), 0.25)
    hear_correct = np.array([[0.85, 0.15], [0.15, 0.85]])       # [tiger side, heard side]
    O[LISTEN * n_a + LISTEN] = np.einsum("si,sj->sij", hear_correct, hear_correct).reshape(2, 4)

    def single(a: int, s: int) -> str:
        """What one agent's action means in state s: listen / tiger door / other door."""
        if a == LISTEN:
            return "listen"
        return "tiger" if a - 1 == s else "gold"          # open-left = 1 is door 0 (left)

    table = {("listen", "listen"): -2.0, ("tiger", "tiger"): -50.0, ("gold", "gold"): 20.0,
             ("tiger", "gold"): -100.0, ("gold", "tiger"): -100.0,
             ("tiger", "listen"): -101.0, ("listen", "tiger"): -101.0,
             ("gold", "listen"): 9.0, ("listen", "gold"): 9.0}
    R = np.empty((A, 2))
    for a1 in range(n_a):
        for a2 in range(n_a):
            for s in range(2):
                R[a1 * n_a + a2, s] = table[(single(a1, s), single(a2, s))]
    return DecPOMDP(2, states, (acts, acts), (obs, obs), T, O, R, np.full(2, 0.5), discount,
                    name="dectiger", meta={"source": "Nair et al. 2003 (IJCAI), Section 3"})


def broadcast_channel(discount: float = 1.0, p_arrival=(0.9, 0.1), p_hear: float = 0.9) -> DecPOMDP:
    """Broadcast Channel (Hansen, Bernstein and Zilberstein 2004).

    Two nodes share a channel. State ``Sab``: ``a`` = 1 when node 1 holds a message, ``b`` for
    node 2; start ``S11``. Actions ``send`` / ``wait``. After the step a node's buffer is empty
    if it sent (successfully or in a collision, where the messages are lost), and an empty
    buffer receives a new message with probability ``p_arrival[i]`` (0.9 and 0.1). Reward 1 when
    exactly one node sends and it holds a message, else 0. Each node independently observes
    ``Collision`` after (send, send) and ``No-Collision`` otherwise, correctly with probability
    ``p_hear`` = 0.9; observations do not depend on the state.
    """
    states = ("S00", "S01", "S10", "S11")        # index = 2 * has1 + has2
    acts = ("send", "wait")
    obs = ("Collision", "No-Collision")
    SEND = 0
    T = np.zeros((4, 4, 4))
    O = np.zeros((4, 4, 4))
    R = np.zeros((4, 4))
    for a1 in range(2):
        for a2 in range(2):
            ja = a1 * 2 + a2
            collision = a1 == SEND and a2 == SEND
            p_right = np.array([p_hear, 1 - p_hear]) if collision else np.array([1 - p_hear, p_hear])
            O[ja] = np.outer(p_right, p_right).ravel()[None, :]
            for s in range(4):
                has = (s // 2, s % 2)
                sent = (a1 == SEND, a2 == SEND)
                p_next = []                          # P(buffer i full after the step)
                for i in range(2):
                    keep = has[i] and not sent[i]
                    p_next.append(1.0 if keep else p_arrival[i])
                for s2 in range(4):
                    h2 = (s2 // 2, s2 % 2)
                    T[ja, s, s2] = np.prod([p if h else 1 - p for p, h in zip(p_next, h2)])
                if sent[0] != sent[1]:
                    R[ja, s] = float(has[0] if sent[0] else has[1])
    b0 = np.array([0.0, 0.0, 0.0, 1.0])
    return DecPOMDP(2, states, (acts, acts), (obs, obs), T, O, R, b0, discount, name="broadcastChannel",
                    meta={"source": "Hansen, Bernstein & Zilberstein 2004 (AAAI), Section 5"})


_BUILDERS = {"dectiger": dectiger, "broadcastChannel": broadcast_channel}


def load_problem(name_or_path) -> DecPOMDP:
    """A shipped problem by name (``dectiger``, ``broadcastChannel``) or a ``.dpomdp`` file path.

    Raises :class:`~policy_solver.dpomdp_io.DpomdpError` naming the argument and the known names
    when it is neither.
    """
    from .dpomdp_io import DpomdpError, read_dpomdp

    key = str(name_or_path)
    if key in SHIPPED:
        return read_dpomdp(PROBLEM_DIR / SHIPPED[key])
    path = Path(key)
    if path.is_file():
        return read_dpomdp(path)
    raise DpomdpError(f"problem {key!r}: not a shipped problem ({', '.join(sorted(SHIPPED))}) "
                      f"and no such file")


def write_shipped(directory: Path = PROBLEM_DIR) -> None:
    """(Re)write ``problems/*.dpomdp`` from the Python constructions (maintainers only)."""
    from .dpomdp_io import write_dpomdp

    directory.mkdir(parents=True, exist_ok=True)
    for key, build in _BUILDERS.items():
        m = build()
        write_dpomdp(m, directory / SHIPPED[key],
                     f"{m.meta['source']}.\nGenerated by policy_solver.benchmarks.write_shipped(); do not edit.")
