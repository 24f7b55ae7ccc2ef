"""Which vehicle position stamps the agent's guidance steps on (docs/network.md, "Faults, clocks").

Pure: no I/O, no clocks of its own. :class:`agent.process.AgentProcess` hands in each
GLOBAL_POSITION_INT stamp with the time of its last guidance step and acts on the
:class:`Verdict` (counts and logs the rejection, restarts the guidance, steps or not).
"""
from __future__ import annotations

from dataclasses import dataclass

STEP = "step"      # run a guidance step on this stamp
EARLY = "early"    # within the guidance period of the last step: a repeat, a reorder, a faster stream
IGNORE = "ignore"  # outside the window around the last step and not (yet) a confirmed new clock


@dataclass(frozen=True)
class Verdict:
    action: str                      # STEP, EARLY or IGNORE
    jump: str | None = None          # a new clock first seen: text for the "jump" rejection
    resync: tuple[str, ...] = ()     # why the guidance restarts at this stamp, in order


_STEP, _EARLY = Verdict(STEP), Verdict(EARLY)       # the ordinary verdicts, made once (hot path)


class VehicleClock:
    #: vehicle clock discontinuity: a stamp more than JUMP_BACK s behind our last step (lockstep:
    #: any step back) or JUMP_AHEAD s ahead of it is not a reorder or a late packet; it is
    #: ignored and counted ("jump") unless RESYNC_AFTER positions in a row agree on the new clock
    #: (same or advancing stamps, < 1 s apart): then the vehicle's clock was reset (world restart,
    #: autopilot reboot) or jumped, and the agent resynchronises to it
    JUMP_BACK = 1.0
    JUMP_AHEAD = 10.0
    RESYNC_AFTER = 3
    #: a first position later than this (s) means joining a flight in progress (agent restart)
    JOIN_AFTER = 1.0

    def __init__(self, guidance_dt: float, lockstep: bool):
        self.gdt = float(guidance_dt)
        self.lockstep = lockstep
        self._jump = None                   # (latest stamp, count) of a clock not yet confirmed
        self._joined = False

    def judge(self, t: float, t_last: float | None, started: bool) -> Verdict:
        """The verdict on a position stamped ``t`` (s); ``t_last``: vehicle time of the last
        guidance step (None: none since the start or the last resync); ``started``: a guidance
        step was run since the start."""
        jump, why = None, []
        back = t_last - (1e-9 if self.lockstep else self.JUMP_BACK) if t_last is not None else 0.0
        if t_last is not None and not back <= t <= t_last + self.JUMP_AHEAD:   # lockstep never goes back
            c = self._jump
            if c is not None and c[0] - 1e-9 <= t <= c[0] + 1.0:
                c = (t, c[1] + 1)
            else:
                c = (t, 1)
                jump = f"time {t:.3f} s, last step {t_last:.3f} s"
            self._jump = c
            if c[1] < self.RESYNC_AFTER:
                return Verdict(IGNORE, jump)
            self._jump = None
            why.append(f"vehicle clock {'reset' if t < t_last else 'jumped'}: {t_last:.3f} s -> {t:.3f} s")
            t_last = None
        else:
            self._jump = None
        if t_last is None and not started and t > self.JOIN_AFTER and not self._joined:
            self._joined = True
            why.append(f"joining a flight in progress at t = {t:.2f} s")
        if t_last is not None and t < t_last + (0.5 if self.lockstep else 0.9) * self.gdt:
            return Verdict(EARLY, jump, tuple(why)) if jump or why else _EARLY   # faster, or a repeat
        return Verdict(STEP, jump, tuple(why)) if jump or why else _STEP
