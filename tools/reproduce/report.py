"""results/REPORT.md: every number beside the paper's, the claims checked, the differences explained.

``collect(runner)`` gathers ``{experiment: {variant: [rows]}}`` for the plan's current keys
(stale rows of older scenarios or policies are never read). ``write_report`` renders the
tables (Secs. 5.1-5.5), the figures, the claims (:mod:`.claims`) and the explanations
(:mod:`.explain`), writes per-experiment CSV exports and returns the JSON summary.
"""
from __future__ import annotations

import csv
import json
import math
import platform
import subprocess
from pathlib import Path

import numpy as np

from . import claims as C
from . import explain, paper, plots
from . import validity as V
from .plan import point_key
from .specs import profile_notes
from .stats import fmt_ci, t_interval, wilson
from .store import COLUMNS, DIALECT

#: Table 6's rows: the methods (variant labels of the table6 experiment), each named.
TABLE6_METHODS = ("pid", "heuristic", "decpomdp", "hybrid", "safe")
#: The claims table's result columns: (header, the variant that plays the proposed method).
#: Claims about the proposed method (claims.Claim.proposed) are judged once per column, the
#: others (baselines, solver) only in the first; another method flown in the same experiments
#: is one more entry here, e.g. ("ours: safe", "safe").
CLAIM_COLUMNS = (("in our runs (the paper's hybrid)", "hybrid"), ("ours: safe (docs/safety.md)", "safe"))


def collect(runner) -> dict:
    data: dict = {}
    for cfg in runner.configs:
        if cfg.config_hash is None:
            continue
        rows = data.setdefault(cfg.experiment, {}).setdefault(cfg.variant, [])
        for p in cfg.points:
            row = runner.store.rows.get(point_key(cfg.config_hash, runner.seed, p))
            if row is not None:
                rows.append(row)
    data["solver"] = runner.solver_doc
    return data


def _n(x, d=2):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    x = float(x)
    return f"{x:.3g}" if abs(x) >= 1e4 else f"{x:.{d}f}"


def _yn(x):
    return "—" if x is None else ("yes" if bool(x) else "no")


def _tbl(head, rows) -> list[str]:
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + ["| " + " | ".join(map(str, r)) + " |" for r in rows]


def _row(data, exp, var):
    r = data.get(exp, {}).get(var, [])
    return r[0] if r else None


def _swap_cell(check) -> str:
    if check is None:
        return "—"
    if check.ok:
        return "yes"
    return "**no**: " + check.reason.split(": ", 1)[-1]


def _swaps(rows) -> str:
    """'k of n' flights whose swap was flown ('—' for flights without a swap)."""
    checks = [V.swap(r) for r in rows]
    if all(c.reason.endswith("has no swap") for c in checks):
        return "—"
    return f"{sum(c.ok for c in checks)} of {len(rows)}"


def _agent(row, m, i):
    return None if row is None or row.get(m) is None or np.size(row[m]) <= i else float(np.atleast_1d(row[m])[i])


