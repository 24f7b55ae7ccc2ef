"""Separation that holds off the tuned distribution (docs/safety.md): the reconfigurations and
partitions that once brought the safe default below r_p, flown as regression tests.

Each case is a ring of N places 20 m apart (the safe guidance's place spacing), the navigation
filter on, the paper-collision airframe and safety layer; every pair must stay beyond r_p for the
whole flight."""
from __future__ import annotations

import math

import numpy as np
import pytest

from agent.scenario import load_scenario
from tools.sim.engine import simulate

R_P = 5.0


def ring(n: int, perm=None, t_ch: float = 60.0, start: str = "places", **over):
    """The scenario: N places on a ring 20 m apart, one permutation at ``t_ch`` (none: only the
    start), starting on the places or in line abreast 40 m behind the leader, 25 m apart."""
    r = 20.0 / (2 * math.sin(math.pi / n))
    th = [math.pi / 2 + 2 * math.pi * k / n for k in range(n)]
    if start == "places":
        pos = [[r * math.sin(t), r * math.cos(t), -100.0] for t in th]
    else:
        pos = [[-40.0, (k - (n - 1) / 2) * 25.0, -100.0] for k in range(n)]
    base = {"formation.thetas": th, "formation.r_r": r, "formation.r_c": max(150.0, 4 * r), "formation.swaps": [],
            "formation.changes": [] if perm is None else [{"t": t_ch, "places": list(perm)}],
            "fleet.positions": pos, "fleet.headings": [0.0] * n, "fleet.speeds": [42.0] * n,
            "duration": t_ch + 80.0, "sensors.nav_filter": "complementary", "guidance.method": "safe"}
    base.update(over)
    return load_scenario("paper-collision").override(base)


N8 = [6, 5, 7, 4, 3, 1, 8, 2]


def test_n8_permutation_stays_beyond_r_p_with_and_without_heading_noise():
    """Once 4.76 m (pair 1-7) at sigma 0, and 19 of 20 seeds below r_p with sigma_psi = 1e-3."""
    res = simulate(ring(8, N8), runs=21, seed=1, sigma_psi=[0.0] + [1e-3] * 20, record_dt=1.0)
    m = res.metrics()
    assert np.min(m["mdba"]) >= R_P, m["mdba"]
    assert np.all(m["reform_time"] <= 60.0), m["reform_time"]


def test_n6_permutation_with_the_rules_of_the_air_stays_beyond_r_p():
    """Once a collision (0.65 m at sigma 0; 18 of 20 seeds below r_s)."""
    scn = ring(6, [3, 5, 6, 1, 4, 2], **{"safety.sense": "rules"})
    res = simulate(scn, runs=11, seed=2, sigma_psi=[0.0] + [1e-3] * 10, record_dt=1.0)
    assert np.min(res.metrics()["mdba"]) >= R_P


@pytest.mark.parametrize("agent", range(1, 9))
def test_any_agent_partitioned_for_20_s_across_the_n8_change_stays_beyond_r_p(agent):
    """The N = 8 change with one agent's radio cut off from every peer for 20 s (before, across
    and after the change): once a collision (0.05 m, agent 1 over 55-75 s). The partitioned agent
    follows its plan; its peers keep out of its layer and its descent column."""
    d = []
    for t0 in (45.0, 55.0, 62.0):
        res = simulate(ring(8, N8, **{"network.partition": [agent, t0, t0 + 20.0]}), record_dt=1.0)
        d.append(float(res.metrics()["mdba"][0]))
    assert min(d) >= R_P, d


@pytest.mark.parametrize("agent", range(1, 9))
def test_any_agent_partitioned_during_the_join_up_stays_beyond_r_p(agent):
    """Line abreast to the ring, no change: once a collision (0.32 m) with one agent silent
    from the start. The join-up has a plan too."""
    d = []
    for t0 in (0.0, 6.0, 12.0):
        scn = ring(8, None, t_ch=40.0, start="abreast", **{"network.partition": [agent, t0, t0 + 20.0]})
        d.append(float(simulate(scn, record_dt=1.0).metrics()["mdba"][0]))
    assert min(d) >= R_P, d


