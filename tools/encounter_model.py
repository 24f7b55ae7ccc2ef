"""Build the encounter Dec-POMDP by Monte Carlo in the compiled simulator, solve it, write the
policy file the safe guidance flies with ``safety.sense = "decpomdp"`` (docs/safety.md).

    python3 -m tools.encounter_model --out policy_solver/data/encounter.json     # the shipped file
    python3 -m tools.encounter_model --samples 500 --json                        # a smaller check
    python3 -m tools.encounter_model --wind 10@90 --turbulence moderate          # in wind, against the same starts in calm air

Two pools of two-agent encounters (the pair about to exchange two places 12 m either side of
the leader's track, or ahead and behind it in trail, at 36-50 m/s, headings within 30 deg of the track, along-track offsets up to
12 m, one in twenty layered 8 m apart, every one at least D_s apart and resolvable by the
barrier: h >= 0) is drawn once; every one of the 25 joint advisories is flown
for one decision period (agent/safe/encounter.py ``PERIOD``) from every start, barrier filter on,
exact sensing; the classes at the start and at the end (``nmac`` if the pair came below r_p
in between) give the transition counts of policy_solver/encounter.py. The model is solved with
JESP (20 restarts) at horizon 3 and the policy written with the counts, so the agent rebuilds and
checks the same model when it loads it.
"""
from __future__ import annotations

import json
import sys
import time

import numpy as np

from agent.safe import encounter as E
from agent.guidance import GuidanceConfig
from agent.records import Policy
from agent.scenario import load_scenario
from agent.safe.sense import alerting
from policy_solver.encounter import ACTIONS, STATES

PLACE = 12.0     # m: the two places either side of the track


LAYOUTS = {"abeam": [float(np.pi), 0.0], "trail": [float(np.pi / 2), float(-np.pi / 2)]}


def base_scenario(layout: str = "abeam"):
    """Two agents on places either side of the leader (abeam: left and right of the track;
    trail: ahead and behind), exchanged at t = 0, the safe method with the encounter policy, no
    layers (the pool carries its own vertical offsets)."""
    return load_scenario("paper-collision").override({
        "formation.thetas": LAYOUTS[layout], "formation.r_r": PLACE, "formation.swaps": [],
        "formation.changes": [{"t": 0.0, "places": [2, 1]}], "duration": E.PERIOD,
        "guidance.method": "safe", "safety.sense": "decpomdp", "safety.layers": False,
        "fleet.positions": [[0.0, -PLACE, -100.0], [0.0, PLACE, -100.0]], "fleet.headings": [0.0, 0.0],
        "fleet.speeds": [42.0, 42.0]})


def draw_pool(scn, n: int, rng, layout: str = "abeam") -> tuple:
    """``n`` starts (FleetStarts arrays) whose pair is in an encounter class (or layered) and
    that the barrier can still resolve (h >= 0 for both: agent/safe/barrier.py), and their classes."""
    from agent.safe.barrier import barrier_values

    cfg = GuidanceConfig.from_scenario(scn)
    c = cfg.record[0]
    pos, hdg, spd, cls = [], [], [], []
    while len(cls) < n:
        a = rng.uniform(-12.0, 12.0, 2)
        lat = np.array([-rng.uniform(3.0, 20.0), rng.uniform(3.0, 20.0)])
        if layout == "trail":                    # role 0 ahead of its place behind role 1 ...
            a, lat = np.array([rng.uniform(3.0, 20.0), -rng.uniform(3.0, 20.0)]), rng.uniform(-6.0, 6.0, 2)
        layered = rng.random() < 0.05
        dz = rng.choice([-8.0, 8.0]) if layered else rng.uniform(-2.0, 2.0)
        h = np.deg2rad(rng.uniform(-30.0, 30.0, 2))
        v = rng.uniform(36.0, 50.0, 2)
        p = np.array([[a[0], lat[0], -100.0], [a[1], lat[1], -100.0 - dz]])
        vel = v[:, None] * np.stack([np.cos(h), np.sin(h)], axis=1)
        dp, dv = p[0, :2] - p[1, :2], vel[0] - vel[1]
        d3 = float(np.linalg.norm(p[0] - p[1]))
        alert = bool(alerting(c, dp[0], dp[1], dv[0], dv[1])) or layout == "trail"
        k = int(E.geometry_class(c, dp[0], dp[1], p[0, 2] - p[1, 2], d3, True, alert, False, 0.0))
        if k in (E.CLEAR_S, E.NMAC) or float(np.linalg.norm(dp)) < cfg.safety.d_safe:
            continue
        v3 = np.column_stack([vel, np.zeros(2)])
        if k != E.VERTICAL and barrier_values(cfg, p, v3, p[::-1], v3[::-1])[:, 3].min() < 0:
            continue
        pos.append(p)
        hdg.append(h)
        spd.append(v)
        cls.append(k)
    return np.array(pos), np.array(hdg), np.array(spd), np.array(cls)


