"""fleet-launch's faults (docs/fleet.md, Faults): the scenario's and the command line's
``kill``, ``freeze`` and ``restart`` of agent processes, applied on fleet time."""
from __future__ import annotations

import signal
import sys


class FaultPlan:
    """The faults of a launch (agent/scenario_specs.py ``Fault``) on fleet time, applied to the
    agents' process groups as the ground-station stream's time reaches them."""

    def __init__(self, faults):
        ev = []
        for f in faults:
            ev.append((f.t, f.kind, f.agent - 1, f))
            if f.kind == "freeze":
                ev.append((f.t + f.duration, "resume", f.agent - 1, f))
        self.faults = tuple(faults)
        self.events = sorted(ev, key=lambda e: e[0])
        self.dead: set[int] = set()
        self.frozen: set[int] = set()
        self.log: list[dict] = []

    def tick(self, launch, t: float) -> None:
        while self.events and self.events[0][0] <= t:
            t_f, kind, i, f = self.events.pop(0)
            c = launch.agents[i]
            if kind == "kill":
                c.signal_group(signal.SIGKILL)
                self.dead.add(i)
            elif kind == "freeze":
                c.signal_group(signal.SIGSTOP)
                self.frozen.add(i)
            elif kind == "resume":
                c.signal_group(signal.SIGCONT)
                self.frozen.discard(i)
            elif kind == "restart":
                c.p.wait(timeout=10)
                launch.restart_agent(i)
                self.dead.discard(i)
            self.log.append({"fault": f.label(), "event": kind, "agent": i + 1, "t_planned": t_f, "t_fleet": round(t, 3)})
            if not launch.a.quiet:
                print(f"\nfleet-launch: fault {f.label()}: {kind} agent {i + 1} at t = {t:.2f} s", file=sys.stderr, flush=True)
