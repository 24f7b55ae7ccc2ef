"""The safety campaign's flights (docs/safety.md, "Campaign"): what is flown, as data.

A *case* is (N, kind, seed): a fleet of N agents on ``policy_solver.formation.default_thetas(N)``
places (radius :func:`formation_radius`: neighbouring places at least 20 m apart, more than 2 D_s) and one
random situation drawn from the seed:

- ``mirror``: every agent exchanges places with its mirror image across the leader's track at
  once (the paper's swap generalised: every pair crosses the axis together);
- ``pairs``: one to N/2 random disjoint pairs exchange places;
- ``perm``: a random permutation of all the places;
- ``start``: no change; the fleet starts at random positions +-30 m about its places with
  headings +-0.5 rad and speeds 35-50 m/s (the encounters of joining up), every pair at least
  15 m apart and inside its barrier's safe set (:func:`safe_start`);
- ``rperm``: a random permutation at a random time (10-150 s), the fleet starting on its places;
- ``rabreast``: the fleet starts in line abreast 40 m behind the leader, 25 m apart (a join-up),
  and a random permutation comes at a random time (60-150 s);
- ``rpart``: as ``rperm``, and one random agent's radio is cut off from every peer for 20 s at a
  random moment from 15 s before the change to 10 s after it (``network.partition``);
- ``jpart``: the line-abreast join-up with no change, one random agent partitioned for 20 s
  from a random moment in the first 15 s;
- ``fault``: as ``rperm``, and one random agent's process fails at a random moment from 15 s
  before the change to 10 s after it: killed and restarted 20 s later, or frozen for 5-15 s
  (``[[faults]]``), every aircraft's ADS-B at 2 Hz;
- ``intruder``: the fleet on its places, no change, and an aircraft outside it heard only by
  its ADS-B at 1 Hz crossing the formation (``[[intruders]]``): course at any angle to the
  formation's, 25-60 m/s, within +-10 m of the fleet's altitude, passing within +-20 m of the
  leader at a random time in 30-150 s; the fleet's ADS-B at 2 Hz too. Judged like a change at
  that time; a flight's separation is the smaller of the fleet's own and the fleet's to it;
- ``wind``, ``wjoin``: as ``rperm`` and ``rabreast`` in wind: 0-15 m/s from any direction, Dryden
  turbulence none, light or moderate (``[wind]``, simplant/wind.py), drawn per case (a wind beyond
  the safe guidance's envelope flies at its edge: :func:`within_envelope`); ``swind``,
  ``sjoin``: the same in severe turbulence.

A *flight* is a case under a condition: link (``ideal``, ``guideline`` 10 % loss / 5 ms,
``bursts``: a Gilbert-Elliott channel of ~9 % mean loss in bursts of ~5 packets) and sense
(``rules``, ``decpomdp``); the three noise levels sigma_pos = 0 / 0.5 / 2 m (navigation filter
on) are the runs of one ``simulate`` call (``lossy`` links: a random loss up to 30 %, delay up to
100 ms and heading noise up to 0.01 rad, drawn per flight). For the first four kinds the change
comes at :data:`T_CHANGE` (the fleet starts on its places; ``start`` has none); every flight lasts
60 s beyond its change plus :data:`T_TAIL`.
"""
from __future__ import annotations

import hashlib
import math
import json
from dataclasses import asdict, dataclass

import numpy as np

KINDS = ("mirror", "pairs", "perm", "start", "rperm", "rabreast", "rpart", "jpart", "fault", "intruder", "wind", "wjoin",
         "swind", "sjoin")
WIDE = ("rperm", "rabreast", "rpart", "jpart")
FAULTS = ("fault", "intruder")
WINDS = ("wind", "wjoin")
SEVERE = ("swind", "sjoin")
LINKS = {"ideal": {}, "guideline": {"network.loss": 0.10, "network.delay": 0.005},
         "bursts": {"network.burst_enter": 0.02, "network.burst_exit": 0.2, "network.burst_loss": 1.0},
         "lossy": None,    # drawn per flight (:func:`link_overrides`)
         # the shared channel at 1 Mbit/s (tools/sim/radio.py): every guidance step, or the adaptive rate
         "csma": {"network.channel": "csma"}, "csma-adaptive": {"network.channel": "csma", "network.rate": "adaptive"}}
SENSES = ("rules", "decpomdp")
SIGMAS = (0.0, 0.5, 2.0)
T_CHANGE = 10.0
T_TAIL = 10.0
REFORM_WITHIN = 60.0
SPACING = 20.0        # m: the closest two neighbouring places may be (agent.safe.reconfig.PLACE_SPACING)