def constant_policy(a0: int, a1: int) -> Policy:
    """Role 0 always advises ``a0``, role 1 ``a1`` (horizon 1: the root, restarted)."""
    return Policy(np.array([[a0], [a1]], np.int64), np.zeros(1, np.int64), E.N_OBS, 1, np.zeros((1, 2)))


def final_classes(scn, res) -> np.ndarray:
    """The class of every run at the end of its decision period (``nmac`` when the pair came
    below r_p in between)."""
    c = GuidanceConfig.from_scenario(scn).record[0]
    pos = res.rec["pos"][:, -1].astype(float)                       # (R, 2, 3)
    alert = (res.safety[:, -1] & 2).astype(bool).any(axis=1)
    blocked = (res.safety[:, -1] & 1).astype(bool).any(axis=1)          # the filter bound: the pair's barrier
    out = np.empty(pos.shape[0], np.int64)
    for r in range(pos.shape[0]):
        dp = pos[r, 0] - pos[r, 1]
        out[r] = E.geometry_class(c, dp[0], dp[1], dp[2], float(np.linalg.norm(dp)), True, bool(alert[r]),
                                  bool(blocked[r]), 0.0)
    out[res.d.min(axis=(1, 2)) < scn.formation.r_p] = E.NMAC
    return out


def estimate_counts(samples: int, seed: int, progress: bool = True, workers: int = 1,
                    air: dict | None = None) -> tuple[np.ndarray, dict]:
    """Monte Carlo transition counts ``(25, 9, 9)`` (module docstring) and a summary; ``air``:
    ``[wind]`` overrides the encounters fly in (default calm)."""
    from tools.sim.engine import FleetStarts, simulate

    rng = np.random.default_rng(seed)
    nA, nS = len(ACTIONS), len(STATES)
    counts = np.zeros((nA * nA, nS, nS), np.int64)
    pools = []
    for layout in LAYOUTS:
        scn = base_scenario(layout).override(air or {})
        pos, hdg, spd, cls = draw_pool(scn, samples // len(LAYOUTS), rng, layout)
        pools.append((scn, FleetStarts(pos, hdg, spd), cls))
    cls_all = np.concatenate([p[2] for p in pools])
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=nA * nA * len(pools), desc="encounter model", unit="joint advisory", file=sys.stderr)
    t0 = time.perf_counter()
    for scn, starts, cls in pools:
        for a0 in range(nA):
            for a1 in range(nA):
                res = simulate(scn, runs=cls.size, starts=starts, record_dt=E.PERIOD,
                               encounter=constant_policy(a0, a1), workers=workers)
                end = final_classes(scn, res)
                np.add.at(counts[a0 * nA + a1], (cls, end), 1)
                if bar is not None:
                    bar.update(1)
    if bar is not None:
        bar.close()
    summary = {"samples": int(cls_all.size), "seed": int(seed), "seconds": round(time.perf_counter() - t0, 2),
               "start_classes": {STATES[k]: int((cls_all == k).sum()) for k in range(nS)},
               "nmac_rate": {f"{ACTIONS[a // nA]}/{ACTIONS[a % nA]}":
                             round(float(counts[a, :, E.NMAC].sum() / cls_all.size), 4) for a in range(nA * nA)}}
    return counts, summary


def build(samples: int, seed: int, horizon: int, restarts: int, progress: bool = True, workers: int = 1,
          air: dict | None = None):
    """``(SolveResult, model, settings)``: counts by Monte Carlo, the model, its JESP solution."""
    from policy_solver.encounter import EncounterParams, encounter_model
    from policy_solver.jesp import solve_jesp

    counts, summary = estimate_counts(samples, seed, progress, workers, air)
    params = EncounterParams()
    model = encounter_model(counts, params)
    result = solve_jesp(model, horizon, restarts=restarts, seed=seed)
    from dataclasses import asdict
    settings = {"encounter": {"counts": counts.tolist(), "params": asdict(params)}, "monte_carlo": summary,
                "restarts": restarts}
    return result, model, settings


