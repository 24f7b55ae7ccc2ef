"""The MAVLink dialect every link speaks: pymavlink's ``mavutil.mavlink`` (ardupilotmega, a
superset of common.xml) in MAVLink 2, even when pymavlink was imported earlier without
``MAVLINK20`` (then the dialect is re-loaded in MAVLink 2)."""
from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":  # imported earlier without MAVLINK20
    os.environ["MAVLINK20"] = "1"
    mavutil.set_dialect(mavutil.current_dialect)
mavlink = mavutil.mavlink
