"""Safety gates of the agent (pure; docs/hardware.md, "Safety gates and failsafes").

The agent takes control only when every gate passes and gives it back when a gate breaks:

- before control (:meth:`SafetyGate.preflight`): the vehicle is armed (the agent arms it only
  with ``allow_arm``), in the expected mode (the agent asks for it only with ``set_mode``),
  has a 3-D fix (GPS_RAW_INT fix_type >= ``min_fix``), is inside the geofence (circle around
  home, or polygon) and inside the altitude band, and (``time_source = vehicle``) its clock
  is known (SYSTEM_TIME time_unix_usec);
- while in control (:meth:`SafetyGate.monitor`): still inside fence and altitude band, the
  position stream fresh (``position_timeout`` s), the mode still the expected one (a pilot or
  the autopilot's own failsafe took over: the agent stops at once, it never fights back).

Each check returns a :class:`Verdict`; the process acts on it (stop streaming, optional
hand-back mode, exit). No I/O here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

# hand-back / expected mode names -> custom_mode, per autopilot (docs/hardware.md)
ARDUPLANE_MODES = {"MANUAL": 0, "CIRCLE": 1, "STABILIZE": 2, "FBWA": 5, "FBWB": 6, "CRUISE": 7,
                   "AUTO": 10, "RTL": 11, "LOITER": 12, "GUIDED": 15}
PX4_MODES = {"OFFBOARD": 6 << 16, "HOLD": (4 << 16) | (3 << 24), "LOITER": (4 << 16) | (3 << 24),
             "RTL": (4 << 16) | (5 << 24), "RETURN": (4 << 16) | (5 << 24), "POSCTL": 3 << 16,
             "ALTCTL": 2 << 16, "MISSION": (4 << 16) | (4 << 24)}
GENERIC_MODES = {"CRUISE": 7, "GUIDED": 15, "LOITER": 7, "RTL": 7}
EXPECTED = {"ardupilot": "GUIDED", "px4": "OFFBOARD", "generic": "GUIDED"}


def mode_table(kind: str) -> dict:
    return {"ardupilot": ARDUPLANE_MODES, "px4": PX4_MODES}.get(kind, GENERIC_MODES)


def mode_number(kind: str, name: str) -> int:
    """Custom mode of ``name`` for autopilot ``kind``; ValueError if it has none."""
    t = mode_table(kind)
    key = str(name).upper()
    if key not in t:
        raise ValueError(f"mode {name!r} unknown for {kind} (one of {', '.join(sorted(t))})")
    return t[key]


def mode_name(kind: str, number: int) -> str:
    for k, v in mode_table(kind).items():
        if v == number:
            return k
    return str(number)


def px4_set_mode_params(custom_mode: int) -> tuple[float, float]:
    """MAV_CMD_DO_SET_MODE param2 (main mode), param3 (sub mode) of a PX4 custom mode."""
    return float((custom_mode >> 16) & 0xFF), float((custom_mode >> 24) & 0xFF)


@dataclass
class Fence:
    """Circle (``radius`` m about home) and/or polygon (NED (north, east) vertices, m)."""
    radius: float | None = None
    polygon: list | None = None

    def contains(self, n: float, e: float) -> bool:
        if self.radius is not None and math.hypot(n, e) > self.radius:
            return False
        if self.polygon:
            return point_in_polygon(n, e, self.polygon)
        return True


def point_in_polygon(n: float, e: float, poly) -> bool:
    """Even-odd rule; points on an edge count as inside."""
    inside = False
    k = len(poly)
    for i in range(k):
        (n1, e1), (n2, e2) = poly[i], poly[(i + 1) % k]
        # on the edge
        cross = (n2 - n1) * (e - e1) - (e2 - e1) * (n - n1)
        if abs(cross) < 1e-9 and min(n1, n2) - 1e-9 <= n <= max(n1, n2) + 1e-9 \
                and min(e1, e2) - 1e-9 <= e <= max(e1, e2) + 1e-9:
            return True
        if (e1 > e) != (e2 > e):
            n_at = n1 + (e - e1) * (n2 - n1) / (e2 - e1)
            if n < n_at:
                inside = not inside
    return inside


@dataclass
class SafetyConfig:
    autopilot: str = "generic"
    expected_mode: str | None = None     # None: EXPECTED[autopilot]
    fence: Fence = field(default_factory=Fence)
    alt_min: float = -math.inf           # m above home
    alt_max: float = math.inf
    min_fix: int = 3                     # GPS_FIX_TYPE_3D_FIX
    position_timeout: float = 1.0        # s without GLOBAL_POSITION_INT while in control
    allow_arm: bool = False
    set_mode: bool = False
    handback_mode: str | None = None     # e.g. LOITER / RTL; None: just stop streaming
    need_clock: bool = False             # time_source = vehicle: SYSTEM_TIME seen


@dataclass
class Observed:
    """What the agent has heard from its vehicle (None: not heard yet)."""
    armed: bool | None = None
    custom_mode: int | None = None
    fix_type: int | None = None
    pos: tuple | None = None             # NED about home (m)
    clock: bool = False
    t_position: float | None = None      # monotonic s of the last GLOBAL_POSITION_INT


@dataclass(frozen=True)
class Verdict:
    ok: bool
    reasons: tuple = ()
    action: str | None = None            # "arm", "set_mode", "handback", "release"

    def __bool__(self) -> bool:
        return self.ok


class SafetyGate:
    def __init__(self, cfg: SafetyConfig):
        self.cfg = cfg
        self.kind = cfg.autopilot
        self.expected_name = (cfg.expected_mode or EXPECTED.get(cfg.autopilot, "GUIDED")).upper()
        self.expected = mode_number(self.kind, self.expected_name)
        self.handback = None if cfg.handback_mode is None else mode_number(self.kind, cfg.handback_mode)

    def _where(self, obs: Observed) -> list:
        r = []
        if obs.pos is None:
            return ["no position yet"]
        n, e, d = (float(x) for x in obs.pos)
        if not self.cfg.fence.contains(n, e):
            r.append(f"outside the geofence ({n:.0f} N, {e:.0f} E m from home)")
        alt = -d
        if not self.cfg.alt_min <= alt <= self.cfg.alt_max:
            r.append(f"altitude {alt:.1f} m outside [{self.cfg.alt_min:g}, {self.cfg.alt_max:g}]")
        return r

    def preflight(self, obs: Observed) -> Verdict:
        """May the agent start streaming? ``action`` says what it may do about a refusal."""
        r = []
        if obs.armed is None or obs.custom_mode is None:
            return Verdict(False, ("no HEARTBEAT from the autopilot yet",))
        if obs.fix_type is None or obs.fix_type < self.cfg.min_fix:
            r.append(f"GPS fix_type {obs.fix_type} < {self.cfg.min_fix}")
        r += self._where(obs)
        if self.cfg.need_clock and not obs.clock:
            r.append("no SYSTEM_TIME with a UTC time yet (--time-source vehicle)")
        if r:
            return Verdict(False, tuple(r))
        if not obs.armed:
            return Verdict(False, ("vehicle disarmed",), "arm" if self.cfg.allow_arm else None)
        if obs.custom_mode != self.expected:
            why = (f"mode {mode_name(self.kind, obs.custom_mode)}, expected {self.expected_name}",)
            if self.kind == "px4":     # OFFBOARD needs the stream first: stream, then switch
                return Verdict(True, why, "set_mode" if self.cfg.set_mode else None)
            return Verdict(False, why, "set_mode" if self.cfg.set_mode else None)
        return Verdict(True)

    def in_control(self, obs: Observed) -> bool:
        return bool(obs.armed) and obs.custom_mode == self.expected

    def monitor(self, obs: Observed, now: float) -> Verdict:
        """While in control: hand back (fence, altitude, stale position) or release (someone
        else changed the mode or disarmed)."""
        if not obs.armed or obs.custom_mode != self.expected:
            return Verdict(False, (f"mode now {mode_name(self.kind, obs.custom_mode)}"
                                   + ("" if obs.armed else ", disarmed"),), "release")
        r = self._where(obs)
        if obs.t_position is None or now - obs.t_position > self.cfg.position_timeout:
            r.append(f"position stream lost (> {self.cfg.position_timeout:g} s)")
        return Verdict(not r, tuple(r), "handback" if r else None)
