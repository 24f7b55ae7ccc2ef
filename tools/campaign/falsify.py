"""``safety-campaign --falsify``: search the scenario space for the flight with the smallest 3-D
separation (docs/safety.md, "The falsifier").

Monte Carlo samples the cases it was told to; a falsifier hunts for the worst one. The
optimiser is the **cross-entropy method** (as adaptive stress testing of ACAS X, Lee,
Kochenderfer et al.; S-TaLiRo and Breach falsify cyber-physical systems the same way with a
robustness metric and a global optimiser). It suits this space: mixed discrete and continuous
dimensions (N, the permutation, the start, which agent is partitioned, the sense) with no
gradient and a noisy objective, and each generation is a batch of independent flights that the
campaign's executor (local processes or Dask) flies in parallel. Generation g draws ``pop``
cases from the current sampling distribution (categorical dimensions: probabilities;
continuous: a clipped normal; the permutation: normal keys, sorted), flies them, keeps the
``elite`` fraction with the smallest 3-D separation and refits the distribution to them
(smoothed, with a floor on every spread, so it keeps exploring).

Everything a case needs is in its row of ``falsify.csv`` (appended and fsync'ed as flights
finish; a run started again with the same arguments replays the stored generations and goes
on). The worst cases are written as scenario files that reproduce them (``fleet-sim FILE``),
with ``summary.json`` and ``figures/falsify.png``.

Variants (``--variant``): ``default`` (the safe guidance as shipped); ``hybrid`` (the paper's
pipeline); ``layers-off`` (the safe guidance without its planned layers, partitions made likely);
``dsafe-rp`` (the barrier's distance at r_p, no margin); ``silent-off`` (a peer unheard past
``max_age`` dropped instead of predicted on its planned place); ``faults`` (the default, every
aircraft's ADS-B at 2 Hz, and the search space widened by :data:`FAULT_CATS` and
:data:`FAULT_CONTS`: a killed-and-restarted or frozen agent, an intruder heard by ADS-B only, or
one aircraft flying the PID guidance, no filter of ours);
``faults-braking`` (the same search, traffic kept by the braking-distance barrier alone: no
collision cone, no vertical step, predicted on a straight line); ``wind`` (the default's search
in wind, :data:`WIND_CATS` and :data:`WIND_CONTS`: 0-15 m/s from anywhere, turbulence none,
light or moderate: the envelope); ``wind-moderate`` (its roughest level alone); ``wind-severe``
(the same in severe turbulence, outside the envelope); ``wind-spacing-off``,
``wind-layers-open`` and ``wind-stale-open`` (``wind-moderate`` without the rough-air spacing,
without the kept layers of unheard movers, without the plan replacing grown stale reports: the
rules measured side by side); ``scale`` (the default's search over fleets of 11 to 50,
:data:`SCALE_N`).
"""
from __future__ import annotations

import csv
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

N_MAX = 10
#: categorical dimensions: name -> options
CATS = {"n": tuple(range(3, N_MAX + 1)), "start": ("places", "abreast"), "bursts": (0, 1),
        "part": tuple(range(0, N_MAX + 1)), "sense": ("rules", "decpomdp")}
#: continuous dimensions: name -> (low, high)
CONTS = {"t_change": (10.0, 150.0), "sigma_pos": (0.0, 5.0), "sigma_psi": (0.0, 0.01), "loss": (0.0, 0.3),
         "delay": (0.0, 0.1), "part_t0": (-20.0, 20.0), **{f"key{k}": (-3.0, 3.0) for k in range(N_MAX)}}
VARIANTS = {"default": {}, "hybrid": {"guidance.method": "hybrid"},
            "layers-off": {"safety.layers": False}, "dsafe-rp": {"safety.d_safe": 5.0},
            "silent-off": {"safety.predict_silent": False}, "faults": {"network.adsb_rate": 2.0},
            "wind": {}, "wind-moderate": {}, "wind-severe": {"safety.envelope": False},
            "wind-spacing-off": {"safety.rough_air": False}, "wind-layers-open": {"safety.layer_keep": False},
            "wind-stale-open": {"safety.stale_plan": False},
            "faults-braking": {"network.adsb_rate": 2.0, "safety.traffic_cone": False, "safety.traffic_vertical": False,
                               "safety.predict_turn": False},
            "scale": {}}
