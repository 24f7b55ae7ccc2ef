"""The paper's qualitative claims, each checked against our data (never against a tuned number).

``data`` is ``{experiment: {variant: [row, ...]}}`` with rows as read from runs.csv
(per-agent metrics are arrays), plus ``data["solver"]`` (solver.json). A check returns
``(status, evidence)``: "holds", "does not hold", or "not evaluated" when the data is missing.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy import stats as sps

from . import paper
from .stats import wilson

HOLDS, FAILS, NA = "holds", "does not hold", "not evaluated"
R_D = {"paper-tracking": 7.0, "paper-collision": 7.0, "zhang": 60.0}


@dataclass(frozen=True)
class Claim:
    id: str
    text: str
    source: str
    check: Callable


def _rows(data, exp, var):
    return list(data.get(exp, {}).get(var, []))


def _one(data, exp, var):
    r = _rows(data, exp, var)
    return r[0] if r else None


def _f(x, d=2):
    return np.array2string(np.asarray(x, float), precision=d, separator=", ") if np.ndim(x) else f"{float(x):.{d}f}"


def _coll(row) -> bool:
    return bool(row["collision"])


def _sweep(data, exp, var, metric):
    rows = sorted(_rows(data, exp, var), key=lambda r: (r["sigma_pos"], r.get("rep") or 0))
    sig = np.array([r["sigma_pos"] for r in rows])
    val = np.array([np.nanmax(np.atleast_1d(r[metric])) for r in rows]) if rows else np.array([])
    return sig, val, rows


def collision_is(exp, var, expected: bool):
    def check(data):
        r = _one(data, exp, var)
        if r is None:
            return NA, f"no {exp}/{var} run"
        ok = _coll(r) == expected
        return (HOLDS if ok else FAILS), f"{var}: MDBA {r['mdba']:.3f} m, collision {'yes' if _coll(r) else 'no'}"
    return check


def hybrid_best(metric, better):                  # better(a, b) -> bool
    def check(data):
        rows = {v: _one(data, "table6", v) for v in ("pid", "heuristic", "decpomdp", "hybrid")}
        if any(r is None for r in rows.values()):
            return NA, "table6 incomplete"
        h = rows["hybrid"][metric]
        ok = all(better(h, r[metric]) for v, r in rows.items() if v != "hybrid")
        return (HOLDS if ok else FAILS), ", ".join(f"{v} {r[metric]:.2f}" for v, r in rows.items())
    return check


def short_stints(data):
    r = _one(data, "table6", "hybrid")
    if r is None:
        return NA, "no table6/hybrid run"
    m = float(np.nanmax(r["decpomdp_longest"]))
    return (HOLDS if m < 1.0 else FAILS), (f"longest policy stint {m:.2f} s (paper {paper.FIG14['longest_s']} s), "
                                          f"activations {_f(r['decpomdp_activations'], 0)}")


def below_rd(exp, var, scen, sigma_max=None):
    def check(data):
        rows = _rows(data, exp, var)
        if sigma_max is not None:
            rows = [r for r in rows if r["sigma_pos"] <= sigma_max + 1e-9]
        if not rows:
            return NA, f"no {exp}/{var} runs"
        worst = max(float(np.nanmax(r["sse"])) for r in rows)
        bad = sum(float(np.nanmax(r["sse"])) >= R_D[scen] for r in rows)
        return (HOLDS if bad == 0 else FAILS), (f"max SSE {worst:.2f} m vs r_d = {R_D[scen]:g} m; "
                                                f"{bad} of {len(rows)} runs at or above r_d")
    return check


def per_agent(exp, a, b, metric, strict=True):
    def check(data):
        ra, rb = _one(data, exp, a), _one(data, exp, b)
        if ra is None or rb is None:
            return NA, f"{exp} incomplete"
        x = np.where(np.isnan(ra[metric]), np.inf, ra[metric])     # not settled = infinitely slow
        y = np.where(np.isnan(rb[metric]), np.inf, rb[metric])
        ok = bool(np.all(x < y)) if strict else bool(np.all(x <= y))
        return (HOLDS if ok else FAILS), f"{metric}: {a} {_f(ra[metric])} vs {b} {_f(rb[metric])}"
    return check


def grows_with_sigma(exp, var):
    def check(data):
        sig, val, _ = _sweep(data, exp, var, "sse")
        if sig.size < 3 or np.ptp(sig) == 0:
            return NA, "fewer than 3 sigma points"
        if np.ptp(val) == 0:
            return FAILS, f"SSE constant ({val[0]:.2f} m) over {sig.size} sigma points"
        rho, p = sps.spearmanr(sig, val)
        ok = bool(rho > 0 and p < 0.05)
        return (HOLDS if ok else FAILS), (f"Spearman rho {rho:.2f} (p = {p:.2g}) over {sig.size} points; "
                                          f"SSE {val[0]:.2f} m at sigma {sig[0]:g} -> {val[-1]:.2f} m at {sig[-1]:g}")
    return check


def collision_rate(exp, var, max_frac, strict=False):
    def check(data):
        _, _, rows = _sweep(data, exp, var, "sse")
        if not rows:
            return NA, f"no {exp}/{var} runs"
        k = sum(_coll(r) for r in rows)
        frac = k / len(rows)
        ok = frac == 1.0 if strict else frac <= max_frac
        where = [f"{r['sigma_pos']:g}" for r in rows if _coll(r)][:12]
        return (HOLDS if ok else FAILS), f"{var}: {k} of {len(rows)} sweep points collide" + (
            f" (sigma = {', '.join(where)}{' ...' if k > 12 else ''})" if k else "")
    return check


def hybrid_mdba_majority(data):
    got = {v: _sweep(data, "fig16", v, "mdba") for v in ("pid", "heuristic", "hybrid")}
    if any(g[0].size == 0 for g in got.values()) or len({g[0].size for g in got.values()}) != 1:
        return NA, "fig16 incomplete"
    h = got["hybrid"][1]
    wins = np.sum((h >= got["pid"][1]) & (h >= got["heuristic"][1]))
    return (HOLDS if wins > h.size / 2 else FAILS), f"hybrid MDBA largest at {wins} of {h.size} sigma points"


def zhang_vs_61(data):
    r = _one(data, "table7", "hybrid")
    if r is None:
        return NA, "no table7 run"
    ours, theirs = float(np.mean(r["mse"])), float(np.mean(paper.TABLE7["zhang61"]["mse"]))
    return (HOLDS if ours < theirs else FAILS), f"mean MSE ours {ours:.3g} m^2 vs [61] {theirs:.3g} m^2 (paper's figure)"


def h3_collision_no_worse(data):
    a, b = _one(data, "table8-collision", "h3"), _one(data, "table8-collision", "h2")
    if a is None or b is None:
        return NA, "table8-collision incomplete"
    ok = a["mdba"] >= b["mdba"] and a["danger_time_max"] <= b["danger_time_max"] and (not _coll(a) or _coll(b))
    return (HOLDS if ok else FAILS), (f"h3 MDBA {a['mdba']:.3f} m / danger {a['danger_time_max']:.2f} s / "
                                      f"collision {_coll(a)}; h2 {b['mdba']:.3f} m / {b['danger_time_max']:.2f} s / {_coll(b)}")


def h3_tracking_better(data):
    outs = [per_agent("table8-tracking", "h3", "h2", m)(data) for m in ("sse", "mse", "settling_time")]
    if any(s == NA for s, _ in outs):
        return NA, "table8-tracking incomplete"
    return (HOLDS if all(s == HOLDS for s, _ in outs) else FAILS), "; ".join(e for _, e in outs)


def h3_fewer_sweep_collisions(data):
    k = {v: sum(_coll(r) for r in _rows(data, "fig20", v)) for v in ("h2", "h3")}
    n = len(_rows(data, "fig20", "h3"))
    if n == 0 or not _rows(data, "fig20", "h2"):
        return NA, "fig20 incomplete"
    return (HOLDS if k["h3"] < k["h2"] else FAILS), f"collisions: h3 {k['h3']} of {n}, h2 {k['h2']} of {n} (paper 2 vs 20 of 101)"


def value_zero(data):
    sol = data.get("solver") or {}
    if not sol:
        return NA, "solver not run"
    vals = {h: sol[h]["value"] for h in ("h2", "h3") if h in sol}
    ok = all(abs(v) < 1e-9 for v in vals.values())
    return (HOLDS if ok else FAILS), ", ".join(f"{h}: {v:.6f}" for h, v in vals.items())


def seeds_hybrid_safer(data):
    k = {}
    for v in ("pid", "hybrid"):
        rows = _rows(data, "seeds", v)
        if len(rows) < 2:
            return NA, "fewer than 2 replicates"
        k[v] = wilson(sum(_coll(r) for r in rows), len(rows))
    ok = k["hybrid"][2] < k["pid"][1]
    ev = "; ".join(f"{v} collision rate {c[0]:.2f} [{c[1]:.2f}, {c[2]:.2f}]" for v, c in k.items())
    return (HOLDS if ok else FAILS), ev + " (Wilson 95 %; holds only if the intervals separate)"


CLAIMS: tuple[Claim, ...] = (
    Claim("T6-hybrid", "The hybrid avoids the collision in the swap", "Table 6", collision_is("table6", "hybrid", False)),
    Claim("T6-pid", "PID only collides", "Table 6", collision_is("table6", "pid", True)),
    Claim("T6-heuristic", "The simple heuristic collides", "Table 6", collision_is("table6", "heuristic", True)),
    Claim("T6-decpomdp", "Dec-POMDP only avoids the collision", "Table 6", collision_is("table6", "decpomdp", False)),
    Claim("T6-mdba", "The hybrid has the largest MDBA of the four methods", "Table 6", hybrid_best("mdba", lambda a, b: a >= b)),
    Claim("T6-danger", "The hybrid spends the least time in the danger zone", "Table 6",
          hybrid_best("danger_time_max", lambda a, b: a <= b)),
    Claim("F14-stints", "The hybrid's policy stints are short (< 1 s; paper 0.43 s)", "Fig. 14", short_stints),
    Claim("T5-sse", "Hybrid SSE < r_d for every agent", "Table 5", below_rd("table5", "hybrid", "paper-tracking")),
    Claim("T5-vs-dec", "Hybrid SSE smaller than Dec-POMDP only for every agent", "Table 5",
          per_agent("table5", "hybrid", "decpomdp", "sse")),
    Claim("T5-slower", "Hybrid settles slower than Dec-POMDP only (the trade-off)", "Table 5",
          per_agent("table5", "decpomdp", "hybrid", "settling_time")),
    Claim("F10-grow", "Tracking errors grow with sigma", "Fig. 10", grows_with_sigma("fig10", "hybrid")),
    Claim("F10-rd", "Tracking SSE stays < r_d for sigma up to 2 m", "Fig. 10", below_rd("fig10", "hybrid", "paper-tracking")),
    Claim("F11-rd", "SSE stays < r_d over the r_r sweep", "Fig. 11", below_rd("fig11", "hybrid", "paper-tracking")),
    Claim("F15-rare", "The hybrid collides at <= 2 % of the sigma points (paper: 2 of 101)", "Fig. 15",
          collision_rate("fig15", "hybrid", 2 / 101)),
    Claim("F15-rd", "Collision-scenario SSE < r_d for sigma <= 1.6 m", "Fig. 15",
          below_rd("fig15", "hybrid", "paper-collision", sigma_max=1.6)),
    Claim("F16-pid", "PID only collides at every sigma point", "Fig. 16", collision_rate("fig16", "pid", 1.0, strict=True)),
    Claim("F16-heuristic", "The heuristic collides at every sigma point", "Fig. 16",
          collision_rate("fig16", "heuristic", 1.0, strict=True)),
    Claim("F16-best", "The hybrid has the largest MDBA at most sigma points", "Fig. 16", hybrid_mdba_majority),
    Claim("T7-61", "Hybrid mean MSE below that of [61] on the Zhang flight", "Table 7", zhang_vs_61),
    Claim("F17-rd", "Zhang flight: SSE < r_d (formation kept)", "Fig. 17", below_rd("table7", "hybrid", "zhang")),
    Claim("F18-rd", "Zhang SSE stays < r_d for sigma up to 2 m", "Fig. 18", below_rd("fig18", "hybrid", "zhang")),
    Claim("T8-coll", "h = 3 no worse than h = 2 in collision avoidance", "Table 8", h3_collision_no_worse),
    Claim("T8-track", "h = 3 tracks better than h = 2 (SSE, MSE, settling, every agent)", "Table 8", h3_tracking_better),
    Claim("F20", "h = 3 collides at fewer sigma points than h = 2", "Fig. 20", h3_fewer_sweep_collisions),
    Claim("S51-value", "The optimised policy value is 0", "Sec. 5.1", value_zero),
    Claim("X-navfilter", "With a navigation filter (not the paper's raw fixes), tracking SSE stays < r_d up to 2 m",
          "beyond (Fig. 10, docs/findings.md 3(f))", below_rd("fig10", "hybrid-navfilter", "paper-tracking")),
    Claim("X-navfilter-zhang", "With a navigation filter, Zhang-flight SSE stays < r_d up to 2 m",
          "beyond (Fig. 18)", below_rd("fig18", "hybrid-navfilter", "zhang")),
    Claim("X-navfilter-swap", "With a navigation filter the hybrid collides at <= 2 % of the sigma points",
          "beyond (Fig. 15)", collision_rate("fig15", "hybrid-navfilter", 2 / 101)),
    Claim("X-seeds", "With the swap's symmetry broken, the hybrid collides less often than PID only",
          "beyond (Table 6 over seeds)", seeds_hybrid_safer),
)


def evaluate(data) -> list[dict]:
    out = []
    for c in CLAIMS:
        try:
            status, evidence = c.check(data)
        except (KeyError, TypeError, ValueError) as e:
            status, evidence = NA, f"check failed on this data: {type(e).__name__}: {e}"
        out.append({"id": c.id, "claim": c.text, "source": c.source, "status": status, "evidence": evidence})
    return out
