"""SITL speed figures: world + N uav-agent processes over loopback (not run by CI).

    python bench/bench_sitl.py [--json] [--max-n 20] [--rt-duration 10] [--lockstep-duration 20]
        [--parts rt3,lockstep,rtn] [--methods safe,hybrid] [--ns 3,5,...] [--keep-going] [--tree DIR] [--busy K] [--rounds R]

1. real time, N = 3: CPU used by the world and by each agent (% of one core, /proc utime+stime
   over a window after start-up);
2. the largest N that holds real time (method pid: only N = 3 has a shipped policy; the per-step
   work differs little): N is held when the world kept its clock (sim time / wall >= 0.97 over
   the window, few overruns) and every agent answered >= 97 % of the guidance periods;
3. lockstep speed-up, N = 3 (simulated / wall time of the world's run);
4. latency from GLOBAL_POSITION_INT received to setpoint sent, p50 / p99 (agents' own
   measurement, real time N = 3 and lockstep N = 3): over every step, and "steady" over the
   steps from STEADY_T s of simulated time on (the agents' CSV logs), which leaves out the
   start-up transient (first fixes, processes still loading on the shared cores).

``--busy K`` (issue #14, speed under load): each part is measured twice in the same session,
as the machine is and with K busy-loop processes (``while True: pass``, nice 0; default one per
CPU) running beside the fleet, and the figures of both are printed with their ratio;
``--rounds R`` repeats that R times, interleaved. ``--parts`` runs only some of them (rt3 = 1 and 4, lockstep = 3, rtn = 2); ``--keep-going``
tries every N of ``--ns`` instead of stopping at the first that does not hold. ``--tree DIR``
runs the world and agents of another checkout (a ``git worktree`` of an older commit, for
before / after figures in one session): the children start in DIR with PYTHONPATH=DIR, which
the bench checks. When the world reports ``datagrams_sent`` the figures include the
datagrams it sent per guidance period.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tools.launch import procs  # noqa: E402

TICK = os.sysconf("SC_CLK_TCK")
STEADY_T = 2.0   # s of simulated time: the steady-state latency figures start here


def steady_latency(tmp: Path, n: int) -> dict:
    """p50 / p99 (us) of the agents' logged latencies from STEADY_T on (median p50, worst p99)."""
    import csv
    p50, p99 = [], []
    for i in range(n):
        try:
            with open(tmp / "agents" / f"agent{i + 1}.csv", newline="") as f:
                lat = [float(r["latency_us"]) for r in csv.DictReader(f) if float(r["t"]) >= STEADY_T]
        except (OSError, KeyError, ValueError):
            continue
        if lat:
            p50.append(float(np.percentile(lat, 50)))
            p99.append(float(np.percentile(lat, 99)))
    return {"latency_us_p50_steady": float(np.median(p50)) if p50 else None,
            "latency_us_p99_steady": max(p99) if p99 else None}


def cpu_seconds(pid: int) -> float:
    try:
        f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(f[11]) + int(f[12])) / TICK
    except (OSError, IndexError):
        return float("nan")


def fleet(tmp: Path, n: int, lockstep: bool, duration: float, method: str | None, scenario: str):
    ports = procs.pick_ports(n, defaults=False)
    agents = []
    extra = ["--method", method] if method else []
    for i in range(n):
        agents.append(procs.Child(f"agent{i + 1}", procs.python_module(
            "agent.cli", "--connect", f"udpin:127.0.0.1:{ports['vehicles'][i]}", "--sysid", str(i + 1),
            "--scenario", scenario, "--peer-radio", f"127.0.0.1:{ports['radio']}", "--log",
            str(tmp / "agents"), "--no-tlog", "--silence-timeout", "3", "--quiet", *extra,
            *(["--lockstep"] if lockstep else [])), tmp))
    for c in agents:
        if not procs.wait_for_text(c, "up:", 180):
            procs.stop_all(agents)
            raise RuntimeError(f"{c.name} did not start: {c.last_line()}")
    wargv = ["--n", str(n), "--scenario", scenario, "--base-port", str(ports["base"]),
             "--radio-port", str(ports["radio"]), "--duration", str(duration), "--json"]
    wargv += ["--lockstep"] if lockstep else []
    world = procs.Child("world", procs.python_module("simplant.world_cli", *wargv), tmp)
    return world, agents


