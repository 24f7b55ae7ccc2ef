"""Run a plan: solve the missing policies, fly the missing points in chunks, keep every result.

Scheduling: JESP solves (Sec. 5.1 timing table, policies for N != 3) and every chunk whose
policy is known go to the executor at once; a config waiting for its policy is planned when
the solve returns. A point already in ``runs.csv`` (same key) is never flown again; a chunk's
rows are appended the moment it completes, so Ctrl-C (or a crash) loses only the chunks in
flight. Progress (tqdm, stderr) counts runs.
"""
from __future__ import annotations

import json
import sys
import time
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path

from . import plan as P
from . import worker
from .store import Store

FIG_NAMES = ("trajectories.png", "formation_error.png", "distances.png", "selecting_signal.png")
SOLVER_HORIZONS = (2, 3)


class Interrupted(Exception):
    """Ctrl-C during a run; the finished points are kept."""


@dataclass
class RunStats:
    points: int = 0            # points in the plan
    cached: int = 0            # already in runs.csv
    flown: int = 0
    chunks: int = 0
    flight_seconds: float = 0.0
    worker_seconds: float = 0.0
    wall: float = 0.0
    solves: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        d = dict(self.__dict__)
        d["seconds_per_flight"] = self.worker_seconds / self.flown if self.flown else None
        return d


def _json_write(path: Path, doc) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(doc, indent=1, default=float) + "\n")
    tmp.replace(path)


