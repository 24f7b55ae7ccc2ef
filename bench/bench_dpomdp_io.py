"""Parse time of every shared .dpomdp benchmark (not run by CI; the tests only check content).

    python bench/bench_dpomdp_io.py [--json] [--repeat 3]

Baseline in the same process: reading the file and splitting it into whitespace tokens, the
least any parser of the format must do; the ratio parse / tokenize says how much the reader
adds. Files come from ``$HF_SHARED_DIR/dpomdp`` or ``../shared/dpomdp``.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from policy_solver.dpomdp_io import read_dpomdp


def shared_dir() -> Path | None:
    base = Path(os.environ["HF_SHARED_DIR"]) if os.environ.get("HF_SHARED_DIR") else \
        Path(__file__).resolve().parents[2] / "shared"
    d = base / "dpomdp"
    return d if d.is_dir() else None


def best_of(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs (default 3)")
    a = ap.parse_args(argv)
    d = shared_dir()
    if d is None:
        print("bench_dpomdp_io: error: ../shared/dpomdp is absent (set HF_SHARED_DIR)", file=sys.stderr)
        return 2
    rows = []
    for path in sorted(d.glob("*.dpomdp")):
        m = read_dpomdp(path)
        parse = best_of(lambda: read_dpomdp(path), a.repeat)
        tok = best_of(lambda: path.read_text().split(), a.repeat)
        rows.append({"file": path.name, "bytes": path.stat().st_size, "states": m.n_states,
                     "joint_actions": m.n_joint_actions, "joint_obs": m.n_joint_obs,
                     "parse_s": round(parse, 4), "tokenize_s": round(tok, 5),
                     "ratio_parse_over_tokenize": round(parse / max(tok, 1e-9), 1)})
        if not a.json:
            r = rows[-1]
            print(f"{r['file']:28s} {r['bytes']:>10d} B  S={r['states']:<4d} A={r['joint_actions']:<4d} "
                  f"parse {r['parse_s']:.4f} s  tokenize {r['tokenize_s']:.5f} s  x{r['ratio_parse_over_tokenize']}")
    if a.json:
        print(json.dumps({"benchmark": "bench_dpomdp_io", "python": sys.version.split()[0], "files": rows}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
