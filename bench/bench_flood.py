"""Flood of one port of a real-time signed world (tests/test_flood.py::flood_world), with figures.

    OMP_NUM_THREADS=1 python3 bench/bench_flood.py [--seconds 10] [--rounds 1] [--json]

Prints, per round, the datagrams the flooder sent, vehicles 2 and 3's GLOBAL_POSITION_INT gaps
during the flood (p50 / p99 / max, kernel receive stamps) and the world's inbound counters of
the flooded socket. Not run by CI.
"""
from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from bench_args import bench_args  # noqa: E402 (bench/ is the script's folder)
from test_flood import flood_world  # noqa: E402


def main(argv=None) -> int:
    a = bench_args(__doc__, argv, seconds=10.0, rounds=1)
    rows = []
    for k in range(a.rounds):
        with tempfile.TemporaryDirectory() as tmp:
            r = flood_world(Path(tmp), a.seconds)
        row = {"round": k, "sent": r["sent"], "returncode": r["returncode"],
               "inbound_flooded": (r["summary"] or {}).get("inbound", {}).get("vehicles", [None])[0]}
        for sysid, g in r["gaps"].items():
            g = np.asarray(g) * 1e3
            row[f"vehicle{sysid}_gap_ms"] = {"n": int(g.size), "p50": round(float(np.median(g)), 2),
                                             "p99": round(float(np.percentile(g, 99)), 2),
                                             "max": round(float(g.max()), 2)} if g.size else None
        rows.append(row)
        if not a.json:
            gaps = ", ".join(f"vehicle {s}: p50 {v['p50']} / p99 {v['p99']} / max {v['max']} ms ({v['n']} gaps)"
                             for s, v in ((s, row[f"vehicle{s}_gap_ms"]) for s in (2, 3)) if v)
            print(f"round {k}: {row['sent']} datagrams in {a.seconds:g} s; {gaps}; flooded socket "
                  f"{row['inbound_flooded']}; world exit {row['returncode']}")
    if a.json:
        print(json.dumps({"seconds": a.seconds, "rounds": rows}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
