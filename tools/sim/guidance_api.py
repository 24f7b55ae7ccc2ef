"""The simulator's side of the guidance contract (docs/interfaces.md, "Guidance core").

:class:`Guidance` holds the batched guidance state and calls
``agent.guidance.init_guidance`` / ``guidance_step`` with ``GuidanceInputs`` built from the
simulator's arrays. ``impl="stub"`` swaps in :class:`StubGuidance`, a proportional-only
navigation + PID stand-in that lets the engine be tested on its own (determinism, batching)
whatever the state of the guidance core.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass

import numpy as np

from agent.navigation import NavInput, navigate


@dataclass
class StubOutput:
    v_cmd: np.ndarray
    omega_cmd: np.ndarray
    alt_cmd: np.ndarray
    z: np.ndarray
    s_s: np.ndarray
    e_d: np.ndarray
    e_psi: np.ndarray
    action: np.ndarray


class StubGuidance:
    """Algorithm 1 + v = v_r + kp_v e_d, omega = omega_r + kp_w e_psi (saturated); no policy."""

    def __init__(self, scn, kp_v: float = 0.5, kp_w: float = 1.0):
        self.scn, self.kp_v, self.kp_w = scn, kp_v, kp_w

    def __call__(self, t, pos, psi, peer_pos, peer_valid, ref_pos, ref_psi, v_r, omega_r, f):
        fm, af = self.scn.formation, self.scn.airframe
        B = pos.shape[0]
        nav = navigate(NavInput(pos, psi, peer_pos, peer_valid, np.broadcast_to(ref_pos, (B, 3)),
                                np.full(B, ref_psi), f, fm.r_r, fm.r_d, fm.r_p))
        v = np.clip(v_r + self.kp_v * nav.e_d, af.v_min, af.v_max)
        w = np.clip(omega_r + self.kp_w * nav.e_psi, -af.omega_max, af.omega_max)
        return StubOutput(v, w, np.full(B, -float(ref_pos[2])), nav.z, nav.s_s, nav.e_d,
                          nav.e_psi, np.full(B, -1))


def load_scenario_policy(scn):
    """The scenario's Dec-POMDP policy (``guidance.policy``: "default" or a file path);
    None for the methods that fly no policy (``pid``, ``heuristic``)."""
    g = scn.guidance
    if g.method in ("pid", "heuristic"):
        return None
    if g.policy == "default":
        from policy_solver.defaults import load_default_policy

        return load_default_policy(scn.n_agents, g.horizon)[0]
    from policy_solver.formation import paper_model
    from policy_solver.policy_file import load_policy

    return load_policy(g.policy, paper_model(scn.n_agents))[0]


class Guidance:
    """Batched guidance of B agents (``agent_index`` (B,) = each row's place 0..N-1)."""

    def __init__(self, scn, B: int, agent_index: np.ndarray, X0: np.ndarray, airframe,
                 policy=None, impl=None):
        self.scn, self.B = scn, B
        self.batched = False     # True: step_batched takes the reference as (B, ...) rows
        if impl == "stub":
            self._stub = StubGuidance(scn)
            return
        self._stub = None
        self.batched = True
        g = importlib.import_module("agent.guidance") if impl is None else impl
        self.g = g
        y = airframe.outputs(X0)
        if hasattr(g, "make_params"):
            self.params = g.make_params(scn)
        elif hasattr(g, "GuidanceConfig"):       # built once, not per step
            self.params = g.GuidanceConfig.from_scenario(scn)
        else:
            self.params = scn
        if policy is None:
            policy = g.load_policy(scn) if hasattr(g, "load_policy") else load_scenario_policy(scn)
        if policy is not None and hasattr(g, "compile_policy"):
            policy = g.compile_policy(policy)
        self.policy = policy
        self.state = g.init_guidance(self.params, B, np.asarray(agent_index), y["v"].copy(),
                                     y["omega"].copy())
        self._inputs = g.GuidanceInputs
        self._dt = scn.guidance_dt

    def step(self, t, pos, psi, peer_pos, peer_valid, ref_pos, ref_psi, v_r, omega_r, f):
        """One guidance period for every row; returns the contract's ``GuidanceOutput``."""
        B = self.B
        if self._stub is not None:
            return self._stub(t, pos, psi, peer_pos, peer_valid, ref_pos, ref_psi, v_r, omega_r, f)
        inp = self._inputs(t=float(t), pos=pos, psi=psi, peer_pos=peer_pos, peer_valid=peer_valid,
                           ref_pos=np.broadcast_to(ref_pos, (B, 3)), ref_psi=np.full(B, ref_psi),
                           v_r=np.full(B, v_r), omega_r=np.full(B, omega_r), f=f)
        self.state, out = self.g.guidance_step(self.params, self.policy, self.state, inp,
                                               self.scn.guidance_dt)
        return out

    def step_batched(self, t, pos, psi, peer_pos, peer_valid, ref_pos, ref_psi, v_r, omega_r, f):
        """:meth:`step` with the reference already given per row: ``ref_pos (B, 3)``,
        ``ref_psi``, ``v_r``, ``omega_r`` ``(B,)`` (fresh arrays or read-only views)."""
        inp = self._inputs(t=float(t), pos=pos, psi=psi, peer_pos=peer_pos, peer_valid=peer_valid,
                           ref_pos=ref_pos, ref_psi=ref_psi, v_r=v_r, omega_r=omega_r, f=f)
        self.state, out = self.g.guidance_step(self.params, self.policy, self.state, inp,
                                               self._dt)
        return out