def test_the_filter_reports_infeasibility_in_output_and_metrics():
    """Two aircraft started overlapping (inside D horizontally and V vertically, closing): no
    command meets every barrier; the least-violation fallback acts and the metrics say so."""
    scn = load_scenario("paper-collision").override({
        "fleet.positions": [[0.0, -2.0, -100.0], [0.0, 2.0, -101.0], [-200.0, 0.0, -100.0]],
        "fleet.headings": [0.3, -0.3, 0.0], "duration": 5.0, "formation.swaps": [],
        "safety.layers": False})
    m = simulate(scn, record_dt=1.0).metrics()
    assert m["infeasible_fraction"][0, :2].min() > 0.0 and m["infeasible_fraction"][0, 2] == 0.0


#: the falsifier's worst case of the shipped guidance (safety-campaign --falsify --budget 20000,
#: docs/safety.md "The falsifier"): N = 5, agent 3 cut off 103-123 s, 5 m position noise, the rules
FALSIFIED = {"n": 5, "start": "places", "bursts": 0, "part": 3, "sense": "rules", "t_change": 119.05976970678134,
             "sigma_pos": 5.0, "sigma_psi": 0.007159053605603349, "loss": 0.1144847421152055,
             "delay": 0.0389437679058226, "part_t0": -15.863017200616598, "key0": -0.9853401533377109,
             "key1": 0.05069834264589858, "key2": -0.06710089561973548, "key3": 1.5248050825983417,
             "key4": 1.4259492304947659, "key5": 0.5052042117429947, "key6": 0.16035821035832812,
             "key7": -0.8415072136421291, "key8": 0.27049617412107296, "key9": 0.8627310411575324}


def test_the_falsifiers_worst_case_stays_beyond_r_p():
    """Once 0.018 m at 116.5 s, before the change: the rules' alerts, raised by 5 m noise in
    formation flight and latched until the pair opened, pushed the fleet 13-45 m off its places,
    where the partitioned agent met a neighbour no barrier watched (docs/safety.md)."""
    from tools.campaign.falsify import scenario as falsified
    res = simulate(falsified(FALSIFIED), seed=14083, record_dt=1.0)
    assert res.metrics()["mdba"][0] >= R_P


def test_the_falsifiers_worst_case_is_safe_at_the_campaigns_noise():
    """The same case at sigma_pos = 2 m (the campaigns' largest noise) keeps every pair beyond r_p."""
    from tools.campaign.falsify import scenario as falsified
    res = simulate(falsified({**FALSIFIED, "sigma_pos": 2.0}), seed=14083, record_dt=1.0)
    assert res.metrics()["mdba"][0] >= R_P


def test_the_rules_hold_the_formation_under_5_m_noise():
    """Alerts that noise raises in formation flight clear once the pair no longer alerts: with
    5 m position noise the rules of the air hold the places as the Dec-POMDP sense does (their
    latched advisories once pushed the fleet 45 m off its places)."""
    from tools.campaign.falsify import scenario as falsified
    for sense in ("rules", "decpomdp"):
        res = simulate(falsified({**FALSIFIED, "part": 0, "sense": sense}), seed=14083, record_dt=1.0)
        e = res.e[0][(res.t > 20.0) & (res.t < 115.0)]          # before the change
        assert e.max() < 6.0, (sense, e.max())


@pytest.mark.parametrize("predict", [True, False])
def test_a_silent_stayer_is_predicted_on_its_place(predict):
    """N = 5, agents 2 and 4 exchange places across agent 3's, which is partitioned for the whole
    flight; layers off, so only the barrier can keep the transits off it. Predicted on the place
    the plan holds it on, it is flown around (10.5 m); dropped as unheard, it is flown into."""
    scn = ring(5, [1, 4, 3, 2, 5], 60.0, **{"safety.layers": False, "network.partition": [3, 0.0, 200.0],
                                           "safety.predict_silent": predict})
    mdba = simulate(scn, seed=0, record_dt=1.0).metrics()["mdba"][0]
    assert (mdba >= 10.0) if predict else (mdba < R_P), mdba
