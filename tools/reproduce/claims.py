"""The paper's qualitative claims, each checked against our data (never against a tuned number).

``data`` is ``{experiment: {variant: [row, ...]}}`` with rows as read from runs.csv
(per-agent metrics are arrays), plus ``data["solver"]`` (solver.json). A check returns an
:class:`Outcome`: "holds" / "does not hold" judged only on flights in which the claim's event
took place (:mod:`.validity`: the swap flown, the formation formed, every agent settled, the
SSE window after the swap), "not tested" with the reason when it did not, "not evaluated"
when the data is missing. ``checked`` says what the validity check found. A claim over
several flights (a sweep, seeds, Table 6's four methods) in which some were not tested is
decided only if no outcome of the untested ones could change it (:func:`verdict`), else it is
"not tested" too.

Every claim names its methods (variant labels of specs.py). Claims about the paper's proposed
method (``proposed=True``) name it :data:`PROPOSED`; :func:`evaluate` puts a variant label in
its place (default "hybrid"), so the same claim can be judged for another method flown in the
same experiments (one more column of the report's claims table).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np
from scipy import stats as sps

from . import paper
from . import validity as V
from .stats import wilson
from .validity import R_D

HOLDS, FAILS, UNTESTED, NA = "holds", "does not hold", "not tested", "not evaluated"
PROPOSED = "<proposed>"          # placeholder for the proposed method's variant label
TABLE6 = ("pid", "heuristic", "decpomdp", "hybrid")   # the paper's four methods (variant labels)


class Outcome(NamedTuple):
    status: str
    evidence: str
    checked: str = ""            # what the validity check found


@dataclass(frozen=True)
class Claim:
    id: str
    text: str
    source: str
    check: Callable              # (data, proposed_label) -> Outcome
    requires: str                # the event the claim needs (validity check), in words
    proposed: bool = False       # about the proposed method (PROPOSED): re-judged per method


def _v(var, p):
    return p if var == PROPOSED else var


def _rows(data, exp, var):
    return list(data.get(exp, {}).get(var, []))


def _one(data, exp, var):
    r = _rows(data, exp, var)
    return r[0] if r else None


def _f(x, d=2):
    return np.array2string(np.asarray(x, float), precision=d, separator=", ") if np.ndim(x) else f"{float(x):.{d}f}"


def _coll(row) -> bool:
    return bool(row["collision"])


def _sorted(rows):
    return sorted(rows, key=lambda r: (r.get("rep") or 0, r["sigma_pos"]))


def _by_point(data, exp, variants):
    """{(rep, sigma_pos): {variant: row}} for the points every variant flew."""
    got = [{(r.get("rep") or 0, r["sigma_pos"]): r for r in _rows(data, exp, v)} for v in variants]
    common = set.intersection(*(set(g) for g in got)) if got else set()
    return {k: {v: g[k] for v, g in zip(variants, got)} for k in sorted(common)}


def _joined(checks) -> str:
    return "; ".join(dict.fromkeys(c.reason for c in checks))


def collision_is(exp, var, expected: bool):
    def check(data, p):
        v = _v(var, p)
        r = _one(data, exp, v)
        if r is None:
            return Outcome(NA, f"no {exp}/{v} run")
        c = V.swap(r)
        ev = f"{v}: MDBA {r['mdba']:.3f} m, collision {'yes' if _coll(r) else 'no'}"
        if not c:
            return Outcome(UNTESTED, ev + " (not the swap's encounter)", c.reason)
        return Outcome(HOLDS if _coll(r) == expected else FAILS, ev, c.reason)
    return check


def best_in_table6(metric, better, unit):        # better(a, b) -> bool: a at least as good as b
    def check(data, p):
        rows = {v: _one(data, "table6", v) for v in (p,) + tuple(m for m in TABLE6 if m != p)}
        if any(r is None for r in rows.values()):
            return Outcome(NA, "table6 incomplete")
        checks = {v: V.swap(r) for v, r in rows.items()}
        if not checks[p]:
            return Outcome(UNTESTED, checks[p].reason, checks[p].reason)
        tested = [v for v in rows if checks[v]]
        untested = [v for v in rows if not checks[v]]
        h = rows[p][metric]
        beaten = [v for v in tested if v != p and not better(h, rows[v][metric])]
        ev = ", ".join(f"{v} {rows[v][metric]:.3f}{unit}" + ("" if checks[v] else " (not tested)") for v in rows)
        if beaten:
            return Outcome(FAILS, f"{ev}; beaten by {', '.join(beaten)}", V.summary(checks))
        if untested:
            return Outcome(UNTESTED, f"{ev}; {p} best of the tested methods, {', '.join(untested)} could change that",
                           V.summary(checks))
        return Outcome(HOLDS, ev, V.summary(checks))
    return check


def short_stints(data, p):
    r = _one(data, "table6", "hybrid")
    if r is None:
        return Outcome(NA, "no table6/hybrid run")
    c = V.swap(r)
    m = float(np.nanmax(r["decpomdp_longest"]))
    ev = f"longest policy stint {m:.2f} s (paper {paper.FIG14['longest_s']} s), activations {_f(r['decpomdp_activations'], 0)}"
    if not c:
        return Outcome(UNTESTED, ev, c.reason)
    return Outcome(HOLDS if m < 1.0 else FAILS, ev, c.reason)


def verdict(holds_anyway: bool, fails_anyway: bool) -> str:
    """A claim over several flights, some of them not tested: "holds" / "does not hold" only if
    no outcome of the untested flights could change it, else "not tested"."""
    return HOLDS if holds_anyway else FAILS if fails_anyway else UNTESTED


def below_rd(exp, var, scen, sigma_max=None):
    def check(data, p):
        v = _v(var, p)
        rows = _rows(data, exp, v)
        if sigma_max is not None:
            rows = [r for r in rows if r["sigma_pos"] <= sigma_max + 1e-9]
        if not rows:
            return Outcome(NA, f"no {exp}/{v} runs")
        ok, bad = V.split(rows, V.steady)
        if not ok:
            return Outcome(UNTESTED, bad[0][1].reason, bad[0][1].reason)
        worst = max(float(np.nanmax(r["sse"])) for r in ok)
        n_bad = sum(float(np.nanmax(r["sse"])) >= R_D[scen] for r in ok)
        note = V.untested_note(bad, "sigma_pos" if len(rows) > 1 else None)
        return Outcome(verdict(n_bad == 0 and not bad, n_bad > 0),
                       f"max SSE {worst:.2f} m vs r_d = {R_D[scen]:g} m; {n_bad} of {len(ok)} tested runs at or "
                       f"above r_d{note}", V.steady(ok[0]).reason)
    return check


def per_agent(exp, a, b, metric):
    """Every agent's ``metric`` smaller in variant a than in b (flights formed; settling: every agent settled)."""
    gate = V.settled if metric == "settling_time" else V.formed

    def check(data, p):
        va, vb = _v(a, p), _v(b, p)
        ra, rb = _one(data, exp, va), _one(data, exp, vb)
        if ra is None or rb is None:
            return Outcome(NA, f"{exp} incomplete")
        ca, cb = gate(ra), gate(rb)
        ev = f"{metric}: {va} {_f(ra[metric])} vs {vb} {_f(rb[metric])}"
        if not (ca and cb):
            return Outcome(UNTESTED, ev, _joined(c for c in (ca, cb) if not c))
        ok = bool(np.all(np.asarray(ra[metric]) < np.asarray(rb[metric])))
        return Outcome(HOLDS if ok else FAILS, ev, _joined((ca, cb)))
    return check