def finish(tmp: Path, world, agents, timeout: float) -> dict:
    try:
        world.p.wait(timeout=timeout)
    except Exception:  # noqa: BLE001
        pass
    procs.stop_all([world, *agents], grace=5)
    try:
        ws = json.loads((tmp / "world.out").read_text().strip().splitlines()[-1])
    except (OSError, ValueError, IndexError):
        ws = {}
    infos = []
    for i in range(len(agents)):
        try:
            infos.append(json.loads((tmp / "agents" / f"agent{i + 1}.json").read_text()))
        except (OSError, ValueError):
            infos.append({})
    return {"world": ws, "agents": infos}


def datagrams_per_period(ws: dict):
    d, periods = ws.get("datagrams_sent"), ws.get("periods") or round(ws.get("sim_time", 0) / 0.02)
    return {k: v / periods for k, v in d.items()} if d and periods else None


def use_tree(tree: str) -> dict:
    """Make children import the world and agents from ``tree`` (cwd and PYTHONPATH)."""
    tree = str(Path(tree).resolve())
    os.chdir(tree)
    os.environ["PYTHONPATH"] = tree + (os.pathsep + os.environ["PYTHONPATH"] if os.environ.get("PYTHONPATH") else "")
    got = subprocess.run([sys.executable, "-c", "import simplant.world, agent.process as a; "
                          "print(simplant.world.__file__); print(a.__file__)"],
                         capture_output=True, text=True, check=True).stdout.split()
    if not all(f.startswith(tree + os.sep) for f in got):
        raise SystemExit(f"--tree {tree}: children would import {got}")
    rev = subprocess.run(["git", "-C", tree, "rev-parse", "--short", "HEAD"], capture_output=True,
                         text=True).stdout.strip()
    return {"tree": tree, "rev": rev or None}


def realtime(n: int, duration: float, method: str | None, scenario: str, window=(2.0, None)) -> dict:
    with tempfile.TemporaryDirectory(prefix=f"bench_sitl_rt{n}_") as d:
        tmp = Path(d)
        world, agents = fleet(tmp, n, False, duration, method, scenario)
        t_start = time.monotonic()
        w0, w1 = window[0], window[1] if window[1] is not None else duration - 1.0
        time.sleep(w0)
        c0 = {c.name: cpu_seconds(c.pid) for c in [world, *agents]}
        t0 = time.monotonic()
        time.sleep(max(0.5, w1 - w0))
        c1 = {c.name: cpu_seconds(c.pid) for c in [world, *agents]}
        t1 = time.monotonic()
        r = finish(tmp, world, agents, timeout=duration * 3 + 30)
        wall = t1 - t0
        cpu = {k: 100.0 * (c1[k] - c0[k]) / wall for k in c0}
        ws = r["world"]
        periods = ws.get("periods") or int(round(ws.get("sim_time", 0) / 0.02))
        sp = [v.get("setpoints", 0) for v in ws.get("vehicles", [])]
        expect = ws.get("sim_time", 0) / 0.02
        lat50 = [a.get("latency_us_p50") for a in r["agents"] if a.get("latency_us_p50") is not None]
        lat99 = [a.get("latency_us_p99") for a in r["agents"] if a.get("latency_us_p99") is not None]
        return {"n": n, "sim_time": ws.get("sim_time"), "world_wall": ws.get("wall_time"),
                "overruns": ws.get("overruns"), "steps": ws.get("steps"), "periods": periods,
                "answered_min": (min(sp) / expect) if sp and expect else 0.0,
                "failsafe_events": sum(v.get("failsafe_events", 0) for v in ws.get("vehicles", [])),
                "cpu_world_pct": cpu["world"],
                "cpu_agents_pct": [cpu[f"agent{i + 1}"] for i in range(n)],
                "cpu_total_pct": sum(cpu.values()),
                "latency_us_p50": float(np.median(lat50)) if lat50 else None,
                "latency_us_p99": float(max(lat99)) if lat99 else None,
                **steady_latency(tmp, n),
                "datagrams_per_period": datagrams_per_period(ws),
                "elapsed": time.monotonic() - t_start}


def holds_real_time(r: dict) -> bool:
    ok_clock = r["sim_time"] and r["world_wall"] and r["sim_time"] / r["world_wall"] >= 0.97
    return bool(ok_clock and r["answered_min"] >= 0.97 and r["failsafe_events"] == 0)


