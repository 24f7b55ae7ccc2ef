"""A periodic timer that does not drift (docs/sitl.md, "Speed"): ``fn()`` at ``t0 + k period``
on the event loop's (monotonic) clock, whatever ``fn`` costs and however late the loop runs it.
Ticks the loop could not run in time are skipped, not run in a burst (``missed``).

``await asyncio.sleep(period)`` in a loop drifts by the callback's cost and the loop's lateness
at every tick: on a loaded machine the agent's 1 Hz heartbeat and 10 Hz watchdog slipped.
"""
from __future__ import annotations


class PeriodicTimer:
    def __init__(self, loop, period: float, fn, start: float | None = None):
        if not period > 0:
            raise ValueError(f"timer period {period!r} must be > 0")
        self.loop, self.period, self.fn = loop, float(period), fn
        self.t0 = loop.time() if start is None else float(start)
        self.k = 0              # the slot of the next tick: t0 + k period
        self.missed = 0         # slots skipped because the loop came back too late
        self.handle = None

    def start(self) -> "PeriodicTimer":
        self._schedule()
        return self

    def _schedule(self) -> None:
        self.k += 1
        due = self.t0 + self.k * self.period
        now = self.loop.time()
        if due <= now:                      # late: the slots already past are skipped
            n = int((now - due) // self.period) + 1
            self.missed += n
            self.k += n
            due = self.t0 + self.k * self.period
        self.handle = self.loop.call_at(due, self._tick)

    def _tick(self) -> None:
        try:
            self.fn()
        finally:
            if self.handle is not None:    # not cancelled from inside fn
                self._schedule()

    def cancel(self) -> None:
        if self.handle is not None:
            self.handle.cancel()
            self.handle = None