class Runner:
    def __init__(self, out, experiments, profile, executor, seed: int = 0, chunk: int | None = None,
                 progress: bool = True, solver: bool = True, on_result=None):
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.exps, self.profile, self.ex = experiments, profile, executor
        self.seed, self.chunk = int(seed), int(chunk or profile.chunk)
        self.progress, self.solver, self.on_result = progress, solver, on_result
        self.store = Store(self.out / "runs.csv")
        self.stats = RunStats()
        self.configs = P.configs_for(experiments, profile)
        self.scheduled: set[str] = set()
        self.pending: dict = {}                   # future -> description
        self.solver_doc = self._read(self.out / "solver.json")
        self.bar = None

    @staticmethod
    def _read(path: Path) -> dict:
        try:
            return json.loads(path.read_text())
        except (OSError, ValueError):
            return {}

    # ---- policies -------------------------------------------------------------------
    def _load_solved(self, need):
        from policy_solver.policy_file import PolicyFileError, load_policy
        path = need.path(self.out)
        try:
            return load_policy(path, need.model())[0] if path.is_file() else None
        except PolicyFileError:
            return None

    def _solve_tasks(self) -> list[dict]:
        tasks = []
        needs = sorted({c.need for c in self.configs if c.need is not None}, key=lambda n: n.n_agents)
        self.waiting = {n: [c for c in self.configs if c.need == n] for n in needs}
        for need in needs:
            pol = self._load_solved(need)
            if pol is not None:
                for c in self.waiting.pop(need):
                    P.resolve(c, pol)
            else:
                tasks.append({"kind": "solve", "id": ("policy", need), "n_agents": need.n_agents,
                              "thetas": need.thetas, "horizon": need.horizon,
                              "restarts": need.restarts, "time_limit": 120.0})
        if self.solver:
            from policy_solver.formation import paper_model
            fp = paper_model(3).fingerprint()[:16]
            for h in SOLVER_HORIZONS:
                rec = self.solver_doc.get(f"h{h}", {})
                if rec.get("restarts") != self.profile.restarts or rec.get("fingerprint") != fp:
                    tasks.append({"kind": "solve", "id": ("table", h), "n_agents": 3, "thetas": None,
                                  "horizon": h, "restarts": self.profile.restarts})
        return tasks

    def _solved(self, res: dict) -> list:
        from policy_solver.policy_file import save_policy
        kind, what = res["id"]
        info = {"value": res["value"], "seconds": res["seconds"], "restarts": res["restarts_done"],
                "seconds_per_restart": res["seconds_per_restart"]}
        if kind == "table":
            from policy_solver.defaults import load_default_policy
            shipped = load_default_policy(3, what)[1]
            info.update(restarts=self.profile.restarts, fingerprint=res["model"].fingerprint()[:16],
                        shipped_value=shipped.get("value"), shipped_restarts=shipped["settings"]["restarts"])
            self.solver_doc[f"h{what}"] = info
            _json_write(self.out / "solver.json", self.solver_doc)
            return []
        path = what.path(self.out)
        path.parent.mkdir(parents=True, exist_ok=True)
        save_policy(path, res["result"], res["model"])
        index = self._read(path.parent / "index.json")
        index[path.name] = {"n_agents": what.n_agents, "horizon": what.horizon, **info}
        _json_write(path.parent / "index.json", index)
        cfgs = self.waiting.pop(what, [])
        for c in cfgs:
            P.resolve(c, res["result"].policy)
        return self._flight_tasks(cfgs)

    # ---- flights --------------------------------------------------------------------
    def _params(self, cfg, p, key) -> dict:
        raw = cfg.raw
        return {"key": key, "config_hash": cfg.config_hash, "scenario": raw["name"], "method": cfg.method,
                "horizon": cfg.horizon, "n_agents": cfg.n_agents, "r_r": repr(float(raw["formation"]["r_r"])),
                "duration": repr(float(raw["duration"])), "sigma_pos": repr(p["sigma_pos"]),
                "sigma_psi": repr(p["sigma_psi"]), "seed": self.seed, "run": p["run"], "rep": p["rep"]}

    def _figures_missing(self, cfg) -> bool:
        d = self.out / "figures" / cfg.label
        return cfg.figures and not all((d / n).is_file() for n in FIG_NAMES)

    def _flight_tasks(self, cfgs) -> list[dict]:
        wanted: dict[str, tuple] = {}             # key -> (cfg, point, figure dirs)
        for cfg in sorted(cfgs, key=lambda c: not c.figures):
            for j, p in enumerate(cfg.points):
                key = P.point_key(cfg.config_hash, self.seed, p)
                fig = j == 0 and self._figures_missing(cfg)
                if key in self.scheduled:
                    continue
                if key in wanted:
                    if fig:
                        wanted[key][2].append(cfg.label)
                    continue
                if key in self.store and not fig:
                    continue
                wanted[key] = (cfg, p, [cfg.label] if fig else [])
        by_cfg: dict[str, list] = {}
        for key, (cfg, p, dirs) in wanted.items():
            by_cfg.setdefault(cfg.config_hash, []).append((p["run"], key, cfg, p, dirs))
        tasks = []
        for items in by_cfg.values():
            runs = {r: it for r, *it in items}
            for piece in P.chunks(list(runs), self.chunk):
                sel = [runs[r] for r in piece]
                cfg = sel[0][1]
                fig = [k for k, (_, _, _, d) in enumerate(sel) if d]
                tasks.append({"kind": "flights", "label": cfg.label, "raw": cfg.raw, "policy": cfg.policy,
                              "seed": self.seed, "runs": piece,
                              "sigma_pos": [it[2]["sigma_pos"] for it in sel],
                              "sigma_psi": [it[2]["sigma_psi"] for it in sel],
                              "params": [self._params(it[1], it[2], it[0]) for it in sel],
                              "figure_index": fig[0] if fig else None,
                              "figure_dirs": sel[fig[0]][3] if fig else []})
                self.scheduled.update(it[0] for it in sel)
        # longest first (simulated seconds), so no long chunk is left alone at the end of a run
        tasks.sort(key=lambda t: -float(t["raw"]["duration"]) * len(t["runs"]))
        return tasks

    def _flown(self, res: dict) -> None:
        self.store.append(res["rows"])
        for d in res["figure_dirs"]:
            fd = self.out / "figures" / d
            fd.mkdir(parents=True, exist_ok=True)
            for name, data in (res["figures"] or {}).items():
                (fd / name).write_bytes(data)
        s = self.stats
        s.flown += res["runs"]
        s.chunks += 1
        s.flight_seconds += res["flight_seconds"]
        s.worker_seconds += res["wall"]
        if self.bar is not None:
            self.bar.update(res["runs"])

    # ---- loop -----------------------------------------------------------------------
    def _submit(self, tasks) -> None:
        for t in tasks:
            self.pending[self.ex.submit(worker.run, t)] = t
            if self.bar is not None and t["kind"] == "flights":
                self.bar.total = (self.bar.total or 0) + len(t["runs"])
                self.bar.refresh()

    def run(self) -> RunStats:
        t0 = time.perf_counter()
        if self.progress:
            from tqdm import tqdm
            self.bar = tqdm(total=0, unit="run", desc=f"reproduce ({self.profile.name})", file=sys.stderr,
                            mininterval=1.0, dynamic_ncols=True)
        try:
            solves = self._solve_tasks()
            ready = [c for c in self.configs if c.need is None or c.config_hash is not None]
            for c in ready:
                if c.config_hash is None:
                    P.resolve(c)
            self._submit(solves + self._flight_tasks(ready))
            while self.pending:
                for fut in self.ex.wait_any(list(self.pending)):
                    task = self.pending.pop(fut)
                    res = fut.result()
                    if res["kind"] == "solve":
                        self.stats.solves[str(res["id"])] = round(res["seconds"], 3)
                        self._submit(self._solved(res))
                    else:
                        self._flown(res)
                    if self.on_result is not None:
                        self.on_result(task, res)
        except (KeyboardInterrupt, BrokenProcessPool):     # Ctrl-C reaches the workers too
            for f in self.pending:
                f.cancel()
            self.ex.close(cancel=True)
            raise Interrupted(f"interrupted: {self.stats.flown} runs flown this time are kept in "
                              f"{self.store.path}; run again to resume") from None
        finally:
            if self.bar is not None:
                self.bar.close()
            self.stats.wall = time.perf_counter() - t0
        keys = set(self.keys())
        self.stats.points = len(keys)
        self.stats.cached = len(keys) - min(len(keys), self.stats.flown)
        return self.stats

    def keys(self):
        """Every resolved config's point keys (the plan's points)."""
        for c in self.configs:
            if c.config_hash is not None:
                for p in c.points:
                    yield P.point_key(c.config_hash, self.seed, p)