def lockstep(n: int, duration: float, scenario: str, method: str | None = None) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench_sitl_ls_") as d:
        tmp = Path(d)
        world, agents = fleet(tmp, n, True, duration, method, scenario)
        r = finish(tmp, world, agents, timeout=duration * 20 + 60)
        ws = r["world"]
        lat50 = [a.get("latency_us_p50") for a in r["agents"] if a.get("latency_us_p50") is not None]
        lat99 = [a.get("latency_us_p99") for a in r["agents"] if a.get("latency_us_p99") is not None]
        return {"n": n, "sim_time": ws.get("sim_time"), "wall_time": ws.get("wall_time"),
                "speedup": ws["sim_time"] / ws["wall_time"] if ws.get("wall_time") else None,
                "periods_per_s": ws["periods"] / ws["wall_time"] if ws.get("wall_time") else None,
                "latency_us_p50": float(np.median(lat50)) if lat50 else None,
                "latency_us_p99": float(max(lat99)) if lat99 else None,
                **steady_latency(tmp, n),
                "datagrams_per_period": datagrams_per_period(ws)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true")
    p.add_argument("--max-n", type=int, default=20)
    p.add_argument("--rt-duration", type=float, default=12.0)
    p.add_argument("--lockstep-duration", type=float, default=20.0)
    p.add_argument("--ns", default="3,5,8,10,12,15,20", help="N tried for the real-time limit")
    p.add_argument("--parts", default="rt3,lockstep,rtn",
                   help="comma list of rt3 (real time N = 3, CPU and latency), lockstep (N = 3 speed-up), "
                        "rtn (largest N holding real time)")
    p.add_argument("--methods", default="safe,hybrid",
                   help="rt3 / lockstep: the methods flown, in this order (the first is the headline; "
                        "default: ours, then the paper's, in the same session)")
    p.add_argument("--keep-going", action="store_true", help="rtn: try every N of --ns")
    p.add_argument("--tree", help="run the world and agents of this checkout (e.g. a git worktree)")
    p.add_argument("--busy", type=int, nargs="?", const=os.cpu_count(), default=0, metavar="K",
                   help="also measure every part with K busy-loop processes beside the fleet (default K: CPUs)")
    p.add_argument("--rounds", type=int, default=1, help="--busy: repeat idle / busy this many times")
    a = p.parse_args(argv)
    parts = set(a.parts.split(","))
    if parts - {"rt3", "lockstep", "rtn"}:
        p.error(f"--parts: unknown {sorted(parts - {'rt3', 'lockstep', 'rtn'})}")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    out = {"cpus": os.cpu_count(), "loadavg_start": os.getloadavg()}
    if a.tree:
        out.update(use_tree(a.tree))
    say = (lambda *x: None) if a.json else (lambda *x: print(*x, flush=True))
    if a.busy:
        if "rtn" in parts:
            say("--busy measures rt3 and lockstep; rtn is not run under load")
        under_load(a, parts, out, say)
    else:
        if "rt3" in parts:
            rt3_part(a, out, say)
        if "lockstep" in parts:
            lockstep_part(a, out, say)
        if "rtn" in parts:
            rtn_part(a, out, say)
    out["loadavg_end"] = os.getloadavg()
    if a.json:
        print(json.dumps(out))
    return 0


def busy_loops(k: int) -> list:
    """``k`` processes spinning a core each (the "busy neighbour"); stop with stop_busy."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(k)]


def stop_busy(ps) -> None:
    for p in ps:
        p.kill()
        p.wait()


def under_load(a, parts, out, say) -> None:
    """Each part (rt3, lockstep; with the first of ``--methods``) as the machine is and with
    ``a.busy`` busy loops beside it, interleaved."""
    rounds = []
    for r in range(a.rounds):
        row = {}
        for label, k in (("as_is", 0), ("busy", a.busy)):
            ps = busy_loops(k)
            try:
                time.sleep(0.5 if k else 0.0)
                res = {"loadavg": os.getloadavg()}
                if "rt3" in parts:
                    res["realtime_n3"] = realtime(3, a.rt_duration, _methods(a)[0], "paper-collision")
                if "lockstep" in parts:
                    res["lockstep_n3"] = lockstep(3, a.lockstep_duration, "paper-collision", _methods(a)[0])
            finally:
                stop_busy(ps)
            row[label] = res
            rt, ls = res.get("realtime_n3"), res.get("lockstep_n3")
            say(f"round {r} {label} ({k} busy loops, load {res['loadavg'][0]:.1f}): "
                + (f"real time p50 {rt['latency_us_p50_steady'] or 0:.0f} us, p99 {rt['latency_us_p99_steady'] or 0:.0f} us "
                   f"(all steps: p99 {rt['latency_us_p99'] or 0:.0f} us), answered {100 * rt['answered_min']:.1f} %; "
                   if rt else "")
                + (f"lockstep {ls['speedup']:.2f}x, p99 {ls['latency_us_p99_steady'] or 0:.0f} us" if ls else ""))
        rounds.append(row)
        if "lockstep" in parts:
            ratio = row["as_is"]["lockstep_n3"]["speedup"] / row["busy"]["lockstep_n3"]["speedup"]
            say(f"round {r}: lockstep speed-up as is / busy = {ratio:.2f}")
    out["under_load"] = {"busy": a.busy, "rounds": rounds}


def _methods(a) -> list[str]:
    return [m for m in a.methods.split(",") if m]


def rt3_part(a, out, say) -> None:
    by = {}
    for m in _methods(a):
        rt3 = by[m] = realtime(3, a.rt_duration, m, "paper-collision")
        say(f"real time N=3 ({m}): world {rt3['cpu_world_pct']:.1f} % CPU, agents "
            f"{', '.join(f'{x:.1f}' for x in rt3['cpu_agents_pct'])} %, total {rt3['cpu_total_pct']:.1f} % "
            f"of one core; answered {100 * rt3['answered_min']:.1f} %; latency p50 "
            f"{rt3['latency_us_p50']:.0f} us, p99 {rt3['latency_us_p99']:.0f} us (steady from {STEADY_T:g} s: p50 "
            f"{rt3['latency_us_p50_steady'] or 0:.0f} us, p99 {rt3['latency_us_p99_steady'] or 0:.0f} us)")
    out["realtime_n3"] = by[_methods(a)[0]]
    out["realtime_n3_by_method"] = by
    if len(by) > 1:
        m0, m1 = list(by)[:2]
        say(f"real time N=3 steady p99 {m0} / {m1} = "
            f"{(by[m0]['latency_us_p99_steady'] or 0) / max(by[m1]['latency_us_p99_steady'] or 1, 1):.2f}")


def lockstep_part(a, out, say) -> None:
    by = {}
    for m in _methods(a):
        ls = by[m] = lockstep(3, a.lockstep_duration, "paper-collision", m)
        say(f"lockstep N=3 ({m}): {ls['sim_time']:.1f} s simulated in {ls['wall_time']:.2f} s = "
            f"{ls['speedup']:.2f}x real time ({ls['periods_per_s']:.0f} guidance periods/s); latency "
            f"p50 {ls['latency_us_p50']:.0f} us, p99 {ls['latency_us_p99']:.0f} us (steady: p50 "
            f"{ls['latency_us_p50_steady'] or 0:.0f} us, p99 {ls['latency_us_p99_steady'] or 0:.0f} us)"
            + (f"; {sum(ls['datagrams_per_period'].values()):.1f} datagrams/period"
               if ls["datagrams_per_period"] else ""))
    out["lockstep_n3"] = by[_methods(a)[0]]
    out["lockstep_n3_by_method"] = by


def rtn_part(a, out, say) -> None:
    from agent.scenario import load_scenario
    from tools.launch.scaled import scaled_scenario
    trials, best = [], None
    with tempfile.TemporaryDirectory(prefix="bench_sitl_scn_") as d:
        for n in [int(x) for x in a.ns.split(",") if int(x) <= a.max_n]:
            scn = "paper-collision" if n == 3 else str(
                scaled_scenario(load_scenario("paper-collision"), n, Path(d) / f"n{n}.toml"))
            r = realtime(n, a.rt_duration, "pid", scn)
            r["holds"] = holds_real_time(r)
            trials.append(r)
            say(f"real time N={n:2d} (pid): sim/wall {r['sim_time'] / r['world_wall']:.3f}, "
                f"answered {100 * r['answered_min']:5.1f} %, overruns {r['overruns']}, CPU total "
                f"{r['cpu_total_pct']:.0f} %, p99 {r['latency_us_p99'] or 0:.0f} us -> "
                f"{'holds' if r['holds'] else 'does NOT hold'}")
            if r["holds"]:
                best = n if best is None else max(best, n)
            elif not a.keep_going:
                break
    out["realtime_trials"] = trials
    out["largest_n_real_time"] = best
    say(f"largest N holding real time: {best} (target 20); load average {out['loadavg_start'][0]:.1f} -> "
        f"{os.getloadavg()[0]:.1f} on {out['cpus']} CPUs")


if __name__ == "__main__":
    raise SystemExit(main())