#: the ``scale`` variant searches fleets of 11 to 50 (docs/fleet.md, "Fleets beyond ten"): its
#: sizes, who may be partitioned, and a permutation key per aircraft
SCALE_N = (11, 13, 16, 20, 25, 30, 40, 50)
#: the variants searching the faults' space too
FAULT_VARIANTS = ("faults", "faults-braking")
#: the ``wind`` variant's further dimensions: a mean wind of ``wind_speed`` m/s from ``wind_from``
#: deg and a Dryden turbulence level (simplant/wind.py)
WIND_CATS = {"turbulence": ("none", "light", "moderate", "severe")}
#: the turbulence levels each wind variant searches: ``wind`` the safe guidance's envelope (up to
#: moderate, docs/safety.md "Rough air"), ``wind-moderate`` its roughest level alone,
#: ``wind-severe`` severe turbulence alone (outside it)
WIND_LEVELS = {"wind": ("none", "light", "moderate"), "wind-moderate": ("moderate",), "wind-severe": ("severe",),
               "wind-spacing-off": ("moderate",), "wind-layers-open": ("moderate",), "wind-stale-open": ("moderate",)}
WIND_CONTS = {"wind_speed": (0.0, 15.0), "wind_from": (0.0, 360.0)}
#: the ``faults`` variant's further dimensions: a fault of one agent's process (kill, restarted
#: ``fault_s`` later; freeze for ``fault_s``) at ``t_change + fault_t``, an intruder heard by
#: ADS-B only (1 Hz) passing the leader then (at least :data:`INTRUDER_LEAD` s into the flight)
#: at ``int_miss`` m, ``int_alt`` m above the fleet, turning at ``int_turn`` deg/s (0: a straight
#: line; 12 deg/s at 40 m/s: an orbit of 190 m radius), or one aircraft flying the PID guidance
INTRUDER_LEAD = 30.0   #: s: an intruder passes no earlier than this: first heard >= 750 m away (ADS-B is heard for tens of km)
FAULT_CATS = {"fault": ("none", "kill", "freeze", "intruder", "pid"), "fault_agent": tuple(range(1, N_MAX + 1))}
FAULT_CONTS = {"fault_t": (-20.0, 20.0), "fault_s": (5.0, 20.0), "int_angle": (-180.0, 180.0), "int_speed": (25.0, 60.0),
               "int_alt": (-10.0, 10.0), "int_miss": (-20.0, 20.0), "int_turn": (-12.0, 12.0)}
FIELDS = ("gen", "idx", "seed", "case", "min_distance", "wall_s")


#: the fleet sizes a variant may fly (the paper's pipeline solves its joint Dec-POMDP for each N,
#: minutes beyond N = 6, docs/model.md: the search keeps to N <= 5 there)
N_ALLOWED = {"hybrid": (3, 4, 5)}


