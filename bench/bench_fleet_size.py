"""Cost of the safe default against fleet size (docs/fleet.md, "Fleets beyond ten"), against the
paper-literal PID in the same process.

    OMP_NUM_THREADS=1 python3 bench/bench_fleet_size.py                      # a table
    OMP_NUM_THREADS=1 python3 bench/bench_fleet_size.py --json
    OMP_NUM_THREADS=1 python3 bench/bench_fleet_size.py --ns 10,20,50 --plot cost.png

Each N flies the campaign's mirror swap (tools/campaign/plan.py, places 20 m apart, ideal link,
no noise) for ``--duration`` simulated seconds, best of ``--repeat``; printed: wall time, real-time
factor and the cost per agent step (wall / (guidance steps x N)), for the safe default and for
PID, whose per-agent work does not depend on N beyond its N - 1 peer reports. Every agent
considers every peer (no neighbour culling), so the safe default's cost per agent step grows
like N. Nothing here is a test; nothing is gated on time.
"""
from __future__ import annotations

import argparse
import json

from bench_safe import flight  # bench/, the script's folder: best of repeat, compiled first


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ns", default="3,5,10,20,30,50", help="fleet sizes, comma separated (default 3,5,10,20,30,50)")
    p.add_argument("--duration", type=float, default=120.0, help="simulated seconds per flight (default 120)")
    p.add_argument("--repeat", type=int, default=2, help="flights per case, the best counts (default 2)")
    p.add_argument("--plot", default=None, help="write the cost per agent step against N to this PNG")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    a = p.parse_args(argv)
    try:
        ns = [int(x) for x in a.ns.split(",")]
        if any(n < 2 or n > 63 for n in ns):
            raise ValueError
    except ValueError:
        p.error(f"--ns {a.ns!r}: expected fleet sizes 2..63, comma separated")
    from tools.campaign.plan import Flight, scenario

    rows = []
    for n in ns:
        scn = scenario(Flight(n, "mirror", 0, "ideal", "decpomdp")).override(
            {"duration": a.duration, "sensors.nav_filter": "none"})
        steps = int(round(a.duration / scn.guidance_dt))
        row = {"n": n}
        for method in ("safe", "pid"):
            s = flight(scn, method, a.repeat)["seconds"]
            row[method] = {"seconds": round(s, 4), "realtime_x": round(a.duration / s, 1),
                           "us_per_agent_step": round(s / (steps * n) * 1e6, 3)}
        row["ratio"] = round(row["safe"]["seconds"] / row["pid"]["seconds"], 2)
        rows.append(row)
        if not a.json:
            print(f"N = {n:2d}  safe {row['safe']['seconds'] * 1e3:8.1f} ms {row['safe']['realtime_x']:7.0f}x "
                  f"{row['safe']['us_per_agent_step']:6.2f} us/agent step | pid {row['pid']['seconds'] * 1e3:8.1f} ms "
                  f"{row['pid']['us_per_agent_step']:6.2f} us/agent step | safe / pid {row['ratio']}x", flush=True)
    if a.plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(6, 4))
        for method, mk in (("safe", "s-"), ("pid", "o--")):
            ax.plot([r["n"] for r in rows], [r[method]["us_per_agent_step"] for r in rows], mk, label=method)
        ax.set_xlabel("agents N")
        ax.set_ylabel("us per agent step (one core)")
        ax.set_title(f"cost per agent step, {a.duration:g} s flights")
        ax.grid(alpha=0.3)
        ax.legend()
        fig.tight_layout()
        fig.savefig(a.plot, dpi=120)
    if a.json:
        print(json.dumps({"duration": a.duration, "rows": rows}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
