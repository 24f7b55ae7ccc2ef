"""A minimal ground station for fleet-launch: listens to the world's GCS stream (every vehicle's
telemetry, MAVLink 2) and keeps what the live status line shows."""
from __future__ import annotations

import math
import os
import socket

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402
from agent.link.datagram import datagram_parser  # noqa: E402

MODE_NAMES = {15: "GUIDED", 7: "CRUISE"}


class GroundStation:
    def __init__(self, port: int, n: int, to_ned, host: str = "127.0.0.1"):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.n = n
        self.to_ned = to_ned
        self.pos = np.full((n, 3), np.nan)
        self.t_ms = np.full(n, -1, dtype=np.int64)
        self.mode = [None] * n
        self.failsafe_text = [False] * n
        self.min_sep = math.inf
        self.messages = 0

    def poll(self) -> int:
        """Read everything waiting; returns the number of datagrams."""
        k = 0
        while True:
            try:
                data = self.sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                continue
            k += 1
            parser = datagram_parser(None, mavlink2)
            try:
                msgs = parser.parse_buffer(data) or []
            except Exception:
                continue
            for m in msgs:
                self._on(m)
        return k

    def _on(self, m) -> None:
        i = m.get_srcSystem() - 1
        if not 0 <= i < self.n:
            return
        self.messages += 1
        t = m.get_type()
        if t == "GLOBAL_POSITION_INT":
            self.pos[i] = self.to_ned(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3)
            self.t_ms[i] = m.time_boot_ms
            if np.all(np.isfinite(self.pos)) and self.n > 1:
                ii, jj = np.triu_indices(self.n, 1)
                d = np.linalg.norm(self.pos[ii] - self.pos[jj], axis=1)
                self.min_sep = min(self.min_sep, float(d.min()))
        elif t == "HEARTBEAT" and m.get_srcComponent() == 1:
            self.mode[i] = MODE_NAMES.get(m.custom_mode, str(m.custom_mode))
        elif t == "STATUSTEXT" and "Failsafe" in m.text and "cleared" not in m.text:
            self.failsafe_text[i] = True

    def sim_time(self) -> float:
        return float(self.t_ms.max()) * 1e-3 if (self.t_ms >= 0).any() else 0.0

    def close(self) -> None:
        self.sock.close()
