"""Flight snapshots: every array of a fixed set of flights, saved once and compared later.

A refactoring must leave flights bit for bit as they were; a change to the safe guidance must
leave the paper's methods so. This flies the paper's methods and the safe default over the
shipped scenarios (with noise, loss and the other senses in a few), and saves or compares every
``SimResult`` array and metric.

    python bench/snapshot.py save /tmp/snap.npz             # before the change
    python bench/snapshot.py check /tmp/snap.npz            # after: "bad 0 of K" when identical
    python bench/snapshot.py check /tmp/snap.npz --only paper   # the paper's methods only

Exit status 1 when a compared array differs.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")

PAPER = ("hybrid", "pid", "heuristic", "decpomdp")
#: (name, scenario, method, simulate kwargs, overrides)
CASES = [(f"{s}-{m}", s, m, dict(duration=60.0 if s != "zhang" else 120.0), {})
         for s in ("paper-collision", "paper-tracking", "zhang") for m in PAPER + ("safe",)] + [
    ("collision-hybrid-noisy", "paper-collision", "hybrid",
     dict(runs=2, seed=3, sigma_pos=[0.5, 1.5], sigma_psi=0.01, duration=200.0), {"network.loss": 0.1}),
    ("collision-safe-swap", "paper-collision", "safe", dict(runs=2, seed=1, sigma_pos=[0.0, 1.0]),
     {"sensors.nav_filter": "complementary"}),
    ("collision-safe-rules", "paper-collision", "safe", dict(seed=2, sigma_psi=1e-3),
     {"safety.sense": "rules", "network.loss": 0.1, "network.delay": 0.005}),
    ("collision-safe-planar", "paper-collision", "safe", dict(seed=0), {"safety.layers": False}),
    ("collision-safe-bursts", "paper-collision", "safe", dict(seed=4, duration=200.0),
     {"network.burst_enter": 0.02, "network.burst_exit": 0.2, "network.partition": [1, 140, 160]}),
]
ARRAYS = ("t", "e", "d", "gt", "z", "s_s", "e_d", "action", "mode", "safety", "rt", "ref_pos", "ref_psi", "x_bar")


def ring(n: int, perm, t_ch: float, **over) -> dict:
    """Overrides of a ring of N places 20 m apart with one permutation at ``t_ch``, on the places."""
    import math
    r = 20.0 / (2 * math.sin(math.pi / n))
    th = [math.pi / 2 + 2 * math.pi * k / n for k in range(n)]
    pos = [[r * math.sin(t), r * math.cos(t), -100.0] for t in th]
    return {"formation.thetas": th, "formation.r_r": r, "formation.r_c": max(150.0, 4 * r), "formation.swaps": [],
            "formation.changes": [{"t": t_ch, "places": list(perm)}], "fleet.positions": pos,
            "fleet.headings": [0.0] * n, "fleet.speeds": [42.0] * n, "duration": t_ch + 60.0,
            "sensors.nav_filter": "complementary", **over}


CASES += [("ring6-safe", "paper-collision", "safe", dict(seed=0), ring(6, [3, 5, 6, 1, 4, 2], 30.0)),
          ("ring8-safe-rules", "paper-collision", "safe", dict(seed=0),
           ring(8, [6, 5, 7, 4, 3, 1, 8, 2], 30.0, **{"safety.sense": "rules"}))]


def fly(case) -> dict:
    from agent.scenario import load_scenario
    from tools.sim.engine import simulate

    name, scn, method, kw, over = case
    s = load_scenario(scn)
    if over:
        s = s.override(over)
    res = simulate(s, method=method, record_dt=0.1, **kw)
    out = {f"{name}/{k}": np.asarray(getattr(res, k)) for k in ARRAYS if getattr(res, k) is not None}
    out.update({f"{name}/rec.{k}": v for k, v in res.rec.items()})
    for k, v in res.metrics().items():
        if isinstance(v, (np.ndarray, float, int, bool, np.floating, np.integer)):
            out[f"{name}/metric.{k}"] = np.asarray(v)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mode", choices=("save", "check"))
    ap.add_argument("path")
    ap.add_argument("--only", choices=("paper", "safe"), help="only the paper's methods / only safe")
    a = ap.parse_args(argv)
    cases = [c for c in CASES if a.only is None or (c[2] in PAPER) == (a.only == "paper")]
    arrays = {}
    for c in cases:
        arrays.update(fly(c))
    if a.mode == "save":
        np.savez_compressed(a.path, **arrays)
        print(f"saved {len(arrays)} arrays of {len(cases)} flights to {a.path}")
        return 0
    ref = np.load(a.path)
    bad = [k for k in arrays if k not in ref or not np.array_equal(ref[k], arrays[k], equal_nan=True)]
    for k in bad[:20]:
        if k in ref and ref[k].shape == arrays[k].shape and ref[k].dtype.kind == "f":
            print(f"  {k}: max |diff| {np.nanmax(np.abs(ref[k].astype(float) - arrays[k].astype(float))):.3g}")
        else:
            print(f"  {k}: differs")
    print(f"bad {len(bad)} of {len(arrays)} arrays ({len(cases)} flights)")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
