"""What runs on a worker (local process or Dask): one chunk of flights, or one JESP solve.

Tasks and results are plain picklable dicts, so the same functions serve
``concurrent.futures`` and ``dask.distributed``. Figures are returned as PNG bytes (the
caller writes them), so a remote worker needs no shared file system.
"""
from __future__ import annotations

import tempfile
import threading
import time
from pathlib import Path

import numpy as np

_MPL = threading.Lock()          # pyplot is not thread-safe (Dask LocalCluster with threads)


def run_flights(task: dict) -> dict:
    """Fly ``task['runs']`` (contiguous streams) of one scenario in one vectorised batch."""
    from agent.scenario import scenario_from_dict
    from tools.sim.engine import simulate
    from tools.sim.metrics import events

    from .store import metric_cells

    scn = scenario_from_dict(task["raw"], source=task.get("label", "task"))
    runs = task["runs"]
    fig_at = task.get("figure_index")
    t0 = time.perf_counter()
    res = simulate(scn, runs=len(runs), seed=task["seed"], first_run=runs[0],
                   sigma_pos=np.asarray(task["sigma_pos"], float),
                   sigma_psi=np.asarray(task["sigma_psi"], float), policy=task.get("policy"),
                   record_dt=0.1 if fig_at is not None else 1.0)
    summary = res.metrics()
    summary.update(events(res.t, res.e, res.metric_params(),
                          [(s.t, s.agents) for s in scn.formation.swaps]))
    wall = time.perf_counter() - t0
    rows = []
    for r, params in enumerate(task["params"]):
        row = dict(params)
        row.update(metric_cells(summary, r))
        row["wall_s"] = repr(round(wall / len(runs), 4))
        rows.append(row)
    figures = None
    if fig_at is not None:
        from tools.sim.figures import write_figures
        with _MPL, tempfile.TemporaryDirectory() as d:
            paths = write_figures(res, d, run=fig_at)
            figures = {Path(p).name: Path(p).read_bytes() for p in paths}
    return {"kind": "flights", "rows": rows, "figures": figures, "figure_dirs": task.get("figure_dirs", []),
            "wall": wall, "runs": len(runs), "flight_seconds": scn.duration * len(runs)}


def run_solve(task: dict) -> dict:
    """JESP (DP best response) on the paper's model for N agents at horizon h."""
    from policy_solver.formation import paper_model
    from policy_solver.jesp import solve_jesp

    model = paper_model(task["n_agents"], thetas=task.get("thetas"))
    res = solve_jesp(model, int(task["horizon"]), best_response="dp", restarts=int(task["restarts"]),
                     seed=int(task.get("seed", 0)), time_limit=task.get("time_limit"))
    secs = res.stats.get("restart_seconds", [])
    return {"kind": "solve", "id": task["id"], "result": res, "model": model,
            "value": res.value, "seconds": res.seconds,
            "seconds_per_restart": float(np.mean(secs)) if secs else res.seconds,
            "restarts_done": res.stats.get("restarts_done", len(secs))}


def run(task: dict) -> dict:
    """Dispatch on ``task['kind']`` (one entry point for every executor)."""
    return run_solve(task) if task["kind"] == "solve" else run_flights(task)
