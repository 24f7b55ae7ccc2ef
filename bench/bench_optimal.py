"""Timings of the optimal planner (GMAA*-ICE) on the standard benchmarks and the paper's model.

    OMP_NUM_THREADS=1 python bench/bench_optimal.py            # a table
    OMP_NUM_THREADS=1 python bench/bench_optimal.py --json     # one JSON object

Published optima are undiscounted, so the benchmarks run with discount 1; the paper's formation
model keeps its discount 0.9 (Section 5). GridSmall is read from ``../shared/dpomdp`` (skipped
when absent), and so is Recycling. Nothing here is gated on time; ``--time-limit`` only caps each run (a capped run
reports ``optimal: false`` and its remaining upper bound).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from policy_solver.benchmarks import broadcast_channel, dectiger
from policy_solver.formation import paper_model
from policy_solver.optimal import solve_optimal

PUBLISHED = {
    "dectiger": {2: -4.0, 3: 5.190812, 4: 4.802755, 5: 7.026451, 6: 10.381625},
    "broadcastChannel": {2: 2.00, 3: 2.99, 4: 3.89, 5: 4.79, 6: 5.69},
    "GridSmall": {2: 0.91, 3: 1.550444, 4: 2.241577, 5: 2.970496},
    "recycling": {2: 7.0, 3: 10.660125, 4: 13.38, 5: 16.486},
}


def _shared_dir() -> Path | None:
    base = Path(os.environ["HF_SHARED_DIR"]) if os.environ.get("HF_SHARED_DIR") else \
        Path(__file__).resolve().parents[2] / "shared"
    d = base / "dpomdp"
    return d if d.is_dir() else None


def problems():
    """(name, model factory, horizons, heuristic)."""
    out = [("dectiger", lambda: dectiger().with_discount(1.0), [2, 3, 4, 5], "qbg"),
           ("broadcastChannel", lambda: broadcast_channel().with_discount(1.0), [2, 3, 4, 5], "qbg")]
    d = _shared_dir()
    if d is not None and (d / "GridSmall.dpomdp").exists():
        from policy_solver.dpomdp_io import read_dpomdp
        out.append(("GridSmall", lambda: read_dpomdp(d / "GridSmall.dpomdp").with_discount(1.0), [2, 3, 4], "qbg"))
        if (d / "recycling.dpomdp").exists():
            out.append(("recycling", lambda: read_dpomdp(d / "recycling.dpomdp").with_discount(1.0),
                        [2, 3, 4, 5], "qbg"))
    # Q_BG's per-belief game (3 agents x 8 observations x 9 actions) is too large: use Q_POMDP
    out.append(("formation", lambda: paper_model(), [2, 3], "qpomdp"))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    ap.add_argument("--time-limit", type=float, default=600.0, help="cap per run in seconds (default 600)")
    ap.add_argument("--only", default=None, help="comma-separated problem names to run")
    args = ap.parse_args(argv)
    only = set(args.only.split(",")) if args.only else None
    rows = []
    for name, make, horizons, heur in problems():
        if only and name not in only:
            continue
        model = make()
        for h in horizons:
            t0 = time.perf_counter()
            res = solve_optimal(model, h, heuristic=heur, time_limit=args.time_limit)
            secs = time.perf_counter() - t0
            row = {"problem": name, "horizon": h, "heuristic": heur, "seconds": round(secs, 4),
                   "value": res.value, "upper_bound": res.upper_bound, "optimal": res.optimal,
                   "published": PUBLISHED.get(name, {}).get(h),
                   "nodes_expanded": res.stats["nodes_expanded"],
                   "heuristic_seconds": round(res.stats["heuristic_seconds"], 4),
                   "max_types": res.stats["max_types"], "max_histories": res.stats["max_histories"]}
            rows.append(row)
            if not args.json:
                pub = "" if row["published"] is None else f"  published {row['published']}"
                print(f"{name:17s} h={h}  {secs:9.3f} s  value {res.value:12.6f}  "
                      f"optimal={res.optimal}  nodes {row['nodes_expanded']:6d}  "
                      f"types/stage {[max(t) for t in res.stats['max_types']]}{pub}", flush=True)
    if args.json:
        print(json.dumps({"benchmark": "bench_optimal", "solver": "gmaa-ice", "python": sys.version.split()[0],
                          "runs": rows}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