def grows_with_sigma(exp, var):
    def check(data, p):
        v = _v(var, p)
        rows = sorted(_rows(data, exp, v), key=lambda r: r["sigma_pos"])
        sig = np.array([r["sigma_pos"] for r in rows])
        if sig.size < 3 or np.ptp(sig) == 0:
            return Outcome(NA, "fewer than 3 sigma points")
        c = V.formed(rows[0])
        if not c:
            return Outcome(UNTESTED, f"the noise-free flight: {c.reason}", c.reason)
        val = np.array([float(np.nanmax(r["sse"])) for r in rows])
        if np.ptp(val) == 0:
            return Outcome(FAILS, f"SSE constant ({val[0]:.2f} m) over {sig.size} sigma points", c.reason)
        rho, pv = sps.spearmanr(sig, val)
        ok = bool(rho > 0 and pv < 0.05)
        return Outcome(HOLDS if ok else FAILS, f"Spearman rho {rho:.2f} (p = {pv:.2g}) over {sig.size} points; SSE "
                       f"{val[0]:.2f} m at sigma {sig[0]:g} -> {val[-1]:.2f} m at {sig[-1]:g}", f"sigma = 0: {c.reason}")
    return check


def collision_rate(exp, var, max_frac, strict=False):
    """Collisions at <= max_frac of the sweep points (strict: at every point); a point whose swap
    was not flown counts either way (:func:`verdict`)."""
    def check(data, p):
        v = _v(var, p)
        rows = _sorted(_rows(data, exp, v))
        if not rows:
            return Outcome(NA, f"no {exp}/{v} runs")
        ok, bad = V.split(rows, V.swap)
        if not ok:
            return Outcome(UNTESTED, f"no point flew the swap: {bad[0][1].reason}", bad[0][1].reason)
        n, k, u = len(rows), sum(_coll(r) for r in ok), len(bad)
        if strict:
            status = verdict(k == len(ok) and u == 0, k < len(ok))
        else:
            status = verdict((k + u) / n <= max_frac, k / n > max_frac)
        where = [f"{r['sigma_pos']:g}" for r in ok if _coll(r)][:12]
        ev = f"{v}: {k} of {len(ok)} tested sweep points collide" + (
            f" (sigma = {', '.join(where)}{' ...' if k > 12 else ''})" if k else "")
        return Outcome(status, ev + V.untested_note(bad), f"swap flown at {len(ok)} of {n} points")
    return check