def tables(data) -> tuple[list[str], dict]:
    L, J = [], {}
    s = data.get("solver") or {}
    L += ["## Sec. 5.1: policy optimisation (JESP)", ""]
    L += _tbl(["h", "value (ours)", "value (paper)", "JESP s (ours, restarts)", "s per restart", "paper s",
               "shipped policy value"],
              [[h[1:], _n(v["value"], 4), _n(paper.SOLVER["value"]), f"{v['seconds']:.3f} ({v['restarts']})",
                f"{v['seconds_per_restart']:.3f}", paper.SOLVER["seconds"][int(h[1:])], _n(v.get("shipped_value"), 4)]
               for h, v in sorted(s.items())]) + [""]
    J["solver"] = s
    t5 = {v: _row(data, "table5", v) for v in ("hybrid", "decpomdp")}
    L += ["## Table 5: reference tracking (paper-tracking)", ""]
    L += _tbl(["agent", "hybrid SSE m", "paper", "hybrid settling s", "paper", "Dec-POMDP SSE m", "paper",
               "Dec-POMDP settling s", "paper"],
              [[i + 1] + sum([[_n(_agent(t5[v], m, i)), paper.TABLE5[v][m][i]] for v in ("hybrid", "decpomdp")
                              for m in ("sse", "settling_time")], []) for i in range(3)]) + [""]
    J["table5"] = {v: {m: None if r is None else np.atleast_1d(r[m]).tolist() for m in ("sse", "settling_time", "mse")}
                   for v, r in t5.items()}
    L += ["## Table 6: collision avoidance (paper-collision)", ""]
    rows, J["table6"] = [], {}
    for v in TABLE6_METHODS:
        r, p = _row(data, "table6", v), paper.TABLE6.get(v, {})
        sw = None if r is None else V.swap(r)
        rows.append([v, _swap_cell(sw), _n(r and r["mdba"], 3), p.get("mdba", "—"), _yn(r and r["collision"]),
                     _yn(p.get("collision")), _n(r and r["danger_time_max"]), p.get("danger_time_max", "—"),
                     _n(r and float(np.nanmax(r["decpomdp_longest"])))])
        J["table6"][v] = None if r is None else {"mdba": r["mdba"], "collision": bool(r["collision"]),
                                                 "danger_time_max": r["danger_time_max"], "swap_flown": sw.ok,
                                                 "swap": sw.reason}
    L += _tbl(["method", "swap flown", "MDBA m", "paper", "collision", "paper", "danger s", "paper",
               "longest s_s = -1 stretch s"], rows)
    L += ["", "*swap flown*: the swapping agents reached their new places (within r_d) after the swap; where they "
          "did not, the row's MDBA and collision are not the paper's encounter and its claims read \"not tested\".", ""]
    r7 = _row(data, "table7", "hybrid")
    L += ["## Table 7: MSE on the Zhang-model flight", ""]
    L += _tbl(["agent", "hybrid MSE m^2 (ours)", "hybrid (paper)", "[61] (paper)", "SSE m (ours)"],
              [[i + 1, _n(_agent(r7, "mse", i)), _n(paper.TABLE7["hybrid"]["mse"][i]),
                _n(paper.TABLE7["zhang61"]["mse"][i]), _n(_agent(r7, "sse", i))] for i in range(3)]) + [""]
    J["table7"] = None if r7 is None else {"mse": r7["mse"].tolist(), "sse": r7["sse"].tolist()}
    L += ["## Table 8: horizon h = 2 vs h = 3", ""]
    rows, J["table8"] = [], {}
    for v in ("h2", "h3"):
        tr, co, p = _row(data, "table8-tracking", v), _row(data, "table8-collision", v), paper.TABLE8[v]
        for i in range(3):
            rows.append([v if i == 0 else "", i + 1] + sum([[_n(_agent(tr, m, i)), p[m][i]]
                                                            for m in ("sse", "mse", "settling_time")], [])
                        + ([_n(co and co["danger_time_max"]), p["danger_time_max"], _n(co and co["mdba"], 3),
                            p["mdba"], _yn(co and co["collision"]), _yn(p["collision"])] if i == 0 else [""] * 6))
        J["table8"][v] = {"tracking": None if tr is None else {m: np.atleast_1d(tr[m]).tolist() for m in ("sse", "mse", "settling_time")},
                          "collision": None if co is None else {"mdba": co["mdba"], "collision": bool(co["collision"]),
                                                                "danger_time_max": co["danger_time_max"]}}
    L += _tbl(["h", "agent", "SSE m", "paper", "MSE m^2", "paper", "settling s", "paper", "danger s", "paper",
               "MDBA m", "paper", "collision", "paper"], rows) + [""]
    return L, J


