"""Anchors for the safe guidance's speed: the barrier filter against RVO2's ORCA, the JSBSim plant
against bare JSBSim, measured in one run (docs/safety.md "Speed", docs/airframes.md).

    OMP_NUM_THREADS=1 python3 bench/bench_anchors.py            # tables on stdout
    OMP_NUM_THREADS=1 python3 bench/bench_anchors.py --json     # one JSON object

Optional bench dependencies, not CI: ``pip install pyrvo`` (RVO2 2-D, C++ ``do_step``) and
``pip install jsbsim`` (``pip install -e '.[bench]'``); a missing one leaves its figures
``null`` with the reason in ``notes``.

- **filter / rvo2**, per control step of the whole fleet, every agent considering every other:
  ``N10_random``, ``N50_random`` (a random non-colliding layout, neighbours at least two safety
  distances apart, random headings at 42 m/s; the same layout for both, RVO2's radius half our
  ``d_safe`` so that its collision distance is our safety distance) and ``N10_circle``,
  ``N50_circle`` (N agents on a circle, neighbours two safety distances apart, all flying at
  the antipode). Ours: :func:`agent.safe.barrier.filter_row` for every agent against its N - 1
  peers (fresh exact reports, all at one altitude), upstream command "fly on, hold altitude".
  RVO2: ``do_step`` (kd-tree, neighbour search, ORCA's linear programs, position update) from
  the same state each time.
  Microseconds, the mean over ``--steps`` steps, the minimum of ``--repeat`` repeats.
- **filter_worst**: one agent (north at 42 m/s) against P peers on a 25 m ring, each closing on
  it at 42 m/s relative to it (every constraint binds: ``binding`` counts them; the QP is then
  infeasible and the least-violation fallback runs), per agent step, P = 9 and 49; and the QP
  alone on the same rows by :func:`agent.safe.qp2.solve` and by the test oracle
  :func:`agent.safe.qp2.solve_enumerate` (same process; the oracle's exact fallback
  enumerates O(P^4) points, so that ratio overstates the gain over an O(P^3) enumeration).
- **jsbsim**: 3 aircraft (c172p) at 0.01 s for ``--seconds`` simulated seconds: bare JSBSim
  (``run`` of each FDM, controls held) against our plant (autopilot, ``run``, state read-back,
  geodetic conversion), the same trimmed aircraft, advanced in alternating chunks (both see the
  same load); seconds, the minimum of ``--repeat`` (at most 3).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from agent.guidance import GuidanceConfig  # noqa: E402
from agent.jit import njit  # noqa: E402
from agent.records import INPUT, PAIR, PEER, empty  # noqa: E402
from agent.safe.barrier import filter_row  # noqa: E402
from agent.safe.qp2 import solve, solve_enumerate  # noqa: E402
from agent.scenario import load_scenario  # noqa: E402

# The bench's own kernels are compiled per run (cache=False): numba's disk cache keys a function by
# its module, and this file runs both as a script and loaded by path from tests.

V = 42.0
G = 9.80665


def layout(kind: str, n: int, dsafe: float, seed: int = 0):
    """``(pos (n, 2), vel (n, 2))`` of the module docstring's layouts."""
    if kind == "circle":
        r = n * 2.0 * dsafe / (2.0 * math.pi)                   # neighbours 2 D apart on the arc
        ang = 2.0 * math.pi * np.arange(n) / n
        pos = r * np.column_stack([np.cos(ang), np.sin(ang)])
        return pos, -V * np.column_stack([np.cos(ang), np.sin(ang)])
    rng = np.random.default_rng(seed)
    side = 2.0 * dsafe * math.sqrt(n) * 1.8
    pos = []
    while len(pos) < n:
        p = rng.uniform(0.0, side, 2)
        if all(math.hypot(*(p - q)) >= 2.0 * dsafe for q in pos):
            pos.append(p)
    psi = rng.uniform(-math.pi, math.pi, n)
    return np.array(pos), V * np.column_stack([np.cos(psi), np.sin(psi)])