@dataclass
class Sampler:
    """The cross-entropy method's sampling distribution (module docstring)."""
    probs: dict
    mean: dict
    std: dict
    mask: dict
    cats: dict
    conts: dict

    @classmethod
    def initial(cls, variant: str) -> "Sampler":
        cats, conts = dict(CATS), dict(CONTS)
        if variant in FAULT_VARIANTS:
            cats.update(FAULT_CATS)
            conts.update(FAULT_CONTS)
        if variant in WIND_LEVELS:
            cats.update(WIND_CATS)
            conts.update(WIND_CONTS)
        mask = {k: np.ones(len(v), bool) for k, v in cats.items()}
        if variant in WIND_LEVELS:
            mask["turbulence"] = np.isin(np.array(WIND_CATS["turbulence"]), WIND_LEVELS[variant])
        if variant == "scale":
            cats.update({"n": SCALE_N, "part": tuple(range(0, SCALE_N[-1] + 1))})
            conts.update({f"key{k}": (-3.0, 3.0) for k in range(SCALE_N[-1])})
            mask = {k: np.ones(len(v), bool) for k, v in cats.items()}
        if variant in N_ALLOWED:
            mask["n"] = np.isin(np.array(CATS["n"]), N_ALLOWED[variant])
        probs = {k: mask[k] / mask[k].sum() for k in cats}
        if variant in ("layers-off", "silent-off"):      # partitions made likely
            probs["part"] = np.r_[0.1, np.full(N_MAX, 0.9 / N_MAX)]
        mean = {k: 0.5 * (lo + hi) for k, (lo, hi) in conts.items()}
        std = {k: 0.5 * (hi - lo) for k, (lo, hi) in conts.items()}
        return cls(probs, mean, std, mask, cats, conts)

    def draw(self, rng: np.random.Generator) -> dict:
        CATS, CONTS = self.cats, self.conts
        case = {k: CATS[k][int(rng.choice(len(CATS[k]), p=self.probs[k]))] for k in CATS}
        for k, (lo, hi) in CONTS.items():
            case[k] = float(np.clip(rng.normal(self.mean[k], self.std[k]), lo, hi))
        return case

    def refit(self, elites: list[dict], smooth: float = 0.7) -> None:
        """Move the distribution toward the elite cases (smoothed; spreads floored at 5 % of
        the range and categorical probabilities at 1 %)."""
        CATS, CONTS = self.cats, self.conts
        for k, opts in CATS.items():
            f = np.array([sum(1 for e in elites if e[k] == o) for o in opts], float) / max(len(elites), 1)
            p = smooth * f + (1 - smooth) * self.probs[k]
            p = np.where(self.mask[k], np.maximum(p, 0.01), 0.0)
            self.probs[k] = p / p.sum()
        for k, (lo, hi) in CONTS.items():
            x = np.array([e[k] for e in elites], float)
            self.mean[k] = smooth * float(x.mean()) + (1 - smooth) * self.mean[k]
            self.std[k] = max(smooth * float(x.std()) + (1 - smooth) * self.std[k], 0.05 * (hi - lo))


def overrides(case: dict, variant: str = "default") -> dict:
    """The scenario overrides of a case (on paper-collision): a ring of N places 20 m apart, the
    permutation (the order of the first N keys; never the identity) at ``t_change`` (at least 60 s
    after a line-abreast start: the join-up first), noise with the navigation filter, the link,
    a 20 s partition of agent ``part`` (0: none) from ``t_change + part_t0`` (a line-abreast
    start: from ``|part_t0|``, the join-up), the sense."""
    from policy_solver.formation import default_thetas
    from .plan import formation_radius

    n = int(case["n"])
    th = list(default_thetas(n)) if n != 3 else [math.pi / 2 + 2 * math.pi * k / 3 for k in range(3)]
    r = formation_radius(n)
    perm = np.argsort(np.array([case[f"key{k}"] for k in range(n)]), kind="stable")
    if np.all(perm == np.arange(n)):
        perm[[0, 1]] = perm[[1, 0]]
    t_ch = max(float(case["t_change"]), 60.0) if case["start"] == "abreast" else float(case["t_change"])
    t_ch = round(t_ch, 2)
    if case["start"] == "places":
        pos = [[r * math.sin(t), r * math.cos(t), -100.0] for t in th]
    else:
        pos = [[-40.0, (k - (n - 1) / 2) * 25.0, -100.0] for k in range(n)]
    over = {"formation.thetas": [float(x) for x in th], "formation.r_r": r, "formation.r_c": max(150.0, 4.0 * r),
            "formation.swaps": [], "formation.changes": [{"t": t_ch, "places": [int(x) + 1 for x in perm]}],
            "fleet.positions": pos, "fleet.headings": [0.0] * n, "fleet.speeds": [42.0] * n,
            "duration": t_ch + 70.0, "sensors.nav_filter": "complementary", "guidance.method": "safe",
            "sensors.sigma_pos": round(case["sigma_pos"], 3), "sensors.sigma_psi": round(case["sigma_psi"], 5),
            "network.loss": round(case["loss"], 3), "network.delay": round(case["delay"], 3),
            "safety.sense": case["sense"], "name": "falsified"}
    if case["bursts"]:
        over.update({"network.burst_enter": 0.02, "network.burst_exit": 0.2, "network.burst_loss": 1.0})
    part = int(case["part"])
    if 1 <= part:
        agent = (part - 1) % n + 1
        t0 = abs(case["part_t0"]) if case["start"] == "abreast" and case["part_t0"] < 0 else t_ch + case["part_t0"]
        t0 = round(max(t0, 0.0), 2)
        over["network.partition"] = [agent, t0, t0 + 20.0]
    fault = case.get("fault", "none")
    if fault in ("kill", "freeze"):
        a, t_f, s = (int(case["fault_agent"]) - 1) % n + 1, round(max(t_ch + case["fault_t"], 1.0), 2), round(case["fault_s"], 2)
        over["faults"] = ([{"kind": "kill", "agent": a, "t": t_f}, {"kind": "restart", "agent": a, "t": t_f + s}]
                          if fault == "kill" else [{"kind": "freeze", "agent": a, "t": t_f, "duration": s}])
    elif fault == "pid":                 # one aircraft flies the PID guidance: no filter, no plan, no advisories
        over["fleet.methods"] = ["pid" if k == (int(case["fault_agent"]) - 1) % n else "" for k in range(n)]
    elif fault == "intruder":
        over["intruders"] = [{"t_cpa": round(max(t_ch + case["fault_t"], INTRUDER_LEAD), 2), "angle": round(case["int_angle"], 2),
                              "speed": round(case["int_speed"], 2), "alt": round(case["int_alt"], 2),
                              "miss": round(case["int_miss"], 2), "adsb_rate": 1.0,
                              "turn": round(case.get("int_turn", 0.0), 2)}]
    if "wind_speed" in case:
        over.update({"wind.speed": round(case["wind_speed"], 2), "wind.from_deg": round(case["wind_from"], 1),
                     "wind.turbulence": case["turbulence"]})
    over.update(VARIANTS[variant])
    return over