def sweeps(data) -> tuple[list[str], dict]:
    L, J = ["## Sweeps (Figs. 10, 11, 15, 16, 18, 20)", ""], {}
    rows = []
    for exp, x in (("fig10", "sigma_pos"), ("fig11", "r_r"), ("fig15", "sigma_pos"), ("fig16", "sigma_pos"),
                   ("fig18", "sigma_pos"), ("fig20", "sigma_pos")):
        for v, rr in data.get(exp, {}).items():
            if not rr:
                continue
            sse = [float(np.nanmax(r["sse"])) for r in rr]
            k = sum(bool(r["collision"]) for r in rr)
            rows.append([exp, v, len(rr), f"{min(r[x] for r in rr):g}..{max(r[x] for r in rr):g}",
                         _n(min(sse)), _n(max(sse)), _n(min(r["mdba"] for r in rr), 3), f"{k} of {len(rr)}", _swaps(rr)])
            J[f"{exp}/{v}"] = {"points": len(rr), "collisions": k, "sse_max": max(sse),
                               "swap_flown": sum(V.swap(r).ok for r in rr)}
    L += _tbl(["figure", "variant", "points", "range", "min SSE m", "max SSE m", "min MDBA m", "collisions",
               "swap flown"], rows)
    return L + [""], J


def beyond(data, out: Path) -> tuple[list[str], dict]:
    L, J = ["## Beyond the paper", "", "### N agents (collision scenario, fleet starts on its places, "
            "sigma_psi = 1e-3 rad; mean [95 % t-interval], collision rate [Wilson 95 %])", ""], {}
    idx = {}
    try:
        idx = json.loads((out / "policies" / "index.json").read_text())
    except (OSError, ValueError):
        pass
    pol = {v["n_agents"]: v for v in idx.values()}
    rows = []
    agents = data.get("agents", {}).get("hybrid", [])
    for n in sorted({r["n_agents"] for r in agents}):
        rr = [r for r in agents if r["n_agents"] == n]
        k = sum(bool(r["collision"]) for r in rr)
        src = "shipped h = 3" if n == 3 else (f"solved h = {pol[n]['horizon']}, value {pol[n]['value']:.3f}, "
                                              f"{pol[n]['seconds']:.1f} s" if n in pol else "solved")
        rows.append([n, src, len(rr), _swaps(rr), fmt_ci(t_interval([r["mdba"] for r in rr])),
                     fmt_ci(wilson(k, len(rr))), fmt_ci(t_interval([np.nanmax(r["sse"]) for r in rr]))])
        J[f"N{n}"] = {"runs": len(rr), "collisions": k, "mdba_mean": float(np.mean([r["mdba"] for r in rr])),
                      "swap_flown": sum(V.swap(r).ok for r in rr)}
    L += _tbl(["N", "policy", "runs", "swap flown", "MDBA m", "collision rate", "max SSE m"], rows) + [""]
    L += ["### Table 6 over seeds (swap symmetry broken by sigma_psi = 1e-3 rad)", ""]
    rows = []
    for v, rr in data.get("seeds", {}).items():
        k = sum(bool(r["collision"]) for r in rr)
        rows.append([v, len(rr), _swaps(rr), fmt_ci(t_interval([r["mdba"] for r in rr]), 3), fmt_ci(wilson(k, len(rr))),
                     fmt_ci(t_interval([r["danger_time_max"] for r in rr]))])
        J[f"seeds/{v}"] = {"runs": len(rr), "collisions": k, "swap_flown": sum(V.swap(r).ok for r in rr)}
    L += _tbl(["method", "seeds", "swap flown", "MDBA m", "collision rate", "danger s"], rows) + [""]
    return L, J


