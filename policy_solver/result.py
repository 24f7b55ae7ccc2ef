"""What every planner returns."""
from __future__ import annotations

from dataclasses import dataclass, field

from .policy import JointPolicy


@dataclass
class SolveResult:
    """A planner's answer.

    ``value`` is the exact value of ``policy`` (Eq. 1) from the model's start distribution;
    ``upper_bound`` is a sound bound on the optimum where the planner has one (an optimal
    planner that finished reports ``upper_bound == value``); ``stats`` holds solver-specific
    counts (restarts, iterations, nodes expanded, ...). ``stopped`` is ``None`` for a planner that
    ran to its end, ``"time"`` or ``"memory"`` when the time limit or the memory budget ended it
    early with the best policy found so far (``stats["stop_reason"]`` says what ran out).
    """

    policy: JointPolicy
    value: float
    solver: str
    horizon: int
    seconds: float
    upper_bound: float | None = None
    seed: int | None = None
    optimal: bool = False
    stats: dict = field(default_factory=dict)
    stopped: str | None = None
