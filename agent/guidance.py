"""The guidance system of Fig. 5, composed: navigation -> (PID | policy + integrator |
heuristic) -> multiplexer, for a batch of agents (docs/interfaces.md, docs/guidance.md).

Methods (``GuidanceConfig.method``): ``hybrid`` (the paper: policy when s_s = -1, PID
otherwise), ``pid`` (PID only), ``heuristic`` (Sec. 5.3 heuristic when s_s = -1), ``decpomdp``
(the [17] baseline: the policy acts all the time, restarting its tree at the horizon).

The PID runs at every step whatever the mode (Fig. 5 runs the blocks in parallel): its
derivative filter stays current, and its integral is held while another block flies.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from . import multiplexer as mx
from .heuristic import heuristic_command, turn_direction
from .integrator import acceleration_table, integrator_step
from .navigation import NavInput, navigate, neighbour_distances
from .pid import PIDGains, PIDState, init_pid, pid_step
from .policy_executor import ExecutorState, compile_policy, executor_step, init_executor


@dataclass(frozen=True)
class GuidanceConfig:
    """Everything ``guidance_step`` needs, gathered from a Scenario (:meth:`from_scenario`)."""
    method: str
    gains: PIDGains
    alpha_vb: float
    alpha_wb: float
    decision_period: float
    heuristic_omega: float
    heuristic_dv: float
    bumpless_tau: float
    r_r: float
    r_d: float
    r_p: float
    r_c: float
    comm_loss_rule: str
    policy_start: str
    v_min: float
    v_max: float
    omega_max: float

    @classmethod
    def from_scenario(cls, scn, method: str | None = None) -> "GuidanceConfig":
        """Gather Secs. 5.2-5.4 parameters (gains, radii, limits) from a Scenario."""
        g, fm, af = scn.guidance, scn.formation, scn.airframe
        cfg = cls(g.method, PIDGains.from_params(g), g.alpha_vb, g.alpha_wb, g.decision_period,
                  g.heuristic_omega, g.heuristic_dv, g.bumpless_tau, fm.r_r, fm.r_d, fm.r_p, fm.r_c,
                  g.comm_loss_rule, g.policy_start, af.v_min, af.v_max, af.omega_max)
        return cfg if method is None else replace(cfg, method=method)

    @cached_property
    def lo(self) -> np.ndarray:
        """Lower airframe limits (v_min, -omega_max), read-only, built once."""
        return _frozen(np.array([self.v_min, -self.omega_max]))

    @cached_property
    def hi(self) -> np.ndarray:
        """Upper airframe limits (v_max, omega_max), read-only, built once."""
        return _frozen(np.array([self.v_max, self.omega_max]))


def _frozen(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def make_params(scn, method: str | None = None) -> GuidanceConfig:
    """The :class:`GuidanceConfig` of a Scenario (hook used by tools/sim/guidance_api.py)."""
    return GuidanceConfig.from_scenario(scn, method)


def load_policy(scn):
    """The scenario's compiled policy (``guidance.policy``: "default" = the shipped solved
    policy for (N, horizon), else a policy file path), checked against the paper's model with
    the scenario's formation places; None for the methods that fly no policy."""
    if scn.guidance.method in ("pid", "heuristic"):
        return None
    from policy_solver.defaults import load_default_policy
    from policy_solver.formation import paper_model
    from policy_solver.policy_file import load_policy as load_file

    model = paper_model(scn.n_agents, thetas=tuple(float(t) for t in scn.formation.thetas))
    if scn.guidance.policy == "default":
        policy, _ = load_default_policy(scn.n_agents, scn.guidance.horizon, model=model)
    else:
        policy, _ = load_file(scn.guidance.policy, model)
    return compile_policy(policy)


def as_config(params) -> GuidanceConfig:
    """A :class:`GuidanceConfig` as is, or one built from a Scenario."""
    return params if isinstance(params, GuidanceConfig) else GuidanceConfig.from_scenario(params)


@dataclass
class GuidanceInputs:
    """One step's inputs (docs/interfaces.md); arrays have the leading batch axis B.

    ``peer_pos (B, M, 3)`` / ``peer_valid (B, M)``: slot m is the m-th other agent in index order.
    """
    t: float | np.ndarray
    pos: np.ndarray         # (B, 3) own position estimate
    psi: np.ndarray         # (B,) own heading estimate
    peer_pos: np.ndarray    # (B, M, 3)
    peer_valid: np.ndarray  # (B, M) bool
    ref_pos: np.ndarray     # (B, 3) x_r
    ref_psi: np.ndarray     # (B,) psi_r
    v_r: np.ndarray         # (B,) feed-forward speed
    omega_r: np.ndarray     # (B,) feed-forward turn rate
    f: np.ndarray           # (B, 2) formation offset f_i (NE, rotated by psi_r)


@dataclass
class GuidanceOutput:
    """Fig. 5 outputs to the flight controller (v, omega, altitude) and the navigation signals."""
    v_cmd: np.ndarray
    omega_cmd: np.ndarray
    alt_cmd: np.ndarray
    z: np.ndarray
    s_s: np.ndarray       # Algorithm 1's selecting signal (whatever the method)
    e_d: np.ndarray
    e_psi: np.ndarray
    action: np.ndarray    # Dec-POMDP action in force, -1 when the policy is not flying
    mode: np.ndarray      # block flying: 0 PID, 1 policy, 2 heuristic (agent/multiplexer.py)


@dataclass
class GuidanceState:
    """State of every Fig. 5 block for the batch."""
    agent_index: np.ndarray   # (B,) int, 0-based
    pid: PIDState
    executor: ExecutorState
    integ: np.ndarray         # (B, 2) Eq. 2 integrator state (v, omega)
    mux: mx.MuxState
    turn_dir: np.ndarray      # (B,) heuristic direction latched at take-over


