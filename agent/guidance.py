"""The guidance system of Fig. 5, composed: navigation -> (PID | policy + integrator |
heuristic) -> multiplexer, for a batch of agents (docs/interfaces.md, docs/guidance.md).

Methods (``GuidanceConfig.method``): ``hybrid`` (the paper: policy when s_s = -1, PID
otherwise), ``pid`` (PID only), ``heuristic`` (Sec. 5.3 heuristic when s_s = -1), ``decpomdp``
(the [17] baseline: the policy acts all the time, restarting its tree at the horizon); ``safe``
(ours, docs/safety.md: PID on the look-ahead law's errors, the plan, the advisories and the
barrier filter after the multiplexer).

The PID runs at every step whatever the mode (Fig. 5 runs the blocks in parallel): its
derivative filter stays current, and its integral is held while another block flies.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from . import multiplexer as mx
from .safe.layer import safety_row
from .heuristic import heuristic_row, turn_row
from .integrator import acceleration_table, integrator_row
from .jit import njit
from .navigation import as_rows, comm_loss_code, navigate_row, peer_records
from .pid import PIDGains, anti_windup_code, clip, pid_channel
from .policy_executor import compile_policy, executor_row, policy_record
from .safe.reconfig import plan_row
from .safe.rough_air import filters
from .records import CONFIG, INPUT, OUTPUT, PAIR, STATE, Policy, empty, records
from .safe.sense import advisory_row
from .safe.tracking import lookahead_row
from .scenario import SafetySpec, TrackingSpec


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
    safety: SafetySpec = SafetySpec()
    tracking: TrackingSpec = TrackingSpec()
    uncoop: int = 0       # bit j: fleet member j flies a method without the safety filter (:func:`uncoop_mask`)

    @classmethod
    def from_scenario(cls, scn, method: str | None = None) -> "GuidanceConfig":
        """Gather Secs. 5.2-5.4 parameters (gains, radii, limits) and the safe guidance's
        (``[safety]``, ``[tracking]``) from a Scenario, for ``method`` (default the fleet's
        ``guidance.method``; a member of a mixed fleet passes its own, ``scn.methods[i]``).
        The ``safe`` method flies the PID with the ``[tracking]`` gains; the paper's methods
        with the ``[guidance]`` gains."""
        g, fm, af = scn.guidance, scn.formation, scn.airframe
        method = g.method if method is None else method
        gains = PIDGains.from_params(scn.tracking if method == "safe" else g, g.d_filter_n, g.anti_windup)
        return cls(method, gains, g.alpha_vb, g.alpha_wb, g.decision_period,
                   g.heuristic_omega, g.heuristic_dv, g.bumpless_tau, fm.r_r, fm.r_d, fm.r_p, fm.r_c,
                   g.comm_loss_rule, g.policy_start, af.v_min, af.v_max, af.omega_max, scn.safety, scn.tracking,
                   uncoop_mask(scn))

    @property
    def safe(self) -> bool:
        """The safety layer flies (the safe method, or any method with ``filter_all_methods``)."""
        return filters(self.method, self.safety)

    @cached_property
    def record(self) -> np.ndarray:
        """The configuration as the compiled core reads it: a read-only one-element
        :data:`agent.records.CONFIG` array, built once. The codes (method, anti-windup, the
        comm-loss rule, the policy start, the safe layer's switches) are set here; every other
        field is copied by name from this config, its ``[safety]`` and its ``[tracking]``
        (:func:`config_record` checks that none is left unset)."""
        g, sf = self.gains, self.safety
        coded = {"kp_v": g.kp[0], "kp_w": g.kp[1], "ki_v": g.ki[0], "ki_w": g.ki[1], "kd_v": g.kd[0],
                 "kd_w": g.kd[1], "d_filter_n": g.n,
                 "method": mx.method_code(self.method), "clamp": anti_windup_code(g.anti_windup),
                 "any_missing": comm_loss_code(self.comm_loss_rule), "policy_start": policy_start_code(self.policy_start),
                 "tracking": 1 if self.method == "safe" and self.tracking.law == "lookahead" else 0,
                 "filter": self.safe, "sense": SENSES.index(sf.sense) if self.safe else 0,
                 "plan": self.safe and sf.layers}
        return config_record(coded, (self, sf, self.tracking))

    @cached_property
    def lo(self) -> np.ndarray:
        """Lower airframe limits (v_min, -omega_max), read-only, built once."""
        return _frozen(np.array([self.v_min, -self.omega_max]))

    @cached_property
    def hi(self) -> np.ndarray:
        """Upper airframe limits (v_max, omega_max), read-only, built once."""
        return _frozen(np.array([self.v_max, self.omega_max]))


def uncoop_mask(scn) -> int:
    """Bit j set: fleet member j flies a method without the safety layer (``fleet.methods``), so
    its peers take the whole responsibility for their pair with it and expect no advisory."""
    return sum(1 << j for j, m in enumerate(scn.methods) if not filters(m, scn.safety))


POLICY_STARTS = ("command", "feedforward")
SENSES = ("none", "rules", "decpomdp")   #: CONFIG.sense codes


def config_record(coded: dict, sources) -> np.ndarray:
    """A read-only one-element :data:`agent.records.CONFIG` array: the ``coded`` fields as given,
    every other field from the first of ``sources`` that has an attribute of its name; a field
    that none has is an error (a record field without an owner)."""
    r = empty(CONFIG, 1)
    for name in CONFIG.names:
        if name in coded:
            r[name] = coded[name]
            continue
        src = next((s for s in sources if hasattr(s, name)), None)
        if src is None:
            raise AttributeError(f"CONFIG.{name}: no scenario field of that name")
        r[name] = getattr(src, name)
    r.flags.writeable = False
    return r


def policy_start_code(name: str) -> int:
    """0 for ``"command"`` (the integrator starts from the command in force), 1 for
    ``"feedforward"`` (from the clipped feed-forward)."""
    if name not in POLICY_STARTS:
        raise ValueError(f"policy_start must be 'command' or 'feedforward', got {name!r}")
    return POLICY_STARTS.index(name)


def _frozen(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def load_policy(scn, say=None, methods=None):
    """The scenario's compiled policy (``guidance.policy``: "default" = the shipped solved
    policy for (N, horizon) when the scenario is its model, else solved for the scenario's own
    places on first use and cached, ``say`` told when it solves; or a policy file path),
    checked against the paper's model with the scenario's formation places; None when none of
    ``methods`` (default: the fleet's, ``scn.methods``) flies a policy."""
    methods = scn.methods if methods is None else methods
    if all(m in ("pid", "heuristic", "safe") for m in methods):
        return None
    from policy_solver.defaults import load_or_solve
    from policy_solver.formation import paper_model
    from policy_solver.policy_file import load_policy as load_file

    model = paper_model(scn.n_agents, thetas=tuple(float(t) for t in scn.formation.thetas))
    if scn.guidance.policy == "default":
        policy, _ = load_or_solve(model, scn.guidance.horizon, say=say)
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


def init_guidance(params, batch: int, agent_index, v0, omega0) -> np.ndarray:
    """Initial state, ``(B,)`` :data:`agent.records.STATE`: every block starts bumplessly from
    the initial ``(v0, omega0)`` (the command in force; mode NONE, so whichever block flies
    first starts from it), the executor inactive, the heuristic turning right."""
    agent_index = np.asarray(agent_index, dtype=np.int64).reshape(-1)
    if agent_index.shape != (batch,):
        raise ValueError(f"agent_index: expected shape ({batch},), got {agent_index.shape}")
    st = empty(STATE, batch)
    st["agent"] = agent_index
    cmd = np.stack([np.broadcast_to(np.asarray(v0, float).reshape(-1), (batch,)),
                    np.broadcast_to(np.asarray(omega0, float).reshape(-1), (batch,))], axis=-1)
    st["prev_cmd"], st["integ"] = cmd, cmd
    st["prev_mode"] = mx.NONE
    st["ex_action"] = -1
    st["turn_dir"] = 1
    st["plan_id"] = -2                 # no plan yet: the first plan row (the join-up, or "none") starts one
    return st


@njit
def ground_frame(inp, tau_v):
    """The safe guidance flies the ground track in wind (``inp.wind``, docs/safety.md):
    ``(course, v_ff, omega_ff)``: its course (the heading turned by the drift angle between its
    ground and air velocities), and the feed-forward that holds its place's ground velocity
    ``v_p = v_r t_r + omega_r z x f`` and course rate ``omega_r`` in the air: the airspeed
    ``v_a = |v_p - W|`` and the heading rate ``omega_r |v_p| / (v_a cos(drift_p))`` (Beard & McLain 2012,
    sec. 9.3: course rate ``(g / V_g) tan(phi) cos(chi - psi)``, heading rate ``g tan(phi) /
    V_a``), the airspeed led by the airspeed hold's lag ``tau_v`` (it changes as the place's
    course turns against the wind). In calm air exactly ``(psi, v_r, omega_r)``."""
    wn, we = inp.wind[0], inp.wind[1]
    if wn == 0.0 and we == 0.0:
        return inp.psi, inp.v_r, inp.omega_r
    vn, ve = inp.vel[0], inp.vel[1]
    qn, qe = vn - wn, ve - we                                           # its air velocity
    drift = math.atan2(qn * ve - qe * vn, qn * vn + qe * ve)            # from the air velocity to the ground velocity
    c_r, s_r = math.cos(inp.ref_psi), math.sin(inp.ref_psi)
    gn = inp.v_r * c_r - inp.omega_r * inp.f[1]                         # its place's ground velocity
    ge = inp.v_r * s_r + inp.omega_r * inp.f[0]
    an, ae = gn - wn, ge - we                                           # the air velocity it needs
    v_a = max(math.hypot(an, ae), 1.0)
    v_g = max(math.hypot(gn, ge), 1e-9)
    cos_r = (an * gn + ae * ge) / (v_a * v_g)                           # cos of its drift angle
    w_ff = inp.omega_r * v_g / (v_a * max(cos_r, 0.2))
    dva = inp.omega_r * (-ge * an + gn * ae) / v_a                    # d v_a / dt as the place turns
    return inp.psi + drift, v_a + tau_v * dva, w_ff


@njit(inline="always")
def guidance_row(c, pol, enc, st, pairs, inp, peers, out, dt) -> bool:
    """One guidance period of Fig. 5 for one agent, its state updated in place (module docstring).

    ``c``: :data:`~agent.records.CONFIG`; ``pol``: :class:`~agent.records.Policy`
    (``horizon = 0``: none); ``enc``: the encounter policy (agent/safe/encounter.py; read only with
    ``sense = decpomdp``); ``st``: the agent's :data:`~agent.records.STATE`; ``pairs``: its
    ``(M,)`` :data:`~agent.records.PAIR` latches; ``inp``: its :data:`~agent.records.INPUT`;
    ``peers``: its ``(M,)`` :data:`~agent.records.PEER` reports; ``out``: its
    :data:`~agent.records.OUTPUT`. Returns False when the policy is needed but absent, True
    otherwise.

    (Plan: the place to fly to, agent/safe/reconfig.py) -> navigation (Algorithm 1; the safe
    method's errors from the look-ahead law, agent/safe/tracking.py) -> mode (multiplexer.mode_row)
    -> PID (Eq. 6) on top of the feed-forward, integrating only while it flies -> policy tree +
    Eq. 2 integrator started from the command in force -> heuristic (Sec. 5.3), direction
    latched at take-over -> multiplexer with bumpless transfer -> (safety layer: advisories and
    the barrier filter, whose output is the command in force).
    """
    if c.plan:
        fn, fe, layer = plan_row(c, st, inp, peers)
    else:
        fn, fe, layer = inp.f[0], inp.f[1], 0.0
    bt, bn, dpsi, dalt = 0.0, 0.0, 0.0, 0.0
    if c.filter and c.sense > 0:                       # the advisories in force (agent/safe/sense.py)
        bt, bn, dpsi, dalt = advisory_row(c, st.agent, pairs, inp, peers)
    z, s_s, e_d, e_psi, fdn, fde, _ = navigate_row(c, inp, peers, fn, fe)
    ff_v, ff_w = inp.v_r, inp.omega_r
    if c.tracking == 1:
        psi_g, ff_v, ff_w = ground_frame(inp, c.tau_v)
        e_d, e_psi = lookahead_row(fdn, fde, psi_g, inp.ref_psi, c.lookahead)
        e_psi += dpsi
    mode = mx.mode_row(c.method, s_s)
    prev_mode = st.prev_mode
    tau = c.bumpless_tau
    lo_v, lo_w, hi_v, hi_w = c.v_min, -c.omega_max, c.v_max, c.omega_max
    prev_cmd, integ = st.prev_cmd, st.integ
    off_v, off_w = mx.decay(st.mux_offset[0], dt, tau), mx.decay(st.mux_offset[1], dt, tau)

    # PID (Eq. 6) as a correction on the feed-forward; integrates only while it flies. Its
    # limits are the airframe's less feed-forward and offset; unlimited at the take-over
    # step, where the offset is then set from the unclipped output (multiplexer.py).
    pid_mode = mode == mx.PID
    steady = pid_mode and prev_mode == mx.PID
    free = pid_mode and not steady and tau > 0
    yv_lo, yv_hi = (-np.inf, np.inf) if free else (lo_v - ff_v - off_v, hi_v - ff_v - off_v)
    yw_lo, yw_hi = (-np.inf, np.inf) if free else (lo_w - ff_w - off_w, hi_w - ff_w - off_w)
    y_v = pid_channel(c, 0, st, e_d, dt, yv_lo, yv_hi, steady)
    y_w = pid_channel(c, 1, st, e_psi, dt, yw_lo, yw_hi, steady)
    st.pid_e[0], st.pid_e[1] = e_d, e_psi
    st.pid_started = True

    # Policy (the agent's tree) + Eq. 2 integrator, started from the command in force.
    pol_mode = mode == mx.POLICY
    if pol_mode and pol.horizon == 0:
        return False
    action = -1
    if pol_mode or st.ex_active:
        action = executor_row(pol, st, z, pol_mode, dt, c.decision_period)
    if pol_mode:
        if prev_mode != mx.POLICY:                     # bumpless entry
            if c.policy_start == 0:
                integ[0], integ[1] = prev_cmd[0], prev_cmd[1]
            else:
                integ[0], integ[1] = clip(ff_v, lo_v, hi_v), clip(ff_w, lo_w, hi_w)
        integ[0], integ[1] = integrator_row(integ[0], integ[1], pol.acc[action + 1, 0], pol.acc[action + 1, 1], dt,
                                            lo_v, lo_w, hi_v, hi_w)
    else:                                              # the integrator tracks the command in force
        integ[0], integ[1] = prev_cmd[0], prev_cmd[1]

    # Heuristic (Sec. 5.3), direction latched at take-over.
    heur_v, heur_w = ff_v, ff_w
    if mode == mx.HEURISTIC:
        if prev_mode != mx.HEURISTIC:
            st.turn_dir = turn_row(inp, peers, c.r_c)
        heur_v, heur_w = heuristic_row(ff_v, st.turn_dir, c.heuristic_omega, c.heuristic_dv, lo_v, lo_w, hi_v, hi_w)

    # Multiplexer (Fig. 5) with bumpless transfer.
    cmd_v, off_v = mx.multiplex_channel(mode, prev_mode, prev_cmd[0], ff_v, y_v, off_v, integ[0], heur_v, lo_v,
                                        hi_v, tau)
    cmd_w, off_w = mx.multiplex_channel(mode, prev_mode, prev_cmd[1], ff_w, y_w, off_w, integ[1], heur_w, lo_w,
                                        hi_w, tau)
    alt = -inp.ref_pos[2]
    out.feasible, out.violation = True, 0.0
    if c.filter:                                       # the safety layer: its output is in force
        cmd_v, cmd_w, alt = safety_row(c, enc, st, pairs, inp, peers, out, dt, cmd_v, cmd_w, alt + layer + dalt,
                                       bt, bn)
    prev_cmd[0], prev_cmd[1] = cmd_v, cmd_w
    st.mux_offset[0], st.mux_offset[1] = off_v, off_w
    st.prev_mode = mode
    out.v_cmd, out.omega_cmd, out.alt_cmd, out.e_d, out.e_psi = cmd_v, cmd_w, alt, e_d, e_psi
    out.z, out.s_s, out.action, out.mode = z, s_s, action, mode
    return True


@njit(borrowed=True)
def guidance_kernel(cfg, pol, enc, state, pairs, inp, peers, out, dt) -> int:
    """:func:`guidance_row` for every row of the batch (``cfg`` the CONFIG array, a row per
    method flown, each agent's by its ``STATE.cfg``;
    ``state, inp, out (B,)``, ``pairs, peers (B, M)``), state updated in place; returns the
    first row whose policy is missing, or -1."""
    for b in range(state.shape[0]):
        if not guidance_row(cfg[state[b].cfg], pol, enc, state[b], pairs[b], inp[b], peers[b], out[b], dt):
            return b
    return -1


def policy_arrays(cfg: GuidanceConfig, policy, n_agents_needed: int) -> Policy:
    """The :class:`agent.records.Policy` for :func:`guidance_kernel` (checked); ``policy``
    None gives an empty one (``horizon = 0``)."""
    if policy is None:
        return Policy(np.zeros((0, 1), np.int64), np.zeros(1, np.int64), 8, 0,
                      acceleration_table(cfg.alpha_vb, cfg.alpha_wb, 0))
    table = compile_policy(policy)
    if table.n_obs != 8:
        raise ValueError(f"policy has {table.n_obs} observations per agent, the navigation gives 8")
    if n_agents_needed > table.n_agents:
        raise ValueError(f"agent index {n_agents_needed - 1} beyond the policy's {table.n_agents} agents")
    return policy_record(table, acceleration_table(cfg.alpha_vb, cfg.alpha_wb, table.n_actions))


def encounter_arrays(cfg: GuidanceConfig) -> Policy:
    """The encounter policy for :func:`guidance_kernel`: the shipped one
    (``policy_solver/data/encounter.json``, agent/safe/encounter.py) when the safety layer flies with
    ``sense = decpomdp``, else a one-node placeholder that is never read."""
    if cfg.safe and cfg.safety.sense == "decpomdp":
        return load_encounter_policy()
    return Policy(np.zeros((2, 1), np.int64), np.zeros(1, np.int64), 1, 1, np.zeros((1, 2)))


def load_encounter_policy(path=None) -> Policy:
    """The encounter policy file (default: the shipped one) as a :class:`agent.records.Policy`,
    checked against the encounter model's sizes (agent/safe/encounter.py)."""
    from policy_solver.encounter import load_encounter_policy as load

    table = compile_policy(load(path))
    return policy_record(table)


def input_records(inp: GuidanceInputs, B: int) -> np.ndarray:
    """``(B,)`` :data:`agent.records.INPUT` rows of a :class:`GuidanceInputs`."""
    rows = empty(INPUT, B)
    rows["pos"], rows["psi"] = as_rows(inp.pos, B, (3,)), as_rows(inp.psi, B, ())
    rows["ref_pos"], rows["ref_psi"] = as_rows(inp.ref_pos, B, (3,)), as_rows(inp.ref_psi, B, ())
    rows["v_r"], rows["omega_r"] = as_rows(inp.v_r, B, ()), as_rows(inp.omega_r, B, ())
    rows["f"] = as_rows(inp.f, B, (2,))
    return rows


def guidance_step(params, policy, state: np.ndarray, inp: GuidanceInputs,
                  dt: float) -> tuple[np.ndarray, GuidanceOutput]:
    """One guidance period of Fig. 5 for the batch (:func:`guidance_row` per agent); ``state``
    (:func:`init_guidance`) is not modified, the new one is returned.

    ``params``: a :class:`GuidanceConfig` or a Scenario; ``policy``: a ``JointPolicy`` or a
    compiled ``PolicyTable`` (``compile_policy``, cheaper), or None for ``pid``/``heuristic``.
    """
    cfg = as_config(params)
    st = records(np.array(state, dtype=STATE))
    B = st.shape[0]
    pol = policy_arrays(cfg, policy, int(st["agent"].max()) + 1 if B else 0)
    out = empty(OUTPUT, B)
    peers = peer_records(inp.peer_pos, inp.peer_valid, B)
    bad = guidance_kernel(cfg.record, pol, encounter_arrays(cfg), st, empty(PAIR, peers.shape), input_records(inp, B),
                          peers, out, float(dt))
    if bad >= 0:
        raise ValueError(f"method {cfg.method!r} needs a policy, got None")
    return st, GuidanceOutput(*(np.array(out[k]) for k in ("v_cmd", "omega_cmd", "alt_cmd", "z", "s_s", "e_d",
                                                            "e_psi", "action", "mode")))
