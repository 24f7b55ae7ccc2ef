"""The agent's truth-free step log, ``agentN.csv`` (docs/sitl.md): one row per guidance step."""
from __future__ import annotations

import csv
import os

LOG_FIELDS = ("t", "time_boot_ms", "north", "east", "down", "psi", "v_cmd", "omega_cmd", "alt_cmd",
              "z", "s_s", "e_d", "e_psi", "action", "n_peers", "latency_us")


class StepLog:
    """CSV writer of :data:`LOG_FIELDS` rows."""

    def __init__(self, path):
        self.file = open(path, "w", newline="")
        self._csv = csv.writer(self.file)
        self._csv.writerow(LOG_FIELDS)

    def row(self, t, t_ms, pos, psi, out, n_peers, lat_s) -> None:
        pn, pe, pd = pos.tolist()         # Python floats: same text, cheaper formatting
        self._csv.writerow([repr(t), t_ms, f"{pn:.4f}", f"{pe:.4f}", f"{pd:.4f}",
                            f"{psi:.7f}", repr(out["v_cmd"]), repr(out["omega_cmd"]),
                            repr(out["alt_cmd"]), out["z"], out["s_s"], f"{out['e_d']:.5f}",
                            f"{out['e_psi']:.6f}", out["action"], n_peers,
                            int(lat_s * 1e6)])

    def flush(self) -> None:
        self.file.flush()

    def close(self) -> None:
        if not self.file.closed:
            self.file.flush()
            os.fsync(self.file.fileno())
            self.file.close()