PROFILES = {
    "full": {"n": tuple(range(3, 11)), "seeds": 7, "kinds": KINDS, "links": tuple(LINKS), "senses": SENSES},
    "quick": {"n": (3, 6, 10), "seeds": 1, "kinds": KINDS, "links": ("ideal", "bursts"), "senses": SENSES},
    "tiny": {"n": (3, 5), "seeds": 1, "kinds": ("mirror", "perm"), "links": ("ideal",), "senses": ("rules",)},
    # the wide campaign: cases nobody tuned to (random permutations at random times, join-ups, partitions)
    "wide": {"n": tuple(range(3, 11)), "seeds": 19, "kinds": WIDE, "links": ("ideal", "lossy", "bursts"),
             "senses": SENSES},
    "wide-quick": {"n": (4, 7, 10), "seeds": 1, "kinds": WIDE, "links": ("ideal", "lossy"), "senses": SENSES},
    # silent aircraft: dead, frozen and restarted agents, intruders heard by ADS-B only
    "faults": {"n": tuple(range(3, 11)), "seeds": 11, "kinds": FAULTS, "links": ("ideal", "lossy"), "senses": SENSES},
    "faults-quick": {"n": (3, 6, 10), "seeds": 1, "kinds": FAULTS, "links": ("ideal",), "senses": SENSES},
    # the air it will meet: wind 0-15 m/s from anywhere, Dryden turbulence none to severe
    "wind": {"n": tuple(range(3, 11)), "seeds": 11, "kinds": WINDS, "links": ("ideal", "lossy"), "senses": SENSES},
    "wind-quick": {"n": (3, 6, 10), "seeds": 1, "kinds": WINDS, "links": ("ideal",), "senses": SENSES},
    "wind-severe": {"n": tuple(range(3, 11)), "seeds": 11, "kinds": SEVERE, "links": ("ideal", "lossy"), "senses": SENSES},
    # fleets beyond ten (docs/fleet.md, "Fleets beyond ten"): the wide campaign's cases at N = 11..50
    "scale": {"n": (11, 13, 16, 20, 25, 30, 40, 50), "seeds": 11, "kinds": WIDE, "links": ("ideal", "lossy"),
              "senses": ("decpomdp",)},
    "radio": {"n": (10, 20, 30, 50), "seeds": 3, "kinds": ("rperm", "rabreast"), "links": ("ideal", "csma", "csma-adaptive"),
              "senses": ("decpomdp",)},
    "radio-quick": {"n": (10, 20), "seeds": 1, "kinds": ("rperm",), "links": ("csma", "csma-adaptive"), "senses": ("decpomdp",)},
    "scale-quick": {"n": (12, 20, 50), "seeds": 1, "kinds": WIDE, "links": ("ideal",), "senses": ("decpomdp",)},
}


@dataclass(frozen=True)
class Flight:
    """One simulate call: a case under a condition (its runs are the noise levels)."""
    n: int
    kind: str
    seed: int
    link: str
    sense: str

    @property
    def key(self) -> str:
        return hashlib.sha256(json.dumps(asdict(self), sort_keys=True).encode()).hexdigest()[:16]


def flights(profile: str) -> list[Flight]:
    """Every flight of a profile, in a fixed order."""
    p = PROFILES[profile]
    return [Flight(n, k, s, link, sense) for n in p["n"] for k in p["kinds"] for s in range(p["seeds"])
            for link in p["links"] for sense in p["senses"]]


def formation_radius(n: int) -> float:
    """r_r of an N-agent formation: 15 m (the paper's) or more, so that neighbouring places on
    the circle are at least :data:`SPACING` apart (agent/safe/reconfig.py)."""
    from agent.shapes import formation_radius as radius
    return radius(n, SPACING, 15.0)


def mirror_index(n: int) -> np.ndarray:
    """Place k's mirror image across the track (places pi/2 + 2 pi k / N, the first in front)."""
    return np.array([(n - k) % n for k in range(n)])


