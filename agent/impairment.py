"""Seeded, per-packet impairment of the peer radio link (docs/sitl.md, "Peer link").

The sender applies it: every outgoing peer packet is handed to :meth:`Impairer.submit` with the
time it is sent, and :meth:`Impairer.pop_due` returns the packets whose delivery time has come.
Nothing here reads a clock or touches a socket: the time is passed in (vehicle time in lockstep,
``time.monotonic()`` otherwise) or taken from an injected ``clock`` callable, and all randomness
comes from the ``numpy.random.Generator`` given at construction.

Model, per submitted packet (in this order):

- Gilbert-Elliott channel state: a two-state Markov chain stepped once per packet, good -> bad
  with probability ``burst_enter``, bad -> good with ``burst_exit``; the packet is lost with
  probability ``loss`` in the good state and ``burst_loss`` in the bad state. With
  ``burst_enter = 0`` (default) this is independent (Bernoulli) loss at rate ``loss``.
- Delay: ``delay + jitter * U(-1, 1)``, clipped at 0, so within
  ``[max(0, delay - jitter), delay + jitter]``.
- Reordering: with probability ``reorder`` the packet is held ``reorder_extra`` seconds more, so
  packets sent after it overtake it.
- Duplication: with probability ``duplicate`` a second copy is scheduled with its own delay draw.

Each packet consumes exactly :data:`DRAWS_PER_PACKET` uniforms whatever the settings, so the
random stream stays aligned when one setting changes.
"""
from __future__ import annotations

import heapq
import math
import re
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

DRAWS_PER_PACKET = 6
_UNITS = {"": 1.0, "s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "ns": 1e-9}
_DURATION = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*([a-zµ]*)\s*$")


def parse_duration(text: str | float, what: str = "duration") -> float:
    """``"5ms"``, ``"1.5 ms"``, ``"200us"``, ``"0.005"``, ``"2s"`` -> seconds (>= 0)."""
    if isinstance(text, (int, float)):
        value = float(text)
    else:
        m = _DURATION.match(str(text))
        if not m or m.group(2) not in _UNITS:
            raise ValueError(f"{what}: cannot read {text!r} as a duration (e.g. 5ms, 200us, 0.01)")
        value = float(m.group(1)) * _UNITS[m.group(2)]
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"{what}: {text!r} must be a finite duration >= 0")
    return value


def parse_probability(text: str | float, what: str = "probability") -> float:
    """``"0.1"`` or ``"10%"`` -> 0.1, checked to lie in [0, 1]."""
    s = str(text).strip()
    try:
        value = float(s[:-1]) / 100.0 if s.endswith("%") else float(s)
    except ValueError:
        raise ValueError(f"{what}: cannot read {text!r} as a probability (e.g. 0.1 or 10%)") from None
    if not (0.0 <= value <= 1.0):
        raise ValueError(f"{what}: {text!r} must lie in [0, 1]")
    return value


@dataclass(frozen=True)
class ImpairmentConfig:
    """Settings of one sender's impairment. Times in seconds, probabilities per packet."""

    loss: float = 0.0
    delay: float = 0.0
    jitter: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    reorder_extra: float = 0.01
    burst_enter: float = 0.0
    burst_exit: float = 1.0
    burst_loss: float = 1.0

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder", "burst_enter", "burst_exit", "burst_loss"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 <= v <= 1.0):
                raise ValueError(f"impairment {name}={v!r}: must lie in [0, 1]")
        for name in ("delay", "jitter", "reorder_extra"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0.0):
                raise ValueError(f"impairment {name}={v!r}: must be a finite time >= 0 s")
        if self.burst_enter > 0 and self.burst_exit <= 0:
            raise ValueError("impairment burst_exit=0 with burst_enter>0: the channel would never recover")

    @property
    def bad_fraction(self) -> float:
        """Stationary probability of the Gilbert-Elliott bad state."""
        if self.burst_enter <= 0:
            return 0.0
        return self.burst_enter / (self.burst_enter + self.burst_exit)

    @property
    def mean_loss(self) -> float:
        """Long-run fraction of packets lost (stationary Gilbert-Elliott chain)."""
        pb = self.bad_fraction
        return (1.0 - pb) * self.loss + pb * self.burst_loss

    @property
    def min_delay(self) -> float:
        return max(0.0, self.delay - self.jitter)

    @property
    def max_delay(self) -> float:
        return self.delay + self.jitter + (self.reorder_extra if self.reorder > 0 else 0.0)

    @property
    def is_null(self) -> bool:
        """True when every packet is delivered once, at once, in order."""
        return (self.loss == 0 and self.delay == 0 and self.jitter == 0 and self.duplicate == 0
                and self.reorder == 0 and (self.burst_enter == 0 or self.burst_loss == 0))


