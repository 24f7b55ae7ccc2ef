"""Autopilot personalities of the emulated vehicle (docs/hardware.md, "simplant personalities").

Each personality is a subclass of :class:`simplant.mavlink_vehicle.MavlinkVehicle` (the
telemetry, streams, commands and encoding stay the base's): it changes what the vehicle says
it is (HEARTBEAT autopilot / custom mode numbers), what it honours and ignores, and what it
does when its companion stops talking, as the real autopilot documents and implements:

- ``generic``: the base class itself (docs/sitl.md).
- ``ardupilot``: ArduPlane GUIDED (:mod:`.ardupilot`).
- ``px4``: PX4 fixed-wing OFFBOARD (:mod:`.px4`).
"""
from __future__ import annotations

from ..mavlink_vehicle import MavlinkVehicle, VehicleConfig
from .base import PersonalityBase, course_rate, orbit_course  # noqa: F401 (the package's names)

KINDS = ("generic", "ardupilot", "px4")


def make_vehicle(kind: str, cfg: VehicleConfig, v0: float, alt0: float, psi0: float,
                 pos0=(0.0, 0.0), limits: dict | None = None) -> MavlinkVehicle:
    """A vehicle of personality ``kind`` (``limits``: v_min, v_max, roll_max of the airframe)."""
    if kind == "generic":
        return MavlinkVehicle(cfg, v0, alt0, psi0)
    if kind == "ardupilot":
        from .ardupilot import ArduPlaneVehicle
        return ArduPlaneVehicle(cfg, v0, alt0, psi0, pos0=pos0, limits=limits)
    if kind == "px4":
        from .px4 import PX4Vehicle
        return PX4Vehicle(cfg, v0, alt0, psi0, pos0=pos0, limits=limits)
    raise ValueError(f"autopilot {kind!r}: expected one of {', '.join(KINDS)}")
