"""Helpers shared by the tests that drive one AgentProcess in-process (no subprocess)."""
from __future__ import annotations

import select
import time


def pump(proc, wait: float = 0.2) -> None:
    """Let the agent read what is waiting on its vehicle socket (up to ``wait`` s)."""
    deadline = time.monotonic() + wait
    while time.monotonic() < deadline:
        r, _, _ = select.select([proc.vehicle.fileno()], [], [], 0.02)
        if not r:
            return
        proc._on_vehicle()
