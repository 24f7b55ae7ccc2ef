"""Speed of the in-process simulator (not run by CI).

1. one 300 s flight of 3 agents at dt = 0.01 (paper-collision, hybrid): real-time factor
   (target >= 1000x on one core);
2. a batch of 101 such flights, the paper's sigma sweep 0..2 m (Sec. 5.3.1): wall time
   (target < 10 s on the 2-core machine), flown with ``--workers`` processes (default 2).

Wall times are whole ``simulate`` calls (reference precomputation, set-up and the results'
assembly included); ``timing_s`` is the engine's own split of its loop.

Baseline in the same process: ``--baseline REV`` (default: the last commit of the numpy core,
before the compiled one) also imports the simulator's own files (the guidance core in agent/,
simplant/, tools/sim/) as they were at REV -- scenarios and policies stay the current ones --
and flies the same workloads with it,
one process, interleaved with the current code (``--repeat`` rounds; best of the rounds),
so both see the same machine load; the ratios baseline / current are printed, on wall time
and on CPU time (this process + its children; "expected wall" = own CPU + children's CPU /
workers, what the run takes with that many free cores: on a machine shared with other
sessions, Linux autogroup scheduling gives a session a share of the cores however many
processes it runs, so there the wall time of --workers 2 says little). The two must
compute the same thing: the bench checks that their results are equal (bitwise) and says so.
Run with OMP_NUM_THREADS=1:

    OMP_NUM_THREADS=1 python bench/bench_sim.py [--json] [--scenario S] [--method M]
        [--runs 101] [--workers 2] [--baseline REV | --baseline none] [--repeat 1]
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BASELINE_REV = "41ebacc"      # the numpy guidance core and engine, before the compiled ones
SWAPPED = ("agent", "simplant", "tools")   # packages imported from the baseline tree
# the simulator's own files (the ones the speed work changes); the rest of simplant/ and
# tools/ is taken as it is now
OWNED = ("agent/navigation.py", "agent/pid.py", "agent/policy_executor.py", "agent/integrator.py",
         "agent/multiplexer.py", "agent/heuristic.py", "agent/guidance.py", "agent/jit.py",
         "simplant/integrators.py", "simplant/airframes.py", "simplant/yf22.py", "simplant/zhang.py",
         "simplant/sensors.py", "tools/sim/engine.py", "tools/sim/network.py",
         "tools/sim/guidance_api.py", "tools/sim/loop.py")


def _swapped(name: str) -> bool:
    return any(name == p or name.startswith(p + ".") for p in SWAPPED)


class BaselineEngine:
    """``simulate`` of the simulator's own files at git revision ``rev``, in this process.

    simplant/ and tools/ are copied from the working tree, the simulator's own files
    (``OWNED``) changed since ``rev`` are overwritten with their ``rev`` versions, and the
    copy is imported under the usual module names while a call runs (``sys.modules`` is
    swapped in and out around it, so lazy imports inside the simulator also see the
    baseline). agent/ and policy_solver/ are the current ones for both.
    """

    def __init__(self, rev: str):
        self.rev = rev
        self.dir = Path(tempfile.mkdtemp(prefix="bench_sim_base_"))
        for top in SWAPPED:
            shutil.copytree(ROOT / top, self.dir / top, ignore=shutil.ignore_patterns("__pycache__"))
        git = ["git", "-C", str(ROOT)]
        changed = subprocess.run(git + ["diff", "--name-only", rev, "--", *OWNED], check=True,
                                 capture_output=True, text=True).stdout.split()
        for rel in changed:
            old = subprocess.run(git + ["show", f"{rev}:{rel}"], capture_output=True)
            if old.returncode == 0:
                (self.dir / rel).write_bytes(old.stdout)
            else:                                   # added after rev
                (self.dir / rel).unlink(missing_ok=True)
        self.changed = changed
        mine = self._take()
        sys.path.insert(0, str(self.dir))
        try:
            self.engine = importlib.import_module("tools.sim.engine")
            for m in ("simplant.yf22", "simplant.zhang", "tools.sim.guidance_api"):
                importlib.import_module(m)
        finally:
            sys.path.remove(str(self.dir))
            self.mods = self._take()
            sys.modules.update(mine)
        assert Path(self.engine.__file__).resolve().is_relative_to(self.dir.resolve())

    @staticmethod
    def _take() -> dict:
        mods = {k: v for k, v in sys.modules.items() if _swapped(k)}
        for k in mods:
            del sys.modules[k]
        return mods

    def simulate(self, *a, **kw):
        mine = self._take()
        sys.modules.update(self.mods)
        try:
            return self.engine.simulate(*a, **kw)
        finally:
            self._take()
            sys.modules.update(mine)

    def close(self):
        shutil.rmtree(self.dir, ignore_errors=True)


def _run(simulate, scenario, method, duration, runs, workers):
    """Fly the workload; record its wall time (the whole call) and the CPU seconds it took
    (this process + its children)."""
    sig = np.linspace(0.0, 2.0, runs) if runs > 1 else 0.0
    kw = dict(method=method, runs=runs, sigma_pos=sig, duration=duration, record_dt=1.0)
    if workers > 1:
        kw["workers"] = workers
    c0 = time.process_time()
    k0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    w0 = time.perf_counter()
    r = simulate(scenario, **kw)
    r.wall_s = time.perf_counter() - w0
    k1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    r.bench_cpu = (time.process_time() - c0,
                   (k1.ru_utime + k1.ru_stime) - (k0.ru_utime + k0.ru_stime), max(1, workers))
    return r


def _summary(r, duration) -> dict:
    m = r.metrics()
    own, kids, w = getattr(r, "bench_cpu", (float("nan"), 0.0, 1))
    # on a machine shared with other sessions (Linux autogroup scheduling) wall time depends
    # on their load; CPU time much less: "cpu_wall_est_s" = own CPU + children's CPU / workers
    # is the wall time to expect with `workers` free cores
    est = own + kids / w
    return {"runs": r.runs, "agents": r.n_agents, "sim_seconds": duration,
            "wall_s": round(r.wall_s, 3),
            "realtime_factor": round(duration * r.runs / r.wall_s, 1),
            "cpu_s": round(own + kids, 3), "cpu_wall_est_s": round(est, 3),
            "cpu_realtime_factor_est": round(duration * r.runs / est, 1),
            "timing_s": {k: round(v, 3) for k, v in r.timing.items()},
            "collisions": int(np.sum(m["collision"])),
            "mdba_min_m": round(float(np.min(m["mdba"])), 3)}


def _same(a, b) -> bool:
    fields = ("e", "d", "z", "s_s", "e_d", "action", "mode")
    return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in fields) and \
        all(np.array_equal(a.rec[k], b.rec[k]) for k in a.rec)


def bench(scenario: str, method: str, duration: float, runs: int, workers: int = 1) -> dict:
    """One measurement with the current simulator (kept for callers of the old bench)."""
    from tools.sim.engine import simulate

    return _summary(_run(simulate, scenario, method, duration, runs, workers), duration)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true")
    p.add_argument("--scenario", default="paper-collision")
    p.add_argument("--method", default="hybrid")
    p.add_argument("--duration", type=float, default=300.0)
    p.add_argument("--runs", type=int, default=101)
    p.add_argument("--workers", type=int, default=2, help="processes for the batch (1: one core)")
    p.add_argument("--baseline", default=BASELINE_REV,
                   help=f"git revision to compare with in this process (default {BASELINE_REV}); 'none' to skip")
    p.add_argument("--repeat", type=int, default=1, help="interleaved rounds; best of them is reported")
    a = p.parse_args(argv)
    from tools.sim.engine import simulate

    base = None if a.baseline.lower() == "none" else BaselineEngine(a.baseline)
    best: dict = {}
    same = {}
    try:
        for who in ((base.simulate, simulate) if base else (simulate,)):   # warm-up: imports, policy
            _run(who, a.scenario, a.method, 1.0, 2, 1)
        for _ in range(max(1, a.repeat)):
            for what, runs in (("single", 1), ("batch", a.runs)):
                for who in (("baseline", "current") if base else ("current",)):
                    sim = base.simulate if who == "baseline" else simulate
                    w = a.workers if (who == "current" and runs > 1) else 1
                    r = _run(sim, a.scenario, a.method, a.duration, runs, w)
                    key = (what, who)
                    if key not in best or r.wall_s < best[key][0].wall_s:
                        best[key] = (r, w)
                if base:
                    same[what] = _same(best[(what, "baseline")][0], best[(what, "current")][0])
    finally:
        if base:
            base.close()
    doc = {"scenario": a.scenario, "method": a.method, "repeat": a.repeat}
    for (what, who), (r, w) in best.items():
        s = _summary(r, a.duration)
        s["workers"] = w
        doc.setdefault(who, {})[what] = s
    doc["single"], doc["batch"] = doc["current"]["single"], doc["current"]["batch"]
    if base:
        doc["baseline"]["rev"] = a.baseline
        doc["ratio_baseline_over_current"] = {
            what: round(doc["baseline"][what]["wall_s"] / doc["current"][what]["wall_s"], 2)
            for what in ("single", "batch")}
        doc["ratio_baseline_over_current_cpu_est"] = {
            what: round(doc["baseline"][what]["cpu_wall_est_s"] / doc["current"][what]["cpu_wall_est_s"], 2)
            for what in ("single", "batch")}
        doc["identical_to_baseline"] = same
    doc["targets"] = {"single_realtime_factor": 1000, "batch_wall_s": 10}
    doc["machine"] = {"python": platform.python_version(), "numpy": np.__version__,
                      "cpus": os.cpu_count(), "load_avg": os.getloadavg()[0],
                      "omp_threads": os.environ.get("OMP_NUM_THREADS")}
    if a.json:
        print(json.dumps(doc))
        return 0
    for who in ("baseline", "current") if base else ("current",):
        s, b = doc[who]["single"], doc[who]["batch"]
        tag = f"{who} ({a.baseline})" if who == "baseline" else who
        print(f"{tag}:")
        print(f"  single {a.duration:g} s flight of {s['agents']} agents: {s['wall_s']} s wall, "
              f"{s['realtime_factor']}x real time (target 1000x); split {s['timing_s']}; "
              f"CPU {s['cpu_s']} s ({s['cpu_realtime_factor_est']}x real time per CPU second)")
        print(f"  batch of {a.runs} ({b['workers']} process(es)): {b['wall_s']} s wall (target < 10 s), "
              f"{b['realtime_factor']}x real time in total; split {b['timing_s']}; CPU {b['cpu_s']} s, "
              f"{b['cpu_wall_est_s']} s wall expected with {b['workers']} free core(s)")
    if base:
        rt, rc = doc["ratio_baseline_over_current"], doc["ratio_baseline_over_current_cpu_est"]
        print(f"speed-up vs {a.baseline} (same process, interleaved): wall single x{rt['single']}, "
              f"batch x{rt['batch']}; CPU-based single x{rc['single']}, batch x{rc['batch']}; "
              f"results identical: {same}")
    print(f"load average {doc['machine']['load_avg']:.2f} on {doc['machine']['cpus']} cpus")
    return 0


if __name__ == "__main__":
    sys.exit(main())