def _paired_swaps(data, exp, variants):
    """Points every variant flew, those where all of them flew the swap, and (row, Check) of the failures."""
    pts = _by_point(data, exp, variants)
    ok, bad = {}, []
    for key, rs in pts.items():
        checks = {v: V.swap(r) for v, r in rs.items()}
        if all(checks.values()):
            ok[key] = rs
        else:
            bad += [(rs[v], c) for v, c in checks.items() if not c]
    return pts, ok, bad


def mdba_majority(data, p):
    vs = (p,) + tuple(m for m in ("pid", "heuristic", "hybrid") if m != p)      # Fig. 16's methods
    pts, ok, bad = _paired_swaps(data, "fig16", vs)
    if not pts or any(not _rows(data, "fig16", v) for v in vs):
        return Outcome(NA, "fig16 incomplete")
    if not ok:
        return Outcome(UNTESTED, f"no sigma point where all of {', '.join(vs)} flew the swap: {bad[0][1].reason}",
                       bad[0][1].reason)
    wins = sum(all(rs[p]["mdba"] >= rs[v]["mdba"] for v in vs[1:]) for rs in ok.values())
    n, u = len(pts), len(pts) - len(ok)
    return Outcome(verdict(wins > n / 2, wins + u <= n / 2),
                   f"{p} MDBA largest at {wins} of {len(ok)} tested sigma points (of {n})" + V.untested_note(bad),
                   f"all of {', '.join(vs)} flew the swap at {len(ok)} of {n} points")


def zhang_vs_61(data, p):
    r = _one(data, "table7", p)
    if r is None:
        return Outcome(NA, f"no table7/{p} run")
    c = V.formed(r)
    ours, theirs = float(np.mean(r["mse"])), float(np.mean(paper.TABLE7["zhang61"]["mse"]))
    ev = f"mean MSE ours {ours:.3g} m^2 vs [61] {theirs:.3g} m^2 (paper's figure)"
    if not c:
        return Outcome(UNTESTED, ev, c.reason)
    return Outcome(HOLDS if ours < theirs else FAILS, ev, c.reason)


def h3_collision_no_worse(data, p):
    a, b = _one(data, "table8-collision", "h3"), _one(data, "table8-collision", "h2")
    if a is None or b is None:
        return Outcome(NA, "table8-collision incomplete")
    checks = {"h3": V.swap(a), "h2": V.swap(b)}
    ev = (f"h3 MDBA {a['mdba']:.3f} m / danger {a['danger_time_max']:.2f} s / collision {_coll(a)}; "
          f"h2 {b['mdba']:.3f} m / {b['danger_time_max']:.2f} s / {_coll(b)}")
    if not all(checks.values()):
        return Outcome(UNTESTED, ev, V.summary(checks))
    ok = a["mdba"] >= b["mdba"] and a["danger_time_max"] <= b["danger_time_max"] and (not _coll(a) or _coll(b))
    return Outcome(HOLDS if ok else FAILS, ev, V.summary(checks))


def h3_tracking_better(data, p):
    outs = [per_agent("table8-tracking", "h3", "h2", m)(data, p) for m in ("sse", "mse", "settling_time")]
    ev, checked = "; ".join(o.evidence for o in outs), "; ".join(dict.fromkeys(o.checked for o in outs if o.checked))
    if any(o.status == NA for o in outs):
        return Outcome(NA, "table8-tracking incomplete")
    if any(o.status == FAILS for o in outs):           # one part that fails decides
        return Outcome(FAILS, ev, checked)
    if any(o.status == UNTESTED for o in outs):
        return Outcome(UNTESTED, ev, checked)
    return Outcome(HOLDS, ev, checked)


