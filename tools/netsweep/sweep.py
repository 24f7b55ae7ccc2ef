"""Network-impairment sweep: points, engines, resumable CSV, breaking points (docs/network.md).

A *point* is one impairment setting on one scenario; each point is flown with several seeds.
Engines:

- ``sitl`` (default): the real system, lockstep: ``fleet-launch --lockstep`` (world + N
  ``uav-agent`` processes over loopback UDP, impairment applied by the sending agent,
  :mod:`agent.impairment`), one process tree per (point, seed). Deterministic and repeatable;
  every impairment kind, including Gilbert-Elliott bursts, jitter and a timed partition.
- ``sim``: the in-process simulator (tools/sim/engine.py, peer network tools/sim/network.py),
  all seeds of a point in one vectorised batch: fast; it models Bernoulli loss, a fixed delay
  (the lockstep release rule), Gilbert-Elliott bursts and a timed partition, so only jitter
  points are skipped.
  The lockstep SITL equals it for the same settings (tests/test_agent_process.py), but the
  random streams differ, so they agree in distribution, not run by run.

A point *holds* when, over its seeds, the formation is achieved (every final formation error
<= r_d) in at least ``hold_fraction`` of them and the collision rate is not above the
scenario's unimpaired baseline. The *breaking point* of a kind is the smallest swept value
that does not hold (None: every value held).
"""
from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

SCENARIOS = ("paper-tracking", "paper-collision")
KINDS = ("loss", "delay", "jitter", "burst", "partition")

GRIDS = {
    "loss": [0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5],
    "delay": [0.0, 0.005, 0.02, 0.05, 0.1, 0.2],
    "jitter": [0.0, 0.005, 0.02, 0.05],            # around delay 20 ms
    "burst": [0.0, 0.05, 0.1, 0.2, 0.3],            # mean loss of a Gilbert-Elliott channel, bursts of ~10
    "partition": [0.0, 2.0, 5.0, 10.0, 20.0],       # s that agent 2 is cut off, from t = 60 s
}
QUICK_GRIDS = {"loss": [0.0, 0.3], "delay": [0.0, 0.1], "jitter": [0.02], "burst": [0.2],
               "partition": [5.0]}
PARTITION_AGENT, PARTITION_T0, JITTER_BASE_DELAY, BURST_LEN = 2, 60.0, 0.02, 10.0

FIELDS = ("engine", "scenario", "kind", "value", "seed", "duration", "loss", "delay", "jitter",
          "burst_enter", "burst_exit", "burst_loss", "partition", "formation_achieved",
          "final_error_max", "mdba", "collision", "danger_time_max", "mse_mean", "peer_delivery",
          "wall_s", "error")


@dataclass(frozen=True)
class Point:
    scenario: str
    kind: str
    value: float
    loss: float = 0.0
    delay: float = 0.0
    jitter: float = 0.0
    burst_enter: float = 0.0
    burst_exit: float = 1.0
    burst_loss: float = 1.0
    partition: str = ""          # "SYSID=T0:T1" or ""

    @property
    def sim_ok(self) -> bool:
        """The in-process simulator models this point (everything but jitter)."""
        return self.jitter == 0

    def sim_overrides(self) -> dict:
        """The point as scenario keys of the in-process link (``network.*``)."""
        over = {"network.loss": self.loss, "network.delay": self.delay, "network.burst_enter": self.burst_enter,
                "network.burst_exit": self.burst_exit, "network.burst_loss": self.burst_loss}
        if self.partition:
            sysid, span = self.partition.split("=")
            t0, t1 = span.split(":")
            over["network.partition"] = [int(sysid), float(t0), float(t1)]
        return over


def make_point(scenario: str, kind: str, value: float) -> Point:
    v = float(value)
    if kind == "loss":
        return Point(scenario, kind, v, loss=v)
    if kind == "delay":
        return Point(scenario, kind, v, delay=v)
    if kind == "jitter":
        return Point(scenario, kind, v, delay=JITTER_BASE_DELAY, jitter=v)
    if kind == "burst":
        if v <= 0:
            return Point(scenario, kind, v)
        # bad state loses everything, mean burst BURST_LEN packets: exit = 1/L, enter from the mean
        ex = 1.0 / BURST_LEN
        en = v * ex / (1.0 - v)
        return Point(scenario, kind, v, burst_enter=min(en, 1.0), burst_exit=ex, burst_loss=1.0)
    if kind == "partition":
        part = "" if v <= 0 else f"{PARTITION_AGENT}={PARTITION_T0!r}:{PARTITION_T0 + v!r}"
        return Point(scenario, kind, v, partition=part)
    raise ValueError(f"unknown kind {kind!r} (one of {', '.join(KINDS)})")


