"""The scenario's faults in the in-process simulator (``[[faults]]``, ``fleet-sim --fault``;
docs/fleet.md, Faults): which agents are down at each guidance step, and their return."""
from __future__ import annotations

import math

import numpy as np

from agent import guidance as g


class FaultSchedule:
    """The scenario's ``[[faults]]`` on the guidance grid (agent/scenario_specs.py
    ``down_windows``): an agent is down for the steps ``k0 <= k < k1`` of its window (no
    guidance flies, no broadcast; its autopilot holds the last setpoint, then CRUISE:
    tools/sim/loop.py ``autopilot_rows``). Coming back it starts its guidance bumplessly from
    its aircraft's speed and turn rate, as uav-agent does when it joins a flight; a restarted
    process has an empty peer table, a resumed one keeps what it held."""

    def __init__(self, scn, gdt: float, n_g: int):
        from agent.scenario_specs import down_windows
        self.N = scn.n_agents
        self.win = [(a, math.ceil(t0 / gdt - 1e-9), math.ceil(t1 / gdt - 1e-9) if math.isfinite(t1) else n_g + 1, how)
                    for a, t0, t1, how in down_windows(scn.faults, self.N)]
        self.edges = sorted({k for _, k0, k1, _ in self.win for k in (k0, k1)})

    def next_after(self, k: int) -> int:
        """The first window edge after step ``k`` (a chunk ends there)."""
        for e in self.edges:
            if e > k:
                return e
        return 1 << 62

    def apply(self, k: int, link, gd, plant, params) -> None:
        """The window edges at step ``k``: agents going down, and coming back."""
        R = link.down.shape[0] // max(self.N, 1)
        for a, k0, k1, how in self.win:
            rows = np.arange(R) * self.N + a
            if k == k0:
                link.down[rows] = True
                plant.u_last[rows] = plant.U[rows]       # the last setpoint its agent sent
                plant.sp_age[rows] = 0.0
                plant.fs[rows, 1] = np.nan               # CRUISE not engaged yet
            elif k == k1:
                link.down[rows] = False
                st = g.init_guidance(params, R, np.full(R, a), plant.y[rows, 4], plant.y[rows, 5])
                st["cfg"] = gd.state["cfg"][rows]             # the method it flies
                gd.state[rows] = st
                gd.pairs[rows] = 0
                if how == "restart":
                    tab = gd.peers[rows]
                    tab["pos"], tab["vel"], tab["advisory"], tab["stamp"], tab["valid"] = 0.0, 0.0, 0, -np.inf, False
                    gd.peers[rows] = tab
