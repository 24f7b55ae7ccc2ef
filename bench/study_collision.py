"""Study: what the paper's Sec. 5.3 / 5.2 claims depend on (docs/findings.md).

Flies paper-collision (the Sec. 5.3 swap of agents 1 and 3 at 150 s) and paper-tracking
(Sec. 5.2) over seeds, methods and the open choices of docs/paper.md §3/§4, and prints one
table per part (``--json``: one JSON document instead).

Parts (``--parts``, comma separated, default all):

- ``methods``  hybrid / pid / heuristic / decpomdp, ``--seeds`` runs with tiny heading noise
  (``--sigma-psi``, default 1e-3 rad, sigma_pos = 0) to break the exact mirror symmetry.
- ``choices``  the open choices one at a time against the shipped defaults (hybrid; pid too
  where the choice touches the PID path): decision period, policy (JESP shipped / GMAA*-ICE,
  which differ only at the tree's last level), derivative filter N, sensor rate,
  acceleration limits, guidance turn-rate limit.
- ``localopt`` the paper's solver run as the paper ran it: one JESP run (one random start, as
  MADP's JESP does) for each of ``--jesp-runs`` seeds; every distinct local optimum found is
  flown (hybrid). The paper reports an "optimized value of 0": the most frequent single-run
  optimum of the model has value 0.79, so the paper's policy may well be one of these.
- ``roles``    a departure from the paper on purpose (NOT a candidate default): agent 3's speed
  factors mirrored like agent 2's (T_v^3 = T_v^2 instead of T_v^1), which makes the model
  asymmetric between the wings; solved by JESP (20 restarts) and flown (hybrid), also with
  alpha_vb / alpha_wb x10 and x30 as in ``diagnostics``.
- ``diagnostics`` paper values changed on purpose (NOT candidates for defaults): the policy
  integrator started from the feed-forward instead of the command in force, and alpha_vb /
  alpha_wb x10 and x30, to measure how much authority the Dec-POMDP branch would need.
- ``starts``   sigma = 0 exactly, the symmetry broken by the fleet's start instead: ``--starts``
  random start perturbations (positions uniform +-a m North/East, headings +-b rad) for two
  sizes, one run per start (the simulator takes one fleet start per batch), hybrid and pid.
  Also the longitudinal offset n_1 - n_3 at the swap, the mechanism's variable.
- ``offset``   the mechanism curve: swap flown from the formation with agent 3 moved dn m
  back (sigma = 0), MDBA against dn for hybrid / pid / heuristic.
- ``tracking`` paper-tracking: per-agent SSE, settled fraction, settling time (defaults and N).
- ``sweep``    the 101-point sigma_pos sweep 0..2 m (Sec. 5.3.1, 5.2.1) with the defaults:
  collision count on paper-collision, SSE < r_d count on paper-tracking.

Run: ``OMP_NUM_THREADS=1 python bench/study_collision.py [--parts methods,starts] [--json]``.
Collision metrics use runs cut to ``--duration`` (200 s; the swap is at 150 s); "post-swap
SSE" is the mean formation error over the last 20 s (180-200 s), max over agents.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from tools.sim.engine import prepare_scenario, simulate

SWAP_T = 150.0
ALL_PARTS = ("methods", "choices", "localopt", "roles", "diagnostics", "starts", "offset", "tracking", "sweep")


def gmaa_policy():
    """GMAA*-ICE optimum of the paper's model (h = 3, Q_POMDP heuristic)."""
    from policy_solver.formation import paper_model
    from policy_solver.optimal import solve_optimal
    return solve_optimal(paper_model(3), 3, heuristic="qpomdp").policy


def after_swap_policy_longest(r) -> np.ndarray:
    """(R,) longest stretch any agent flies the policy (mode 1) after the swap, s."""
    from tools.sim.metrics import longest_run
    if r.mode is None:
        return np.zeros(r.runs)
    sel = r.gt >= SWAP_T
    on = r.mode[:, sel, :] == 1
    return longest_run(on, axis=-2).max(axis=-1) * r.scenario.guidance_dt


def swap_offsets(r) -> tuple[np.ndarray, np.ndarray]:
    """(R,) longitudinal n_1 - n_3 and lateral e_1 + e_3 (asymmetry) at the swap, m."""
    j = int(np.searchsorted(r.rt, SWAP_T))
    p = r.rec["pos"][:, j]
    return p[:, 0, 0] - p[:, 2, 0], p[:, 0, 1] + p[:, 2, 1]


