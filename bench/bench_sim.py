"""Speed of the in-process simulator (not run by CI).

1. one 300 s flight of 3 agents at dt = 0.01 (paper-collision, hybrid): real-time factor
   (target >= 1000x on one core);
2. a batch of 101 such flights, the paper's sigma sweep 0..2 m (Sec. 5.3.1), in one
   vectorised loop: wall time (target < 10 s on the 2-core machine).

Each figure is split into guidance core / plant (+ per-step metric rows) / the rest
(sensors, network, recording). Run with OMP_NUM_THREADS=1:

    OMP_NUM_THREADS=1 python bench/bench_sim.py [--json] [--scenario S] [--method M]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys

import numpy as np


def bench(scenario: str, method: str, duration: float, runs: int, guidance_impl=None) -> dict:
    from tools.sim.engine import simulate

    sig = np.linspace(0.0, 2.0, runs) if runs > 1 else 0.0
    r = simulate(scenario, method=method, runs=runs, sigma_pos=sig, duration=duration,
                 record_dt=1.0, guidance_impl=guidance_impl)
    m = r.metrics()
    return {"runs": runs, "agents": r.n_agents, "sim_seconds": duration, "wall_s": round(r.wall_s, 3),
            "realtime_factor": round(duration * runs / r.wall_s, 1),
            "timing_s": {k: round(v, 3) for k, v in r.timing.items()},
            "collisions": int(np.sum(m["collision"])),
            "mdba_min_m": round(float(np.min(m["mdba"])), 3)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true")
    p.add_argument("--scenario", default="paper-collision")
    p.add_argument("--method", default="hybrid")
    p.add_argument("--duration", type=float, default=300.0)
    p.add_argument("--runs", type=int, default=101)
    p.add_argument("--stub", action="store_true", help="stand-in guidance (engine + plant only)")
    a = p.parse_args(argv)
    impl = "stub" if a.stub else None
    single = bench(a.scenario, a.method, a.duration, 1, impl)
    batch = bench(a.scenario, a.method, a.duration, a.runs, impl)
    doc = {"scenario": a.scenario, "method": a.method, "guidance": "stub" if a.stub else "agent.guidance",
           "single": single, "batch": batch,
           "targets": {"single_realtime_factor": 1000, "batch_wall_s": 10},
           "machine": {"python": platform.python_version(), "numpy": np.__version__,
                       "cpus": os.cpu_count(), "load_avg": os.getloadavg()[0],
                       "omp_threads": os.environ.get("OMP_NUM_THREADS")}}
    if a.json:
        print(json.dumps(doc))
    else:
        print(f"single {a.duration:g} s flight of {single['agents']} agents: {single['wall_s']} s wall, "
              f"{single['realtime_factor']}x real time (target 1000x); split {single['timing_s']}")
        print(f"batch of {a.runs}: {batch['wall_s']} s wall (target < 10 s), "
              f"{batch['realtime_factor']}x real time in total; split {batch['timing_s']}")
        print(f"load average {doc['machine']['load_avg']:.2f} on {doc['machine']['cpus']} cpus")
    return 0


if __name__ == "__main__":
    sys.exit(main())
