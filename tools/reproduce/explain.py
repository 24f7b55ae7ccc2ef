"""Explanations of the differences from the paper, each printed only when the data shows it.

Every entry tests a condition on our rows (so an explanation disappears when the system
changes) and points to the measured finding in the project docs (docs/metrics.md,
docs/model.md) rather than guessing.
"""
from __future__ import annotations

import numpy as np

from . import paper
from . import validity as V


def _row(data, exp, var):
    r = data.get(exp, {}).get(var, [])
    return r[0] if r else None


def _status(claims, cid):
    return next((c["status"] for c in claims if c["id"] == cid), None)


def explain(data, claims) -> list[str]:
    out = []
    h = _row(data, "table6", "hybrid")
    if h is not None and h["collision"]:
        sse = np.atleast_1d(h["sse"])
        mirror = sse.size >= 3 and abs(sse[0] - sse[2]) < 1e-3 * max(1.0, abs(sse[0]))
        seeds = data.get("seeds", {}).get("hybrid", [])
        k = sum(bool(r["collision"]) for r in seeds)
        out.append(
            f"**The hybrid collides in the noise-free swap (MDBA {h['mdba']:.3f} m; paper {paper.TABLE6['hybrid']['mdba']} m, "
            "no collision).** " + (
                f"Agents 1 and 3 stay mirror images (SSE {sse[0]:.4f} vs {sse[2]:.4f} m): the places, the start and "
                "the policy trees are mirror-symmetric, so both reach the axis at the same instant whatever the "
                "policy does (docs/metrics.md, finding 1). " if mirror else "") + (
                f"With the symmetry broken (sigma_psi = 1e-3 rad) the hybrid collided in {k} of {len(seeds)} seeds. "
                if seeds else ""))
    d = _row(data, "table5", "decpomdp")
    if d is not None and float(np.nanmax(d["sse"])) > 10 * max(paper.TABLE5["decpomdp"]["sse"]):
        out.append(f"**Dec-POMDP only never tracks (SSE up to {float(np.nanmax(d['sse'])):.3g} m; paper 1.68-2.53 m).** "
                   "The shipped policies are open-loop in effect (each agent plays one action at every node, "
                   "docs/metrics.md finding 1): integrated accelerations with no feedback drift away; the paper's "
                   "[17] baseline had its own tuned policy.")
    for exp, cid in (("fig10", "F10-rd"), ("fig15", "F15-rd"), ("fig18", "F18-rd")):
        rows = sorted(data.get(exp, {}).get("hybrid", []), key=lambda r: r["sigma_pos"])
        if _status(claims, cid) != "does not hold" or not rows:
            continue
        r_d = 60.0 if exp == "fig18" else 7.0
        bad = [r["sigma_pos"] for r in rows if float(np.nanmax(r["sse"])) >= r_d]
        if rows[0]["sigma_pos"] == 0 and float(np.nanmax(rows[0]["sse"])) >= r_d:
            out.append(f"**{exp}: SSE is above r_d = {r_d:g} m already at sigma = 0** "
                       f"({float(np.nanmax(rows[0]['sse'])):.1f} m): the noise-free flight itself ends outside the "
                       "margin (for a shortened flight the SSE window may still hold a reference manoeuvre), so "
                       "the sweep cannot stay inside it.")
        elif exp == "fig18":
            out.append(f"**fig18: SSE leaves r_d from sigma = {bad[0]:g} m** (paper: inside up to 2 m); the Zhang "
                       "branch is PI only (no D term), so here the noise enters through the heading and e_d errors.")
        else:
            out.append(f"**{exp}: SSE leaves r_d from sigma = {bad[0]:g} m** (paper: inside r_d up to 2 m). The D terms "
                       "(K_Dv = 1, K_Dw = 3, filter N = 100/s) differentiate a fresh GPS sample every step; the saturated "
                       "command noise is rectified into a speed bias by the airframe's asymmetric acceleration limits "
                       "(docs/metrics.md finding 3). The paper does not give its noise model or sample rate.")
    for v in ("pid", "heuristic", "decpomdp", "hybrid"):
        r = _row(data, "table6", v)
        c = None if r is None else V.swap(r)
        if c is None or c.ok or "never came within" not in c.reason:
            continue
        out.append(f"**{v} never flew the swap** (MDBA {r['mdba']:.2f} m, {c.reason.split(': ', 1)[-1]}), so Table 6's "
                   f"claims about it read \"not tested\"." + (
                       " An agent whose new place lies abeam or behind has e_d <= 0, and Algorithm 1 (lines 25-26) then "
                       "drops the psi_e term: from a fleet at or ahead of its places PID only never turns toward the "
                       "new ones (docs/findings.md §7, the abeam stall)." if v == "pid" else ""))
    t8 = [_row(data, "table8-collision", v) for v in ("h2", "h3")] + [_row(data, "table8-tracking", v) for v in ("h2", "h3")]
    if all(r is not None for r in t8) and abs(t8[0]["mdba"] - t8[1]["mdba"]) < 1e-9 and \
            np.allclose(t8[2]["sse"], t8[3]["sse"], rtol=0, atol=1e-9, equal_nan=True):
        out.append("**h = 2 and h = 3 fly identical flights** (same MDBA and SSE to 1e-9): both shipped policies "
                   "take the same root actions and, restarted at each horizon, the same sequence in flight "
                   "(docs/metrics.md finding 1). The paper's Table 8 difference cannot appear with these policies.")
    if _status(claims, "S51-value") == "does not hold":
        s = data.get("solver", {})
        out.append("**The optimised value is not 0**: " + ", ".join(f"{k} {v['value']:.4f}" for k, v in sorted(s.items()))
                   + " (JESP; docs/model.md: GMAA*-ICE and brute force agree at h = 2, 3). Under R(s) with b0 = state 0 "
                   "no policy reaches 0 at h = 2; we do not know what the paper's figure measures.")
    t = _row(data, "table5", "hybrid")
    if t is not None:
        st = np.atleast_1d(t["settling_time"])
        out.append(f"**Settling times** ({', '.join('not settled' if not np.isfinite(x) else f'{x:.1f} s' for x in st)}; "
                   "paper 85.5 / 50.0 / 87.8 s) depend on two choices the paper does not state: the settling band "
                   "(scenario [metrics] settle_band, 2 m) and the initial positions (the scenario's fleet; the formation places in the tiny profile). "
                   "Neither was tuned to the paper's number.")
    s = data.get("solver", {})
    if s:
        out.append("**Solver time** is ours (Python DP-JESP, all restarts and per restart) on a shared 2-core machine "
                   "vs MADP's C++ JESP on an i5 2.3 GHz; restart counts differ (the paper does not give its own), "
                   "so only the order of magnitude compares.")
    return out
