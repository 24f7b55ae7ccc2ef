"""The campaign's report: rates with Wilson 95 % intervals per N, per link, per kind and per
sense, against the goals, a figure, REPORT.md and summary.json."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from tools.reproduce.stats import wilson

GOALS = {"below_rs": ("flights below r_s", "0"),
         "below_rp": ("flights below r_p", "0 (Wilson upper bound <= 3.7e-4 per flight with >= 10,000 flights)"),
         "reformed": ("re-formed within 60 s", ">= 99 %")}


def rates(rows: list[dict], by: tuple[str, ...]) -> list[dict]:
    """Per group of ``by``: flights and, for each goal, (k, rate, low, high)."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in by), []).append(r)
    out = []
    for key in sorted(groups):
        g = groups[key]
        item = {**dict(zip(by, key)), "flights": len(g)}
        for name in GOALS:
            k = int(sum(int(r[name]) for r in g))
            p, lo, hi = wilson(k, len(g))
            item[name] = {"k": k, "rate": p, "low": lo, "high": hi}
        item["mdba_min"] = float(min(r["mdba"] for r in g))
        item["infeasible_flights"] = int(sum(1 for r in g if r.get("infeasible_fraction", 0.0) > 0.0))
        rt = [r["reform_time"] for r in g if math.isfinite(r["reform_time"])]
        item["reform_median"] = float(np.median(rt)) if rt else None
        st = [r["stale_fraction"] for r in g if math.isfinite(r.get("stale_fraction", math.nan))]
        hz = [r["heard_hz"] for r in g if math.isfinite(r.get("heard_hz", math.nan))]
        item["stale_fraction"] = float(np.mean(st)) if st else None        # peers out of N_i, of every view
        item["heard_hz"] = float(np.mean(hz)) if hz else None              # reports heard per peer and second
        out.append(item)
    return out


def verdicts(rows: list[dict]) -> dict:
    """Each goal over every flight: holds / does not hold, with the interval."""
    n = len(rows)
    out = {}
    for name in GOALS:
        k = int(sum(int(r[name]) for r in rows))
        p, lo, hi = wilson(k, n)
        if name == "below_rs":           # 0 of n; "< 1e-3 at 95 %" needs n >= ~3000 flights
            out[name] = {"k": k, "n": n, "rate": p, "high": hi, "holds": k == 0, "bound_below_1e-3": hi < 1e-3}
        elif name == "below_rp":
            out[name] = {"k": k, "n": n, "rate": p, "high": hi, "holds": k == 0, "bound_below_3.7e-4": hi <= 3.7e-4}
        else:
            out[name] = {"k": k, "n": n, "rate": p, "low": lo, "holds": p >= 0.99}
    return out


def _fmt(c) -> str:
    return f"{c['k']} ({100 * c['rate']:.1f} % [{100 * c['low']:.1f}, {100 * c['high']:.1f}])"


def table(groups: list[dict], by: tuple[str, ...]) -> list[str]:
    head = " | ".join(by) + (" | flights | below r_s | below r_p | re-formed in 60 s | min distance (m) | "
                             "re-form median (s) | filter infeasible (flights)")
    lines = ["| " + head + " |", "|" + "---|" * (len(by) + 7)]
    for g in groups:
        med = "n/a" if g["reform_median"] is None else f"{g['reform_median']:.1f}"
        lines.append("| " + " | ".join(str(g[k]) for k in by) + f" | {g['flights']} | {_fmt(g['below_rs'])} | "
                     f"{_fmt(g['below_rp'])} | {_fmt(g['reformed'])} | {g['mdba_min']:.2f} | {med} | "
                     f"{g['infeasible_flights']} |")
    return lines


def figure(rows: list[dict], path: Path) -> None:
    """Rates below r_p and re-formed within 60 s per N, one line per sense, 95 % intervals."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for sense, mk in (("rules", "o"), ("decpomdp", "s")):
        g = rates([r for r in rows if r["sense"] == sense], ("n",))
        if not g:
            continue
        n = np.array([x["n"] for x in g], float)
        for ax, name in zip(axes[:2], ("below_rp", "reformed")):
            p = np.array([x[name]["rate"] for x in g])
            lo = np.array([x[name]["low"] for x in g])
            hi = np.array([x[name]["high"] for x in g])
            ax.errorbar(n + (0.08 if sense == "decpomdp" else -0.08), 100 * p, yerr=100 * np.stack([p - lo, hi - p]),
                        marker=mk, capsize=3, label=f"sense: {sense}")
        axes[2].plot(n, [x["mdba_min"] for x in g], marker=mk, label=f"sense: {sense}")
    axes[0].axhline(0.0, color="r", lw=0.8, ls="--", label="goal 0")
    axes[1].axhline(99.0, color="r", lw=0.8, ls="--", label="goal 99 %")
    axes[2].axhline(5.0, color="r", lw=0.8, ls="--", label="r_p")
    axes[2].axhline(3.0, color="k", lw=0.8, ls=":", label="r_s")
    for ax, title, yl in zip(axes, ("flights below r_p", "re-formed within 60 s", "smallest distance"),
                             ("% of flights", "% of flights", "m")):
        ax.set_title(title)
        ax.set_xlabel("agents N")
        ax.set_ylabel(yl)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write(rows: list[dict], out: Path, meta: dict) -> dict:
    """REPORT.md, summary.json and figures/campaign.png; returns the summary."""
    out = Path(out)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    summary = {"flights": len(rows), "verdicts": verdicts(rows), "meta": meta,
               "by_n": rates(rows, ("n",)), "by_link": rates(rows, ("link",)), "by_kind": rates(rows, ("kind",)),
               "by_sense": rates(rows, ("sense",)), "by_sigma": rates(rows, ("sigma_pos",)),
               "by_n_sense": rates(rows, ("n", "sense"))}
    if rows:
        figure(rows, out / "figures" / "campaign.png")
    lines = ["# Safety campaign (docs/safety.md)", "",
             f"{len(rows)} flights; profile {meta.get('profile')}; the safe method, navigation filter on; "
             "rates with Wilson 95 % intervals.", "", "| goal | flights | measured | holds? |", "|---|---|---|---|"]
    for name, (what, goal) in GOALS.items():
        v = summary["verdicts"][name]
        lines.append(f"| {what}: {goal} | {v['n']} | {v['k']} ({100 * v['rate']:.2f} %) | "
                     f"{'yes' if v['holds'] else 'no'} |")
    for title, key, by in (("Per N", "by_n", ("n",)), ("Per link", "by_link", ("link",)),
                           ("Per situation", "by_kind", ("kind",)), ("Per sense", "by_sense", ("sense",)),
                           ("Per noise", "by_sigma", ("sigma_pos",)), ("Per N and sense", "by_n_sense", ("n", "sense"))):
        lines += ["", f"## {title}", ""] + table(summary[key], by)
    radio = [g for g in summary["by_link"] if g.get("heard_hz") is not None and str(g["link"]).startswith(("csma", "aloha"))]
    if radio:                            # the shared channel's flights (tools/sim/radio.py)
        lines += ["", "## The radio (per link)", "", "| link | reports heard per peer (Hz) | peer views out of N_i |",
                  "|---|---|---|"]
        lines += [f"| {g['link']} | {g['heard_hz']:.1f} | {100 * g['stale_fraction']:.1f} % |"
                  for g in summary["by_link"] if g.get("heard_hz") is not None]
    lines += ["", "![campaign](figures/campaign.png)", ""]
    (out / "REPORT.md").write_text("\n".join(lines))
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
    return summary
