"""Scale targets of policy-solve (issue #15): each case is the command a user types, run as its own
process; printed with its value, bound, wall time and peak memory.

    OMP_NUM_THREADS=1 python bench/bench_scale.py            # a table
    OMP_NUM_THREADS=1 python bench/bench_scale.py --json     # one JSON object
    OMP_NUM_THREADS=1 python bench/bench_scale.py --only N7h3,N3h5 [--extra]

Targets: N = 5, 6, 7 at h = 3 under 60 s each with a finite bound; h = 5 at N = 3 returns a policy
and a bound within ``--time-limit 600 --memory 8G``. ``--extra`` adds N = 8 at h = 3 (no target).
The baseline is ``policy-solve`` with no arguments (the paper's N = 3, h = 3) run in the same
session: ``x base`` is each case's wall time over the baseline's, a figure that does not depend on
the machine as much as seconds do. Nothing here is a test; nothing is gated on time.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

BASELINE = ("base", [], None, None)
CASES = [
    ("N5h3", ["--agents", "5", "--horizon", "3"], 60.0, None),
    ("N6h3", ["--agents", "6", "--horizon", "3"], 60.0, None),
    ("N7h3", ["--agents", "7", "--horizon", "3"], 60.0, None),
    ("N3h5", ["--horizon", "5", "--time-limit", "600", "--memory", "8G"], 600.0, 8 << 30),
]
EXTRA = [("N8h3", ["--agents", "8", "--horizon", "3"], None, None)]


def run_case(name, argv, folder) -> dict:
    """Run ``policy-solve ARGV --json`` in a child process; its wall time and peak RSS (wait4)."""
    out = os.path.join(folder, f"{name}.json")
    cmd = [sys.executable, "-m", "tools.policy_solve", *argv, "--json", "--no-progress", "-o", out]
    so, se = os.path.join(folder, f"{name}.out"), os.path.join(folder, f"{name}.err")
    t0 = time.perf_counter()
    with open(so, "w") as fo, open(se, "w") as fe:
        p = subprocess.Popen(cmd, stdout=fo, stderr=fe)
        _, status, usage = os.wait4(p.pid, 0)
        p.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - t0
    row = {"case": name, "command": "policy-solve " + " ".join(argv), "exit": p.returncode,
           "wall_seconds": wall, "peak_mib": usage.ru_maxrss / 1024}
    stdout, stderr = open(so).read(), open(se).read()
    if p.returncode != 0:
        row["error"] = stderr.strip().splitlines()[-1] if stderr.strip() else "no output"
        return row
    doc = json.loads(stdout)
    row.update({k: doc.get(k) for k in ("value", "bound", "bound_kind", "bound_note", "optimal", "stopped",
                                        "stop_reason", "seconds", "n_agents", "horizon")})
    if doc.get("bound") is not None:
        row["gap"] = doc["bound"] - doc["value"]
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    ap.add_argument("--only", default=None, help="comma-separated case names (N5h3, N6h3, N7h3, N3h5, N8h3)")
    ap.add_argument("--extra", action="store_true", help="also N = 8 at h = 3")
    a = ap.parse_args(argv)
    cases = CASES + (EXTRA if a.extra else [])
    if a.only:
        want = set(a.only.split(","))
        cases = [c for c in CASES + EXTRA if c[0] in want]
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for name, args, target_s, target_mem in [BASELINE] + cases:
            r = run_case(name, args, folder)
            r["target_seconds"], r["target_bytes"] = target_s, target_mem
            rows.append(r)
            if not a.json:
                print(f"... {name}: {r['wall_seconds']:.1f} s", file=sys.stderr, flush=True)
    base = rows[0]["wall_seconds"]
    for r in rows:
        r["x_base"] = r["wall_seconds"] / base
        ok = r.get("exit") == 0 and r.get("bound") is not None
        if r["target_seconds"] is not None:
            ok = ok and r["wall_seconds"] < r["target_seconds"]
        if r["target_bytes"] is not None and r["peak_mib"] is not None:
            ok = ok and r["peak_mib"] * (1 << 20) < r["target_bytes"]
        r["meets_target"] = ok if r["target_seconds"] is not None else None
    if a.json:
        print(json.dumps({"benchmark": "bench_scale", "python": sys.version.split()[0],
                          "machine": platform.processor() or platform.machine(), "cases": rows}))
        return 0
    print(f"{'case':5} {'value':>11} {'bound':>11} {'gap':>9} {'kind':>7} {'stopped':>7} {'wall s':>7} "
          f"{'x base':>7} {'peak MiB':>8} {'target':>12}  command")
    for r in rows:
        if r.get("exit") != 0:
            print(f"{r['case']:5} exit {r['exit']}: {r.get('error')}   ({r['command']})")
            continue
        tgt = "" if r["target_seconds"] is None else f"<{r['target_seconds']:.0f} s" + (
            f", <{r['target_bytes'] >> 30} G" if r["target_bytes"] else "")
        tgt += "" if r["meets_target"] is None else (" ok" if r["meets_target"] else " MISSED")
        peak = f"{r['peak_mib']:.0f}"
        print(f"{r['case']:5} {r['value']:11.6f} {r['bound']:11.6f} {r['gap']:9.3g} {r['bound_kind']:>7} "
              f"{str(r['stopped']):>7} {r['wall_seconds']:7.1f} {r['x_base']:7.1f} {peak:>8} {tgt:>12}  {r['command']}")
        if r.get("bound_note"):
            print(f"      bound note: {r['bound_note']}")
        if r.get("stop_reason"):
            print(f"      stopped: {r['stop_reason']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