def points(scenarios, kinds, grids) -> list[Point]:
    return [make_point(s, k, v) for s in scenarios for k in kinds for v in grids[k]]


# ---------------------------------------------------------------- engines
def _row(engine, p: Point, seed, duration, **res) -> dict:
    r = {"engine": engine, "seed": seed, "duration": duration, **asdict(p)}
    r.update(res)
    return r


def run_sim(p: Point, seeds: list[int], duration: float | None) -> list[dict]:
    """All seeds of a point in one batch of the in-process simulator; seed s = run s of
    SeedSequence(0) (tools/sim/engine.py)."""
    from tools.sim.engine import prepare_scenario, simulate
    scn = prepare_scenario(p.scenario, duration=duration)
    scn = scn.override(p.sim_overrides())
    t0 = time.perf_counter()
    out = []
    # contiguous runs: simulate(first_run=s0, runs=k) flies runs s0..s0+k-1 exactly
    s_sorted = sorted(seeds)
    groups, cur = [], [s_sorted[0]]
    for s in s_sorted[1:]:
        if s == cur[-1] + 1:
            cur.append(s)
        else:
            groups.append(cur)
            cur = [s]
    groups.append(cur)
    for g in groups:
        res = simulate(scn, runs=len(g), seed=0, first_run=g[0], record_dt=max(1.0, scn.guidance_dt))
        m = res.metrics()
        e_end = res.e[:, -1, :].astype(float)
        wall = (time.perf_counter() - t0) / len(seeds)
        for r, s in enumerate(g):
            out.append(_row("sim", p, s, scn.duration,
                            formation_achieved=bool(np.all(e_end[r] <= scn.formation.r_d)),
                            final_error_max=float(e_end[r].max()), mdba=float(m["mdba"][r]),
                            collision=bool(m["collision"][r]),
                            danger_time_max=float(m["danger_time_max"][r]),
                            mse_mean=float(np.mean(m["mse"][r])),
                            peer_delivery=float(res.net_stats.get("delivered", np.nan) /
                                                max(1, res.net_stats.get("sent", 0)))
                            if res.net_stats else None,
                            wall_s=round(wall, 3), error=""))
    return out


def fleet_argv(p: Point, seed: int, duration: float | None, out: Path, key: str | None = None) -> list[str]:
    argv = [sys.executable, "-m", "tools.fleet_launch", "--scenario", p.scenario, "--lockstep",
            "--seed", str(seed), "--out", str(out), "--json", "--quiet", "--free-ports", "--no-figures",
            "--loss", repr(p.loss), "--delay", repr(p.delay), "--jitter", repr(p.jitter),
            "--burst-enter", repr(p.burst_enter), "--burst-exit", repr(p.burst_exit),
            "--burst-loss", repr(p.burst_loss)]
    if duration is not None:
        argv += ["--duration", repr(float(duration))]
    if p.partition:
        argv += ["--partition", p.partition]
    if key:
        argv += ["--key", key]
    return argv


def result_row(engine: str, p: Point, seed: int, res: dict, wall: float) -> dict:
    """A CSV row from fleet-launch's JSON."""
    m = res.get("metrics") or {}
    fe = res.get("final_error") or []
    sent = sum((a.get("impairment") or {}).get("submitted", 0) or a.get("radio_sent", 0)
               for a in res.get("agents", []))
    acc = sum((a.get("peers") or {}).get("accepted", 0) for a in res.get("agents", []))
    n = max(1, res.get("n", 3))
    return _row(engine, p, seed, res.get("sim_time"),
                formation_achieved=bool(res.get("formation_achieved", False)),
                final_error_max=float(max(fe)) if fe else None, mdba=res.get("mdba"),
                collision=bool(res.get("collision", False)),
                danger_time_max=(m.get("danger_time_max") or [None])[0],
                mse_mean=float(np.nanmean([x for x in (m.get("mse") or [[np.nan]])[0] if x is not None]))
                if m.get("mse") else None,
                peer_delivery=acc / max(1, sent * (n - 1)) if sent else None,
                wall_s=round(wall, 3), error=res.get("failure") or "")


