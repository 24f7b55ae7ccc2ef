"""Speed of the safe guidance (docs/safety.md, "Speed"), against the paper-literal hybrid in the
same process.

    OMP_NUM_THREADS=1 python3 bench/bench_safe.py            # tables on stdout
    OMP_NUM_THREADS=1 python3 bench/bench_safe.py --json

- a 300 s flight of N = 3 (paper-collision) and N = 10 (the campaign's mirror swap; also in a
  10 m/s crosswind with moderate turbulence) with the
  default (safe) and with the paper's hybrid (N = 3; PID at N = 10, which needs no policy):
  wall time and real-time factor, best of ``--repeat``;
- the barrier filter's worst case per agent step: ``filter_row`` against 9 peers that all
  bind (the QP is infeasible and its least-violation fallback runs), per call, against the
  pass-through case. bench/bench_anchors.py has the 49-peer case and RVO2 beside it.
"""
from __future__ import annotations

import json
import math
import time

import numpy as np

from bench_args import bench_args  # bench/, the script's folder
from agent.safe.barrier import filter_row
from agent.guidance import GuidanceConfig
from agent.jit import njit
from agent.records import INPUT, PAIR, PEER, empty
from agent.scenario import load_scenario


def flight(scn, method: str, repeat: int) -> dict:
    from tools.sim.engine import simulate

    simulate(scn, method=method, duration=1.0)                      # compiled / loaded
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        simulate(scn, method=method, record_dt=1.0)
        best = min(best, time.perf_counter() - t0)
    return {"method": method, "n": scn.n_agents, "seconds": round(best, 4), "realtime_x": round(scn.duration / best, 1)}


@njit
def _filter_loop(cfg, inp, peers, pairs, n, v_cmd, w_cmd):
    c = cfg[0]
    acc = 0.0
    for _ in range(n):
        v, w, _, _, _, _, _ = filter_row(c, inp[0], peers[0], pairs[0], v_cmd, w_cmd, -inp[0].pos[2], 0.0, 0.0, 0)
        acc += v + w
    return acc


def filter_cost(calls: int) -> dict:
    """Seconds per filter_row call: 9 peers closing on the agent from every side (every
    constraint binds, the QP is infeasible: the worst case) and 9 peers in formation (nothing
    binds)."""
    cfg = GuidanceConfig.from_scenario(load_scenario("paper-collision"))
    out = {}
    for case in ("worst", "formation"):
        inp, peers, pairs = empty(INPUT, 1), empty(PEER, (1, 9)), empty(PAIR, (1, 9))
        inp["pos"][0], inp["vel"][0], inp["psi"][0] = (0.0, 0.0, -100.0), (42.0, 0.0, 0.0), 0.0
        ang = np.linspace(0, 2 * np.pi, 9, endpoint=False)
        r = 25.0 if case == "worst" else 30.0
        peers["pos"][0] = np.column_stack([r * np.cos(ang), r * np.sin(ang), np.full(9, -100.0)])
        if case == "worst":                                   # each closing on me at 42 m/s relative to me
            peers["vel"][0] = np.column_stack([42 - 42 * np.cos(ang), -42 * np.sin(ang), np.zeros(9)])
        else:
            peers["vel"][0] = (42.0, 0.0, 0.0)
        peers["valid"] = True
        _filter_loop(cfg.record, inp, peers, pairs, 10, 42.0, 0.0)
        t0 = time.perf_counter()
        _filter_loop(cfg.record, inp, peers, pairs, calls, 42.0, 0.0)
        out[case] = round((time.perf_counter() - t0) / calls * 1e6, 3)
    return {"filter_us_per_call": out}


def main(argv=None) -> int:
    a = bench_args(__doc__, argv, repeat=3, calls=200000)
    from tools.campaign.plan import Flight, scenario

    n3 = load_scenario("paper-collision")
    n10 = scenario(Flight(10, "mirror", 0, "ideal", "rules")).override({"duration": 300.0, "sensors.nav_filter": "none"})
    rows = [flight(n3, "safe", a.repeat), flight(n3, "hybrid", a.repeat), flight(n10, "safe", a.repeat),
            flight(n10, "pid", a.repeat)]
    windy = flight(n10.override({"wind.speed": 10.0, "wind.from_deg": 90.0, "wind.turbulence": "moderate"}), "safe", a.repeat)
    windy["wind"] = "10 m/s crosswind, moderate turbulence"
    rows.append(windy)
    res = {"flights": rows, **filter_cost(a.calls)}
    res["ratio_wind_n10"] = round(windy["seconds"] / next(r for r in rows if r["n"] == 10 and r["method"] == "safe")["seconds"], 2)
    for n in (3, 10):
        safe = next(r for r in rows if r["n"] == n and r["method"] == "safe")
        other = next(r for r in rows if r["n"] == n and r["method"] != "safe" and "wind" not in r)
        res[f"ratio_n{n}"] = round(safe["seconds"] / other["seconds"], 2)
    if a.json:
        print(json.dumps(res))
        return 0
    print("300 s flights (best of %d, one core):" % a.repeat)
    for r in rows:
        print(f"  N = {r['n']:2d}  {r['method']:7s}  {r['seconds'] * 1000:8.1f} ms  {r['realtime_x']:8.0f}x real time"
              + (f"  ({r['wind']})" if "wind" in r else ""))
    print(f"  safe / paper-literal: N = 3 {res['ratio_n3']}x, N = 10 {res['ratio_n10']}x (vs pid); "
          f"in wind / calm at N = 10: {res['ratio_wind_n10']}x")
    f = res["filter_us_per_call"]
    print(f"barrier filter per agent step, 9 peers: worst case (all bind) {f['worst']:.2f} us, "
          f"formation (none binds) {f['formation']:.2f} us")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
