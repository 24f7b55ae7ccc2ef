"""Benchmark JESP (DP best response) on the paper's formation model.

    OMP_NUM_THREADS=1 python bench/bench_jesp.py [--restarts 10] [--seed 0] [--json] [--check]

Cases: N = 3 at h = 2, 3, 4 and N = 5 at h = 3.  Per case: best value over the restarts,
seconds per JESP run (one restart, to convergence), total seconds, rounds, the Q_MDP upper
bound (policy_solver.heuristics) where available.  Targets (brief): N = 3 h = 3 < 0.2 s per
run, h = 4 < 60 s per run, N = 5 h = 3 solvable.  The paper reports MADP's JESP at 0.17 s
(h = 2) and 2.04 s (h = 3) on an Intel i5 2.3 GHz.  ``--check`` re-evaluates the best policy
with policy_solver.evaluate.evaluate on the dense model.
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
import time

import numpy as np

from policy_solver.formation import paper_model
from policy_solver.jesp import solve_jesp

CASES = ((3, 2), (3, 3), (3, 4), (5, 3))


def bench_case(n_agents: int, horizon: int, restarts: int, seed: int, check: bool) -> dict:
    model = paper_model(n_agents)
    t0 = time.perf_counter()
    r = solve_jesp(model, horizon, restarts=restarts, seed=seed)
    total = time.perf_counter() - t0
    secs = np.asarray(r.stats["restart_seconds"])
    row = {"n_agents": n_agents, "horizon": horizon, "restarts": restarts, "seed": seed,
           "value": r.value, "values": r.stats["values"], "rounds": r.stats["rounds"],
           "seconds_per_run_mean": float(secs.mean()), "seconds_per_run_max": float(secs.max()),
           "seconds_total": total, "best_responses": r.stats["best_responses"]}
    try:
        from policy_solver.heuristics import upper_bound
        row["qmdp_bound"] = float(upper_bound(model, horizon, "qmdp"))
    except (ImportError, MemoryError, ValueError):
        row["qmdp_bound"] = None
    if check:
        from policy_solver.evaluate import evaluate
        row["evaluate"] = float(evaluate(model.dense(), r.policy))
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--restarts", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--check", action="store_true")
    a = ap.parse_args(argv)
    rows = [bench_case(n, h, a.restarts, a.seed, a.check) for n, h in CASES]
    if a.json:
        print(json.dumps({"machine": platform.processor() or platform.machine(), "python": sys.version.split()[0],
                          "cases": rows}))
        return 0
    print(f"{'N':>2} {'h':>2} {'best value':>12} {'Q_MDP bound':>12} {'s/run mean':>10} {'s/run max':>10} "
          f"{'total s':>8}  rounds")
    for r in rows:
        ub = "n/a" if r["qmdp_bound"] is None else f"{r['qmdp_bound']:.6f}"
        print(f"{r['n_agents']:>2} {r['horizon']:>2} {r['value']:>12.6f} {ub:>12} {r['seconds_per_run_mean']:>10.4f} "
              f"{r['seconds_per_run_max']:>10.4f} {r['seconds_total']:>8.3f}  {r['rounds']}")
        if "evaluate" in r:
            print(f"      evaluate() of the best policy: {r['evaluate']:.9f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
