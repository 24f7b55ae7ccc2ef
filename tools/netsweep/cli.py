"""``net-sweep``: fly the paper scenarios over a grid of peer-link impairments (docs/network.md).

    net-sweep --out runs/sweep                      # every kind, both scenarios, lockstep SITL
    net-sweep --engine sim --seeds 5 --out runs/s   # the fast in-process simulator (loss, delay)
    net-sweep --quick --json                        # a few points, short, for tests

Rows go to OUT/sweep.csv as points complete (a rerun skips what is there), then a table,
OUT/summary.json (per point means, the breaking point of loss and delay per scenario) and
OUT/figures/sweep_<engine>_<kind>.png. Bad options: one line on stderr, exit status 2.
"""
from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

from agent.cli_args import OneLineParser, finite_positive, int_at_least, typed
from tools.netsweep import sweep as sw

ENGINES = ("sitl", "sim", "netns", "rt")


def _list(kind_of: str, conv):
    def parse(text, option):
        out = []
        for part in str(text).split(","):
            part = part.strip()
            if not part:
                raise ValueError(f"{option} {text!r}: empty item")
            out.append(conv(part, option))
        return out
    return parse


def _name_in(choices):
    def conv(s, option):
        if s not in choices:
            raise ValueError(f"{option} {s!r}: expected one of {', '.join(choices)}")
        return s
    return conv


def _value(s, option):
    from agent.impairment import parse_duration
    try:
        v = float(s[:-1]) / 100 if s.endswith("%") else parse_duration(s, option)
    except ValueError:
        raise ValueError(f"{option} {s!r}: not a number, percentage or duration") from None
    if not math.isfinite(v) or v < 0:
        raise ValueError(f"{option} {s!r}: must be >= 0")
    return v


def _frac(s, option):
    v = finite_positive(s, option)
    if v > 1:
        raise ValueError(f"{option} {s!r}: must lie in (0, 1]")
    return v


def build_parser() -> OneLineParser:
    p = OneLineParser(prog="net-sweep", description="Peer-link impairment sweep of the paper scenarios.")
    p.add_argument("--engine", default="sitl", type=typed(_name_in(ENGINES), "--engine"),
                   help="sitl (lockstep world + agent processes), sim (in-process, fast: loss, delay, "
                        "bursts and partitions; no jitter), netns (real time, agents in network namespaces, kernel impairment: "
                        "root + iproute2), rt (real time over loopback, sender-side impairment: netns's "
                        "reference)")
    p.add_argument("--scenarios", default=",".join(sw.SCENARIOS),
                   type=typed(_list("scenario", _name_in(sw.SCENARIOS)), "--scenarios"))
    p.add_argument("--kinds", default="loss,delay,jitter,burst,partition",
                   type=typed(_list("kind", _name_in(sw.KINDS)), "--kinds"))
    for k in sw.KINDS:
        p.add_argument(f"--{k}-values", default=None, type=typed(_list(k, _value), f"--{k}-values"),
                       help=f"grid of {k} values (default {','.join(map(str, sw.GRIDS[k]))})")
    p.add_argument("--seeds", default=3, type=typed(int_at_least(1), "--seeds"), help="seeds per point")
    p.add_argument("--first-seed", default=0, type=typed(int_at_least(0), "--first-seed"))
    p.add_argument("--duration", default=None, type=typed(finite_positive, "--duration"),
                   help="simulated s per run (default: the scenario's)")
    p.add_argument("--hold-fraction", default=0.9, type=typed(_frac, "--hold-fraction"),
                   help="a point holds when this fraction of seeds reach formation (and no extra collisions)")
    p.add_argument("--key", default=None, metavar="PATH", help="fly signed (fleet-key file; sitl)")
    p.add_argument("--out", default=None, help="output folder (default runs/netsweep-<time>)")
    p.add_argument("--quick", action="store_true", help="two values per kind, 1 seed, 20 s: for tests")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--run-timeout", default=900.0, type=typed(finite_positive, "--run-timeout"),
                   help="wall s allowed per SITL flight")
    return p


