"""The guidance core's data, as named records (docs/guidance.md, "Records").

Every compiled law of Fig. 5 reads and writes these NumPy structured types by field name
(numba compiles ``rec.field`` to a fixed offset, so this costs nothing against bare arrays).
A row function's signature reads like the figure: configuration, policy, state, inputs,
outputs. The simulator holds arrays of them with the batch axis first (``B = runs x
agents``); the agent process holds a batch of one.

- :data:`CONFIG` -- one record: gains, radii, limits, method codes (from a Scenario).
- :data:`STATE` -- per agent: the memory of every block (PID, executor, integrator,
  multiplexer, heuristic).
- :data:`INPUT` -- per agent, per step: its own estimate, the virtual leader, its place.
- :data:`PEER` -- per agent and peer slot (``(B, M)``, slot m = the m-th other agent in
  index order): the freshest report held of that peer.
- :data:`OUTPUT` -- per agent, per step: the commands to the flight controller and the
  navigation signals.
- :class:`Policy` -- the compiled policy trees (a named tuple of arrays; sizes vary).

``NUMBA_DISABLE_JIT=1`` runs the same source as Python: :func:`records` then hands out
``np.recarray`` views, whose rows take the same attribute access (``st[b].pid_i[0]``).
"""
from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

_F, _I, _B = np.float64, np.int64, np.bool_

#: Fig. 5's configuration (one record; :meth:`agent.guidance.GuidanceConfig.record`)
CONFIG = np.dtype([
    ("kp_v", _F), ("kp_w", _F), ("ki_v", _F), ("ki_w", _F), ("kd_v", _F), ("kd_w", _F),
    ("d_filter_n", _F),          # Simulink's derivative filter coefficient N (1/s)
    ("alpha_vb", _F), ("alpha_wb", _F),        # Eq. 2 base accelerations
    ("decision_period", _F),     # s, one policy tree step
    ("heuristic_omega", _F), ("heuristic_dv", _F),
    ("bumpless_tau", _F),        # s, decay of the PID take-over offset
    ("r_r", _F), ("r_d", _F), ("r_p", _F), ("r_c", _F),
    ("v_min", _F), ("v_max", _F), ("omega_max", _F),   # guidance output limits
    ("method", _I),              # agent.multiplexer.METHODS index
    ("clamp", _B),               # clamping anti-windup
    ("any_missing", _B),         # comm_loss_rule = "any_missing"
    ("policy_start", _I),        # 0 command in force, 1 feed-forward
], align=True)

#: one agent's memory of every Fig. 5 block
STATE = np.dtype([
    ("agent", _I),               # index 0..N-1: the policy tree it flies
    ("pid_i", _F, (2,)), ("pid_e", _F, (2,)), ("pid_d", _F, (2,)),   # Eq. 6 (v, omega channels)
    ("pid_started", _B),
    ("ex_active", _B), ("ex_depth", _I), ("ex_q", _I), ("ex_action", _I),   # policy executor
    ("ex_elapsed", _F),
    ("integ", _F, (2,)),         # Eq. 2 integrator (v, omega)
    ("prev_cmd", _F, (2,)),      # multiplexer: the command in force (v, omega)
    ("mux_offset", _F, (2,)),    # multiplexer: PID take-over offset
    ("prev_mode", _I),           # multiplexer: mode at the previous step (-1 before the first)
    ("turn_dir", _I),            # heuristic: direction latched at take-over
], align=True)

#: one agent's inputs of one step
INPUT = np.dtype([
    ("pos", _F, (3,)),           # own position estimate x̂_i (NED)
    ("psi", _F),                 # own heading estimate ψ̂_i
    ("ref_pos", _F, (3,)),       # virtual leader x_r
    ("ref_psi", _F),             # ψ_r
    ("v_r", _F), ("omega_r", _F),   # feed-forward
    ("f", _F, (2,)),             # formation offset f_i (NE, rotated by ψ_r)
], align=True)

#: what an agent holds of one peer (peer slot m of agent i)
PEER = np.dtype([
    ("pos", _F, (3,)),           # the peer's reported position estimate x̂_j
    ("stamp", _F),               # time that report refers to (s; -inf: never heard)
    ("valid", _B),               # fresh enough to be in N_i
], align=True)

#: one agent's outputs of one step
OUTPUT = np.dtype([
    ("v_cmd", _F), ("omega_cmd", _F), ("alt_cmd", _F),   # to the flight controller
    ("e_d", _F), ("e_psi", _F),  # Algorithm 1 line 24, 25-29
    ("z", _I), ("s_s", _I),      # observation, selecting signal
    ("action", _I),              # Dec-POMDP action in force (-1: not flying)
    ("mode", _I),                # block flying (agent.multiplexer PID / POLICY / HEURISTIC)
], align=True)


class Policy(NamedTuple):
    """The agents' policy trees flattened for lookup (``flat[agent, offsets[depth] + q]``)
    and the Eq. 2 accelerations of actions -1.. (row ``action + 1``; ``horizon = 0``: none)."""
    flat: np.ndarray      # (N, n_nodes) int64
    offsets: np.ndarray   # (h,) int64
    n_obs: int
    horizon: int
    acc: np.ndarray       # (n_actions + 1, 2)


def records(a: np.ndarray) -> np.ndarray:
    """``a`` as the compiled core reads it: the structured array itself, or an
    ``np.recarray`` view when numba is disabled (attribute access in plain Python)."""
    return a.view(np.recarray) if numba.config.DISABLE_JIT else a


def empty(dtype: np.dtype, shape) -> np.ndarray:
    """A zeroed array of records of ``dtype`` (:func:`records` view)."""
    return records(np.zeros(shape, dtype))
