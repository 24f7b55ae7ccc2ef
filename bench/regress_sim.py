"""Regression harness for the simulator's speed work: results must not change.

The reference is what the simulator computed with the numpy guidance core and engine
(commit ``BASE``, before the compiled core of agent/jit.py) with the scenarios and policies of
the current tree: the files the compiled core rewrote (``OWNED``) are taken from ``BASE`` and
overlaid on a copy of the current tree, and the cases are flown there in child processes. So
a concurrent change to another file or a scenario changes reference and candidate alike (the
reference cache is keyed by a hash of the non-owned files and regenerated when they change).

    OMP_NUM_THREADS=1 python bench/regress_sim.py            # check (records the reference first if needed)
    OMP_NUM_THREADS=1 python bench/regress_sim.py --quick    # only the short extra cases

Every SimResult array (e, d, z, s_s, e_d, action, mode, t, gt, rt, rec[*], ref_*, x_bar),
net_stats and metrics() are compared; "bitwise" means ``np.array_equal`` (NaN == NaN).
"""
from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BASE = "41ebacc"
OWNED = ["agent/navigation.py", "agent/pid.py", "agent/policy_executor.py", "agent/integrator.py",
         "agent/multiplexer.py", "agent/heuristic.py", "agent/guidance.py", "agent/reference.py",
         "simplant/integrators.py", "simplant/airframes.py", "simplant/yf22.py", "simplant/zhang.py",
         "simplant/sensors.py", "tools/sim/engine.py", "tools/sim/network.py",
         "tools/sim/guidance_api.py"]
NEW = ["agent/jit.py", "tools/sim/loop.py"]   # files the compiled core added (absent at BASE)
CACHE = Path(os.environ.get("SIM_REGRESS_CACHE", "/tmp/sim_regress"))

# (name, scenario, kwargs for simulate, overrides)
FULL = [(f"{s}-seed{seed}-sigma{sig:g}", s, dict(seed=seed, sigma_pos=sig), {})
        for s in ("paper-collision", "paper-tracking") for seed in (0, 1, 2) for sig in (0.0, 1.0)]
EXTRA = [
    ("collision-batch4", "paper-collision", dict(seed=5, runs=4, sigma_pos=[0.0, 0.5, 1.0, 2.0],
                                                 duration=40.0), {}),
    ("collision-lossy", "paper-collision", dict(seed=1, runs=2, sigma_pos=[0.3, 1.0], sigma_psi=0.01,
                                                duration=30.0),
     {"network.loss": 0.2, "network.delay": 0.05, "sensors.rate": 10.0}),
    ("collision-pid", "paper-collision", dict(seed=0, method="pid", sigma_pos=0.5, duration=30.0), {}),
    ("collision-heuristic", "paper-collision", dict(seed=0, method="heuristic", sigma_pos=0.5,
                                                    duration=30.0), {}),
    ("collision-decpomdp", "paper-collision", dict(seed=0, method="decpomdp", sigma_pos=0.5,
                                                   duration=20.0), {}),
    ("collision-batch4-workers2", "paper-collision", dict(seed=5, runs=4, sigma_pos=[0.0, 0.5, 1.0, 2.0],
                                                          duration=40.0, workers=2), {}),
    ("zhang", "zhang", dict(seed=2, runs=2, sigma_pos=[0.0, 1.0], duration=40.0), {}),
    ("tracking-rec", "paper-tracking", dict(seed=3, sigma_pos=1.0, duration=30.0, record_dt=0.02), {}),
]
ARRAYS = ("t", "e", "d", "gt", "z", "s_s", "e_d", "action", "mode", "rt", "ref_pos", "ref_psi",
          "x_bar", "sigma_pos")


_PROBE = ("import sys, tools.sim.engine, agent.guidance, policy_solver.defaults, "
          "policy_solver.formation, policy_solver.policy_file, simplant.yf22, simplant.zhang; "
          "print('\\n'.join(sorted(m.__file__ for m in list(sys.modules.values()) "
          "if getattr(m, '__file__', None))))")


def _tree_key() -> str:
    """Hash of the non-owned files the simulator reads: the modules it imports (found by
    importing it in a child), the scenarios and the shipped policies."""
    out = subprocess.run([sys.executable, "-c", _PROBE], check=True, capture_output=True, text=True,
                         cwd=str(ROOT)).stdout.split()
    files = {Path(f).resolve() for f in out if Path(f).resolve().is_relative_to(ROOT)}
    files |= set((ROOT / "agent" / "scenarios").glob("*.toml"))
    files |= set((ROOT / "policy_solver" / "data").glob("*.json"))
    skip = set(OWNED) | set(NEW)
    h = hashlib.sha256(BASE.encode())
    for p in sorted(files):
        rel = p.relative_to(ROOT).as_posix()
        if rel not in skip and not rel.startswith("bench/"):
            h.update(rel.encode())
            h.update(p.read_bytes())
    return h.hexdigest()[:16]


def _base_tree(key: str) -> Path:
    """Copy of the current tree with the OWNED files as they were at BASE."""
    dst = CACHE / f"tree-{key}"
    if (dst / ".ready").exists():
        return dst
    if dst.exists():
        shutil.rmtree(dst)
    for top in ("agent", "policy_solver", "simplant", "tools"):
        shutil.copytree(ROOT / top, dst / top, ignore=shutil.ignore_patterns("__pycache__"))
    for rel in OWNED:
        txt = subprocess.run(["git", "-C", str(ROOT), "show", f"{BASE}:{rel}"], check=True,
                             capture_output=True).stdout
        (dst / rel).write_bytes(txt)
    for rel in NEW:
        (dst / rel).unlink(missing_ok=True)
    (dst / ".ready").write_text(BASE)
    return dst