def collision_row(r, label: str, **extra) -> dict:
    m = r.metrics(sse_window=20.0)
    mdba = np.asarray(m["mdba"], float)
    dn, de = swap_offsets(r)
    sse = np.asarray(m["sse"], float).max(axis=-1)
    return {"label": label, "method": r.method, "runs": int(r.runs),
            "collision_rate": float(np.mean(m["collision"])),
            "mdba_median": float(np.median(mdba)), "mdba_min": float(mdba.min()),
            "mdba_max": float(mdba.max()),
            "danger_median": float(np.median(m["danger_time_max"])),
            "danger_max": float(np.max(m["danger_time_max"])),
            "policy_stint_max": float(after_swap_policy_longest(r).max()),
            "sse_post_swap_median": float(np.median(sse)),
            "swap_dn_abs_median": float(np.median(np.abs(dn))),
            "mdba": mdba.round(4).tolist(), "swap_dn": np.round(dn, 4).tolist(), **extra}


def fly_collision(label, scn, method, args, policy=None, **extra):
    t0 = time.perf_counter()
    r = simulate(scn, method=method, runs=args.seeds, seed=args.seed, sigma_pos=0.0,
                 sigma_psi=args.sigma_psi, policy=policy)
    row = collision_row(r, label, **extra)
    row["wall_s"] = round(time.perf_counter() - t0, 1)
    log(f"  {label} [{method}] {row['wall_s']} s")
    return row


def log(msg):
    print(msg, file=sys.stderr, flush=True)


# ------------------------------------------------------------------ parts
def part_methods(args, base):
    return [fly_collision("defaults", base, m, args) for m in ("hybrid", "pid", "heuristic", "decpomdp")]


CHOICES = [  # label, overrides, methods
    ("decision_period 0.02 s", {"guidance.decision_period": 0.02}, ("hybrid",)),
    ("decision_period 0.5 s", {"guidance.decision_period": 0.5}, ("hybrid",)),
    ("d_filter_n 10 /s", {"guidance.d_filter_n": 10.0}, ("hybrid", "pid")),
    ("sensors.rate 25 Hz (hold)", {"sensors.rate": 25.0}, ("hybrid", "pid")),
    ("a_min -4 m/s^2 (symmetric)", {"airframe.params": {"a_min": -4.0}}, ("hybrid", "pid")),
    ("omega_max 0.234 rad/s (bank limit at 42 m/s)", {"airframe.omega_max": 0.234}, ("hybrid", "pid")),
]
DIAGNOSTICS = [
    ("policy_start feedforward (not bumpless)", {"guidance.policy_start": "feedforward"}),
    ("alpha x10", {"guidance.alpha_vb": 10.0, "guidance.alpha_wb": 0.6283185307179586}),
    ("alpha x30", {"guidance.alpha_vb": 30.0, "guidance.alpha_wb": 1.8849555921538759}),
    ("alpha x30 + feedforward", {"guidance.alpha_vb": 30.0, "guidance.alpha_wb": 1.8849555921538759,
                                 "guidance.policy_start": "feedforward"}),
]


def part_choices(args, base):
    rows = [fly_collision("policy GMAA*-ICE (last level = action 0)", base, "hybrid", args,
                          policy=gmaa_policy())]
    for label, ch, methods in CHOICES:
        scn = base.override(ch)
        rows += [fly_collision(label, scn, m, args) for m in methods]
    return rows


def part_localopt(args, base):
    """Every distinct local optimum of single-start JESP runs (seeds 0..jesp_runs-1), flown."""
    from policy_solver.formation import paper_model
    from policy_solver.jesp import solve_jesp
    model = paper_model(3)
    found: dict = {}                         # trees -> (value, seeds, policy)
    for s in range(args.jesp_runs):
        r = solve_jesp(model, 3, restarts=1, seed=s)
        key = tuple(tuple(int(a) for lvl in t.actions for a in lvl) for t in r.policy.trees)
        found.setdefault(key, [float(r.value), [], r.policy])[1].append(s)
    rows = []
    for value, seeds, policy in sorted(found.values(), key=lambda v: -v[0]):
        rows.append(fly_collision(f"JESP 1 start, value {value:.3f} ({len(seeds)} of {args.jesp_runs} runs)",
                                  base, "hybrid", args, policy=policy, jesp_value=value, jesp_seeds=seeds))
    return rows