def transition_distance(counts: np.ndarray, ref: np.ndarray, min_count: int = 50) -> dict:
    """How far the transitions of ``counts`` are from those of ``ref`` (both ``(25, 9, 9)``):
    the total-variation distance between the two next-class distributions of every (joint
    advisory, start class) row both saw at least ``min_count`` times, its largest and its
    count-weighted mean."""
    tv, w = [], []
    for a in range(counts.shape[0]):
        for k in range(counts.shape[1]):
            n1, n2 = counts[a, k].sum(), ref[a, k].sum()
            if n1 >= min_count and n2 >= min_count:
                tv.append(0.5 * float(np.abs(counts[a, k] / n1 - ref[a, k] / n2).sum()))
                w.append(float(n1))
    if not tv:
        return {"rows": 0, "max_tv": None, "mean_tv": None}
    return {"rows": len(tv), "max_tv": round(max(tv), 4), "mean_tv": round(float(np.average(tv, weights=w)), 4)}


def shipped_counts() -> np.ndarray:
    """The transition counts the shipped policy file was built from (policy_solver/data/encounter.json)."""
    from importlib import resources
    doc = json.loads(resources.files("policy_solver").joinpath("data/encounter.json").read_text())
    return np.asarray(doc["settings"]["encounter"]["counts"], np.int64)


def main(argv=None) -> int:
    from agent.cli_args import OneLineParser

    p = OneLineParser(prog="encounter-model", description=__doc__.splitlines()[0])
    p.add_argument("--samples", type=int, default=2000, help="Monte Carlo starts per joint advisory (default 2000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--horizon", type=int, default=3)
    p.add_argument("--restarts", type=int, default=20)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--out", default=None, help="write the policy file here")
    p.add_argument("--json", action="store_true", help="print one JSON object with the results")
    p.add_argument("--wind", default=None, metavar="SPEED@FROM_DEG", help="fly the encounters in this mean wind "
                   "(m/s, degrees true) and compare their transitions with the same starts' in calm air")
    p.add_argument("--turbulence", default="none", choices=("none", "light", "moderate", "severe"),
                   help="and in this Dryden turbulence (with or without --wind)")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    air = {}
    if a.wind is not None:
        from agent.scenario_specs import parse_wind
        try:
            air.update(parse_wind(a.wind))
        except ValueError as e:
            p.error(str(e))
    if a.turbulence != "none":
        air["wind.turbulence"] = a.turbulence
    for name in ("samples", "horizon", "restarts", "workers"):
        if getattr(a, name) < 1:
            p.error(f"--{name} {getattr(a, name)}: must be >= 1")
    result, model, settings = build(a.samples, a.seed, a.horizon, a.restarts, not a.no_progress, a.workers, air)
    if a.out:
        from policy_solver.policy_file import save_policy
        save_policy(a.out, result, model, settings)
    trees = {f"role{k}": [ACTIONS[x] for x in t.actions[0]] for k, t in enumerate(result.policy.trees)}
    out = {"value": float(result.value), "seconds": float(result.seconds), "roots": trees,
           "monte_carlo": settings["monte_carlo"], "out": a.out}
    if air:                 # the same starts (same seed) in calm air: what the wind alone changes
        calm, _ = estimate_counts(a.samples, a.seed, not a.no_progress, a.workers)
        windy = np.asarray(settings["encounter"]["counts"])
        out["air"] = air
        out["against_calm"] = transition_distance(windy, calm)
        out["calm_against_shipped"] = transition_distance(calm, shipped_counts())
        out["nmac_rate_calm"] = round(float(calm[:, :, -1].sum() / max(calm.sum(), 1)), 5)
        out["nmac_rate_wind"] = round(float(windy[:, :, -1].sum() / max(windy.sum(), 1)), 5)
    if a.json:
        print(json.dumps(out))
    else:
        print(f"encounter model: {a.samples} starts x 25 joint advisories in {settings['monte_carlo']['seconds']} s; "
              f"JESP h = {a.horizon}: value {result.value:.3f} in {result.seconds:.2f} s; roots {trees}"
              + (f"; written to {a.out}" if a.out else ""))
        if air:
            d, e = out["against_calm"], out["calm_against_shipped"]
            print(f"in {air}: transitions against the same starts in calm air, total-variation distance over "
                  f"{d['rows']} rows: largest {d['max_tv']}, mean {d['mean_tv']} (calm against the shipped model's: "
                  f"{e['max_tv']}, {e['mean_tv']}); NMAC per transition {out['nmac_rate_wind']} (calm {out['nmac_rate_calm']})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