def _run_case(case) -> dict:
    """Fly one case with whatever ``tools.sim.engine`` is importable; flat dict of arrays."""
    name, scenario, kw, over = case
    from agent.scenario import load_scenario
    from tools.sim.engine import simulate

    scn = load_scenario(scenario)
    if over:
        scn = scn.override(over)
    t0 = time.perf_counter()
    r = simulate(scn, **kw)
    wall = time.perf_counter() - t0
    out = {k: np.asarray(getattr(r, k)) for k in ARRAYS if getattr(r, k) is not None}
    for k, v in r.rec.items():
        out["rec." + k] = v
    for k, v in r.metrics().items():
        out["metric." + k] = np.asarray(v)
    for k, v in r.net_stats.items():
        out["net." + k] = np.asarray(v)
    out["_wall"] = np.asarray(wall)
    return out


def _record_child(args) -> None:
    """Child entry: fly the named cases (reference tree on sys.path) and save them."""
    names, outdir = args.record_child, Path(args.out)
    cases = {c[0]: c for c in FULL + EXTRA}
    import tools.sim.engine as eng
    assert str(Path(eng.__file__).resolve()).startswith(str(Path(args.tree).resolve())), eng.__file__
    for n in names.split(","):
        name, scenario, kw, over = cases[n]
        np.savez(outdir / f"{n}.npz", **_run_case((name, scenario, kw, over)))


def reference(cases, jobs: int) -> Path:
    key = _tree_key()
    tree = _base_tree(key)
    outdir = CACHE / f"ref-{key}"
    outdir.mkdir(parents=True, exist_ok=True)
    todo = [c[0] for c in cases if not (outdir / f"{c[0]}.npz").exists()]
    if todo:
        print(f"recording {len(todo)} reference case(s) at {BASE} (+ current agent/, scenarios) "
              f"into {outdir}", flush=True)
        env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS="1")
        chunks = [todo[i::jobs] for i in range(jobs) if todo[i::jobs]]
        procs = [subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--record-child",
                                   ",".join(ch), "--out", str(outdir), "--tree", str(tree)],
                                  env=env, cwd=str(CACHE)) for ch in chunks]
        if any(p.wait() for p in procs):
            raise SystemExit("reference recording failed")
    return outdir


def compare(ref: dict, new: dict) -> tuple[str, list[str]]:
    """('bitwise' | 'close' | 'DIFF', details)."""
    worst, notes = "bitwise", []
    for k in sorted(set(ref) | set(new)):
        if k == "_wall":
            continue
        if k not in ref or k not in new:
            worst = "DIFF"
            notes.append(f"{k}: only in {'reference' if k in ref else 'candidate'}")
            continue
        a, b = ref[k], new[k]
        if a.shape != b.shape or a.dtype != b.dtype:
            worst = "DIFF"
            notes.append(f"{k}: shape/dtype {a.shape} {a.dtype} vs {b.shape} {b.dtype}")
        elif not np.array_equal(a, b, equal_nan=a.dtype.kind == "f"):
            if a.dtype.kind == "f":
                diff = float(np.nanmax(np.abs(a.astype(float) - b.astype(float))))
                scale = max(1.0, float(np.nanmax(np.abs(a))))
                ok = diff <= 1e-12 * scale and np.array_equal(np.isnan(a), np.isnan(b))
                notes.append(f"{k}: max |diff| {diff:.3g} (scale {scale:.3g})")
                if not ok:
                    worst = "DIFF"
                elif worst == "bitwise":
                    worst = "close"
            else:
                worst = "DIFF"
                notes.append(f"{k}: {int(np.sum(a != b))} element(s) differ")
    return worst, notes


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="only the short extra cases")
    p.add_argument("--only", help="comma-separated case names")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--record-child", help=argparse.SUPPRESS)
    p.add_argument("--out", help=argparse.SUPPRESS)
    p.add_argument("--tree", help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.record_child:
        _record_child(a)
        return 0
    cases = EXTRA if a.quick else FULL + EXTRA
    if a.only:
        keep = set(a.only.split(","))
        cases = [c for c in FULL + EXTRA if c[0] in keep]
    refdir = reference(cases, a.jobs)
    with ProcessPoolExecutor(a.jobs) as ex:
        results = list(ex.map(_run_case, cases))
    bad = 0
    t_ref = t_new = 0.0
    for case, new in zip(cases, results):
        with np.load(refdir / f"{case[0]}.npz") as z:
            ref = {k: z[k] for k in z.files}
        verdict, notes = compare(ref, new)
        t_ref += float(ref["_wall"])
        t_new += float(new["_wall"])
        bad += verdict == "DIFF"
        print(f"{verdict:8s} {case[0]:32s} wall {float(ref['_wall']):7.2f} s -> {float(new['_wall']):7.2f} s"
              + ("".join(f"\n           {n}" for n in notes[:12])))
    print(f"{len(cases) - bad}/{len(cases)} cases unchanged; summed wall {t_ref:.1f} s (reference, "
          f"when recorded) -> {t_new:.1f} s")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
