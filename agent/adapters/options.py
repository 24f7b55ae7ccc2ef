"""uav-agent's hardware options (docs/hardware.md): autopilot, safety gates, vehicle clock."""
from __future__ import annotations

import argparse
import math

from agent.gates import Fence, SafetyConfig, mode_number


def _fence_polygon(text: str):
    try:
        pts = [tuple(float(v) for v in p.split(",")) for p in text.split(";") if p.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected N,E;N,E;N,E (metres about home)") from None
    if len(pts) < 3 or any(len(p) != 2 or not all(math.isfinite(v) for v in p) for p in pts):
        raise argparse.ArgumentTypeError(f"{text!r}: expected at least 3 points N,E;N,E;N,E (metres)")
    return pts


def _finite(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r}: must be finite")
    return v


def _positive(text: str) -> float:
    v = _finite(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: must be > 0")
    return v


def _nonneg(text: str) -> float:
    v = _finite(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: must be >= 0")
    return v


def add_hardware_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("real autopilots and safety (docs/hardware.md)")
    g.add_argument("--autopilot", default="auto", choices=("auto", "ardupilot", "px4", "generic"),
                   help="adapter: from the vehicle's HEARTBEAT (auto, default) or forced")
    g.add_argument("--allow-arm", action="store_true", help="may arm a disarmed vehicle (never by default)")
    g.add_argument("--set-mode", action="store_true",
                   help="may switch the vehicle into the expected mode (GUIDED / OFFBOARD); never by default")
    g.add_argument("--expected-mode", default=None, metavar="MODE",
                   help="mode the agent flies in (default GUIDED for ArduPlane/generic, OFFBOARD for PX4)")
    g.add_argument("--handback-mode", default=None, metavar="MODE",
                   help="mode asked for when the agent gives control back (e.g. LOITER, RTL); "
                        "default: just stop streaming (the autopilot's own failsafe takes over)")
    g.add_argument("--fence-radius", default=None, type=_positive, metavar="M",
                   help="geofence: circle of this radius about home (m)")
    g.add_argument("--fence-polygon", default=None, type=_fence_polygon, metavar="N,E;N,E;...",
                   help="geofence: polygon about home (NED metres)")
    g.add_argument("--alt-min", default=-math.inf, type=_finite, metavar="M", help="altitude band floor (m above home)")
    g.add_argument("--alt-max", default=math.inf, type=_finite, metavar="M", help="altitude band ceiling (m above home)")
    g.add_argument("--position-timeout", default=1.5, type=_positive, metavar="S",
                   help="hand back after this long without GLOBAL_POSITION_INT (s, real time)")
    g.add_argument("--time-source", default="boot", choices=("boot", "vehicle"),
                   help="virtual-leader time: vehicle time_boot_ms (boot) or the vehicle's UTC clock "
                        "(SYSTEM_TIME time_unix_usec) minus --t0 (vehicle)")
    g.add_argument("--t0", default=None, type=_finite, metavar="UNIX_S",
                   help="mission epoch for --time-source vehicle (UTC seconds; every agent the same)")
    g.add_argument("--px4-speed", default="param", choices=("param", "none"),
                   help="PX4 airspeed channel: FW_AIRSPD_TRIM by PARAM_SET (param) or none (trim)")
    g.add_argument("--speed-quantum", default=None, type=_nonneg, metavar="M_S",
                   help="re-send the airspeed command (ArduPlane GUIDED_CHANGE_SPEED, PX4 FW_AIRSPD_TRIM) only "
                        "after it moved this much (default: ArduPlane 0.01, PX4 0.1 m/s)")
    g.add_argument("--speed-interval", default=None, type=_nonneg, metavar="S",
                   help="and at most once per this many seconds (default: ArduPlane 0 = every guidance step, "
                        "PX4 0.2 s); 0.1 with --speed-quantum 0.1 fits a 57600-baud radio (docs/hardware.md)")


def hardware_from_args(a: argparse.Namespace):
    """HardwareOptions from parsed args; ValueError naming the option on a bad mode name."""
    from agent.adapters.control import HardwareOptions
    safety = SafetyConfig(fence=Fence(radius=a.fence_radius, polygon=a.fence_polygon),
                          alt_min=a.alt_min, alt_max=a.alt_max, position_timeout=a.position_timeout,
                          allow_arm=a.allow_arm, set_mode=a.set_mode, expected_mode=a.expected_mode,
                          handback_mode=a.handback_mode)
    if a.alt_min > a.alt_max:
        raise ValueError(f"--alt-min {a.alt_min:g} above --alt-max {a.alt_max:g}")
    kinds = ("ardupilot", "px4", "generic") if a.autopilot == "auto" else (a.autopilot,)
    for opt, name in (("--handback-mode", a.handback_mode), ("--expected-mode", a.expected_mode)):
        if name is not None and not any(_known(k, name) for k in kinds):
            raise ValueError(f"{opt} {name!r}: not a mode of {' / '.join(kinds)}")
    return HardwareOptions(autopilot=a.autopilot, safety=safety, time_source=a.time_source,
                           t0_unix=a.t0, px4_speed=a.px4_speed, speed_quantum=a.speed_quantum,
                           speed_interval=a.speed_interval)


def _known(kind: str, name: str) -> bool:
    try:
        mode_number(kind, name)
        return True
    except ValueError:
        return False
