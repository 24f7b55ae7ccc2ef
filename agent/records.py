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
- :data:`PAIR` -- per agent and peer slot (``(B, M)``): the advisory latched against it.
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
    # --- the safe guidance (docs/safety.md; agent/safe/tracking.py, barrier.py, sense.py, reconfig.py)
    ("tracking", _I),            # 0 Algorithm 1 lines 23-29, 1 look-ahead law
    ("lookahead", _F),           # m, look-ahead distance of the look-ahead law
    ("filter", _B),              # the barrier filter after the multiplexer
    ("sense", _I),               # 0 none, 1 rules of the air, 2 Dec-POMDP advisories
    ("plan", _B),                # planned reconfigurations (altitude layers)
    ("layer_keep", _B),          # an unheard mover's layer is kept v_sep clear everywhere (agent/safe/barrier.py layer_row)
    ("stale_plan", _B),          # a stale report grown past the plan's prediction is replaced by it (agent/safe/barrier.py by_plan)
    ("d_safe", _F),              # m, D_s: separation the barrier keeps (horizontal)
    ("v_sep", _F),               # m, vertical separation that exempts a pair
    ("a_acc", _F), ("a_dec", _F),   # m/s^2, guaranteed along-track acceleration / deceleration
    ("a_lat", _F),               # m/s^2, guaranteed lateral acceleration (bank-limited, lag-derated)
    ("bank_max", _F),            # rad, the autopilot's bank limit (the filter's lateral box)
    ("tau_v", _F),               # s, the autopilot's airspeed-hold time constant
    ("gamma", _F),               # 1/s, barrier class-K gain
    ("t_pred", _F),              # s, prediction over the roll lag and the link delay
    ("fresh_age", _F),           # s, a peer report younger than this shares responsibility
    ("max_age", _F),             # s, a report older than this is not used by the filter
    ("a_peer", _F),              # m/s^2, a stale peer's reachable set grows as a_peer age^2 / 2
    ("alert_miss", _F),          # m, alert when the predicted miss is below this ...
    ("alert_time", _F),          # s, ... within this time
    ("clear_range", _F),         # m, an opening pair beyond this clears its advisory
    ("kappa", _F),               # m/s^2, advisory acceleration
    ("sense_tie", _F),           # m^2/s, |L| below this is a tie (rules of the air)
    ("layer_h", _F),             # m, altitude step of an advisory layer
    ("alt_tol", _F),             # m, "at its layer" tolerance of the plan
    ("k_h", _F),                 # 1/s, the altitude hold's climb-rate gain (climb rate = k_h x altitude error)
    ("tau_h", _F),               # s, the altitude hold's climb-rate time constant
    ("climb_rate", _F),          # m/s, the climb / descent rate the filter may command (its vertical box)
    ("a_vert", _F),              # m/s^2, guaranteed vertical acceleration (the vertical barrier's authority)
    ("handover", _F),            # m/s, both barriers of a pair are enforced while |h_H - h_V| is below this
    ("arrive_tol", _F),          # m, a mover at most this far from its new place may descend
    ("predict_silent", _B),      # a peer unheard past max_age is predicted on its planned place
    ("silent_radius", _F),       # m, how far from its place such a peer may be (added to d_safe)
    ("traffic_last", _B),        # an infeasible program keeps the fleet's pairs first, traffic after
    ("traffic_cone", _B),        # traffic pairs: the collision-cone barrier besides the braking-distance one
    ("cone_bias", _F),           # m, the cone's disk moved away from agent i and widened by this (a side is kept)
    ("predict_turn", _B),        # traffic turning (PEER.turn) is predicted on its turn, not on a straight line
    ("traffic_vertical", _B),    # an encounter with traffic (alert_miss / alert_time) also enforces its vertical barrier
    ("uncoop", _I),              # bit j: fleet member j flies a method without this filter (the whole responsibility, no advisories)
], align=True)

#: one agent's memory of every Fig. 5 block
STATE = np.dtype([
    ("agent", _I),               # index 0..N-1: the policy tree it flies
    ("cfg", _I),                 # the CONFIG row it flies (a fleet whose members fly different methods has one per method)
    ("pid_i", _F, (2,)), ("pid_e", _F, (2,)), ("pid_d", _F, (2,)),   # Eq. 6 (v, omega channels)
    ("pid_started", _B),
    ("ex_active", _B), ("ex_depth", _I), ("ex_q", _I), ("ex_action", _I),   # policy executor
    ("ex_elapsed", _F),
    ("integ", _F, (2,)),         # Eq. 2 integrator (v, omega)
    ("prev_cmd", _F, (2,)),      # multiplexer: the command in force (v, omega)
    ("mux_offset", _F, (2,)),    # multiplexer: PID take-over offset
    ("prev_mode", _I),           # multiplexer: mode at the previous step (-1 before the first)
    ("turn_dir", _I),            # heuristic: direction latched at take-over
    ("plan_id", _I),             # reconfiguration in force (-1: none yet)
    ("plan_phase", _I),          # 0 settled (on its place, at the formation's altitude), 1 climbing on its old place, 2 in transit
    ("safe_cmd", _F, (2,)),      # the barrier filter's last output (v, omega)
], align=True)

