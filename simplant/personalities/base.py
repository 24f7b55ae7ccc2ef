"""The shared pieces of the vehicle personalities (simplant/personalities/__init__.py): the
orbit and course-hold laws and the parameter-table base class."""
from __future__ import annotations

import dataclasses
import math

from ..mavlink_vehicle import MavlinkVehicle, VehicleConfig, mavlink, wrap_pi


def orbit_course(n: float, e: float, cn: float, ce: float, radius: float, clockwise: bool = True,
                 k: float = 2.0) -> float:
    """Desired course of a circular-orbit vector field (Beard & McLain, Small Unmanned Aircraft,
    Sec. 10.3): far away it points at the circle, on it along it."""
    d = math.hypot(n - cn, e - ce)
    gamma = math.atan2(e - ce, n - cn)
    lam = 1.0 if clockwise else -1.0
    return gamma + lam * (math.pi / 2 + math.atan(k * (d - radius) / max(radius, 1.0)))


def course_rate(chi_d: float, psi: float, gain: float = 0.5) -> float:
    """Turn-rate command of a course hold (the airframe applies its own limits)."""
    return gain * wrap_pi(chi_d - psi)


class PersonalityBase(MavlinkVehicle):
    """Shared bits: a parameter table (PARAM_SET / PARAM_REQUEST_READ -> PARAM_VALUE), the
    base's CRUISE failsafe disabled (each personality has its own), a navigation turn."""

    PARAMS: dict = {}

    def __init__(self, cfg: VehicleConfig, v0, alt0, psi0, pos0=(0.0, 0.0), limits=None):
        self.own_timeout = cfg.setpoint_timeout
        cfg = dataclasses.replace(cfg, setpoint_timeout=math.inf)
        super().__init__(cfg, v0, alt0, psi0)
        self.params = dict(self.PARAMS)
        self.pos0 = (float(pos0[0]), float(pos0[1]))
        self._last_tick_us = 0
        self.counts["ignored"] = 0

    # parameters ------------------------------------------------------------
    def _param_value(self, name: str):
        names = list(self.params)
        return self.mav.param_value_encode(name.encode(), float(self.params[name]),
                                           mavlink.MAV_PARAM_TYPE_REAL32, len(names), names.index(name))

    def set_param(self, name: str, value: float) -> bool:
        if name not in self.params or not math.isfinite(value):
            return False
        self.params[name] = float(value)
        return True

    def handle(self, msg, t_us: int | None = None) -> list:
        mt = msg.get_type()
        if mt in ("PARAM_SET", "PARAM_REQUEST_READ"):
            if t_us is not None:
                self.t_us = int(t_us)
            self.counts["rx"] += 1
            if not self._for_me(msg):
                self.reject()
                return []
            name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else \
                msg.param_id.decode(errors="replace").rstrip("\x00")
            if mt == "PARAM_SET":
                if not self.set_param(name, float(msg.param_value)):
                    self.reject()
                    return []
                self.counts["commands"] += 1
            elif name not in self.params:
                return []
            return [self._param_value(name)]
        return super().handle(msg, t_us)

    def _dt(self, t_us: int) -> float:
        dt = max(0, t_us - self._last_tick_us) * 1e-6
        self._last_tick_us = t_us
        return dt
