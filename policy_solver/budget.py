"""Memory and time budgets of a solve (``policy-solve --memory``, ``--time-limit``).

A :class:`Budget` holds a memory limit (bytes for the whole process) and an optional deadline
(a ``time.perf_counter()`` value). Planners call :meth:`Budget.need` with the size of a table
*before* allocating it: the call raises :class:`OverBudget` (a ``MemoryError``) when the
process's resident memory plus the table would exceed the limit, so a planner can stop and
return the best it has instead of being killed by the kernel. :meth:`Budget.check_time` raises
:class:`OutOfTime` once the deadline has passed.

The default memory limit is :data:`DEFAULT_FRACTION` of the machine's RAM (or of the cgroup's
limit when that is lower).
"""
from __future__ import annotations

import math
import os
import re
import time

#: Default memory budget: this fraction of the machine's (or cgroup's) memory.
DEFAULT_FRACTION = 0.5
_UNITS = {"": 1, "B": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}
_SIZE = re.compile(r"\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([KMGT]?)(?:I?B)?\s*$", re.IGNORECASE)


class OverBudget(MemoryError):
    """A table that would not fit the memory budget (raised before allocating it)."""

    reason = "memory"


class OutOfTime(Exception):
    """The deadline of the budget has passed."""

    reason = "time"


def physical_memory() -> int:
    """Bytes of RAM of the machine, capped by a cgroup (v2 or v1) memory limit when one is set."""
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        total = 8 << 30
    for p in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            with open(p, encoding="ascii") as f:
                text = f.read().strip()
        except OSError:
            continue
        if text.isdigit() and 0 < int(text) < total:
            total = int(text)
    return int(total)


def default_memory() -> int:
    return int(DEFAULT_FRACTION * physical_memory())


def parse_size(text: str) -> int:
    """``'8G'``, ``'8GB'``, ``'8GiB'``, ``'512M'``, ``'1.5g'``, ``'100000000'`` -> bytes (K/M/G/T are
    powers of 1024). ValueError for anything else or a size below 1 MiB."""
    m = _SIZE.match(str(text))
    if not m:
        raise ValueError(f"expected a size such as 8G, 512M or 1.5G, got {text!r}")
    n = float(m.group(1)) * _UNITS[m.group(2).upper()]
    if not math.isfinite(n) or n < (1 << 20):
        raise ValueError(f"a memory budget must be at least 1M, got {text!r}")
    return int(n)


def format_size(n: float) -> str:
    for unit, div in (("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if abs(n) >= div:
            return f"{n / div:.3g} {unit}"
    return f"{int(n)} B"


def current_rss() -> int:
    """Resident memory of this process in bytes (0 when it cannot be read)."""
    try:
        with open("/proc/self/statm", encoding="ascii") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        try:
            import resource
            return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024
        except Exception:                                   # pragma: no cover
            return 0


class Budget:
    """Memory limit in bytes (whole process) and an optional deadline (see the module docstring)."""

    def __init__(self, memory: int | None = None, time_limit: float | None = None, start: float | None = None):
        self.memory = default_memory() if memory is None else int(memory)
        self.start = time.perf_counter() if start is None else float(start)
        self.time_limit = None if time_limit is None else float(time_limit)
        self.deadline = None if time_limit is None else self.start + float(time_limit)

    @classmethod
    def of(cls, budget: "Budget | None" = None, time_limit: float | None = None) -> "Budget":
        """``budget`` itself, or a default one with ``time_limit`` (the planners' ``time_limit=`` argument)."""
        if budget is not None:
            if time_limit is not None:
                return budget.until(time.perf_counter() + time_limit)
            return budget
        return cls(time_limit=time_limit)

    def until(self, deadline: float | None) -> "Budget":
        """The same memory limit with the earlier of the two deadlines."""
        b = Budget(self.memory)
        b.start = self.start
        if deadline is None:
            b.deadline = self.deadline
        else:
            b.deadline = deadline if self.deadline is None else min(deadline, self.deadline)
        b.time_limit = None if b.deadline is None else b.deadline - b.start
        return b

    # ---------------------------------------------------------------- time
    def seconds_left(self) -> float:
        return math.inf if self.deadline is None else self.deadline - time.perf_counter()

    def expired(self) -> bool:
        return self.deadline is not None and time.perf_counter() > self.deadline

    def check_time(self, what: str = "the solve") -> None:
        if self.expired():
            raise OutOfTime(f"{what}: time limit reached")

    # -------------------------------------------------------------- memory
    def fits(self, nbytes: float) -> bool:
        return current_rss() + float(nbytes) <= self.memory

    def need(self, nbytes: float, what: str) -> None:
        """Raise :class:`OverBudget` unless ``nbytes`` more fit the budget (call before allocating).

        The resident size is re-read unless a reading of the last 50 ms leaves four times the room
        asked for (small requests in a tight loop cost no system call)."""
        now = time.perf_counter()
        rss, at = getattr(self, "_rss", (0, -1.0))
        if now - at < 0.05 and rss + 4.0 * float(nbytes) <= self.memory:
            return
        rss = current_rss()
        self._rss = (rss, now)
        if rss + float(nbytes) > self.memory:
            raise OverBudget(f"{what} needs {format_size(nbytes)} (memory budget {format_size(self.memory)}, "
                             f"{format_size(rss)} in use)")

    def need_floats(self, n: float, what: str) -> None:
        self.need(8.0 * float(n), what)


def unlimited() -> Budget:
    """A budget that only refuses what the machine cannot hold (used when no budget is given)."""
    return Budget(memory=physical_memory())