def fleet_rows(pos, vel):
    """INPUT (n,) and PEER (n, n - 1) rows: agent i, and every other agent as its peer."""
    n = pos.shape[0]
    inp, peers, pairs = empty(INPUT, n), empty(PEER, (n, n - 1)), empty(PAIR, (n, n - 1))
    inp["pos"][:, 0:2], inp["pos"][:, 2] = pos, -100.0
    inp["vel"][:, 0:2] = vel
    inp["psi"] = np.arctan2(vel[:, 1], vel[:, 0])
    for i in range(n):
        others = [j for j in range(n) if j != i]
        peers["pos"][i, :, 0:2], peers["pos"][i, :, 2] = pos[others], -100.0
        peers["vel"][i, :, 0:2] = vel[others]
    peers["valid"] = True
    return inp, peers, pairs


@njit(cache=False)
def _fleet_steps(cfg, inp, peers, pairs, steps):
    """``steps`` fleet steps of the filter: every agent's filter_row, command "fly on, hold altitude"."""
    c = cfg[0]
    acc, nbind = 0.0, 0
    for _ in range(steps):
        nbind = 0
        for i in range(inp.shape[0]):
            sp = math.hypot(inp[i].vel[0], inp[i].vel[1])
            v, w, alt, binding, _, _, _ = filter_row(c, inp[i], peers[i], pairs[i], sp, 0.0, -inp[i].pos[2],
                                                     0.0, 0.0, i)
            acc += v + w + alt
            nbind += binding
    return acc, nbind


def time_filter(cfg, inp, peers, pairs, steps: int, repeat: int):
    """(us per fleet step, agents whose filter bound)."""
    _fleet_steps(cfg.record, inp, peers, pairs, 1)
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        _, nbind = _fleet_steps(cfg.record, inp, peers, pairs, steps)
        best = min(best, (time.perf_counter() - t0) / steps)
    return best * 1e6, int(nbind)


def time_rvo2(pos, vel, dsafe: float, dt: float, steps: int, repeat: int) -> float:
    """us per ``do_step`` of pyrvo's RVOSimulator, every agent a neighbour of every other."""
    import pyrvo

    n = pos.shape[0]
    sim = pyrvo.RVOSimulator(dt, 1e6, n, 2.0, 2.0, dsafe / 2.0, 60.0)
    for i in range(n):
        sim.add_agent((float(pos[i, 0]), float(pos[i, 1])))
    P = [(float(x), float(y)) for x, y in pos]
    W = [(float(x), float(y)) for x, y in vel]

    def reset():
        for i in range(n):
            sim.set_agent_position(i, P[i])
            sim.set_agent_velocity(i, W[i])
            sim.set_agent_pref_velocity(i, W[i])

    reset()
    sim.do_step()
    best = math.inf
    for _ in range(repeat):
        tot = 0.0
        for _ in range(steps):
            reset()
            t0 = time.perf_counter()
            sim.do_step()
            tot += time.perf_counter() - t0
        best = min(best, tot / steps)
    return best * 1e6


@njit(cache=False)
def _agent_steps(cfg, inp, peers, pairs, calls):
    c = cfg[0]
    acc = 0.0
    for _ in range(calls):
        v, w, alt, _, _, _, _ = filter_row(c, inp[0], peers[0], pairs[0], V, 0.0, -inp[0].pos[2], 0.0, 0.0, 0)
        acc += v + w + alt
    return acc


@njit(cache=False)
def _qp_calls(fn, u0x, u0y, lo0, lo1, hi0, hi1, ax, ay, b, calls):
    acc = 0.0
    ok = True
    for _ in range(calls):
        x, y, ok = fn(u0x, u0y, lo0, lo1, hi0, hi1, ax, ay, b, ax.shape[0])
        acc += x + y
    return acc, ok


