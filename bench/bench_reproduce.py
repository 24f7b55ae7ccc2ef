"""Wall time of the full reproduction on this machine, and its time per flight (not run by CI).

    OMP_NUM_THREADS=1 python bench/bench_reproduce.py [--profile full|quick|tiny] [--jobs N] [--out DIR] [--json]

Runs ``reproduce-paper`` from scratch into a fresh directory (a temporary one unless --out is
given; an existing runs.csv there would be reused, which is not a benchmark) and reports
the wall time, the runs flown, the simulated flight seconds, worker seconds per run (one
batched simulate() call's wall time / its runs) and wall seconds per run.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--profile", choices=("full", "quick", "tiny"), default="full")
    p.add_argument("--jobs", type=int, default=None)
    p.add_argument("--out", type=Path)
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from tools.reproduce.executors import make_executor
    from tools.reproduce.report import write_report
    from tools.reproduce.runner import Runner
    from tools.reproduce.specs import EXPERIMENTS, PROFILES

    tmp = None
    out = a.out
    if out is None:
        tmp = tempfile.TemporaryDirectory(prefix="bench_reproduce_")
        out = Path(tmp.name)
    elif (out / "runs.csv").exists():
        print(f"{out}/runs.csv exists: its points would be reused; choose an empty --out", file=sys.stderr)
        return 2
    ex = make_executor(a.jobs)
    t0 = time.perf_counter()
    try:
        runner = Runner(out, EXPERIMENTS, PROFILES[a.profile], ex, progress=not a.json)
        st = runner.run()
        t_fly = time.perf_counter() - t0
        summary = write_report(runner, st)
    finally:
        ex.close()
    wall = time.perf_counter() - t0
    doc = {"profile": a.profile, "wall_s": round(wall, 1), "flights_wall_s": round(t_fly, 1),
           "report_s": round(wall - t_fly, 1), "runs": st.flown, "chunks": st.chunks,
           "flight_seconds": round(st.flight_seconds, 1),
           "worker_s_per_run": round(st.worker_seconds / max(st.flown, 1), 3),
           "wall_s_per_run": round(t_fly / max(st.flown, 1), 3),
           "solves_s": st.solves, "claims_hold": summary["holds"], "claims_fail": summary["fails"],
           "claims_untested": summary["untested"],
           "machine": {"python": platform.python_version(), "cpus": os.cpu_count(), "workers": ex.workers,
                       "load_avg": round(os.getloadavg()[0], 2), "omp_threads": os.environ.get("OMP_NUM_THREADS")}}
    if tmp is not None:
        tmp.cleanup()
    if a.json:
        print(json.dumps(doc))
    else:
        print(f"{a.profile} reproduction: {doc['wall_s']} s wall ({doc['flights_wall_s']} s flying, "
              f"{doc['report_s']} s report) for {st.flown} runs in {st.chunks} chunks "
              f"({doc['flight_seconds']} simulated flight-s); {doc['wall_s_per_run']} s wall per run, "
              f"{doc['worker_s_per_run']} worker-s per run; {ex.workers} workers, load {doc['machine']['load_avg']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