#: what one agent keeps about one peer (peer slot m of agent i): the latched advisory
PAIR = np.dtype([
    ("alert", _B),               # an encounter is declared with this peer
    ("sense", _I),               # latched sense of the relative rotation (+1 / -1; 0 none)
    ("advisory", _I),            # own advisory against this peer (agent.safe.sense codes)
    ("t_alert", _F),             # s since the alert
    ("ex_depth", _I), ("ex_q", _I), ("ex_elapsed", _F),   # the encounter policy's place in its tree
    ("ct", _F), ("cn", _F), ("b", _F),   # the barrier's half-plane of this step: ct a_t + cn a_n >= b
    ("b_relaxed", _F),           # scratch: b with the traffic's rows relaxed (agent/safe/traffic.py fleet_first)
    ("h", _F),                   # the horizontal barrier value of this step (m/s; inf: report unusable)
    ("cz", _F), ("bz", _F),      # the vertical barrier's half-line of this step: cz a_z >= bz
    ("hv", _F),                  # the vertical barrier value of this step (m/s; inf: report unusable)
    ("enforce", _I),             # barriers enforced this step: bit 0 horizontal, bit 1 vertical
    ("blocked", _B),             # the upstream command violated this pair's horizontal barrier at the last step
    ("side", _F),                # traffic: the side of its relative line latched for the collision cone (+1 right, -1 left; 0 none)
    ("vsense", _F),              # traffic: the vertical sense latched for its encounter (+1 stay above it, -1 below; 0 none)
], align=True)

#: one agent's inputs of one step
INPUT = np.dtype([
    ("t", _F),                   # guidance time (s)
    ("pos", _F, (3,)),           # own position estimate x̂_i (NED)
    ("vel", _F, (3,)),           # own velocity estimate (NED, m/s)
    ("psi", _F),                 # own heading estimate ψ̂_i
    ("ref_pos", _F, (3,)),       # virtual leader x_r
    ("ref_psi", _F),             # ψ_r
    ("v_r", _F), ("omega_r", _F),   # feed-forward
    ("f", _F, (2,)),             # formation offset f_i (NE, rotated by ψ_r) of the place in force
    ("f_old", _F, (2,)),         # the place before the last reconfiguration
    ("layer", _F),               # m, this agent's altitude layer for that reconfiguration
    ("change", _I),              # index of that reconfiguration (-1: none yet)
    ("t_go", _F),                # s, when its transit may start (after every climb)
    ("blockers", _I),            # bit j: fleet member j may be in this agent's descent column (plan); unheard, it holds the descent
    ("wind", _F, (3,)),          # the autopilot's wind estimate (NED, m/s): air velocity = vel - wind
], align=True)

#: what an agent holds of one peer (peer slot m of agent i)
PEER = np.dtype([
    ("pos", _F, (3,)),           # the peer's reported position estimate x̂_j
    ("vel", _F, (3,)),           # its reported velocity (NED, m/s)
    ("advisory", _I),            # the advisory it holds against me (agent.safe.sense codes; 0: none, or lost)
    ("stamp", _F),               # time that report refers to (s; -inf: never heard)
    ("valid", _B),               # fresh enough to be in N_i
    ("adsb", _B),                # that report came by ADS-B, not the peer radio (no shared responsibility, no advisory)
    ("traffic", _B),             # the slot is no fleet member: an aircraft heard by ADS-B only (only the barrier reads it)
    ("turn", _F),                # rad/s, + right: its turn rate from its last two ADS-B reports (traffic; agent/traffic.py turn_rate)
    # --- the plan's prediction of the peer (agent.inputs.fill_input; the filter's when the report is too old)
    ("plan_pos", _F, (3,)),      # where the plan holds the peer now: its place, at the formation's altitude (NED)
    ("plan_vel", _F, (3,)),      # that place's velocity (NED, m/s)
    ("plan_on", _B),             # the plan holds the peer on that place now (not in a transit of its own)
    ("plan_layer", _F),          # the peer's layer in the change in force (m above the formation's altitude; 0: none)
    ("plan_old", _F, (3,)),      # its position before that change (its old place, at the formation's altitude, NED)
    ("plan_old_vel", _F, (3,)),  # that old place's velocity (NED, m/s)
], align=True)

#: PEER rows an agent process holds after its fleet's, for aircraft outside the fleet (ADS-B only)
TRAFFIC_SLOTS = 4

#: advisories one broadcast carries at most (one per peer in an encounter; docs/interfaces.md, "Advisories")
ADV_SLOTS = 16

#: one agent's outputs of one step
OUTPUT = np.dtype([
    ("v_cmd", _F), ("omega_cmd", _F), ("alt_cmd", _F),   # to the flight controller
    ("e_d", _F), ("e_psi", _F),  # Algorithm 1 line 24, 25-29
    ("z", _I), ("s_s", _I),      # observation, selecting signal
    ("action", _I),              # Dec-POMDP action in force (-1: not flying)
    ("mode", _I),                # block flying (agent.multiplexer PID / POLICY / HEURISTIC)
    ("filtered", _B),            # a barrier constraint was active: the filter changed the command
    ("feasible", _B),            # the filter's program had a solution (False: the least-violation fallback acted)
    ("violation", _F),           # m/s^2, the fallback's worst constraint shortfall (0 when feasible)
    ("n_alert", _I),             # encounters declared
    ("h_min", _F),               # smallest 3-D barrier value max(h_H, h_V) over the peers (m/s; inf: none)
    ("n_adv", _I),               # advisories in force to broadcast (agent.safe.sense): the first n_adv of ...
    ("adv_slot", _I, (ADV_SLOTS,)),   # ... the peer slot each is against ...
    ("adv_code", _I, (ADV_SLOTS,)),   # ... and its code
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
