"""Helpers of the vehicle tests (personalities, conventions): a decoded round trip of a
message, a vehicle state and a vehicle of one personality, ticked once, no sockets."""
from __future__ import annotations

import math

import numpy as np

from simplant.mavlink_vehicle import VehicleConfig, mavlink
from simplant.personalities import make_vehicle
from simplant.vehicle_telemetry import VehicleState

ENC = mavlink.MAVLink(None, 255, 190)


def rt(msg):
    """Pack with a GCS encoder and decode, as the world does with a datagram."""
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(ENC)))


def state(n=0.0, e=0.0, psi=0.0, v=42.0, alt=100.0):
    return VehicleState(np.array([n, e, -alt]), psi, v, 0.0, 0.0, 0.0, 0, 0, int((584 + alt) * 1000),
                        int(alt * 1000))


def vehicle(kind):
    cfg = VehicleConfig(sysid=1, home=(-35.0, 149.0, 584.0), setpoint_timeout=1.0)
    veh = make_vehicle(kind, cfg, 42.0, 100.0, 0.0, limits={"v_min": 25.0, "v_max": 60.0,
                                                            "roll_max": math.radians(45)})
    veh.tick(0, state())
    return veh