def part_roles(args, base):
    """The model with T_v^3 = T_v^2 (agent 3 speeds up where agent 1 slows down), solved, flown."""
    from policy_solver import formation as F
    from policy_solver.jesp import solve_jesp
    mats = F.appendix_matrices()

    def factor(v_role, w_role):
        out = np.empty((9, 8, 8))
        for a in range(9):
            bv, bw = F.action_betas(a)
            out[a] = mats[("v", v_role, int(bv))] * mats[("w", w_role, int(bw))]
        return F._normalise_rows(out, f"T_i (v role {v_role}, w role {w_role})")

    model = F.paper_model(3)
    model.factors = np.stack([factor(1, 1), factor(2, 2), factor(2, 3)])
    r = solve_jesp(model, 3, restarts=20, seed=0)
    first = [int(t.actions[0][0]) for t in r.policy.trees]
    rows = [fly_collision(f"T_v^3 = T_v^2, JESP value {float(r.value):.3f}, first actions {first}",
                          base, "hybrid", args, policy=r.policy, jesp_value=float(r.value))]
    for k in (10, 30):     # and with the diagnostics' extra authority (NOT candidates either)
        scn = base.override({"guidance.alpha_vb": 1.0 * k, "guidance.alpha_wb": 2 * np.pi / 100 * k})
        rows.append(fly_collision(f"T_v^3 = T_v^2 and alpha x{k}", scn, "hybrid", args, policy=r.policy))
    return rows


def part_diagnostics(args, base):
    return [fly_collision(label, base.override(ch), "hybrid", args) for label, ch in DIAGNOSTICS]


def part_starts(args, base):
    rows = []
    P0 = np.asarray(base.fleet.positions, float)
    H0 = np.asarray(base.fleet.headings, float)
    for a_pos, a_psi in ((2.0, 0.02), (10.0, 0.1)):
        rng = np.random.default_rng([args.seed, int(a_pos * 10)])
        starts = [(rng.uniform(-a_pos, a_pos, (P0.shape[0], 2)), rng.uniform(-a_psi, a_psi, P0.shape[0]))
                  for _ in range(args.starts)]
        for method in ("hybrid", "pid"):
            t0 = time.perf_counter()
            res = []
            for dp, dpsi in starts:
                P = P0.copy()
                P[:, :2] += dp
                scn = base.override({"fleet.positions": P.tolist(), "fleet.headings": (H0 + dpsi).tolist()})
                res.append(simulate(scn, method=method, runs=1, seed=args.seed, sigma_pos=0.0, sigma_psi=0.0))
            ms = [r.metrics(sse_window=20.0) for r in res]
            mdba = np.array([float(m["mdba"][0]) for m in ms])
            dn = np.array([float(swap_offsets(r)[0][0]) for r in res])
            rows.append({"label": f"start +-{a_pos:g} m, +-{a_psi:g} rad", "method": method,
                         "runs": len(res), "collision_rate": float(np.mean(mdba < base.formation.r_s)),
                         "mdba_median": float(np.median(mdba)), "mdba_min": float(mdba.min()),
                         "mdba_max": float(mdba.max()),
                         "danger_median": float(np.median([m["danger_time_max"][0] for m in ms])),
                         "danger_max": float(np.max([m["danger_time_max"][0] for m in ms])),
                         "policy_stint_max": float(max(after_swap_policy_longest(r)[0] for r in res)),
                         "sse_post_swap_median": float(np.median([np.max(m["sse"][0]) for m in ms])),
                         "swap_dn_abs_median": float(np.median(np.abs(dn))),
                         "mdba_over_abs_dn_median": float(np.median(mdba / np.maximum(np.abs(dn), 1e-9))),
                         "mdba": mdba.round(4).tolist(), "swap_dn": dn.round(4).tolist(),
                         "wall_s": round(time.perf_counter() - t0, 1)})
            log(f"  starts +-{a_pos} [{method}] {rows[-1]['wall_s']} s")
    return rows