def scenario(case: dict, variant: str = "default"):
    from agent.scenario import load_scenario
    from tools.campaign.plan import flown_through, within_envelope
    return flown_through(load_scenario("paper-collision").override(within_envelope(overrides(case, variant))), 70.0, 30.0)


def fly(task: dict) -> dict:
    """Worker: fly one case; its smallest 3-D distance between any two aircraft (intruders
    included)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from tools.sim.engine import simulate

    t0 = time.perf_counter()
    res = simulate(scenario(task["case"], task["variant"]), seed=int(task["seed"]), record_dt=1.0)
    return {"gen": task["gen"], "idx": task["idx"], "seed": int(task["seed"]), "case": task["case"],
            "min_distance": min(float(res.metrics()["mdba"][0]), float(res.traffic_min[0])), "wall_s": round(time.perf_counter() - t0, 3)}


def read_rows(path: Path) -> dict:
    """``{(gen, idx): row}`` of a falsifier CSV (a torn last line is skipped)."""
    out = {}
    if not path.is_file():
        return out
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            try:
                out[(int(r["gen"]), int(r["idx"]))] = {"gen": int(r["gen"]), "idx": int(r["idx"]), "seed": int(r["seed"]),
                                                       "case": json.loads(r["case"]),
                                                       "min_distance": float(r["min_distance"]),
                                                       "wall_s": float(r["wall_s"])}
            except (TypeError, ValueError, KeyError):
                continue
    return out


def falsify(out: Path, executor, budget: int = 2000, pop: int = 100, elite: float = 0.1, seed: int = 0,
            variant: str = "default", progress: bool = True) -> dict:
    """Run the cross-entropy search (module docstring) for ``budget`` flights in generations of
    ``pop``; returns the summary (also written to ``out``)."""
    if variant not in VARIANTS:
        raise ValueError(f"--variant {variant!r}: one of {', '.join(VARIANTS)}")
    out.mkdir(parents=True, exist_ok=True)
    path = out / "falsify.csv"
    done = read_rows(path)
    new = not path.is_file()
    f = open(path, "a", newline="")
    w = csv.DictWriter(f, fieldnames=FIELDS)
    if new:
        w.writeheader()
    sampler = Sampler.initial(variant)
    gens = max(1, math.ceil(budget / pop))
    rows_all, history = [], []
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=gens * pop, desc=f"falsify ({variant})", unit="flight", mininterval=1.0)
    try:
        for g in range(gens):
            rng = np.random.default_rng([seed, g])
            cases = [sampler.draw(rng) for _ in range(pop)]
            rows = [done.get((g, k)) for k in range(pop)]
            futs = {executor.submit(fly, {"gen": g, "idx": k, "case": cases[k], "variant": variant,
                                          "seed": seed * 100003 + g * pop + k})
                    for k in range(pop) if rows[k] is None}
            if bar is not None:
                bar.update(pop - len(futs))
            while futs:
                for fut in executor.wait_any(futs):
                    futs.discard(fut)
                    r = fut.result()
                    rows[r["idx"]] = r
                    w.writerow({**r, "case": json.dumps(r["case"])})
                    f.flush()
                    os.fsync(f.fileno())
                    if bar is not None:
                        bar.update(1)
            rows_all += rows
            d = np.array([r["min_distance"] for r in rows])
            order = np.argsort(d, kind="stable")
            k_el = max(2, int(round(elite * pop)))
            history.append({"gen": g, "flights": len(rows_all), "gen_min": float(d.min()),
                            "elite_max": float(d[order[k_el - 1]]), "best_so_far": float(min(r["min_distance"]
                                                                                              for r in rows_all))})
            sampler.refit([rows[i]["case"] for i in order[:k_el]])
            if g % 5 == 4:                               # a summary of the search so far
                write_summary(out, rows_all, history, budget, pop, variant)
    finally:
        if bar is not None:
            bar.close()
        f.close()
    return write_summary(out, rows_all, history, budget, pop, variant)


def write_summary(out: Path, rows: list[dict], history: list[dict], budget: int, pop: int, variant: str) -> dict:
    """summary.json, the worst cases as scenario files (worst/worst-K.toml) and figures/falsify.png."""
    import tomli_w

    from agent.scenario import load_scenario
    from tools.campaign.plan import within_envelope

    rows = sorted(rows, key=lambda r: r["min_distance"])
    (out / "worst").mkdir(exist_ok=True)
    worst = []
    for k, r in enumerate(rows[:5]):
        raw = load_scenario("paper-collision").override(within_envelope(overrides(r["case"], variant))).raw
        raw["name"] = f"falsified-{variant}-{k}"
        p = out / "worst" / f"worst-{k}.toml"
        p.write_text(f"# safety-campaign --falsify --variant {variant}: smallest 3-D separation "
                     f"{r['min_distance']:.3f} m (fly it: fleet-sim {p.name} --seed {r['seed']})\n"
                     + tomli_w.dumps(raw))
        worst.append({"file": str(p), "min_distance": r["min_distance"], "seed": r["seed"], "case": r["case"]})
    d = np.array([r["min_distance"] for r in rows]) if rows else np.array([np.inf])
    summary = {"variant": variant, "min_distance": float(d.min()), "flights": len(rows), "budget": budget,
               "pop": pop, "below_rp": int((d < 5.0).sum()), "below_rs": int((d < 3.0).sum()),
               "generations": history, "worst": worst}
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
    figure(rows, history, out / "figures" / "falsify.png", variant)
    return summary


def figure(rows, history, path: Path, variant: str) -> None:
    """Every flight's smallest separation in search order, the generation's best and elite
    threshold, r_p and r_s."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(8, 4))
    rs = sorted(rows, key=lambda r: (r["gen"], r["idx"]))
    floor = 1e-2                                   # m: what the log axis shows of a collision
    ax.scatter(np.arange(1, len(rs) + 1), np.maximum([r["min_distance"] for r in rs], floor), s=4, alpha=0.35,
               label="flight")
    fl = [h["flights"] for h in history]
    ax.plot(fl, np.maximum([h["elite_max"] for h in history], floor), "g-", lw=1.2, label="elite threshold")
    ax.plot(fl, np.maximum([h["best_so_far"] for h in history], floor), "k-", lw=1.5, label="smallest so far")
    ax.axhline(5.0, color="r", ls="--", lw=0.8, label="r_p")
    ax.axhline(3.0, color="r", ls=":", lw=0.8, label="r_s")
    ax.set_xlabel("flights searched")
    ax.set_ylabel("smallest 3-D separation (m)")
    ax.set_yscale("log")
    ax.set_ylim(floor * 0.8, None)
    ax.set_title(f"falsifier (cross-entropy method), variant {variant}")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
