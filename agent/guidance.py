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
from .heuristic import heuristic_row, turn_row
from .integrator import acceleration_table, integrator_row
from .jit import njit
from .navigation import as_rows, comm_loss_code, navigate_row
from .pid import PIDGains, PIDState, anti_windup_code, clip, init_pid, pid_channel
from .policy_executor import ExecutorState, compile_policy, executor_row, init_executor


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
    def vector(self) -> np.ndarray:
        """The configuration as the compiled kernel reads it (:data:`CFG` names the slots),
        read-only, built once; the strings become codes (their checks raise here)."""
        g = self.gains
        v = np.array([g.kp[0], g.kp[1], g.ki[0], g.ki[1], g.kd[0], g.kd[1], g.n, self.alpha_vb,
                      self.alpha_wb, self.decision_period, self.heuristic_omega, self.heuristic_dv,
                      self.bumpless_tau, self.r_r, self.r_d, self.r_p, self.r_c, self.v_min, self.v_max,
                      self.omega_max, mx.method_code(self.method), anti_windup_code(g.anti_windup),
                      comm_loss_code(self.comm_loss_rule), policy_start_code(self.policy_start)], float)
        return _frozen(v)

    @cached_property
    def lo(self) -> np.ndarray:
        """Lower airframe limits (v_min, -omega_max), read-only, built once."""
        return _frozen(np.array([self.v_min, -self.omega_max]))

    @cached_property
    def hi(self) -> np.ndarray:
        """Upper airframe limits (v_max, omega_max), read-only, built once."""
        return _frozen(np.array([self.v_max, self.omega_max]))


#: slots of :attr:`GuidanceConfig.vector`
CFG = ("kp_v", "kp_w", "ki_v", "ki_w", "kd_v", "kd_w", "d_filter_n", "alpha_vb", "alpha_wb",
       "decision_period", "heuristic_omega", "heuristic_dv", "bumpless_tau", "r_r", "r_d", "r_p", "r_c",
       "v_min", "v_max", "omega_max", "method", "clamp", "any_missing", "policy_start")
(_KP, _KI, _KD, _N, _AV, _AW, _DEC, _HW, _HDV, _TAU, _RR, _RD, _RP, _RC, _VMIN, _VMAX, _WMAX, _METHOD,
 _CLAMP, _ANYMISS, _PSTART) = (0, 2, 4, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23)
POLICY_STARTS = ("command", "feedforward")


def policy_start_code(name: str) -> int:
    """0 for ``"command"`` (the integrator starts from the command in force), 1 for
    ``"feedforward"`` (from the clipped feed-forward)."""
    if name not in POLICY_STARTS:
        raise ValueError(f"policy_start must be 'command' or 'feedforward', got {name!r}")
    return POLICY_STARTS.index(name)


