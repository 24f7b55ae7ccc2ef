"""MAVProxy-style telemetry logs (``.tlog``): each record is a big-endian uint64 of microseconds
since the Unix epoch, then the raw MAVLink frame. Written by the agent (its vehicle link) and by
the world (one per vehicle); read back by ``mavutil.mavlink_connection(path)``."""
from __future__ import annotations

import struct
import time


class TlogWriter:
    """Append frames to a MAVProxy-style telemetry log."""

    def __init__(self, path):
        self.f = open(path, "wb")

    def write(self, msgbuf: bytes, t: float | None = None) -> None:
        """One record stamped ``t`` (Unix seconds; None: now)."""
        self.write_us(int((time.time() if t is None else t) * 1e6), msgbuf)

    def write_us(self, usec: int, msgbuf: bytes) -> None:
        """One record stamped ``usec`` (integer microseconds since the Unix epoch)."""
        self.f.write(struct.pack(">Q", usec) + bytes(msgbuf))

    def close(self) -> None:
        if not self.f.closed:
            self.f.flush()
            self.f.close()