def figures(data, out: Path) -> list[str]:
    """Draw the sweep figures; a figure that fails is named in the report, the others still drawn."""
    fd = out / "figures"
    fd.mkdir(parents=True, exist_ok=True)
    d = lambda e, v="hybrid": data.get(e, {}).get(v, [])      # noqa: E731
    jobs = []                                                 # (name, thunk) of the figures to draw
    if d("fig10"):
        jobs.append(("fig10", lambda: plots.error_sweep(d("fig10"), "sigma_pos", "Fig. 10: tracking vs sigma", 7.0,
                                                        fd / "fig10_tracking_sigma.png")))
    if d("fig10", "hybrid-navfilter"):
        jobs.append(("fig10-navfilter", lambda: plots.error_sweep(
            d("fig10", "hybrid-navfilter"), "sigma_pos", "Fig. 10 with a navigation filter (beyond the paper)", 7.0,
            fd / "fig10_tracking_sigma_navfilter.png")))
    if d("fig11"):
        jobs.append(("fig11", lambda: plots.error_sweep(d("fig11"), "r_r", "Fig. 11: tracking vs r_r", 7.0,
                                                        fd / "fig11_tracking_rr.png")))
    if d("fig15"):
        jobs.append(("fig15", lambda: plots.mdba_sweep({"hybrid": d("fig15")}, "Fig. 15: collision scenario vs sigma",
                                                       fd / "fig15_collision_sigma.png", sse_rows=d("fig15"))))
    if d("fig15", "hybrid-navfilter"):
        jobs.append(("fig15-navfilter", lambda: plots.mdba_sweep(
            {v: r for v, r in data["fig15"].items() if r}, "Fig. 15: raw fixes vs a navigation filter",
            fd / "fig15_collision_sigma_navfilter.png", sse_rows=d("fig15", "hybrid-navfilter"),
            sse_title="SSE, hybrid-navfilter")))
    for exp, name, title in (("fig16", "fig16_methods_sigma.png", "Fig. 16: MDBA vs sigma"),
                             ("fig20", "fig20_horizon_sigma.png", "Fig. 20: MDBA vs sigma, h = 2 / 3")):
        if any(data.get(exp, {}).values()):
            jobs.append((exp, lambda exp=exp, name=name, title=title: plots.mdba_sweep(
                {v: r for v, r in data[exp].items() if r}, title, fd / name)))
    if d("fig18"):
        jobs.append(("fig18", lambda: plots.error_sweep(d("fig18"), "sigma_pos", "Fig. 18: Zhang model vs sigma", 60.0,
                                                        fd / "fig18_zhang_sigma.png", metrics=("sse",))))
    if d("fig18", "hybrid-navfilter"):
        jobs.append(("fig18-navfilter", lambda: plots.error_sweep(
            d("fig18", "hybrid-navfilter"), "sigma_pos", "Fig. 18 with a navigation filter (beyond the paper)", 60.0,
            fd / "fig18_zhang_sigma_navfilter.png", metrics=("sse",))))
    if d("agents"):
        jobs.append(("agents", lambda: plots.agents_figure(d("agents"), fd / "agents_N.png")))
    if any(data.get("seeds", {}).values()):
        jobs.append(("seeds", lambda: plots.seeds_figure({v: r for v, r in data["seeds"].items() if r},
                                                         fd / "seeds_table6.png")))
    if data.get("solver"):
        jobs.append(("solver", lambda: plots.solver_figure(data["solver"], fd / "solver_jesp.png")))
    made, failed = [], []
    for name, draw in jobs:
        try:
            made.append(draw())
        except Exception as e:                                # keep the report and the other figures
            failed.append(f"- figure `{name}` could not be drawn: {type(e).__name__}: {e}")
    lines = ["## Figures", ""]
    lines += [f"![{p.stem}](figures/{p.name})" for p in made]
    lines += ([""] + failed) if failed else []
    flights = sorted(p for p in fd.iterdir() if p.is_dir())
    lines += ["", "Per-flight figures (Figs. 8, 9, 12, 13, 14, 17; tools/sim/figures.py): "
              + (", ".join(f"[{p.name}](figures/{p.name}/)" for p in flights) or "none drawn in this profile"), ""]
    return lines


def export(data, out: Path) -> None:
    td = out / "tables"
    td.mkdir(parents=True, exist_ok=True)
    for exp, by_var in data.items():
        if exp == "solver":
            continue
        with (td / f"{exp}.csv").open("w", newline="") as f:
            w = csv.writer(f, **DIALECT)
            w.writerow(("experiment", "variant") + COLUMNS)
            for v, rows in by_var.items():
                for r in rows:
                    w.writerow([exp, v] + [json.dumps(np.asarray(x).tolist()) if isinstance(x, np.ndarray)
                                           else ("" if x is None else x) for x in (r[c] for c in COLUMNS)])