def h3_fewer_sweep_collisions(data, p):
    pts, ok, bad = _paired_swaps(data, "fig20", ("h2", "h3"))
    if not pts:
        return Outcome(NA, "fig20 incomplete")
    if not ok:
        return Outcome(UNTESTED, f"no sigma point where h2 and h3 both flew the swap: {bad[0][1].reason}",
                       bad[0][1].reason)
    k = {v: sum(_coll(rs[v]) for rs in ok.values()) for v in ("h2", "h3")}
    u = len(pts) - len(ok)
    return Outcome(verdict(k["h3"] + u < k["h2"], k["h3"] >= k["h2"] + u),
                   f"collisions at the {len(ok)} tested points: h3 {k['h3']}, h2 {k['h2']} (paper 2 vs 20 of 101)"
                   + V.untested_note(bad), f"both flew the swap at {len(ok)} of {len(pts)} points")


def value_zero(data, p):
    sol = data.get("solver") or {}
    if not sol:
        return Outcome(NA, "solver not run")
    vals = {h: sol[h]["value"] for h in ("h2", "h3") if h in sol}
    ok = all(abs(v) < 1e-9 for v in vals.values())
    restarts = ", ".join(f"{h} {sol[h].get('restarts', '?')}" for h in vals)
    return Outcome(HOLDS if ok else FAILS, ", ".join(f"{h}: {v:.6f}" for h, v in vals.items()),
                   f"JESP restarts: {restarts} (no flight)")


def seeds_safer(data, p):
    """Wilson intervals of the collision rates separate; an untested seed counts either way."""
    got, notes = {}, []
    for v in ("pid", p):
        rows = _rows(data, "seeds", v)
        ok, bad = V.split(rows, V.swap)
        if len(ok) < 2:
            return Outcome(NA if len(rows) < 2 else UNTESTED, f"{v}: {len(ok)} of {len(rows)} seeds flew the swap"
                           + (f": {bad[0][1].reason}" if bad else ""), bad[0][1].reason if bad else "")
        got[v] = (sum(_coll(r) for r in ok), len(bad), len(rows))
        notes.append(f"{v}: swap flown in {len(ok)} of {len(rows)} seeds")
    (kp, up, np_), (kh, uh, nh) = got["pid"], got[p]
    holds = wilson(kh + uh, nh)[2] < wilson(kp, np_)[1]         # worst case for the claim
    fails = not wilson(kh, nh)[2] < wilson(kp + up, np_)[1]     # best case for the claim
    ev = "; ".join(f"{v} collision rate {c[0]:.2f} [{c[1]:.2f}, {c[2]:.2f}]"
                   for v, c in ((v, wilson(got[v][0], got[v][2] - got[v][1])) for v in got))
    return Outcome(verdict(holds, fails), ev + " (Wilson 95 %; holds only if the intervals separate)", "; ".join(notes))