def main(argv=None) -> int:
    p = build_parser()
    a = p.parse_args(argv)
    if a.key:
        from agent.cli_args import key_from_args
        key_from_args(p, a.key)
        a.key = str(Path(a.key).resolve())
    grids = dict(sw.QUICK_GRIDS if a.quick else sw.GRIDS)
    for k in sw.KINDS:
        v = getattr(a, f"{k}_values")
        if v is not None:
            grids[k] = v
    seeds = list(range(a.first_seed, a.first_seed + (1 if a.quick and a.seeds == 3 else a.seeds)))
    duration = a.duration if a.duration is not None else (20.0 if a.quick else None)
    out = Path(a.out) if a.out else Path("runs") / time.strftime("netsweep-%Y%m%d-%H%M%S")
    try:
        log = sw.CsvLog(out / "sweep.csv")
    except OSError as e:
        p.error(f"--out {str(out)!r}: {e}")
    pts = sw.points(a.scenarios, a.kinds, grids)
    skipped = []
    backend = None
    if a.engine == "netns":
        from tools.netsweep import netns, topology
        ks = topology.kernel_support()
        if ks["backend"] is None:
            print(f"net-sweep: --engine netns skipped: {ks['reason']}", file=sys.stderr)
            return 0
        backend = ks["backend"]
        if ks["reason"]:
            print(f"net-sweep: netns backend {backend}: {ks['reason']}", file=sys.stderr)
    if a.engine in ("netns", "rt") and duration is None:
        duration = 30.0                 # real-time flights: short by default
    t0 = time.monotonic()
    for i, pt in enumerate(pts):
        if a.engine == "sim" and not pt.sim_ok:
            skipped.append(f"{pt.scenario}/{pt.kind}={pt.value:g}")
            continue
        if a.engine in ("netns", "rt") and (pt.partition or (backend == "bpf" and pt.burst_enter > 0)):
            skipped.append(f"{pt.scenario}/{pt.kind}={pt.value:g}")     # not modelled in this mode
            continue
        todo = [s for s in seeds if not log.has(a.engine, pt, s, duration if a.engine != "sim" else
                                               duration or _scn_duration(pt.scenario))]
        if not todo:
            continue
        if a.engine == "sim":
            rows = sw.run_sim(pt, todo, duration)
        elif a.engine == "netns":
            rows = [netns.run_point(pt, s, duration, timeout=a.run_timeout, backend=backend) for s in todo]
        elif a.engine == "rt":
            from tools.netsweep import netns as _nn
            rows = [_nn.run_point_sender(pt, s, duration, timeout=a.run_timeout) for s in todo]
        else:
            rows = [sw.run_sitl(pt, s, duration, key=a.key, timeout=a.run_timeout) for s in todo]
        for r in rows:
            if a.engine == "sitl" and duration is None:
                r["duration"] = _scn_duration(pt.scenario)
            log.add(r)
        print(f"net-sweep: [{i + 1}/{len(pts)}] {pt.scenario} {pt.kind}={pt.value:g}: "
              f"{sum(r['formation_achieved'] for r in rows if not r.get('error'))}/{len(rows)} formed, "
              f"{sum(r['collision'] for r in rows if not r.get('error'))} collided "
              f"({time.monotonic() - t0:.0f} s)", file=sys.stderr, flush=True)
    rows = [r for r in log.rows if r["engine"] == a.engine and r["scenario"] in a.scenarios
            and r["kind"] in a.kinds]
    agg = sw.aggregate(rows, a.hold_fraction)
    bp = sw.breaking_points(agg)
    figs = [] if a.no_figures or not agg else sw.plot(agg, out / "figures")
    summary = {"engine": a.engine, "out": str(out), "csv": str(log.path), "seeds": seeds,
               "duration": duration, "points": agg, "breaking_points": bp, "figures": figs,
               "skipped": skipped, "errors": [r for r in rows if r.get("error")],
               "wall_s": round(time.monotonic() - t0, 1)}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    if a.json:
        print(json.dumps(summary))
    else:
        print(sw.table(agg))
        for eng, per in bp.items():
            for scn, d in per.items():
                print(f"breaking point ({eng}, {scn}): " + ", ".join(
                    f"{k} {'none in grid' if v is None else v if isinstance(v, str) else f'{v:g}'}" for k, v in d.items()))
        if skipped:
            print(f"skipped (not modelled by the {a.engine} engine): {', '.join(skipped)}")
        print(f"rows in {log.path}")
    return 0


def _scn_duration(name: str) -> float:
    from agent.scenario import load_scenario
    return float(load_scenario(name).duration)


if __name__ == "__main__":
    raise SystemExit(main())
