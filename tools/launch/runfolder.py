"""The run folder of fleet-launch, after the flight: truth and estimate CSVs from the vehicles'
.tlogs and the agents' logs, the metrics (tools/sim/metrics.py) and figures (tools/sim/figures.py).

Truth: the world draws no sensor noise, so the GLOBAL_POSITION_INT each vehicle sends (degE7 /
mm, about 1 cm resolution) is its true position; the heading is the ATTITUDE yaw stamped with
the same time. Samples are on the guidance-period grid over the span every vehicle reported
(lockstep: exactly its stamps; real time: positions interpolated linearly between reports,
heading, s_s and estimates the latest at or before each grid time).
"""
from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402


def read_tlog_truth(path: Path, sysid: int) -> dict[int, dict]:
    """time_boot_ms -> {lat, lon, alt, yaw, mode} of vehicle ``sysid`` (component 1) in a .tlog
    ({} when there is none: the world never started)."""
    out: dict[int, dict] = {}
    if not Path(path).is_file():
        return out
    yaw: dict[int, float] = {}
    mlog = mavutil.mavlink_connection(str(path), robust_parsing=True)
    try:
        while True:
            m = mlog.recv_match(type=["GLOBAL_POSITION_INT", "ATTITUDE"])
            if m is None:
                break
            if m.get_srcSystem() != sysid or m.get_srcComponent() != 1:
                continue
            if m.get_type() == "ATTITUDE":
                yaw[m.time_boot_ms] = float(m.yaw)
            elif m.time_boot_ms not in out:
                out[m.time_boot_ms] = {"lat": m.lat * 1e-7, "lon": m.lon * 1e-7, "alt": m.alt * 1e-3,
                                       "hdg": m.hdg}
    finally:
        mlog.close()
    for ms, rec in out.items():
        rec["yaw"] = yaw.get(ms, np.radians(rec["hdg"] / 100.0) if rec["hdg"] != 65535 else np.nan)
    return out


def read_agent_csv(path: Path) -> dict[int, dict]:
    """time_boot_ms -> row (strings) of one agent's log; {} when absent."""
    if not path.is_file():
        return {}
    with open(path, newline="") as f:
        return {int(r["time_boot_ms"]): r for r in csv.DictReader(f) if r.get("time_boot_ms")}


