"""``reproduce-paper``: every table and figure of the paper's Sec. 5 from one command.

    reproduce-paper --out results/                  # the full run (101-point sweeps)
    reproduce-paper --out results/ --quick          # the same flights, fewer: 11-point sweeps, 5 seeds
    reproduce-paper --only table6,fig15 --json      # some experiments; one JSON object on stdout
    reproduce-paper --scheduler tcp://host:8786     # the same sweep on a Dask cluster

Writes OUT/runs.csv (one row per point, appended as chunks finish; a rerun resumes),
OUT/REPORT.md, OUT/summary.json, OUT/figures/, OUT/tables/*.csv, OUT/solver.json and
OUT/policies/. Progress on stderr. Bad options: one line on stderr, exit 2. Ctrl-C keeps the
finished points (exit 130).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

PROG = "reproduce-paper"


class _BadInput(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise _BadInput(message)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description="Reproduce every table and figure of the paper's Sec. 5.")
    p.add_argument("--out", type=Path, default=Path("results"), help="output directory (default results/)")
    p.add_argument("--quick", action="store_true", help="the full profile's flights, fewer of them (11-point sweeps, 5 seeds)")
    p.add_argument("--profile", choices=("full", "quick", "tiny"), help="size profile (default full)")
    p.add_argument("--only", type=str, help="comma-separated experiments (default: all)")
    p.add_argument("--jobs", type=int, help="local worker processes (default: all cores)")
    p.add_argument("--scheduler", type=str, help="Dask scheduler address, e.g. tcp://host:8786")
    p.add_argument("--seed", type=int, default=0, help="root seed (default 0)")
    p.add_argument("--chunk", type=int, help="max runs per vectorised simulate() call")
    p.add_argument("--no-solver", action="store_true", help="skip the Sec. 5.1 JESP timing table")
    p.add_argument("--json", action="store_true", help="print one JSON summary object on stdout")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--list", action="store_true", help="list the experiments and exit")
    p.add_argument("--campaign", action="store_true",
                   help="also fly the safe guidance's campaign (safety-campaign, the same profile and executor) "
                        "into OUT/campaign")
    return p


def _check(a) -> None:
    from .specs import by_name
    if a.quick and a.profile not in (None, "quick"):
        raise _BadInput(f"--quick conflicts with --profile {a.profile}")
    for name in ("jobs", "chunk"):
        v = getattr(a, name)
        if v is not None and v < 1:
            raise _BadInput(f"--{name} {v}: must be >= 1")
    if a.seed < 0:
        raise _BadInput(f"--seed {a.seed}: must be >= 0")
    if a.scheduler is not None and a.jobs is not None:
        raise _BadInput("--jobs applies to the local pool, not with --scheduler")
    if a.scheduler is not None and (":" not in a.scheduler or a.scheduler.startswith("-")):
        raise _BadInput(f"--scheduler {a.scheduler!r}: expected an address such as tcp://host:8786")
    try:
        a.experiments = by_name([s.strip() for s in a.only.split(",") if s.strip()] if a.only else None)
    except ValueError as e:
        raise _BadInput(f"--only: {e}") from None
    if a.out.exists() and not a.out.is_dir():
        raise _BadInput(f"--out {a.out}: not a directory")


def run_campaign(out, profile: str, executor, progress: bool) -> dict:
    """The safety campaign (tools/campaign) on the reproduction's executor: its summary."""
    import time

    from tools.campaign import plan as cplan, run as crun

    flights = cplan.flights(profile)
    t0 = time.perf_counter()
    counts = crun.run(flights, out, executor, progress=progress)
    return crun.write_report(flights, out, {"profile": profile, "seconds": round(time.perf_counter() - t0, 1),
                                            **counts})


def main(argv=None) -> int:
    try:
        a = build_parser().parse_args(argv)
        _check(a)
    except _BadInput as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    from .specs import EXPERIMENTS, PROFILES
    if a.list:
        for e in EXPERIMENTS:
            print(f"{e.name:18s} {e.scenario:16s} {e.title}")
        return 0
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from .executors import make_executor
    from .report import write_report
    from .runner import Interrupted, Runner

    profile = PROFILES["quick" if a.quick else (a.profile or "full")]
    try:
        ex = make_executor(a.jobs, a.scheduler)
    except (ValueError, OSError) as e:
        print(f"{PROG}: error: {str(e).splitlines()[0]}", file=sys.stderr)
        return 2
    code = 0
    try:
        runner = Runner(a.out, a.experiments, profile, ex, seed=a.seed, chunk=a.chunk,
                        progress=not a.no_progress, solver=not a.no_solver)
        try:
            stats = runner.run()
        except Interrupted as e:
            print(f"{PROG}: {e}", file=sys.stderr)
            stats, code = runner.stats, 130
        summary = write_report(runner, stats)
        if a.campaign and code == 0:
            summary["campaign"] = run_campaign(a.out / "campaign", profile.name, ex, not a.no_progress)
            with open(a.out / "REPORT.md", "a") as f:
                v = summary["campaign"]["verdicts"]
                f.write(f"\n## Ours: the safety campaign (docs/safety.md)\n\n{summary['campaign']['flights']} flights of "
                        f"the safe guidance: {v['below_rs']['k']} below r_s, {v['below_rp']['k']} below r_p, "
                        f"{100 * v['reformed']['rate']:.1f} % re-formed within 60 s; [campaign/REPORT.md]"
                        "(campaign/REPORT.md)\n")
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; finished points are kept in {a.out / 'runs.csv'}", file=sys.stderr)
        return 130
    finally:
        ex.close(cancel=code != 0)
    if a.json:
        print(json.dumps(summary, allow_nan=False))
    else:
        print(f"wrote {a.out / 'REPORT.md'}: {summary['holds']} claims hold, {summary['fails']} do not, "
              f"{summary['untested']} not tested "
              f"({stats.flown} runs flown, {stats.cached} reused, {stats.wall:.1f} s)", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