@dataclass
class ImpairmentCounters:
    submitted: int = 0
    lost: int = 0
    burst_lost: int = 0
    duplicated: int = 0
    reordered: int = 0
    delivered: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass(order=True)
class _Pending:
    due: float
    seq: int
    packet: Any = field(compare=False)


class Impairer:
    """Schedules submitted packets for delivery according to an :class:`ImpairmentConfig`."""

    def __init__(self, config: ImpairmentConfig, rng: np.random.Generator,
                 clock: Callable[[], float] | None = None):
        self.config = config
        self.rng = rng
        self.clock = clock
        self.counters = ImpairmentCounters()
        self._bad = False
        self._seq = 0
        self._heap: list[_Pending] = []

    def _now(self, t: float | None) -> float:
        if t is not None:
            return float(t)
        if self.clock is None:
            raise ValueError("Impairer: no time given and no clock injected")
        return float(self.clock())

    def _delay(self, u: float) -> float:
        c = self.config
        return max(0.0, c.delay + c.jitter * (2.0 * u - 1.0))

    def _push(self, due: float, packet: Any) -> None:
        heapq.heappush(self._heap, _Pending(due, self._seq, packet))
        self._seq += 1

    def submit(self, packet: Any, t: float | None = None) -> int:
        """Hand one packet sent at time ``t``; returns how many copies were scheduled (0, 1, 2)."""
        c = self.config
        now = self._now(t)
        u = self.rng.random(DRAWS_PER_PACKET)
        self.counters.submitted += 1
        if c.burst_enter > 0:
            self._bad = (u[0] >= c.burst_exit) if self._bad else (u[0] < c.burst_enter)
        p_loss = c.burst_loss if self._bad else c.loss
        if u[1] < p_loss:
            self.counters.lost += 1
            self.counters.burst_lost += int(self._bad)
            return 0
        due = now + self._delay(u[2])
        if u[4] < c.reorder:
            due += c.reorder_extra
            self.counters.reordered += 1
        self._push(due, packet)
        if u[3] < c.duplicate:
            self._push(now + self._delay(u[5]), packet)
            self.counters.duplicated += 1
            return 2
        return 1

    def pop_due(self, t: float | None = None) -> list[Any]:
        """Packets whose delivery time is <= ``t``, earliest first (ties in submission order)."""
        now = self._now(t)
        out = []
        while self._heap and self._heap[0].due <= now:
            out.append(heapq.heappop(self._heap).packet)
        self.counters.delivered += len(out)
        return out

    def pop_due_timed(self, t: float | None = None) -> list[tuple[float, Any]]:
        """Like :meth:`pop_due` but with each packet's scheduled delivery time."""
        now = self._now(t)
        out = []
        while self._heap and self._heap[0].due <= now:
            p = heapq.heappop(self._heap)
            out.append((p.due, p.packet))
        self.counters.delivered += len(out)
        return out

    def next_due(self) -> float | None:
        """Delivery time of the earliest pending packet, or None."""
        return self._heap[0].due if self._heap else None

    def pending(self) -> int:
        return len(self._heap)

    def flush(self) -> list[Any]:
        """Every pending packet regardless of time (used at shutdown)."""
        out = [p.packet for p in sorted(self._heap)]
        self._heap.clear()
        self.counters.delivered += len(out)
        return out