def safe_start(pos, hdg, spd, d_min: float = 15.0) -> bool:
    """Every pair at least ``d_min`` apart and inside its barrier's safe set (h >= 0 both ways,
    agent/safe/barrier.py with paper-collision's safety model): what the filter can promise to keep."""
    from agent.safe.barrier import barrier_values
    from agent.guidance import GuidanceConfig
    from agent.scenario import load_scenario

    cfg = GuidanceConfig.from_scenario(load_scenario("paper-collision"))
    vel = np.column_stack([spd * np.cos(hdg), spd * np.sin(hdg), np.zeros(len(spd))])
    i, j = np.triu_indices(len(spd), 1)
    if np.min(np.linalg.norm(pos[i] - pos[j], axis=1)) < d_min:
        return False
    h = barrier_values(cfg, np.concatenate([pos[i], pos[j]]), np.concatenate([vel[i], vel[j]]),
                       np.concatenate([pos[j], pos[i]]), np.concatenate([vel[j], vel[i]]))[:, 3]
    return bool(np.all(h >= 0))


def situation(n: int, kind: str, seed: int) -> dict:
    """The scenario overrides of a case (module docstring): places, the change, the start."""
    from policy_solver.formation import default_thetas

    rng = np.random.default_rng([n, KINDS.index(kind), seed])
    th = np.array(default_thetas(n)) if n != 3 else np.pi / 2 + 2 * np.pi * np.arange(3) / 3
    r = formation_radius(n)
    over = {"formation.thetas": [float(x) for x in th], "formation.r_r": r, "formation.swaps": [],
            "formation.changes": [], "formation.r_c": max(150.0, 4.0 * r)}
    new = np.arange(n)
    if kind == "mirror":
        new = mirror_index(n)
    elif kind == "pairs":
        k = int(rng.integers(1, n // 2 + 1))
        order = rng.permutation(n)
        for a, b in zip(order[0:2 * k:2], order[1:2 * k:2]):
            new[a], new[b] = b, a
    elif kind in ("perm", "rperm", "rabreast", "rpart", "fault", "wind", "wjoin", "swind", "sjoin"):
        new = rng.permutation(n)
        while n > 1 and np.all(new == np.arange(n)):
            new = rng.permutation(n)
    t_ch = T_CHANGE
    if kind in ("rperm", "rpart", "fault", "wind", "swind"):
        t_ch = round(float(rng.uniform(10.0, 150.0)), 2)
    elif kind == "intruder":
        t_ch = round(float(rng.uniform(30.0, 150.0)), 2)
    elif kind in ("rabreast", "wjoin", "sjoin"):
        t_ch = round(float(rng.uniform(60.0, 150.0)), 2)
    elif kind == "jpart":
        t_ch = 30.0                                      # no change: the join-up is judged like one at 30 s
    if kind not in ("start", "jpart", "intruder"):
        over["formation.changes"] = [{"t": t_ch, "places": [int(x) + 1 for x in new]}]
    if kind == "rpart":
        over["network.partition"] = [int(rng.integers(1, n + 1)), *_window(float(rng.uniform(t_ch - 15.0, t_ch + 10.0)))]
    elif kind == "jpart":
        over["network.partition"] = [int(rng.integers(1, n + 1)), *_window(float(rng.uniform(0.0, 15.0)))]
    elif kind == "fault":
        a, t_f = int(rng.integers(1, n + 1)), round(max(float(rng.uniform(t_ch - 15.0, t_ch + 10.0)), 1.0), 2)
        if rng.random() < 0.5:
            over["faults"] = [{"kind": "kill", "agent": a, "t": t_f}, {"kind": "restart", "agent": a, "t": t_f + 20.0}]
        else:
            over["faults"] = [{"kind": "freeze", "agent": a, "t": t_f, "duration": round(float(rng.uniform(5.0, 15.0)), 2)}]
        over["network.adsb_rate"] = 2.0
    elif kind == "intruder":
        over["intruders"] = [{"t_cpa": t_ch, "angle": round(float(rng.uniform(-180.0, 180.0)), 2),
                              "speed": round(float(rng.uniform(25.0, 60.0)), 2), "alt": round(float(rng.uniform(-10.0, 10.0)), 2),
                              "miss": round(float(rng.uniform(-20.0, 20.0)), 2), "adsb_rate": 1.0}]
        over["network.adsb_rate"] = 2.0
    if kind in WINDS + SEVERE:
        levels = ("none", "light", "moderate") if kind in WINDS else ("severe",)
        over.update({"wind.speed": round(float(rng.uniform(0.0, 15.0)), 2), "wind.from_deg": round(float(rng.uniform(0.0, 360.0)), 1),
                     "wind.turbulence": levels[int(rng.integers(0, len(levels)))]})
        if kind in SEVERE:
            over["safety.envelope"] = False              # outside the envelope by design: measured, not refused
    # on the places at t = 0 (North, 42 m/s), or perturbed about them
    f = r * np.stack([np.sin(th), np.cos(th)], axis=1)               # (north, east) when pointing North
    pos = np.column_stack([f, np.full(n, -100.0)])
    hdg, spd = np.zeros(n), np.full(n, 42.0)
    if kind in ("rabreast", "jpart", "wjoin", "sjoin"):
        pos = np.array([[-40.0, (k - (n - 1) / 2) * 25.0, -100.0] for k in range(n)])
    if kind == "start":
        base = pos.copy()
        while True:                              # a start every pair of which the barrier can hold
            pos = base.copy()
            pos[:, :2] += rng.uniform(-30.0, 30.0, (n, 2))
            hdg = rng.uniform(-0.5, 0.5, n)
            spd = rng.uniform(35.0, 50.0, n)
            if safe_start(pos, hdg, spd):
                break
    over.update({"fleet.positions": pos.tolist(), "fleet.headings": hdg.tolist(), "fleet.speeds": spd.tolist(),
                 "duration": t_ch + REFORM_WITHIN + T_TAIL})
    return over


def _window(t0: float) -> list[float]:
    """A 20 s partition window from ``t0`` (clipped at 0)."""
    t0 = max(round(t0, 2), 0.0)
    return [t0, t0 + 20.0]


def change_time(scn) -> float:
    """The time a flight's situation is judged from (a campaign Scenario): its change, or 0 for a
    start (``start``), 30 s for a partitioned join-up (``jpart``)."""
    ch = scn.formation.changes
    if scn.intruders:
        return float(scn.intruders[0].t_cpa)
    return float(ch[0].t) if ch else (30.0 if scn.network.partition is not None else 0.0)


def link_overrides(fl: "Flight") -> dict:
    """The network (and heading-noise) overrides of a flight's link; ``lossy`` is drawn from the
    flight's own seed: loss up to 30 %, delay up to 100 ms, heading noise up to 0.01 rad."""
    if fl.link != "lossy":
        return dict(LINKS[fl.link])
    rng = np.random.default_rng([fl.n, KINDS.index(fl.kind), fl.seed, 7])
    return {"network.loss": round(float(rng.uniform(0.0, 0.3)), 3), "network.delay": round(float(rng.uniform(0.0, 0.1)), 3),
            "sensors.sigma_psi": round(float(rng.uniform(0.0, 0.01)), 4)}


def scenario(fl: Flight):
    """The Scenario of a flight: paper-collision's airframe, sensors (navigation filter on) and
    safety layer, the case's situation, the condition's link and sense."""
    from agent.scenario import load_scenario

    over = situation(fl.n, fl.kind, fl.seed)
    over.update(link_overrides(fl))
    over.update({"guidance.method": "safe", "safety.sense": fl.sense, "sensors.nav_filter": "complementary",
                 "name": f"campaign-n{fl.n}-{fl.kind}-{fl.seed}"})
    return flown_through(load_scenario("paper-collision").override(within_envelope(over)), REFORM_WITHIN + T_TAIL)


def flown_through(scn, tail: float, after_go: float = 0.0):
    """``scn`` lengthened, where needed, to ``tail`` seconds after its last change comes into
    force (the plan may defer it until the previous change has settled, agent/safe/reconfig.py
    ``plan``) and ``after_go`` seconds after that change's transits may start."""
    from agent.safe.reconfig import plan

    tr = [x for x in plan(scn) if x.ordered is not None]
    if not tr:
        return scn
    end = max(tr[-1].t + tail, tr[-1].t_go + after_go)
    return scn.override({"duration": round(end, 2)}) if end > scn.duration + 1e-9 else scn


def within_envelope(over: dict) -> dict:
    """``over`` (paper-collision overrides) with its mean wind, if any, cut to the strongest the
    safe guidance's wind envelope accepts from its direction (agent/safe/rough_air.py
    ``max_wind``): a drawn wind beyond it flies at the envelope's edge, the hardest case inside."""
    if "wind.speed" not in over:
        return over
    from agent.safe.rough_air import max_wind
    from agent.scenario import load_scenario
    calm = {k: v for k, v in over.items() if not k.startswith("wind.")}
    top = max_wind(load_scenario("paper-collision").override(calm), over["wind.from_deg"], upto=over["wind.speed"])
    return {**over, "wind.speed": min(over["wind.speed"], math.floor(top * 100.0) / 100.0)}