def _git() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).parent, timeout=5).stdout.strip() or "?"
    except (OSError, subprocess.SubprocessError):
        return "?"


def claims_table(judged: dict, columns=None) -> list[str]:
    """The claims table: one row per claim, per column of CLAIM_COLUMNS its status and evidence;
    "event checked" is what the validity check found (tools/reproduce/validity.py)."""
    columns = CLAIM_COLUMNS if columns is None else columns
    first = judged[columns[0][1]]
    head = ["id", "claim", "source", "needs"]
    for h, _ in columns:
        head += [h, "evidence", "event checked"]
    rows = []
    for k, c in enumerate(first):
        row = [c["id"], c["claim"], c["source"], c["requires"]]
        for j, (_, label) in enumerate(columns):
            o = judged[label][k]
            if j and not o["proposed"]:
                row += ["—", "", ""]
            else:
                row += [f"**{o['status']}**", o["evidence"], o["checked"] or "—"]
        rows.append(row)
    n = {s: sum(c["status"] == s for c in first) for s in (C.HOLDS, C.FAILS, C.UNTESTED, C.NA)}
    return (["## Claims", "", f"{n[C.HOLDS]} hold, {n[C.FAILS]} do not, {n[C.UNTESTED]} not tested (their event did "
             f"not take place in the flights: the reason is given), {n[C.NA]} not evaluated (no data).", ""]
            + _tbl(head, rows) + [""])


def write_report(runner, stats) -> dict:
    out = runner.out
    data = collect(runner)
    tl, tj = tables(data)
    sl, sj = sweeps(data)
    bl, bj = beyond(data, out)
    judged = {label: C.evaluate(data, label) for _, label in CLAIM_COLUMNS}
    cl = judged[CLAIM_COLUMNS[0][1]]
    head = ["# Reproduction of 'Hybrid Dec-POMDP/PID Guidance System for Formation Flight of Multiple UAVs'", "",
            f"Profile **{runner.profile.name}**, root seed {runner.seed}, commit {_git()}, "
            f"{stats.points} points ({stats.flown} flown now, {stats.cached} from runs.csv), "
            f"wall {stats.wall:.1f} s, executor {runner.ex.name} ({runner.ex.workers} workers), "
            f"Python {platform.python_version()}. Paper values: tools/reproduce/paper.py (Sec. 5).", ""]
    head += [f"> {t}" for t in profile_notes(runner.profile, runner.exps)] + ([""] if runner.profile.name != "full" else [])
    claim_lines = claims_table(judged)
    notes = ["## Differences that matter", ""] + [f"- {t}" for t in explain.explain(data, cl)] + [""]
    body = head + claim_lines + tl + sl + bl + notes + figures(data, out)
    (out / "REPORT.md").write_text("\n".join(body) + "\n")
    export(data, out)
    summary = {"profile": runner.profile.name, "out": str(out), "seed": runner.seed, "stats": stats.as_dict(),
               "tables": tj, "sweeps": sj, "beyond": bj, "claims": cl,
               "claims_by_method": {label: judged[label] for _, label in CLAIM_COLUMNS[1:]},
               "holds": sum(c["status"] == C.HOLDS for c in cl), "fails": sum(c["status"] == C.FAILS for c in cl),
               "untested": sum(c["status"] == C.UNTESTED for c in cl)}
    summary = _clean(summary)
    (out / "summary.json").write_text(json.dumps(summary, indent=1, allow_nan=False) + "\n")
    return summary


def _clean(x):
    """JSON-safe: arrays -> lists, NaN/inf -> None, numpy scalars -> Python."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple, np.ndarray)):
        return [_clean(v) for v in (x.tolist() if isinstance(x, np.ndarray) else x)]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    return x
