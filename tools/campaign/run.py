"""Flying the campaign: one task per flight (tools/campaign/plan.py), resumable, on the
reproduction's executors (in-process, local processes, or a Dask cluster)."""
from __future__ import annotations

import csv
import math
import os
import time
from pathlib import Path

import numpy as np

from tools.sim.metrics import reform_time

from .plan import REFORM_WITHIN, SIGMAS, Flight, change_time, scenario

FIELDS = ("key", "n", "kind", "seed", "link", "sense", "sigma_pos", "mdba", "below_rs", "below_rp",
          "danger_time", "reform_time", "reformed", "filter_fraction", "alert_fraction", "infeasible_fraction",
          "sse_max", "traffic_min", "stale_fraction", "heard_hz", "wall_s")


INTS = ("n", "seed", "below_rs", "below_rp", "reformed")


def fly(task: dict) -> dict:
    """Worker: fly one flight (its three noise levels in one batch); rows of :data:`FIELDS`."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from tools.sim.engine import simulate

    fl = Flight(**task["flight"])
    scn = scenario(fl)
    t0 = time.perf_counter()
    res = simulate(scn, runs=len(SIGMAS), seed=fl.seed, sigma_pos=list(SIGMAS), record_dt=1.0)
    m = res.metrics()
    wall = (time.perf_counter() - t0) / len(SIGMAS)
    fm = scn.formation
    rows = []
    # a start (no change): re-formed = formed for good within 60 s of the start (a partitioned
    # join-up: of 30 s)
    rts = m.get("reform_time", np.full(len(SIGMAS), np.nan)) if scn.formation.changes else \
        reform_time(res.t, res.e, fm.r_d, change_time(scn))
    tq = res.traffic_min                 # to intruders (inf: none)
    ns = res.net_stats                   # the batch's: the same for its runs' rows
    stale = ns["stale_views"] / ns["views"] if ns.get("views") else 0.0
    heard = ns["delivered"] / (res.runs * fl.n * max(fl.n - 1, 1) * float(res.t[-1])) if fl.n > 1 else 0.0
    for r, sg in enumerate(SIGMAS):
        rt = float(rts[r])
        sep = min(float(m["mdba"][r]), float(tq[r]))      # the fleet's own and the fleet's to intruders
        rows.append({"key": task["key"], "n": fl.n, "kind": fl.kind, "seed": fl.seed, "link": fl.link,
                     "sense": fl.sense, "sigma_pos": sg, "mdba": sep,
                     "below_rs": int(sep < fm.r_s), "below_rp": int(sep < fm.r_p),
                     "danger_time": float(m["danger_time_max"][r]), "reform_time": rt,
                     "reformed": int(math.isfinite(rt) and rt <= REFORM_WITHIN),
                     "filter_fraction": float(np.max(m["filter_fraction"][r])),
                     "alert_fraction": float(np.max(m["alert_fraction"][r])),
                     "infeasible_fraction": float(np.max(m["infeasible_fraction"][r])),
                     "sse_max": float(np.max(m["sse"][r])), "traffic_min": float(tq[r]),
                     "stale_fraction": round(stale, 5), "heard_hz": round(heard, 3), "wall_s": round(wall, 4)})
    return {"key": task["key"], "rows": rows}


def write_report(flights, out: Path, meta: dict) -> dict:
    """The report (REPORT.md, summary.json; tools/campaign/report.py) of the planned
    ``flights`` from the rows in ``out/flights.csv`` (a resumed campaign's earlier rows
    included, other profiles' rows left out); ``meta`` joins ``planned`` in the summary."""
    from .report import write

    keys = {fl.key for fl in flights}
    rows = [r for r in read_rows(out / "flights.csv") if r["key"] in keys]
    return write(rows, out, {"planned": len(flights) * len(SIGMAS), **meta})


def read_rows(path: Path) -> list[dict]:
    """The rows of a campaign CSV (a torn last line is skipped)."""
    if not path.is_file():
        return []
    out = []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            row.setdefault("traffic_min", "inf")        # a campaign flown before intruders were
            row.setdefault("stale_fraction", "nan")     # ... or before the radio's figures were kept
            row.setdefault("heard_hz", "nan")
            if len(row) != len(FIELDS) or any(v is None for v in row.values()):
                continue
            try:
                out.append({k: (v if k in ("key", "kind", "link", "sense") else
                                int(v) if k in INTS else float(v)) for k, v in row.items()})
            except ValueError:
                continue
    return out


class Store:
    """``flights.csv`` of a campaign folder: rows appended and fsync'ed as flights finish."""

    def __init__(self, out: Path):
        self.path = Path(out) / "flights.csv"
        new = not self.path.is_file()
        if not new:
            self._upgrade()
        self.f = open(self.path, "a", newline="")
        self.w = csv.DictWriter(self.f, fieldnames=FIELDS)
        if new:
            self.w.writeheader()
            self.f.flush()

    def _upgrade(self) -> None:
        """A folder an earlier version wrote, with fewer columns: its rows rewritten under
        today's header (the missing columns read as :func:`read_rows` reads them), atomically."""
        with open(self.path, newline="") as f:
            header = next(csv.reader(f), None)
        if header is None or list(header) == list(FIELDS):
            return
        rows = read_rows(self.path)
        tmp = self.path.with_suffix(".csv.tmp")
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=FIELDS)
            w.writeheader()
            w.writerows(rows)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)

    def done(self) -> set[str]:
        return {r["key"] for r in read_rows(self.path)}

    def add(self, rows: list[dict]) -> None:
        for r in rows:
            self.w.writerow(r)
        self.f.flush()
        os.fsync(self.f.fileno())

    def close(self) -> None:
        self.f.close()


def run(flights: list[Flight], out: Path, executor, progress: bool = True) -> dict:
    """Fly every flight not yet in ``out/flights.csv``; returns counts. Ctrl-C keeps what is done."""
    from dataclasses import asdict

    out.mkdir(parents=True, exist_ok=True)
    store = Store(out)
    done = store.done()
    todo = [fl for fl in flights if fl.key not in done]
    bar = None
    if progress and todo:
        from tqdm import tqdm
        bar = tqdm(total=len(todo) * len(SIGMAS), desc="campaign", unit="flight", mininterval=1.0)
    futures = {executor.submit(fly, {"key": fl.key, "flight": asdict(fl)}) for fl in todo}
    flown = 0
    try:
        while futures:
            for fut in executor.wait_any(futures):
                futures.discard(fut)
                res = fut.result()
                store.add(res["rows"])
                flown += len(res["rows"])
                if bar is not None:
                    bar.update(len(res["rows"]))
    finally:
        if bar is not None:
            bar.close()
        store.close()
    return {"flown": flown, "reused": len(done & {fl.key for fl in flights}) * len(SIGMAS)}
