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
    def __init__(self, port: int, n: int, to_ned, host: str = "127.0.0.1", guidance_dt: float | None = None):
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
        self.min_sep = math.inf   # the final MDBA's definition: 3-D, same stamp, guidance grid
        self.messages = 0
        self.step_ms = max(1, int(round(guidance_dt * 1000))) if guidance_dt else 1
        self._at: dict[int, dict[int, np.ndarray]] = {}   # stamp -> {vehicle: position} not yet complete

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
            self._separation(i, int(m.time_boot_ms), self.pos[i].copy())
        elif t == "HEARTBEAT" and m.get_srcComponent() == 1:
            self.mode[i] = MODE_NAMES.get(m.custom_mode, str(m.custom_mode))
        elif t == "STATUSTEXT" and "Failsafe" in m.text and "cleared" not in m.text:
            self.failsafe_text[i] = True

    def _separation(self, i: int, ms: int, p: np.ndarray) -> None:
        """Minimum separation as the run folder's MDBA (tools/launch/runfolder.py, metrics):
        pair distances of the positions every vehicle reported with the same stamp on the
        guidance-period grid (its first report of that stamp), not of the latest reports."""
        if self.n < 2 or ms % self.step_ms:
            return
        at = self._at.setdefault(ms, {})
        at.setdefault(i, p)
        if len(at) == self.n:
            pos = np.array([at[k] for k in range(self.n)])
            ii, jj = np.triu_indices(self.n, 1)
            self.min_sep = min(self.min_sep, float(np.linalg.norm(pos[ii] - pos[jj], axis=1).min()))
            for old in [k for k in self._at if k <= ms]:   # complete: this one and every older one
                del self._at[old]
        elif len(self._at) > 256:                          # a vehicle silent: forget the oldest
            del self._at[min(self._at)]

    def sim_time(self) -> float:
        return float(self.t_ms.max()) * 1e-3 if (self.t_ms >= 0).any() else 0.0

    def close(self) -> None:
        self.sock.close()