def part_offset(args, base):
    """The mechanism curve: MDBA against the longitudinal offset dn of agents 1 and 3 at the
    swap. The fleet starts on its places at cruise with agent 3 moved dn m back, the swap is
    at 1 s, the flight 8 s (sigma = 0; the crossing is at ~2.5 s)."""
    from agent.navigation import formation_offsets
    ref = base.reference
    n = base.n_agents
    f = formation_offsets(base.thetas_at(0.0), np.full(n, ref.psi0), np.full(n, base.formation.r_r))
    rows = []
    for method in ("hybrid", "pid", "heuristic"):
        for dn in (0.0, 0.5, 1.0, 2.0, 3.0, 4.0, 6.0):
            pos = np.tile(ref.pos0, (n, 1))
            pos[:, :2] += f
            pos[2, 0] -= dn
            scn = base.override({"duration": 8.0, "formation.swaps": [{"t": 1.0, "agents": [1, 3]}],
                                 "fleet.positions": pos.tolist()})
            r = simulate(scn, method=method, runs=1, seed=args.seed, sigma_pos=0.0, sigma_psi=0.0)
            m = r.metrics()
            rows.append({"label": f"offset dn = {dn:g} m", "method": method, "dn": dn,
                         "mdba": float(m["mdba"][0]), "collision": bool(m["collision"][0]),
                         "danger": float(m["danger_time_max"][0]),
                         "policy_stint": float(np.max(m["decpomdp_longest"][0]))})
    log("  offset curve done")
    return rows


def print_offset(rows):
    print("\n## offset curve: MDBA (m) against the longitudinal offset dn at the swap (sigma = 0)\n")
    dns = sorted({r["dn"] for r in rows})
    print("| method | " + " | ".join(f"dn={d:g}" for d in dns) + " |")
    print("|---|" + "---|" * len(dns))
    for m in dict.fromkeys(r["method"] for r in rows):
        cells = {r["dn"]: r for r in rows if r["method"] == m}
        print(f"| {m} | " + " | ".join(f"{cells[d]['mdba']:.2f}{'*' if cells[d]['collision'] else ''}"
                                        for d in dns) + " |")
    print("\n(* = collision, MDBA < r_s = 3 m)")


def tracking_row(r, label):
    m = r.metrics()
    sse = np.asarray(m["sse"], float)
    st = np.asarray(m["settling_time"], float)
    return {"label": label, "method": r.method, "runs": int(r.runs),
            "sse_median": np.median(sse, axis=0).round(3).tolist(), "sse_max": float(sse.max()),
            "settled_fraction": float(np.mean(m["settled"])),
            "settling_median": [None if not np.isfinite(x) else round(float(x), 1)
                                for x in np.nanmedian(np.where(np.isfinite(st), st, np.nan), axis=0)]
            if np.isfinite(st).any() else [None] * sse.shape[1],
            "mdba_min": float(np.min(m["mdba"]))}


def part_tracking(args, _base):
    base = prepare_scenario("paper-tracking")
    rows = []
    for label, ch, method in (("defaults", {}, "hybrid"), ("defaults", {}, "pid"),
                              ("d_filter_n 10 /s", {"guidance.d_filter_n": 10.0}, "hybrid")):
        t0 = time.perf_counter()
        r = simulate(base.override(ch) if ch else base, method=method, runs=args.seeds, seed=args.seed,
                     sigma_pos=0.0, sigma_psi=args.sigma_psi)
        rows.append(tracking_row(r, label) | {"wall_s": round(time.perf_counter() - t0, 1)})
        log(f"  tracking {label} [{method}] {rows[-1]['wall_s']} s")
    return rows


def part_sweep(args, base):
    sig = np.linspace(0.0, 2.0, args.sweep_points)
    t0 = time.perf_counter()
    r = simulate(base, method="hybrid", runs=sig.size, seed=args.seed, sigma_pos=sig)
    m = r.metrics(sse_window=20.0)
    col = np.asarray(m["collision"], bool)
    mdba = np.asarray(m["mdba"], float)
    out = [{"label": "paper-collision sweep (hybrid)", "points": int(sig.size),
            "collisions": int(col.sum()), "collide_at": sig[col].round(3).tolist(),
            "mdba": mdba.round(3).tolist(), "wall_s": round(time.perf_counter() - t0, 1)}]
    log(f"  sweep collision {out[-1]['wall_s']} s")
    t0 = time.perf_counter()
    trk = prepare_scenario("paper-tracking")
    r = simulate(trk, method="hybrid", runs=sig.size, seed=args.seed, sigma_pos=sig)
    m = r.metrics()
    sse = np.asarray(m["sse"], float).max(axis=-1)
    ok = sse < trk.formation.r_d
    out.append({"label": "paper-tracking sweep (hybrid)", "points": int(sig.size),
                "sse_below_r_d": int(ok.sum()), "largest_sigma_all_below": float(sig[np.argmin(ok)] if not ok.all() else sig[-1]),
                "sse_max_agent": sse.round(2).tolist(), "wall_s": round(time.perf_counter() - t0, 1)})
    log(f"  sweep tracking {out[-1]['wall_s']} s")
    return out


