"""The simulator's side of the guidance contract (docs/interfaces.md, "Guidance core").

:class:`Guidance` builds the batched guidance of the simulator from a Scenario: the
configuration (``agent.guidance.GuidanceConfig``), the compiled policy, and the initial
state (``agent.guidance.init_guidance``) as the contiguous arrays the compiled loop
(tools/sim/loop.py) updates in place. :meth:`Guidance.step` flies one period through
``agent.guidance.guidance_step`` (the dataclass contract the agent process uses) for callers
that step the guidance themselves.
"""
from __future__ import annotations

import numpy as np

from agent import guidance as g


class Guidance:
    """Batched guidance of B agents (``agent_index`` (B,) = each row's place 0..N-1)."""

    def __init__(self, scn, B: int, agent_index: np.ndarray, X0: np.ndarray, airframe, policy=None):
        self.scn, self.B = scn, B
        y = airframe.outputs(X0)
        self.params = g.GuidanceConfig.from_scenario(scn)
        if policy is None:
            policy = g.load_policy(scn)
        self.policy = None if policy is None else g.compile_policy(policy)
        self.state = g.init_guidance(self.params, B, np.asarray(agent_index), y["v"].copy(),
                                     y["omega"].copy())
        self._dt = scn.guidance_dt

    def kernel_state(self) -> "g.KernelState":
        """The state as the compiled loop's arrays (a copy; :attr:`state` is not followed)."""
        return g.KernelState(self.state)

    def policy_arrays(self) -> tuple:
        """``(flat, offsets, n_obs, horizon, acc_table)`` of :func:`agent.guidance.policy_arrays`."""
        return g.policy_arrays(self.params, self.policy, int(self.state.agent_index.max()) + 1)

    def step(self, t, pos, psi, peer_pos, peer_valid, ref_pos, ref_psi, v_r, omega_r, f):
        """One guidance period for every row (reference given per row or once for all)."""
        B = self.B
        inp = g.GuidanceInputs(t=float(t), pos=pos, psi=psi, peer_pos=peer_pos, peer_valid=peer_valid,
                               ref_pos=np.broadcast_to(ref_pos, (B, 3)), ref_psi=np.broadcast_to(ref_psi, (B,)),
                               v_r=np.broadcast_to(v_r, (B,)), omega_r=np.broadcast_to(omega_r, (B,)), f=f)
        self.state, out = g.guidance_step(self.params, self.policy, self.state, inp, self._dt)
        return out