def run_sitl(p: Point, seed: int, duration: float | None, key: str | None = None,
             timeout: float = 900.0, keep: Path | None = None) -> dict:
    """One lockstep SITL flight through fleet-launch (its own process tree, bounded in time)."""
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="netsweep-") as tmp:
        out = keep or Path(tmp) / "run"
        argv = fleet_argv(p, seed, duration, out, key) + ["--wall-timeout", repr(timeout - 30)]
        import os
        env = {**os.environ, "OMP_NUM_THREADS": "1"}
        try:
            r = subprocess.run(argv, capture_output=True, text=True, timeout=timeout, env=env)
        except subprocess.TimeoutExpired:
            return _row("sitl", p, seed, duration, error=f"timeout after {timeout:g} s",
                        wall_s=round(time.perf_counter() - t0, 3))
        try:
            res = json.loads(r.stdout.strip().splitlines()[-1])
        except (ValueError, IndexError):
            return _row("sitl", p, seed, duration, error=f"exit {r.returncode}: {(r.stderr.strip().splitlines() or ['(no output)'])[-1][:200]}",
                        wall_s=round(time.perf_counter() - t0, 3))
    return result_row("sitl", p, seed, res, time.perf_counter() - t0)


# ---------------------------------------------------------------- CSV (resumable)
def row_key(r: dict) -> tuple:
    return (r["engine"], r["scenario"], r["kind"], float(r["value"]), int(r["seed"]),
            "" if r.get("duration") in (None, "") else round(float(r["duration"]), 3))