def filter_worst(cfg, peers_n: int, calls: int, repeat: int) -> dict:
    """One agent against ``peers_n`` peers closing on it from every side (module docstring)."""
    inp, peers, pairs = empty(INPUT, 1), empty(PEER, (1, peers_n)), empty(PAIR, (1, peers_n))
    inp["pos"][0], inp["vel"][0], inp["psi"][0] = (0.0, 0.0, -100.0), (V, 0.0, 0.0), 0.0
    ang = np.linspace(0, 2 * np.pi, peers_n, endpoint=False)
    peers["pos"][0] = np.column_stack([25.0 * np.cos(ang), 25.0 * np.sin(ang), np.full(peers_n, -100.0)])
    peers["vel"][0] = np.column_stack([V - V * np.cos(ang), -V * np.sin(ang), np.zeros(peers_n)])
    peers["valid"] = True                              # each closes on me at V relative to me
    _agent_steps(cfg.record, inp, peers, pairs, 10)
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        _agent_steps(cfg.record, inp, peers, pairs, calls)
        best = min(best, (time.perf_counter() - t0) / calls)
    binding = int(pairs["blocked"][0].sum())
    r = cfg.record[0]                                  # the filter's QP (agent/safe/barrier.py filter_row)
    a_lat = min(G * math.tan(r["bank_max"]), V * r["omega_max"])
    lo_t, hi_t = max(-r["a_dec"], (r["v_min"] - V) / r["tau_v"]), min(r["a_acc"], (r["v_max"] - V) / r["tau_v"])
    args = (min(max(0.0, lo_t), hi_t), 0.0, lo_t, -a_lat, hi_t, a_lat,
            *(np.ascontiguousarray(pairs[k][0]) for k in ("ct", "cn", "b")))
    qp = {}
    for name, fn in (("seidel", solve), ("enumerate", solve_enumerate)):
        _qp_calls(fn, *args, 10)
        q = math.inf
        n_calls = calls if name == "seidel" else max(calls // 20, 10)
        for _ in range(repeat):
            t0 = time.perf_counter()
            _, ok = _qp_calls(fn, *args, n_calls)
            q = min(q, (time.perf_counter() - t0) / n_calls)
        qp[name] = (q * 1e6, bool(ok))
    return {"peers": peers_n, "binding": binding, "agent_step_us": round(best * 1e6, 3),
            "qp_us": round(qp["seidel"][0], 3), "qp_enumerate_us": round(qp["enumerate"][0], 3),
            "qp_ratio": round(qp["enumerate"][0] / qp["seidel"][0], 1), "qp_feasible": qp["seidel"][1]}


def jsbsim_anchor(seconds: float, repeat: int, dt: float = 0.01, chunk: int = 500) -> dict:
    """Bare JSBSim against our plant, 3 trimmed c172p, ``seconds`` at ``dt`` (module docstring).
    The two flights advance in alternating chunks of ``chunk`` steps, so that both see the same
    load on a shared machine; each total is the sum over its chunks, the minimum of ``repeat``."""
    from simplant.airframes import make_airframe

    pos = np.array([[0.0, 0.0, -100.0], [30.0, 20.0, -110.0], [-20.0, 40.0, -90.0]])
    psi, v = np.array([0.0, 1.0, -2.0]), np.full(3, 42.0)
    U = np.array([[45.0, 0.05, 105.0], [40.0, -0.1, 100.0], [42.0, 0.0, 95.0]])
    steps = int(round(seconds / dt))
    bare, ours = math.inf, math.inf
    for _ in range(repeat):
        ref = make_airframe({"model": "jsbsim"})
        ref.init_state(pos, psi, v)
        fdms = ref._fdms
        for f in fdms:
            f.set_dt(dt)
        af = make_airframe({"model": "jsbsim"})
        X = af.init_state(pos, psi, v)
        tb = to = 0.0
        for k0 in range(0, steps, chunk):
            k1 = min(k0 + chunk, steps)
            t0 = time.perf_counter()
            for _ in range(k0, k1):
                for f in fdms:
                    f.run()
            t1 = time.perf_counter()
            for _ in range(k0, k1):
                X = af.step(X, U, dt)
            t2 = time.perf_counter()
            tb, to = tb + t1 - t0, to + t2 - t1
        bare, ours = min(bare, tb), min(ours, to)
    return {"bare_s": round(bare, 4), "ours_s": round(ours, 4), "ratio": round(ours / bare, 2),
            "aircraft": 3, "model": "c172p", "dt": dt, "seconds": seconds}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--steps", type=int, default=200, help="fleet steps per repeat (filter, rvo2)")
    p.add_argument("--calls", type=int, default=100000, help="calls per repeat (filter_worst)")
    p.add_argument("--seconds", type=float, default=300.0, help="simulated seconds (jsbsim)")
    p.add_argument("--only", choices=("fleet", "worst", "jsbsim"), help="one part only")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    for name in ("repeat", "steps", "calls"):
        if getattr(a, name) < 1:
            p.error(f"--{name} must be >= 1 (got {getattr(a, name)})")
    if not a.seconds > 0:
        p.error(f"--seconds must be > 0 (got {a.seconds})")
    cfg = GuidanceConfig.from_scenario(load_scenario("paper-collision"))
    dsafe = float(cfg.record[0]["d_safe"])
    res: dict = {"filter": {}, "rvo2": {}, "jsbsim": {}, "filter_binding_agents": {}, "notes": {}}
    try:
        import pyrvo  # noqa: F401
    except ImportError as e:
        res["notes"]["rvo2"] = f"not measured: {e} (pip install pyrvo)"
    for n in (10, 50) if a.only in (None, "fleet") else ():
        for kind in ("random", "circle"):
            key = f"N{n}_{kind}"
            pos, vel = layout(kind, n, dsafe)
            us, nbind = time_filter(cfg, *fleet_rows(pos, vel), a.steps, a.repeat)
            res["filter"][key] = round(us, 2)
            res["filter_binding_agents"][key] = nbind
            res["rvo2"][key] = None if "rvo2" in res["notes"] else \
                round(time_rvo2(pos, vel, dsafe, 0.02, a.steps, a.repeat), 2)
    res["filter_worst"] = [filter_worst(cfg, k, a.calls, a.repeat) for k in (9, 49)] \
        if a.only in (None, "worst") else []
    try:
        if a.only in (None, "jsbsim"):
            res["jsbsim"] = jsbsim_anchor(a.seconds, max(1, min(a.repeat, 3)))
    except ImportError as e:
        res["jsbsim"] = {"bare_s": None, "ours_s": None}
        res["notes"]["jsbsim"] = f"not measured: {e} (pip install jsbsim)"
    res["loadavg"] = open("/proc/loadavg").read().split()[:3] if os.path.exists("/proc/loadavg") else None
    if a.json:
        print(json.dumps(res))
        return 0
    print(f"load average {' '.join(res['loadavg'] or [])}")
    if res["filter"]:
        print(f"per fleet step, every agent considering every other (us, min of {a.repeat})")
        print(f"  {'case':12s} {'filter':>10s} {'rvo2':>10s} {'filter/rvo2':>12s}  binding agents")
    for key, us in res["filter"].items():
        r = res["rvo2"].get(key)
        ratio = f"{us / r:12.2f}" if r else f"{'-':>12s}"
        print(f"  {key:12s} {us:10.2f} {r if r else '-':>10} {ratio}  {res['filter_binding_agents'][key]}")
    for note in res["notes"].values():
        print("  " + note)
    for w in res["filter_worst"]:
        print(f"worst case, {w['peers']} peers ({w['binding']} binding): {w['agent_step_us']:.2f} us per agent "
              f"step; QP alone {w['qp_us']:.2f} us (enumeration {w['qp_enumerate_us']:.2f} us, "
              f"{w['qp_ratio']}x; feasible {w['qp_feasible']})")
    j = res["jsbsim"]
    if j and j["bare_s"] is not None:
        print(f"jsbsim, {j['aircraft']} x {j['model']}, {j['seconds']:.0f} s at {j['dt']} s: bare {j['bare_s']:.3f} s, "
              f"ours {j['ours_s']:.3f} s ({j['ratio']}x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
