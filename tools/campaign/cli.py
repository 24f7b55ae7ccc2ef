"""``safety-campaign``: thousands of flights of the safe guidance over fleet sizes,
reconfigurations, noise, links and senses, with the rates that matter (docs/safety.md).

    safety-campaign --out runs/campaign                 # full: 3456 flights (N = 3..10)
    safety-campaign --out runs/campaign --profile quick # 144 flights, a few minutes
    safety-campaign --out DIR --scheduler tcp://host:8786   # on a Dask cluster
    safety-campaign --out DIR --json                    # one JSON object (verdicts, tables)

Run the same command again to resume: finished flights are kept in ``flights.csv``.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from agent.cli import OneLineParser

from . import plan, run


def build_parser() -> OneLineParser:
    p = OneLineParser(prog="safety-campaign", description=__doc__.splitlines()[0])
    p.add_argument("--out", default=None, help="campaign folder (default runs/campaign-<time>)")
    p.add_argument("--profile", default="full", choices=tuple(plan.PROFILES), help="how many flights (default full)")
    p.add_argument("--jobs", type=int, default=None, help="local worker processes (default: all cores)")
    p.add_argument("--scheduler", default=None, help="a Dask scheduler address (pip install '.[dask]')")
    p.add_argument("--json", action="store_true", help="print one JSON object with the results")
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv=None) -> int:
    import os

    p = build_parser()
    a = p.parse_args(argv)
    if a.jobs is not None and a.jobs < 1:
        p.error(f"--jobs {a.jobs}: must be >= 1")
    out = Path(a.out) if a.out else Path("runs") / time.strftime("campaign-%Y%m%d-%H%M%S")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        p.error(f"--out {str(out)!r}: {e}")
    from tools.reproduce.executors import DaskPool, LocalPool, Serial

    jobs = a.jobs or os.cpu_count() or 1
    try:
        ex = DaskPool(a.scheduler) if a.scheduler else (Serial() if jobs == 1 else LocalPool(jobs))
    except ValueError as e:
        p.error(f"--scheduler: {e}")
    flights = plan.flights(a.profile)
    t0 = time.perf_counter()
    interrupted = False
    try:
        counts = run.run(flights, out, ex, progress=not a.no_progress)
    except KeyboardInterrupt:
        interrupted, counts = True, {}
        ex.close(cancel=True)
    else:
        ex.close()
    summary = run.write_report(flights, out, {"profile": a.profile, "seconds": round(time.perf_counter() - t0, 1),
                                              **counts, "interrupted": interrupted})
    if a.json:
        print(json.dumps({"out": str(out), **summary}, default=float))
    else:
        v = summary["verdicts"]
        print(f"safety-campaign: {summary['flights']} flights in {summary['meta']['seconds']} s; "
              f"below r_s {v['below_rs']['k']}, below r_p {v['below_rp']['k']} ({100 * v['below_rp']['rate']:.2f} %), "
              f"re-formed within 60 s {100 * v['reformed']['rate']:.1f} %; report {out / 'REPORT.md'}")
    if interrupted:
        print("safety-campaign: interrupted; run the same command again to resume", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
