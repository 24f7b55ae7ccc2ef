"""``safety-campaign``: thousands of flights of the safe guidance over fleet sizes,
reconfigurations, noise, links and senses, with the rates that matter (docs/safety.md).

    safety-campaign --out runs/campaign                 # full: 3456 flights (N = 3..10)
    safety-campaign --out runs/campaign --profile quick # 144 flights, a few minutes
    safety-campaign --out DIR --scheduler tcp://host:8786   # on a Dask cluster
    safety-campaign --out DIR --json                    # one JSON object (verdicts, tables)
    safety-campaign --profile wide --out DIR            # 10,944 flights nobody tuned to (docs/safety.md)
    safety-campaign --falsify --budget 20000 --out DIR  # hunt for the worst case (cross-entropy method)
    safety-campaign --falsify --variant hybrid --budget 500 --out DIR   # ... of the paper's pipeline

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
    p.add_argument("--falsify", action="store_true",
                   help="search for the smallest 3-D separation instead (tools/campaign/falsify.py)")
    p.add_argument("--budget", type=int, default=2000, help="--falsify: flights to search (default 2000)")
    p.add_argument("--pop", type=int, default=100, help="--falsify: flights per generation (default 100)")
    p.add_argument("--variant", default="default", help="--falsify: default, hybrid, layers-off, dsafe-rp, silent-off, faults, faults-braking, wind (turbulence up to moderate), wind-moderate, wind-severe, wind-spacing-off, wind-layers-open, wind-stale-open, scale (N = 11..50)")
    p.add_argument("--seed", type=int, default=0, help="--falsify: the search's seed (default 0)")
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
    if a.falsify:
        return _falsify(p, a, out, ex)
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


def _falsify(p, a, out: Path, ex) -> int:
    from . import falsify

    if a.variant not in falsify.VARIANTS:
        ex.close()
        p.error(f"--variant {a.variant!r}: must be one of {', '.join(falsify.VARIANTS)}")
    if a.budget < 1 or a.pop < 2:
        ex.close()
        p.error(f"--budget {a.budget} / --pop {a.pop}: need budget >= 1 and pop >= 2")
    t0 = time.perf_counter()
    try:
        s = falsify.falsify(out, ex, budget=a.budget, pop=a.pop, seed=a.seed, variant=a.variant,
                            progress=not a.no_progress)
    except KeyboardInterrupt:
        ex.close(cancel=True)
        print("safety-campaign: interrupted; run the same command again to resume", file=sys.stderr)
        return 130
    ex.close()
    s["seconds"] = round(time.perf_counter() - t0, 1)
    if a.json:
        print(json.dumps({"out": str(out), **s}, default=float))
    else:
        w = s["worst"][0] if s["worst"] else {}
        print(f"safety-campaign --falsify ({a.variant}): {s['flights']} flights in {s['seconds']} s; smallest "
              f"3-D separation {s['min_distance']:.2f} m ({s['below_rp']} flights below r_p, {s['below_rs']} below "
              f"r_s); worst case {w.get('file')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
