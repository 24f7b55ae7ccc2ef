"""``fleet-sim``: fly one scenario in-process and write its metrics and figures.

    fleet-sim paper-collision --method hybrid --out runs/collision
    fleet-sim paper-tracking --json                       # one JSON object on stdout
    fleet-sim paper-collision --sigma 0:2:101 --json      # the paper's sigma sweep, one batch

The scenario is a shipped name or a TOML path. ``--sigma`` is a number (every run) or
``start:stop:count`` (one run per value, ``numpy.linspace``). With ``--out DIR``: DIR/metrics.json,
DIR/metrics.txt (table of run 0, and a summary of every run for a batch) and DIR/figures/: the
figures of run 0 (tools/sim/figures.py, the layout of fleet-launch's run folder) and, for a
``--sigma`` sweep, ``sweep.png`` (MDBA and SSE of every run against sigma). Bad input: one line
on stderr, exit status 2.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from agent.multiplexer import METHODS  # safe: ours (docs/safety.md); the rest: the paper's


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise _BadInput(message)


class _BadInput(Exception):
    pass


def _sigma(text: str) -> np.ndarray:
    try:
        if ":" in text:
            a, b, n = text.split(":")
            n = int(n)
            if n < 1:
                raise ValueError
            return np.linspace(float(a), float(b), n)
        return np.array([float(text)])
    except ValueError:
        raise _BadInput(f"--sigma {text!r}: expected a number or start:stop:count") from None


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="fleet-sim", description="In-process formation-flight simulator "
                "(hybrid Dec-POMDP/PID guidance).")
    p.add_argument("scenario", help="shipped scenario name (paper-tracking, paper-collision, "
                   "zhang) or a TOML path")
    p.add_argument("--method", choices=METHODS, help="guidance method (default: the scenario's)")
    p.add_argument("--out", type=Path, help="directory for metrics.json, metrics.txt and figures")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")
    p.add_argument("--seed", type=int, default=0, help="root seed (default 0)")
    p.add_argument("--sigma", type=str, help="GPS sigma (m): a number or start:stop:count")
    p.add_argument("--sigma-psi", type=float, help="heading noise sigma (rad)")
    p.add_argument("--duration", type=float, help="flight duration (s)")
    p.add_argument("--runs", type=int, help="independent runs in the batch (default 1)")
    p.add_argument("--n", type=int, default=None, metavar="N",
                   help="fly the scenario re-made for N aircraft, as fleet-launch --n does: its ring (or shape) of N "
                        "places, 20 m apart for the safe guidance, the fleet started where the world puts it (written "
                        "to OUT/scenario.toml with --out)")
    p.add_argument("--record-dt", type=float, default=0.1, help="figure-channel decimation (s)")
    p.add_argument("--no-figures", action="store_true", help="with --out: metrics only")
    p.add_argument("--progress", action="store_true", help="progress bar on stderr")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario key (dotted, TOML value; bare words are strings), e.g. "
                        "--set sensors.nav_filter=complementary --set formation.r_r=20; repeatable")
    p.add_argument("--fault", action="append", default=[], metavar="KIND:AGENT@T[:DURATION]",
                   help="a fault of one agent's process, added to the scenario's [[faults]]: kill:1@140 (dies), "
                        "freeze:3@145:10 (suspended 10 s), restart:1@200; its aircraft flies its last setpoint, then "
                        "the autopilot's CRUISE failsafe (docs/fleet.md, Faults); repeatable")
    p.add_argument("--method-of", action="append", default=[], metavar="AGENT=METHOD",
                   help="one aircraft flies another method than the fleet's (fleet.methods), e.g. 2=pid: its peers "
                        "take the whole responsibility for their pairs with it (docs/safety.md); repeatable")
    return p


def _overrides(items: list[str]) -> dict:
    """``--set KEY=VALUE`` -> {dotted key: value}; VALUE is read as TOML, else as a string."""
    import tomllib

    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise _BadInput(f"--set {item!r}: expected KEY=VALUE")
        try:
            out[key] = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            out[key] = text.strip()
    return out


def sweep_text(sigma, summary) -> str:
    """Every run of a batch in a few lines: MDBA, collisions and SSE over the runs, the worst run."""
    mdba = np.asarray(summary["mdba"], float)
    coll = np.asarray(summary["collision"], bool)
    sse = np.asarray(summary["sse"], float).max(axis=-1)
    worst = int(np.argmin(mdba))
    sig = np.asarray(sigma, float)
    lines = [f"all {mdba.size} runs: MDBA min {mdba.min():.3f} / median {np.median(mdba):.3f} / max "
             f"{mdba.max():.3f} m, collisions {int(coll.sum())} of {mdba.size}; worst SSE per run min "
             f"{sse.min():.3f} / median {np.median(sse):.3f} / max {sse.max():.3f} m",
             f"closest run: {worst} (sigma {sig[worst] if sig.size == mdba.size else sig[0]:g} m), MDBA "
             f"{mdba[worst]:.3f} m{' (collision)' if coll[worst] else ''}"]
    return "\n".join(lines)


def _resized(args) -> str:
    """``--n``: the scenario (its ``--set`` keys applied first) re-made for N aircraft
    (tools/launch/scaled.py), written to OUT/scenario.toml or a temporary file; its path."""
    import tempfile

    from agent.scenario import load_scenario
    from agent.shapes import PLACE_SPACING
    from tools.launch.scaled import scaled_scenario

    if args.n < 2:
        raise _BadInput(f"--n {args.n}: a fleet needs at least 2 aircraft")
    base = load_scenario(args.scenario)
    if args.set:
        base = base.override(_overrides(args.set))
    method = args.method or base.guidance.method
    temp = args.out is None
    out = Path(tempfile.mkdtemp(prefix="fleet-sim-")) if temp else args.out
    if temp:
        import atexit
        import shutil

        atexit.register(shutil.rmtree, out, True)
    out.mkdir(parents=True, exist_ok=True)
    path = scaled_scenario(base, args.n, out / "scenario.toml", spacing=PLACE_SPACING if method == "safe" else None,
                           method=args.method)
    try:
        load_scenario(path)
    except ValueError as e:                       # the re-made file is ours: name the option, not the file
        raise _BadInput(f"--n {args.n}: {str(e).splitlines()[0].rsplit(': ', 1)[-1]}") from None
    return str(path)


def run(args) -> dict:
    from agent.scenario import ScenarioError  # noqa: F401  (import errors surface early)

    from agent.safe.reconfig import change_delays, change_times

    from .engine import simulate
    from .metrics import table, to_jsonable

    sig = _sigma(args.sigma) if args.sigma is not None else None
    runs = args.runs
    if runs is not None and runs < 1:
        raise _BadInput(f"--runs {runs}: must be >= 1")
    if sig is not None and sig.size > 1:
        if runs not in (None, sig.size):
            raise _BadInput(f"--runs {runs} disagrees with --sigma ({sig.size} values)")
        runs = sig.size
    runs = runs or 1
    if sig is not None and np.any(sig < 0):
        raise _BadInput(f"--sigma {args.sigma!r}: must be >= 0")
    if args.duration is not None and not args.duration > 0:
        raise _BadInput(f"--duration {args.duration}: must be > 0")
    if args.sigma_psi is not None and args.sigma_psi < 0:
        raise _BadInput(f"--sigma-psi {args.sigma_psi}: must be >= 0")
    scenario = args.scenario
    if args.n is not None:
        scenario = _resized(args)
    if args.set or args.fault or args.method_of:
        from agent.scenario import load_scenario
        from agent.scenario_specs import methods_with, parse_fault
        try:
            added = [parse_fault(f) for f in args.fault]
        except ValueError as e:
            raise _BadInput(str(e)) from None
        over = _overrides(args.set)
        base = load_scenario(scenario).override(over)
        if added:
            over["faults"] = list(base.raw.get("faults", [])) + added
        if args.method_of:
            try:
                over["fleet.methods"] = methods_with(base, args.method_of)
            except ValueError as e:
                raise _BadInput(str(e)) from None
        scenario = load_scenario(scenario).override(over)
    res = simulate(scenario, method=args.method, runs=runs, seed=args.seed,
                   sigma_pos=None if sig is None else (sig if sig.size > 1 else float(sig[0])),
                   sigma_psi=args.sigma_psi, duration=args.duration, record_dt=args.record_dt,
                   progress=args.progress)
    summary = res.metrics()
    params = res.metric_params()
    doc = {"scenario": res.scenario.name, "method": res.method, "methods": list(res.scenario.methods), "seed": args.seed,
           "runs": res.runs, "duration": res.scenario.duration,
           "sigma_pos": res.sigma_pos.tolist(), "wall_s": round(res.wall_s, 3),
           "realtime_factor": round(res.scenario.duration * res.runs / max(res.wall_s, 1e-9), 1),
           "faults": [f.label() for f in res.scenario.faults], "network": res.net_stats,
           "changes": [{"ordered": a, "in_force": round(b, 3)} for a, b in change_times(res.scenario)],
           "metrics": to_jsonable(summary, params)}
    text = table(summary)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "metrics.json").write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
        (args.out / "metrics.txt").write_text(
            f"{res.scenario.name} / {res.method} / seed {args.seed} / run 0 of {res.runs}\n" + text + "\n"
            + (sweep_text(res.sigma_pos, summary) + "\n" if res.runs > 1 else ""))
        if not args.no_figures:
            from .figures import write_figures, write_sweep

            write_figures(res, args.out / "figures")          # the run folder layout of fleet-launch
            if res.runs > 1 and sig is not None and sig.size > 1:
                write_sweep(res.sigma_pos, summary, params, args.out / "figures", res.scenario.name, res.method)
    if args.json:
        print(json.dumps(doc, allow_nan=False))
    else:
        print(f"{res.scenario.name} / {res.method}: {res.runs} run(s) of {res.scenario.duration:g} s "
              f"in {res.wall_s:.1f} s")
        if res.runs > 1:
            print(sweep_text(res.sigma_pos, summary))
            print(f"run 0 of {res.runs}:")
        for a, b in change_delays(res.scenario):
            print(f"the change ordered at {a:g} s came into force at {b:.1f} s, once the plan had the previous "
                  f"change's movers settled (safety.defer)")
        print(text)
        if args.out is not None:
            print(f"wrote {args.out}/metrics.json, metrics.txt" +
                  ("" if args.no_figures else f" and {args.out / 'figures'}/"))
    return doc


def main(argv=None) -> int:
    try:
        args = build_parser().parse_args(argv)
        run(args)
        return 0
    except _BadInput as e:
        print(f"fleet-sim: error: {e}", file=sys.stderr)
        return 2
    except (ValueError, FileNotFoundError, OSError) as e:   # ScenarioError is a ValueError
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        print(f"fleet-sim: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
