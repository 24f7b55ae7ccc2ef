"""Append-only CSV of finished points (``results/runs.csv``), the resume mechanism.

One row per flown point: its key, its parameters (config hash, scenario, method, horizon,
N, r_r, duration, sigma_pos, sigma_psi, seed, run, rep), every metric of
``tools.sim.metrics.summarize`` for that run (per-agent / per-pair values as JSON lists),
and the batch's wall time per run. Rows are appended and flushed (fsync) as each chunk
completes, so an interrupted sweep keeps every finished chunk; a torn last line (killed
mid-write) is ignored on reading. The latest row of a key wins.
"""
from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

import numpy as np

PARAM_COLS = ("key", "config_hash", "scenario", "method", "horizon", "n_agents", "r_r", "duration",
              "sigma_pos", "sigma_psi", "seed", "run", "rep")
#: summarize() keys (tools/sim/metrics.py); any other metric of a run (a key summarize adds
#: later, and the events() of tools/sim/metrics.py: formed_time, swap_arrival, ...) is stored
#: in ``extra`` (JSON) and read back as a key of the row like a column.
METRIC_COLS = ("sse", "mse", "settling_time", "settled", "mdba", "mdba_pair", "collision",
               "danger_time_agent", "danger_time_max", "decpomdp_time", "pid_time",
               "decpomdp_longest", "decpomdp_activations", "flying_pid", "flying_policy",
               "flying_heuristic")
COLUMNS = PARAM_COLS + METRIC_COLS + ("extra", "wall_s")
#: No quoting ever (commas escaped): a line torn by a kill cannot swallow the next one.
DIALECT = {"quoting": csv.QUOTE_NONE, "escapechar": "\\", "lineterminator": "\n"}
INT_COLS = ("horizon", "n_agents", "seed", "run", "rep")
FLOAT_COLS = ("r_r", "duration", "sigma_pos", "sigma_psi", "wall_s")


def _cell(v) -> str:
    a = np.asarray(v)
    if a.ndim == 0:
        x = a.item()
        if isinstance(x, bool):
            return "1" if x else "0"
        if isinstance(x, float) and not math.isfinite(x):
            return "nan"
        return repr(float(x)) if isinstance(x, float) else str(x)
    lst = a.tolist()
    return json.dumps([None if isinstance(x, float) and not math.isfinite(x) else x for x in lst])


def metric_cells(summary: dict, r: int) -> dict:
    """The metric columns of run ``r`` of a summarize() dict."""
    out = {k: _cell(summary[k][r]) for k in METRIC_COLS if k in summary}
    extra = {k: np.asarray(v[r]).tolist() for k, v in summary.items() if k not in METRIC_COLS}
    out["extra"] = json.dumps(extra) if extra else ""
    return out


def _parse(col: str, s: str):
    if s == "":
        return None
    if col in INT_COLS:
        return int(s)
    if col in FLOAT_COLS:
        return float(s)
    if col in METRIC_COLS:
        if s.startswith("["):
            return np.array([np.nan if x is None else x for x in json.loads(s)], dtype=float)
        return float(s)
    if col == "extra":
        return json.loads(s)
    return s


def _extra_value(v):
    """An ``extra`` metric as the metric columns read: lists -> float arrays (None -> NaN), bool lists stay bool."""
    if isinstance(v, list):
        if v and all(isinstance(x, bool) for x in v):
            return np.array(v, dtype=bool)
        return np.array([np.nan if x is None else x for x in v], dtype=float)
    return np.nan if v is None else v


def _row(rec: dict) -> dict:
    row = {c: _parse(c, rec[c]) for c in COLUMNS}
    for k, v in (row["extra"] or {}).items():      # metrics added after the columns (e.g. events())
        row.setdefault(k, _extra_value(v))
    return row


class Store:
    """The points CSV: ``done`` keys, ``rows`` by key, ``append(rows)``."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.rows: dict[str, dict] = {}
        if self.path.is_file():
            with self.path.open(newline="", encoding="utf-8") as f:
                for rec in csv.DictReader(f, **DIALECT):
                    if any(rec.get(c) is None for c in COLUMNS) or not rec.get("wall_s"):
                        continue                       # torn line
                    try:
                        self.rows[rec["key"]] = _row(rec)
                    except (ValueError, json.JSONDecodeError):
                        continue

    def __contains__(self, key: str) -> bool:
        return key in self.rows

    def append(self, rows: list[dict]) -> None:
        """Write raw rows (strings from :func:`metric_cells` + params) and remember them."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        new = not self.path.is_file() or self.path.stat().st_size == 0
        if not new:
            with self.path.open("rb") as f:
                f.seek(-1, os.SEEK_END)
                torn = f.read(1) != b"\n"
        with self.path.open("a", newline="", encoding="utf-8") as f:
            if not new and torn:
                f.write("\n")
            w = csv.DictWriter(f, fieldnames=COLUMNS, **DIALECT)
            if new:
                w.writeheader()
            for row in rows:
                w.writerow({c: row.get(c, "") for c in COLUMNS})
            f.flush()
            os.fsync(f.fileno())
        for row in rows:
            self.rows[row["key"]] = _row({c: str(row.get(c, "")) for c in COLUMNS})
