"""Every experiment of the reproduction as a small declarative spec (docs/reproduce.md).

An :class:`Experiment` names a shipped scenario, the variants flown (method / horizon /
overrides), an optional sweep and the metrics its table or figure shows. A sweep over
``sigma_pos`` / ``sigma_psi`` is a *run axis*: its points share one scenario and are batched
into one vectorised ``simulate(runs=...)`` call; a sweep over ``r_r`` or ``n_agents`` is a
*scenario axis*: one scenario per value. ``reps`` replicates every point with independent
random streams (confidence intervals). Adding an experiment is a few lines in
:data:`EXPERIMENTS`; the profile (full / quick / tiny) picks the sweep values and flight
lengths.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

RUN_AXES = ("sigma_pos", "sigma_psi")
SCENARIO_AXES = ("r_r", "n_agents")


@dataclass(frozen=True)
class Variant:
    """One method flown in an experiment. ``method`` is always named (never the scenario file's
    default, which may change): ``label`` is what the report and the claims call it."""
    label: str
    method: str
    horizon: int | None = None         # None: the scenario's guidance.horizon
    overrides: dict = field(default_factory=dict)

    def __post_init__(self):
        if not isinstance(self.method, str) or not self.method:
            raise ValueError(f"variant {self.label!r}: method must be named, got {self.method!r}")


@dataclass(frozen=True)
class Sweep:
    param: str                          # one of RUN_AXES + SCENARIO_AXES
    full: tuple
    quick: tuple
    tiny: tuple

    def values(self, profile: str) -> tuple:
        return tuple(getattr(self, profile))

    @property
    def batched(self) -> bool:
        return self.param in RUN_AXES


@dataclass(frozen=True)
class Experiment:
    name: str
    title: str
    scenario: str
    paper: str                          # where in the paper
    variants: tuple = ()                # the methods flown, each named (Variant)
    overrides: dict = field(default_factory=dict)
    sweep: Sweep | None = None
    reps: dict = field(default_factory=lambda: {"full": 1, "quick": 1, "tiny": 1})
    metrics: tuple = ()
    figures: bool = False               # per-flight figures of each variant's nominal run
    start_on_places: bool = False       # fleet starts on its formation places (any profile)

    def __post_init__(self):
        if not self.variants:
            raise ValueError(f"experiment {self.name!r}: name its variants (the methods it flies)")


@dataclass(frozen=True)
class Profile:
    """How big a reproduction is. ``flights``: per-scenario overrides that shorten flights
    (tiny also starts the fleet on its places so a short flight is past its transient; quick
    flies the full profile's flights, only fewer of them)."""
    name: str
    flights: dict
    start_on_places: bool
    restarts: int                       # JESP restarts (Sec. 5.1 table, policies for N != 3)
    chunk: int                          # max runs per simulate() call
    flight_figures: bool = True         # the per-flight figures of Tables 5-8 (Figs. 8, 9, 12-14, 17)


def _lin(a, b, n):
    return tuple(float(x) for x in np.round(np.linspace(a, b, n), 10))


SIGMA = Sweep("sigma_pos", _lin(0, 2, 101), _lin(0, 2, 11), (0.0, 1.0))
HYBRID = Variant("hybrid", "hybrid")
PID = Variant("pid", "pid")
HEUR = Variant("heuristic", "heuristic")
DEC = Variant("decpomdp", "decpomdp")
H2 = Variant("h2", "hybrid", horizon=2)
H3 = Variant("h3", "hybrid", horizon=3)
#: beyond the paper: the hybrid fed by a navigation filter instead of raw fixes
#: (simplant/sensors.py, docs/findings.md §3(f)), flown beside the paper's sweeps
NAV = Variant("hybrid-navfilter", "hybrid", overrides={"sensors.nav_filter": "complementary"})
#: ours, the default (docs/safety.md), flown beside the paper's methods; with the navigation filter
#: as every safe-method sweep (at sigma = 0 it changes nothing)
SAFE = Variant("safe", "safe", overrides={"sensors.nav_filter": "complementary"})

PROFILES = {
    "full": Profile("full", {}, False, 20, 26),
    # the full profile's flights (same scenarios, starts, durations, swap at 150 s), fewer points:
    # a short flight started on the places flies another encounter (docs/findings.md, the abeam stall)
    "quick": Profile("quick", {}, False, 5, 11, flight_figures=False),
    "tiny": Profile("tiny", {
        "paper-tracking": {"duration": 8.0},
        "paper-collision": {"duration": 10.0, "formation.swaps": [{"t": 3.0, "agents": [1, 3]}]},
        "zhang": {"duration": 8.0}}, True, 2, 11),
}

#: Policies for N != 3 (Sec. 5.1 extended): h = 3 where one JESP restart costs <= ~2 s on
#: this machine (N = 4, 5), h = 2 beyond (docs/reproduce.md has the measured costs; under R(s)
#: an h = 2 restart decides level 0 only and costs ~0.01 s up to N = 10).
H_FOR_N = {4: 3, 5: 3}
DEFAULT_H_LARGE_N = 2

EXPERIMENTS: tuple[Experiment, ...] = (
    Experiment("table5", "Table 5: reference tracking, hybrid vs Dec-POMDP only", "paper-tracking",
               "Sec. 5.2, Table 5, Figs. 8-9", variants=(HYBRID, DEC, SAFE),
               metrics=("sse", "settling_time", "mse"), figures=True),
    Experiment("table6", "Table 6: collision avoidance, four methods", "paper-collision",
               "Sec. 5.3, Table 6, Figs. 12-14", variants=(PID, HEUR, DEC, HYBRID, SAFE),
               metrics=("mdba", "collision", "danger_time_max", "decpomdp_longest"), figures=True),
    Experiment("table7", "Table 7: MSE on the Zhang-model flight", "zhang",
               "Sec. 5.4, Table 7, Fig. 17", variants=(HYBRID, SAFE), metrics=("mse", "sse"), figures=True),
    Experiment("table8-tracking", "Table 8: h = 2 vs h = 3, tracking", "paper-tracking",
               "Sec. 5.5, Table 8", variants=(H2, H3), metrics=("sse", "mse", "settling_time"),
               figures=True),
    Experiment("table8-collision", "Table 8: h = 2 vs h = 3, collision", "paper-collision",
               "Sec. 5.5, Table 8", variants=(H2, H3),
               metrics=("danger_time_max", "mdba", "collision"), figures=True),
    Experiment("fig10", "Fig. 10: tracking errors vs GPS sigma", "paper-tracking", "Sec. 5.2.1, Fig. 10",
               variants=(HYBRID, NAV, SAFE), sweep=SIGMA, metrics=("sse", "mse")),
    Experiment("fig11", "Fig. 11: tracking errors vs formation radius r_r", "paper-tracking",
               "Sec. 5.2.2, Fig. 11", variants=(HYBRID,), sweep=Sweep("r_r", _lin(10, 60, 11), (10.0, 25.0, 40.0, 60.0),
                                                  (15.0, 40.0)), metrics=("sse", "mse")),
    Experiment("fig15", "Fig. 15: collision scenario vs sigma, hybrid", "paper-collision",
               "Sec. 5.3.1, Fig. 15", variants=(HYBRID, NAV, SAFE), sweep=SIGMA,
               metrics=("sse", "mdba", "collision")),
    Experiment("fig16", "Fig. 16: MDBA vs sigma, PID only / heuristic / hybrid", "paper-collision",
               "Sec. 5.3.1, Fig. 16", variants=(PID, HEUR, HYBRID, SAFE), sweep=SIGMA,
               metrics=("mdba", "collision")),
    Experiment("fig18", "Fig. 18: Zhang-model SSE vs sigma", "zhang", "Sec. 5.4.1, Fig. 18",
               variants=(HYBRID, NAV, SAFE), sweep=SIGMA, metrics=("sse",)),
    Experiment("fig20", "Fig. 20: MDBA vs sigma, h = 2 vs h = 3", "paper-collision",
               "Sec. 5.5.1, Fig. 20", variants=(H2, H3), sweep=SIGMA, metrics=("mdba", "collision")),
    # ---- beyond the paper ----
    Experiment("agents", "N = 3..10 agents, collision scenario (Sec. 6 future work)", "paper-collision",
               "beyond the paper", variants=(HYBRID,), sweep=Sweep("n_agents", tuple(range(3, 11)), (3, 4, 5), (3, 4)),
               overrides={"sensors.sigma_psi": 1e-3}, reps={"full": 10, "quick": 3, "tiny": 1},
               metrics=("sse", "mdba", "collision", "danger_time_max"), start_on_places=True),
    Experiment("seeds", "Swap with the mirror symmetry broken (sigma_psi = 1e-3 rad), over seeds",
               "paper-collision", "beyond the paper (Table 6 with confidence intervals)",
               variants=(PID, HEUR, HYBRID, SAFE), overrides={"sensors.sigma_psi": 1e-3},
               reps={"full": 20, "quick": 5, "tiny": 2},
               metrics=("mdba", "collision", "danger_time_max", "sse")),
    Experiment("guideline", "Sec. 5.6 guideline: the swap at 10 % loss and 5 ms delay, over seeds", "paper-collision",
               "Sec. 5.6", variants=(HYBRID, SAFE), overrides={"network.loss": 0.10, "network.delay": 0.005},
               reps={"full": 20, "quick": 5, "tiny": 2}, metrics=("mdba", "collision", "danger_time_max", "sse")),
)


def by_name(names=None) -> tuple[Experiment, ...]:
    """The experiments named (all when ``names`` is empty); ValueError on an unknown name."""
    if not names:
        return EXPERIMENTS
    known = {e.name: e for e in EXPERIMENTS}
    bad = [n for n in names if n not in known]
    if bad:
        raise ValueError(f"unknown experiment {bad[0]!r} (known: {', '.join(known)})")
    return tuple(known[n] for n in names)


def profile_notes(profile: Profile, experiments=EXPERIMENTS) -> list[str]:
    """How ``profile`` differs from the full one and what that changes (the report's preamble)."""
    if profile.name == "full":
        return []
    full = PROFILES["full"]
    if profile.flights or profile.start_on_places:
        return [f"**{profile.name} profile**: flights shortened ({profile.flights}) and started on their formation "
                "places: a different encounter from the paper's (the swap may not even happen: docs/findings.md, "
                "the abeam stall; the claims say so when it does not), sweeps coarse. Settling times and MSE include "
                "no approach transient and are not comparable with the paper; use the full run for that."]
    sizes = []
    seen = set()
    for e in experiments:
        if e.sweep is not None and e.sweep.param not in seen:
            seen.add(e.sweep.param)
            sizes.append(f"{e.sweep.param} {len(e.sweep.values(profile.name))} values instead of "
                         f"{len(e.sweep.values(full.name))}")
        if e.reps.get(profile.name, 1) != e.reps.get(full.name, 1):
            sizes.append(f"{e.name} {e.reps.get(profile.name, 1)} replicates instead of {e.reps.get(full.name, 1)}")
    if profile.restarts != full.restarts:
        sizes.append(f"JESP {profile.restarts} restarts instead of {full.restarts}")
    return [f"**{profile.name} profile**: the full profile's flights (same scenarios, starts, durations and swap "
            "times; every flight of Tables 5-8 and every replicate of the seed and N studies is the full profile's, "
            "bit for bit, except where a policy for N != 3 is solved with fewer restarts), fewer of them: "
            + "; ".join(sizes) + ". What that changes: a sweep claim rests on fewer points (with 11 points one point "
            "is 9 %, so \"at <= 2 % of the points\" means at none), and a sweep point at sigma > 0 draws other noise "
            "than the full profile's point at that sigma (its random stream is its place in the sweep); confidence "
            "intervals over replicates are wider; the Sec. 5.1 table and the N != 3 policies come from fewer JESP "
            "restarts (possibly a local optimum; the N = 3 flights fly the shipped policy either way)."
            + ("" if profile.flight_figures else " The per-flight figures (Figs. 8, 9, 12-14, 17) are not drawn "
               "(the same flights as the full profile's: `reproduce-paper --only table6` draws Table 6's in seconds).")]
