"""The simulator's side of the guidance contract (docs/interfaces.md, "Guidance core").

:class:`Guidance` builds the batched guidance of the simulator from a Scenario: the
configuration (``agent.guidance.GuidanceConfig``), the compiled policy, and the initial
state (``agent.guidance.init_guidance``: ``agent.records.STATE`` rows), which the compiled
loop (tools/sim/loop.py) updates in place.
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
        # a fleet whose members fly different methods (``fleet.methods``): a CONFIG row per
        # method, the fleet's first; each agent flies its own (STATE.cfg)
        methods = scn.methods
        flown = [scn.guidance.method] + sorted(set(methods) - {scn.guidance.method}, key=methods.index)
        self.configs = [self.params] + [g.GuidanceConfig.from_scenario(scn, m) for m in flown[1:]]
        self.records = np.concatenate([c.record for c in self.configs])
        self.records.flags.writeable = False
        if policy is None:
            policy = g.load_policy(scn)
        self.policy = None if policy is None else g.compile_policy(policy)
        self.state = g.init_guidance(self.params, B, np.asarray(agent_index), y["v"].copy(),
                                     y["omega"].copy())
        self.state["cfg"] = [flown.index(methods[a]) for a in np.asarray(agent_index)]

    def encounter_arrays(self):
        """The encounter policy of :func:`agent.guidance.encounter_arrays` for the methods flown."""
        safe = [c for c in self.configs if c.safe]
        return g.encounter_arrays(safe[0] if safe else self.params)

    def policy_arrays(self):
        """The :class:`agent.records.Policy` of :func:`agent.guidance.policy_arrays`."""
        return g.policy_arrays(self.params, self.policy, int(self.state["agent"].max()) + 1)