def _frozen(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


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


@njit
def guidance_row(c, flat, offsets, n_obs, horizon, acc_table, agent,
                 pid_i, pid_e, pid_d, pid_started, ex, ex_elapsed, integ, prev_cmd, mux_offset, mode_turn,
                 pos, psi, peer_pos, peer_valid, ref_pos, ref_psi, v_r, omega_r, f, dt,
                 d_scratch, out_f, out_i):
    """One guidance period of Fig. 5 for one agent, its state updated in place (module docstring).

    ``c``: :attr:`GuidanceConfig.vector`; ``flat, offsets, n_obs, horizon``: the compiled
    policy (:class:`PolicyTable`; ``horizon = 0`` for none); ``acc_table``: Eq. 2
    accelerations of actions -1.. (row ``action + 1``). State: PID ``pid_i, pid_e, pid_d (2,)``
    and ``pid_started (1,)``; executor ``ex = [active, depth, q, action] (4,)`` and
    ``ex_elapsed (1,)``; integrator ``integ (2,)``; multiplexer ``prev_cmd, mux_offset (2,)``;
    ``mode_turn = [prev_mode, turn_dir] (2,)``. Outputs: ``out_f = [v_cmd, omega_cmd, alt,
    e_d, e_psi]``, ``out_i = [z, s_s, action, mode]``. Returns False when the policy is
    needed but absent (``horizon = 0``), True otherwise.

    Navigation (Algorithm 1) -> mode (multiplexer.mode_row) -> PID (Eq. 6) on top of the
    feed-forward, integrating only while it flies -> policy tree + Eq. 2 integrator started
    from the command in force -> heuristic (Sec. 5.3), direction latched at take-over ->
    multiplexer with bumpless transfer.
    """
    z, s_s, e_d, e_psi, _, _, _ = navigate_row(pos, psi, peer_pos, peer_valid, ref_pos, ref_psi, f,
                                               c[_RR], c[_RD], c[_RP], c[_RC], c[_ANYMISS] != 0.0,
                                               d_scratch)
    method = int(c[_METHOD])
    mode = mx.mode_row(method, s_s)
    prev_mode = mode_turn[0]
    tau = c[_TAU]
    lo_v, lo_w, hi_v, hi_w = c[_VMIN], -c[_WMAX], c[_VMAX], c[_WMAX]
    ff_v, ff_w = v_r, omega_r
    off_v, off_w = mx.decay(mux_offset[0], dt, tau), mx.decay(mux_offset[1], dt, tau)

    # PID (Eq. 6) as a correction on the feed-forward; integrates only while it flies. Its
    # limits are the airframe's less feed-forward and offset; unlimited at the take-over
    # step, where the offset is then set from the unclipped output (multiplexer.py).
    pid_mode = mode == mx.PID
    steady = pid_mode and prev_mode == mx.PID
    free = pid_mode and not steady and tau > 0
    clamp = c[_CLAMP] != 0.0
    started = pid_started[0]
    yv_lo, yv_hi = (-np.inf, np.inf) if free else (lo_v - ff_v - off_v, hi_v - ff_v - off_v)
    yw_lo, yw_hi = (-np.inf, np.inf) if free else (lo_w - ff_w - off_w, hi_w - ff_w - off_w)
    pid_i[0], pid_d[0], y_v = pid_channel(c[_KP], c[_KI], c[_KD], c[_N], clamp, pid_i[0], pid_e[0], pid_d[0],
                                          started, e_d, dt, yv_lo, yv_hi, steady)
    pid_i[1], pid_d[1], y_w = pid_channel(c[_KP + 1], c[_KI + 1], c[_KD + 1], c[_N], clamp, pid_i[1], pid_e[1],
                                          pid_d[1], started, e_psi, dt, yw_lo, yw_hi, steady)
    pid_e[0], pid_e[1] = e_d, e_psi
    pid_started[0] = True

    # Policy (the agent's tree) + Eq. 2 integrator, started from the command in force.
    pol_mode = mode == mx.POLICY
    if pol_mode and horizon == 0:
        return False
    if pol_mode or ex[0] != 0:
        act, depth, q, action, elapsed = executor_row(flat, offsets, n_obs, horizon, agent, z, pol_mode,
                                                      ex[0] != 0, ex[1], ex[2], ex[3], ex_elapsed[0], dt,
                                                      c[_DEC])
        ex[0], ex[1], ex[2], ex[3], ex_elapsed[0] = 1 if act else 0, depth, q, action, elapsed
    action = ex[3] if pol_mode else -1
    if pol_mode:
        if prev_mode != mx.POLICY:                     # bumpless entry
            if c[_PSTART] == 0.0:
                integ[0], integ[1] = prev_cmd[0], prev_cmd[1]
            else:
                integ[0], integ[1] = clip(ff_v, lo_v, hi_v), clip(ff_w, lo_w, hi_w)
        integ[0], integ[1] = integrator_row(integ[0], integ[1], acc_table[action + 1, 0],
                                            acc_table[action + 1, 1], dt, lo_v, lo_w, hi_v, hi_w)
    else:                                              # the integrator tracks the command in force
        integ[0], integ[1] = prev_cmd[0], prev_cmd[1]

    # Heuristic (Sec. 5.3), direction latched at take-over.
    heur_v, heur_w = ff_v, ff_w
    if mode == mx.HEURISTIC:
        if prev_mode != mx.HEURISTIC:
            mode_turn[1] = turn_row(pos, psi, peer_pos, d_scratch < np.inf)
        heur_v, heur_w = heuristic_row(ff_v, mode_turn[1], c[_HW], c[_HDV], lo_v, lo_w, hi_v, hi_w)

    # Multiplexer (Fig. 5) with bumpless transfer.
    cmd_v, off_v = mx.multiplex_channel(mode, prev_mode, prev_cmd[0], ff_v, y_v, off_v, integ[0], heur_v, lo_v,
                                        hi_v, tau)
    cmd_w, off_w = mx.multiplex_channel(mode, prev_mode, prev_cmd[1], ff_w, y_w, off_w, integ[1], heur_w, lo_w,
                                        hi_w, tau)
    prev_cmd[0], prev_cmd[1] = cmd_v, cmd_w
    mux_offset[0], mux_offset[1] = off_v, off_w
    mode_turn[0] = mode
    out_f[0], out_f[1], out_f[2], out_f[3], out_f[4] = cmd_v, cmd_w, -ref_pos[2], e_d, e_psi
    out_i[0], out_i[1], out_i[2], out_i[3] = z, s_s, action, mode
    return True


@njit
def guidance_kernel(c, flat, offsets, n_obs, horizon, acc_table, agent, pid_i, pid_e, pid_d, pid_started,
                    ex, ex_elapsed, integ, prev_cmd, mux_offset, mode_turn, pos, psi, peer_pos, peer_valid,
                    ref_pos, ref_psi, v_r, omega_r, f, dt, d_scratch, out_f, out_i) -> int:
    """:func:`guidance_row` for every row of the batch, state arrays (leading axis B) updated
    in place; returns the first row whose policy is missing, or -1."""
    for b in range(agent.shape[0]):
        if not guidance_row(c, flat, offsets, n_obs, horizon, acc_table, agent[b], pid_i[b], pid_e[b],
                            pid_d[b], pid_started[b:b + 1], ex[b], ex_elapsed[b:b + 1], integ[b], prev_cmd[b],
                            mux_offset[b], mode_turn[b], pos[b], psi[b], peer_pos[b], peer_valid[b],
                            ref_pos[b], ref_psi[b], v_r[b], omega_r[b], f[b], dt, d_scratch[b], out_f[b],
                            out_i[b]):
            return b
    return -1


_NO_POLICY = (np.zeros((0, 1), np.int64), np.zeros(1, np.int64), 8, 0)


class KernelState:
    """The batched :class:`GuidanceState` as the contiguous arrays :func:`guidance_kernel`
    updates in place (what the simulator's compiled loop holds)."""

    __slots__ = ("agent", "pid_i", "pid_e", "pid_d", "pid_started", "ex", "ex_elapsed", "integ",
                 "prev_cmd", "mux_offset", "mode_turn")

    def __init__(self, st: GuidanceState):
        c = lambda a, t: np.array(a, dtype=t, order="C", copy=True)
        e = st.executor
        self.agent = c(st.agent_index, np.int64)
        self.pid_i, self.pid_e, self.pid_d = c(st.pid.integral, float), c(st.pid.e_prev, float), c(st.pid.d, float)
        self.pid_started = c(st.pid.started, bool)
        self.ex = np.stack([e.active.astype(np.int64), e.depth, e.q, e.action], axis=1).astype(np.int64)
        self.ex_elapsed = c(e.elapsed, float)
        self.integ, self.prev_cmd = c(st.integ, float), c(st.mux.prev_cmd, float)
        self.mux_offset = c(st.mux.offset, float)
        self.mode_turn = np.stack([st.mux.prev_mode, st.turn_dir], axis=1).astype(np.int64)

    def arrays(self) -> tuple:
        return tuple(getattr(self, k) for k in self.__slots__)

    def state(self) -> GuidanceState:
        """Back to the dataclass form (copies)."""
        ex = self.ex
        return GuidanceState(self.agent.copy(),
                             PIDState(self.pid_i.copy(), self.pid_e.copy(), self.pid_d.copy(), self.pid_started.copy()),
                             ExecutorState(ex[:, 0] != 0, ex[:, 1].copy(), ex[:, 2].copy(), ex[:, 3].copy(),
                                           self.ex_elapsed.copy()),
                             self.integ.copy(), mx.MuxState(self.prev_cmd.copy(), self.mode_turn[:, 0].copy(),
                                                            self.mux_offset.copy()),
                             self.mode_turn[:, 1].copy())


def policy_arrays(cfg: GuidanceConfig, policy, n_agents_needed: int):
    """``(flat, offsets, n_obs, horizon, acc_table)`` for :func:`guidance_kernel` (checked)."""
    if policy is None:
        flat, offsets, n_obs, horizon = _NO_POLICY
        return flat, offsets, n_obs, horizon, acceleration_table(cfg.alpha_vb, cfg.alpha_wb, 0)
    table = compile_policy(policy)
    if table.n_obs != 8:
        raise ValueError(f"policy has {table.n_obs} observations per agent, the navigation gives 8")
    if n_agents_needed > table.n_agents:
        raise ValueError(f"agent index {n_agents_needed - 1} beyond the policy's {table.n_agents} agents")
    return (np.ascontiguousarray(table.flat, dtype=np.int64), np.ascontiguousarray(table.offsets, dtype=np.int64),
            int(table.n_obs), int(table.horizon), acceleration_table(cfg.alpha_vb, cfg.alpha_wb, table.n_actions))


def guidance_step(params, policy, state: GuidanceState, inp: GuidanceInputs,
                  dt: float) -> tuple[GuidanceState, GuidanceOutput]:
    """One guidance period of Fig. 5 for the batch (:func:`guidance_row` per agent); ``state``
    is not modified.

    ``params``: a :class:`GuidanceConfig` or a Scenario; ``policy``: a ``JointPolicy`` or a
    compiled ``PolicyTable`` (``compile_policy``, cheaper), or None for ``pid``/``heuristic``.
    """
    cfg = as_config(params)
    B = state.agent_index.shape[0]
    pa = policy_arrays(cfg, policy, int(state.agent_index.max()) + 1 if B else 0)
    ks = KernelState(state)
    pos = as_rows(inp.pos, B, (3,))
    peer_pos = np.ascontiguousarray(np.asarray(inp.peer_pos, dtype=float).reshape(B, -1, 3))
    valid = np.ascontiguousarray(np.asarray(inp.peer_valid, dtype=bool).reshape(peer_pos.shape[:2]))
    out_f = np.empty((B, 5))
    out_i = np.empty((B, 4), np.int64)
    bad = guidance_kernel(cfg.vector, *pa, *ks.arrays(), pos, as_rows(inp.psi, B, ()), peer_pos, valid,
                          as_rows(inp.ref_pos, B, (3,)), as_rows(inp.ref_psi, B, ()), as_rows(inp.v_r, B, ()),
                          as_rows(inp.omega_r, B, ()), as_rows(inp.f, B, (2,)), float(dt),
                          np.empty(peer_pos.shape[:2]), out_f, out_i)
    if bad >= 0:
        raise ValueError(f"method {cfg.method!r} needs a policy, got None")
    out = GuidanceOutput(out_f[:, 0].copy(), out_f[:, 1].copy(), out_f[:, 2].copy(), out_i[:, 0].copy(),
                         out_i[:, 1].copy(), out_f[:, 3].copy(), out_f[:, 4].copy(), out_i[:, 2].copy(),
                         out_i[:, 3].copy())
    return ks.state(), out