def collect(run: Path, n: int, to_ned, guidance_dt: float) -> dict:
    """Truth (T, N, 3) on the stamps every vehicle reported, headings, s_s and estimates."""
    truth = [read_tlog_truth(run / "tlog" / f"vehicle{i + 1}.tlog", i + 1) for i in range(n)]
    agents = [read_agent_csv(run / "agents" / f"agent{i + 1}.csv") for i in range(n)]
    step_ms = max(1, int(round(guidance_dt * 1000)))
    if not all(truth):
        stamps = np.zeros(0, dtype=np.int64)
    else:   # guidance-period grid over the span every vehicle covers
        lo = max(min(tr) for tr in truth)
        hi = min(max(tr) for tr in truth)
        stamps = np.arange(-(-lo // step_ms) * step_ms, hi + 1, step_ms, dtype=np.int64)
    T = stamps.size
    pos = np.full((T, n, 3), np.nan)
    psi = np.full((T, n), np.nan)
    s_s = np.ones((T, n), dtype=np.int8)
    est = np.full((T, n, 3), np.nan)
    for i in range(n):
        ms = np.array(sorted(truth[i]), dtype=np.int64)
        if T == 0 or ms.size == 0:
            continue
        geo = np.array([[truth[i][int(m)][k] for k in ("lat", "lon", "alt", "yaw")] for m in ms])
        ned = np.asarray(to_ned(geo[:, 0], geo[:, 1], geo[:, 2]), dtype=float).reshape(-1, 3)
        # lockstep: the stamps are the grid, exact; real time: linear between the 50 Hz reports
        for c in range(3):
            pos[:, i, c] = np.interp(stamps, ms, ned[:, c])
        psi[:, i] = geo[np.clip(np.searchsorted(ms, stamps, side="right") - 1, 0, ms.size - 1), 3]
        a_ms = np.array(sorted(agents[i]), dtype=np.int64)
        if a_ms.size:
            j = np.clip(np.searchsorted(a_ms, stamps, side="right") - 1, 0, a_ms.size - 1)
            for k, m in enumerate(a_ms[j]):
                if m <= stamps[k]:
                    a = agents[i][int(m)]
                    s_s[k, i] = int(a["s_s"])
                    est[k, i] = (float(a["north"]), float(a["east"]), float(a["down"]))
    return {"t": stamps * 1e-3, "ms": stamps, "pos": pos, "psi": psi, "s_s": s_s, "est": est,
            "agents": agents}


def write_csvs(run: Path, data: dict) -> None:
    t, pos, psi, est = data["t"], data["pos"], data["psi"], data["est"]
    n = pos.shape[1]
    with open(run / "truth.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "sysid", "north", "east", "down", "psi"])
        for k in range(t.size):
            for i in range(n):
                w.writerow([f"{t[k]:.3f}", i + 1, *(f"{x:.4f}" for x in pos[k, i]), f"{psi[k, i]:.7f}"])
    fields = None
    with open(run / "estimates.csv", "w", newline="") as f:
        w = csv.writer(f)
        for i, rows in enumerate(data["agents"]):
            for ms in sorted(rows):
                r = rows[ms]
                if fields is None:
                    fields = list(r.keys())
                    w.writerow(["sysid", *fields])
                w.writerow([i + 1, *(r[c] for c in fields)])


def metrics(scn, data: dict) -> tuple[dict, object]:
    """tools.sim.metrics.summarize of the flight (one run), and its MetricParams."""
    from agent.safe.reconfig import places_in_force
    from agent.reference import reference_trajectory
    from tools.sim.metrics import MetricParams, change_times, formation_error, pair_distances, summarize

    t, pos = data["t"], data["pos"]
    n = pos.shape[1]
    grid = t if t.size and t[0] == 0.0 else np.concatenate([[0.0], t])
    ref = reference_trajectory(scn, grid)
    sl = slice(grid.size - t.size, None)
    if scn.n_agents != n:
        raise ValueError(f"scenario has {scn.n_agents} places for {n} vehicles")
    f = places_in_force(scn, t, ref.psi[sl])
    x_bar = ref.pos[sl][:, None, :2] + f
    e = formation_error(x_bar, pos)
    d = pair_distances(pos)
    fm, m = scn.formation, scn.metrics
    params = MetricParams(r_d=fm.r_d, r_p=fm.r_p, r_s=fm.r_s, sse_window=m.sse_window,
                          settle_band=m.settle_band)
    dt = float(np.median(np.diff(t))) if t.size > 1 else scn.guidance_dt
    summ = summarize(t, e[None], d[None], data["s_s"][None], dt, scn.guidance_dt, params,
                     changes=change_times(scn))
    data["e"], data["d"], data["x_bar"], data["ref_pos"], data["ref_psi"] = e, d, x_bar, ref.pos[sl], ref.psi[sl]
    data["params"] = params
    return summ, params


def figures(run: Path, scn, data: dict, method: str) -> list[str]:
    """The simulator's figures (tools/sim/figures.py) of the SITL flight (``data`` after
    :func:`metrics`): the flight is handed over as a one-run, SimResult-shaped record sampled at
    the guidance period (every attribute the figures read: tests/test_fleet_launch.py)."""
    from types import SimpleNamespace

    from tools.sim import figures as figs
    from tools.sim.metrics import pairs

    n = data["pos"].shape[1]
    params = data["params"]
    res = SimpleNamespace(
        scenario=scn, method=method, t=data["t"], e=data["e"][None], d=data["d"][None],
        gt=data["t"], rt=data["t"], s_s=data["s_s"][None], rec={"pos": data["pos"][None]},
        ref_pos=data["ref_pos"], ref_psi=data["ref_psi"], x_bar=data["x_bar"], n_agents=n,
        pairs=pairs(n), metric_params=lambda: params)
    return [str(p) for p in figs.write_figures(res, run / "figures")]