def init_guidance(params, batch: int, agent_index, v0, omega0) -> GuidanceState:
    """Initial state: every block starts bumplessly from the initial ``(v0, omega0)``."""
    agent_index = np.asarray(agent_index, dtype=np.int64).reshape(-1)
    if agent_index.shape != (batch,):
        raise ValueError(f"agent_index: expected shape ({batch},), got {agent_index.shape}")
    mux = mx.init_mux(np.broadcast_to(np.asarray(v0, float), (batch,)),
                      np.broadcast_to(np.asarray(omega0, float), (batch,)))
    return GuidanceState(agent_index, init_pid(batch), init_executor(batch), mux.prev_cmd.copy(), mux,
                         np.ones(batch, np.int64))


def guidance_step(params, policy, state: GuidanceState, inp: GuidanceInputs,
                  dt: float) -> tuple[GuidanceState, GuidanceOutput]:
    """One guidance period of Fig. 5 for the batch (module docstring).

    ``params``: a :class:`GuidanceConfig` or a Scenario; ``policy``: a ``JointPolicy`` or a
    compiled ``PolicyTable`` (``compile_policy``, cheaper), or None for ``pid``/``heuristic``.
    """
    cfg = as_config(params)
    B = state.agent_index.shape[0]
    nav = navigate(NavInput(inp.pos, inp.psi, inp.peer_pos, inp.peer_valid, inp.ref_pos, inp.ref_psi,
                            inp.f, cfg.r_r, cfg.r_d, cfg.r_p, cfg.r_c, cfg.comm_loss_rule))
    mode = mx.select_mode(cfg.method, nav.s_s)
    ff = np.empty((B, 2))                          # feed-forward (v_r, omega_r)
    ff[:, 0], ff[:, 1] = inp.v_r, inp.omega_r
    lo, hi = cfg.lo, cfg.hi

    # PID (Eq. 6) as a correction on the feed-forward; integrates only while it flies.
    offset = mx.decayed_offset(state.mux, dt, cfg.bumpless_tau)
    pid_mode = mode == mx.PID
    steady = pid_mode & (state.mux.prev_mode == mx.PID)
    # limits of the correction: airframe limits less feed-forward and offset; unlimited at the
    # take-over step, where the offset is then set from the unclipped output (multiplexer.py)
    free = (pid_mode & ~steady)[:, None] & (cfg.bumpless_tau > 0)
    e = np.empty((B, 2))                           # Eq. 6 input u = [e_d, e_psi]
    e[:, 0], e[:, 1] = nav.e_d, nav.e_psi
    pid_state, y = pid_step(cfg.gains, state.pid, e, dt,
                            np.where(free, -np.inf, lo - ff - offset), np.where(free, np.inf, hi - ff - offset),
                            integrate=steady)

    # Policy (per-agent tree) + Eq. 2 integrator, started from the command in force.
    pol_mode = mode == mx.POLICY
    any_pol = pol_mode.any()
    if any_pol or state.executor.active.any():
        if policy is None:
            raise ValueError(f"method {cfg.method!r} needs a policy, got None")
        table = compile_policy(policy)
        if table.n_obs != 8:
            raise ValueError(f"policy has {table.n_obs} observations per agent, the navigation gives 8")
        if int(state.agent_index.max()) >= table.n_agents:
            raise ValueError(f"agent index {int(state.agent_index.max())} beyond the policy's {table.n_agents} agents")
        ex_state, action = executor_step(table, state.executor, state.agent_index, nav.z, pol_mode, dt,
                                         cfg.decision_period)
    else:   # nobody in policy mode now or at the previous step: the executor stays inactive
        ex_state, action = state.executor, np.full(B, -1, np.int64)
    if any_pol:
        enter_pol = pol_mode & (state.mux.prev_mode != mx.POLICY)
        acc = acceleration_table(cfg.alpha_vb, cfg.alpha_wb, table.n_actions)[action + 1]   # Eq. 2
        start_from = (state.mux.prev_cmd if cfg.policy_start == "command"
                      else np.minimum(np.maximum(ff, lo), hi))
        integ = integrator_step(state.integ, acc, dt, lo, hi, start=enter_pol, start_from=start_from)
        integ = np.where(pol_mode[:, None], integ, state.mux.prev_cmd)
    else:   # the integrator tracks the command in force
        integ = state.mux.prev_cmd.copy()

    # Heuristic (Sec. 5.3), direction latched at take-over.
    heur_mode = mode == mx.HEURISTIC
    turn_dir = state.turn_dir
    if heur_mode.any():
        enter_h = heur_mode & (state.mux.prev_mode != mx.HEURISTIC)
        _, member = neighbour_distances(inp.pos, inp.peer_pos, inp.peer_valid, cfg.r_c)
        turn_dir = np.where(enter_h, turn_direction(inp.pos, inp.psi, inp.peer_pos, member), turn_dir)
        heur = heuristic_command(ff[:, 0], turn_dir, cfg.heuristic_omega, cfg.heuristic_dv, lo, hi)
    else:   # every agent is in PID or policy mode: the multiplexer never selects this
        heur = ff

    mux, cmd = mx.multiplex(state.mux, mode, ff, y, offset, integ, heur, lo, hi, cfg.bumpless_tau)
    alt = -np.asarray(inp.ref_pos, float).reshape(-1, 3)[:, 2]
    out = GuidanceOutput(cmd[:, 0].copy(), cmd[:, 1].copy(), alt, nav.z, nav.s_s, nav.e_d, nav.e_psi,
                         action, mode)
    return GuidanceState(state.agent_index, pid_state, ex_state, integ, mux, turn_dir), out