def _fmt(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(v)
    return v


class CsvLog:
    """Rows appended (and flushed) as points complete; a rerun skips the rows already there."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.rows: list[dict] = []
        if self.path.is_file() and self.path.stat().st_size > 0:
            with open(self.path, newline="") as f:
                self.rows = [self._parse(r) for r in csv.DictReader(f) if r.get("engine")]
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with open(self.path, "w", newline="") as f:
                csv.writer(f).writerow(FIELDS)
        self.done = {row_key(r) for r in self.rows if not r.get("error")}

    @staticmethod
    def _parse(r: dict) -> dict:
        out = dict(r)
        for k in ("value", "loss", "delay", "jitter", "burst_enter", "burst_exit", "burst_loss",
                  "final_error_max", "mdba", "danger_time_max", "mse_mean", "peer_delivery", "wall_s",
                  "duration"):
            out[k] = float(r[k]) if r.get(k) not in (None, "") else None
        out["seed"] = int(r["seed"])
        for k in ("formation_achieved", "collision"):
            out[k] = r.get(k) == "True"
        return out

    def has(self, engine, p: Point, seed, duration) -> bool:
        return (engine, p.scenario, p.kind, float(p.value), int(seed),
                "" if duration is None else round(float(duration), 3)) in self.done

    def add(self, row: dict) -> None:
        with open(self.path, "a", newline="") as f:
            csv.writer(f).writerow([_fmt(row.get(k)) for k in FIELDS])
            f.flush()
        self.rows.append(row)
        if not row.get("error"):
            self.done.add(row_key(row))


# ---------------------------------------------------------------- aggregation
def aggregate(rows: list[dict], hold_fraction: float = 0.9) -> list[dict]:
    """One line per (engine, scenario, kind, value): means over seeds, and whether it holds."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        if r.get("error"):
            continue
        groups.setdefault((r["engine"], r["scenario"], r["kind"], float(r["value"])), []).append(r)
    base = {}
    for (eng, scn, kind, val), rs in groups.items():
        if val == 0.0:
            base[(eng, scn)] = max(base.get((eng, scn), 0.0), float(np.mean([r["collision"] for r in rs])))
    out = []
    for (eng, scn, kind, val), rs in sorted(groups.items()):
        def arr(k):
            return np.array([np.nan if r[k] is None else float(r[k]) for r in rs], dtype=float)
        fa = float(np.mean([r["formation_achieved"] for r in rs]))
        col = float(np.mean([r["collision"] for r in rs]))
        b = base.get((eng, scn), 0.0)
        out.append({"engine": eng, "scenario": scn, "kind": kind, "value": val, "seeds": len(rs),
                    "formation_rate": fa, "final_error_mean": float(np.nanmean(arr("final_error_max"))),
                    "final_error_max": float(np.nanmax(arr("final_error_max"))),
                    "mdba_min": float(np.nanmin(arr("mdba"))), "mdba_mean": float(np.nanmean(arr("mdba"))),
                    "collision_rate": col, "danger_time_mean": float(np.nanmean(arr("danger_time_max"))),
                    "baseline_collision_rate": b,
                    "holds": bool(fa >= hold_fraction and col <= b + 1e-9)})
    return out


def breaking_points(agg: list[dict]) -> dict:
    """{engine: {scenario: {kind: smallest value that does not hold, or None}}}."""
    out: dict = {}
    for a in sorted(agg, key=lambda a: a["value"]):
        d = out.setdefault(a["engine"], {}).setdefault(a["scenario"], {})
        if a["kind"] not in d:
            d[a["kind"]] = None
        if d[a["kind"]] is None and not a["holds"] and f"{a['kind']}_done" not in d:
            d[a["kind"]] = a["value"] if a["value"] > 0 else "baseline fails"
            d[f"{a['kind']}_done"] = True
    for e in out.values():
        for s in e.values():
            for k in [k for k in s if k.endswith("_done")]:
                del s[k]
    return out


def table(agg: list[dict]) -> str:
    hdr = (f"{'engine':6} {'scenario':16} {'kind':9} {'value':>7} {'seeds':>5} {'form%':>6} "
           f"{'e_end m':>8} {'MDBA m':>8} {'coll%':>6} {'danger s':>8} holds")
    lines = [hdr]
    for a in agg:
        lines.append(f"{a['engine']:6} {a['scenario']:16} {a['kind']:9} {a['value']:7.3g} {a['seeds']:5d} "
                     f"{100 * a['formation_rate']:6.0f} {a['final_error_mean']:8.2f} {a['mdba_min']:8.2f} "
                     f"{100 * a['collision_rate']:6.0f} {a['danger_time_mean']:8.2f} "
                     f"{'yes' if a['holds'] else 'NO'}")
    return "\n".join(lines)


def plot(agg: list[dict], out_dir: Path) -> list[str]:
    """One PNG per (engine, kind): formation error, MDBA, collision rate, time in danger vs value."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = []
    units = {"loss": "loss probability", "delay": "delay (s)", "jitter": "jitter (s) around 20 ms",
             "burst": "mean loss (Gilbert-Elliott, bursts ~10 packets)", "partition": "agent 2 cut off (s)"}
    for eng in sorted({a["engine"] for a in agg}):
        for kind in KINDS:
            sel = [a for a in agg if a["engine"] == eng and a["kind"] == kind]
            if not sel:
                continue
            fig, ax = plt.subplots(1, 4, figsize=(16, 3.6))
            for scn in sorted({a["scenario"] for a in sel}):
                s = sorted([a for a in sel if a["scenario"] == scn], key=lambda a: a["value"])
                x = [a["value"] for a in s]
                ax[0].plot(x, [a["final_error_mean"] for a in s], "o-", label=scn)
                ax[1].plot(x, [a["mdba_min"] for a in s], "o-", label=scn)
                ax[2].plot(x, [100 * a["collision_rate"] for a in s], "o-", label=scn)
                ax[3].plot(x, [a["danger_time_mean"] for a in s], "o-", label=scn)
            for a_, t in zip(ax, ("final formation error (m, mean)", "MDBA (m, min over seeds)",
                                  "collision rate (%)", "longest time in danger (s, mean)")):
                a_.set_title(t, fontsize=9)
                a_.set_xlabel(units[kind], fontsize=8)
                a_.grid(alpha=0.3)
            ax[0].legend(fontsize=7)
            fig.suptitle(f"net-sweep: {kind} ({eng} engine)", fontsize=10)
            fig.tight_layout()
            f = out_dir / f"sweep_{eng}_{kind}.png"
            fig.savefig(f, dpi=90)
            plt.close(fig)
            files.append(str(f))
    return files