P = PROPOSED
SWAP, FORMED, SETTLED, STEADY = ("swap flown", "flights formed", "every agent settled", "SSE window after the swap")
CLAIMS: tuple[Claim, ...] = (
    Claim("T6-hybrid", "The hybrid avoids the collision in the swap", "Table 6", collision_is("table6", P, False), SWAP, True),
    Claim("T6-pid", "PID only collides", "Table 6", collision_is("table6", "pid", True), SWAP),
    Claim("T6-heuristic", "The simple heuristic collides", "Table 6", collision_is("table6", "heuristic", True), SWAP),
    Claim("T6-decpomdp", "Dec-POMDP only avoids the collision", "Table 6", collision_is("table6", "decpomdp", False), SWAP),
    Claim("T6-mdba", "The hybrid has the largest MDBA of the four methods", "Table 6",
          best_in_table6("mdba", lambda a, b: a >= b, " m"), SWAP, True),
    Claim("T6-danger", "The hybrid spends the least time in the danger zone", "Table 6",
          best_in_table6("danger_time_max", lambda a, b: a <= b, " s"), SWAP, True),
    Claim("F14-stints", "The hybrid's policy stints are short (< 1 s; paper 0.43 s)", "Fig. 14", short_stints, SWAP),
    Claim("T5-sse", "Hybrid SSE < r_d for every agent", "Table 5", below_rd("table5", P, "paper-tracking"), STEADY, True),
    Claim("T5-vs-dec", "Hybrid SSE smaller than Dec-POMDP only for every agent", "Table 5",
          per_agent("table5", P, "decpomdp", "sse"), FORMED, True),
    Claim("T5-slower", "Hybrid settles slower than Dec-POMDP only (the trade-off)", "Table 5",
          per_agent("table5", "decpomdp", P, "settling_time"), SETTLED, True),
    Claim("F10-grow", "Tracking errors grow with sigma", "Fig. 10", grows_with_sigma("fig10", P), "noise-free flight formed", True),
    Claim("F10-rd", "Tracking SSE stays < r_d for sigma up to 2 m", "Fig. 10", below_rd("fig10", P, "paper-tracking"),
          STEADY, True),
    Claim("F11-rd", "SSE stays < r_d over the r_r sweep", "Fig. 11", below_rd("fig11", P, "paper-tracking"), STEADY, True),
    Claim("F15-rare", "The hybrid collides at <= 2 % of the sigma points (paper: 2 of 101)", "Fig. 15",
          collision_rate("fig15", P, 2 / 101), SWAP, True),
    Claim("F15-rd", "Collision-scenario SSE < r_d for sigma <= 1.6 m", "Fig. 15",
          below_rd("fig15", P, "paper-collision", sigma_max=1.6), STEADY, True),
    Claim("F16-pid", "PID only collides at every sigma point", "Fig. 16", collision_rate("fig16", "pid", 1.0, strict=True),
          SWAP),
    Claim("F16-heuristic", "The heuristic collides at every sigma point", "Fig. 16",
          collision_rate("fig16", "heuristic", 1.0, strict=True), SWAP),
    Claim("F16-best", "The hybrid has the largest MDBA at most sigma points", "Fig. 16", mdba_majority, SWAP, True),
    Claim("T7-61", "Hybrid mean MSE below that of [61] on the Zhang flight", "Table 7", zhang_vs_61, FORMED, True),
    Claim("F17-rd", "Zhang flight: SSE < r_d (formation kept)", "Fig. 17", below_rd("table7", P, "zhang"), STEADY, True),
    Claim("F18-rd", "Zhang SSE stays < r_d for sigma up to 2 m", "Fig. 18", below_rd("fig18", P, "zhang"), STEADY, True),
    Claim("T8-coll", "h = 3 no worse than h = 2 in collision avoidance", "Table 8", h3_collision_no_worse, SWAP),
    Claim("T8-track", "h = 3 tracks better than h = 2 (SSE, MSE, settling, every agent)", "Table 8", h3_tracking_better,
          f"{FORMED}; {SETTLED}"),
    Claim("F20", "h = 3 collides at fewer sigma points than h = 2", "Fig. 20", h3_fewer_sweep_collisions, SWAP),
    Claim("S51-value", "The optimised policy value is 0", "Sec. 5.1", value_zero, "the solver ran (no flight)"),
    Claim("X-navfilter", "With a navigation filter (not the paper's raw fixes), tracking SSE stays < r_d up to 2 m",
          "beyond (Fig. 10, docs/findings.md 3(f))", below_rd("fig10", "hybrid-navfilter", "paper-tracking"), STEADY),
    Claim("X-navfilter-zhang", "With a navigation filter, Zhang-flight SSE stays < r_d up to 2 m",
          "beyond (Fig. 18)", below_rd("fig18", "hybrid-navfilter", "zhang"), STEADY),
    Claim("X-navfilter-swap", "With a navigation filter the hybrid collides at <= 2 % of the sigma points",
          "beyond (Fig. 15)", collision_rate("fig15", "hybrid-navfilter", 2 / 101), SWAP),
    Claim("X-seeds", "With the swap's symmetry broken, the hybrid collides less often than PID only",
          "beyond (Table 6 over seeds)", seeds_safer, SWAP, True),
    Claim("S56-guideline", "At the guideline's 10 % loss and 5 ms delay the swap never collides", "Sec. 5.6",
          collision_rate("guideline", P, 0.0), SWAP, True),
)


def evaluate(data, proposed: str = "hybrid") -> list[dict]:
    """Every claim judged on ``data``; claims about the proposed method use the variant ``proposed``."""
    out = []
    for c in CLAIMS:
        try:
            o = c.check(data, proposed)
        except (KeyError, TypeError, ValueError) as e:
            o = Outcome(NA, f"check failed on this data: {type(e).__name__}: {e}")
        out.append({"id": c.id, "claim": c.text, "source": c.source, "status": o.status, "evidence": o.evidence,
                    "requires": c.requires, "checked": o.checked, "proposed": c.proposed,
                    "method": proposed if c.proposed else None})
    return out