# ------------------------------------------------------------------ output
COLS = (("label", "{:<44s}"), ("method", "{:<9s}"), ("runs", "{:>4d}"), ("collision_rate", "{:>5.2f}"),
        ("mdba_median", "{:>7.3f}"), ("mdba_min", "{:>7.3f}"), ("mdba_max", "{:>7.3f}"),
        ("danger_median", "{:>6.2f}"), ("policy_stint_max", "{:>6.2f}"),
        ("sse_post_swap_median", "{:>8.2f}"), ("swap_dn_abs_median", "{:>7.3f}"))
HEAD = ("setting", "method", "runs", "coll", "MDBA~", "min", "max", "dngr~", "pol", "SSEpost~", "|dn|~")


def print_collision(title, rows):
    print(f"\n## {title}\n")
    print("| " + " | ".join(HEAD) + " |")
    print("|" + "---|" * len(HEAD))
    for row in rows:
        print("| " + " | ".join(f.format(row[k]).strip() for k, f in COLS) + " |")


def print_tracking(rows):
    print("\n## tracking (paper-tracking, per-agent SSE median, m)\n")
    print("| setting | method | runs | SSE~ (1/2/3) | SSE max | settled | settling~ (s) |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['label']} | {r['method']} | {r['runs']} | {' / '.join(f'{x:.2f}' for x in r['sse_median'])} "
              f"| {r['sse_max']:.2f} | {r['settled_fraction']:.2f} | {r['settling_median']} |")


def print_sweep(rows):
    print("\n## 101-point sigma_pos sweep, 0..2 m (defaults, hybrid)\n")
    for r in rows:
        if "collisions" in r:
            print(f"- {r['label']}: {r['collisions']} of {r['points']} collide")
        else:
            print(f"- {r['label']}: SSE < r_d at {r['sse_below_r_d']} of {r['points']} "
                  f"(first failure at sigma = {r['largest_sigma_all_below']:.2f} m)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--parts", default=",".join(ALL_PARTS))
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sigma-psi", type=float, default=1e-3)
    ap.add_argument("--duration", type=float, default=200.0)
    ap.add_argument("--starts", type=int, default=12)
    ap.add_argument("--sweep-points", type=int, default=101)
    ap.add_argument("--jesp-runs", type=int, default=20, help="single-start JESP runs for --parts localopt")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--from-json", metavar="FILE", action="append", default=[],
                    help="print the tables of saved --json output(s) instead of flying")
    args = ap.parse_args(argv)
    if args.from_json:
        for path in args.from_json:
            with open(path) as fh:
                saved = json.load(fh)
            render(saved, [p for p in ALL_PARTS if p in saved], saved["settings"]["duration"])
        return
    parts = [p.strip() for p in args.parts.split(",") if p.strip()]
    bad = sorted(set(parts) - set(ALL_PARTS))
    if bad:
        ap.error(f"--parts: unknown {bad} (known: {', '.join(ALL_PARTS)})")
    base = prepare_scenario("paper-collision", duration=args.duration)
    out = {"settings": vars(args)}
    fns = {"methods": part_methods, "choices": part_choices, "localopt": part_localopt, "roles": part_roles, "diagnostics": part_diagnostics,
           "starts": part_starts, "offset": part_offset, "tracking": part_tracking, "sweep": part_sweep}
    for p in parts:
        log(f"part {p}")
        out[p] = fns[p](args, base)
    if args.json:
        json.dump(out, sys.stdout, indent=1)
        print()
        return
    render(out, parts, args.duration)


def render(out, parts, duration):
    for p in parts:
        if p == "tracking":
            print_tracking(out[p])
        elif p == "offset":
            print_offset(out[p])
        elif p == "sweep":
            print_sweep(out[p])
        else:
            print_collision(f"{p} (paper-collision, {duration:g} s)", out[p])


if __name__ == "__main__":
    main()
