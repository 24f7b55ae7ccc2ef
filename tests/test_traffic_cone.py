"""The collision-cone barrier of a pair with an aircraft outside the fleet (agent/safe/barrier.py
``cone_row``, docs/safety.md "Traffic outside the fleet"): its value says whether the straight
relative line misses the disk, its constraint is the value's exact time derivative, and a fleet
that met a fast head-on intruder below r_p with the braking-distance barrier alone now passes it."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from agent.guidance import GuidanceConfig
from agent.safe.traffic import cone_row
from agent.scenario import load_scenario

SCN = load_scenario("paper-collision").override({"guidance.method": "safe"})
CFG = GuidanceConfig.from_scenario(SCN)
R_P = 5.0


def _c(bias: float = 0.0):
    return GuidanceConfig.from_scenario(SCN.override({"safety.cone_bias": bias})).record[0]


def _miss(dpn, dpe, dvn, dve):
    """Closest approach of the straight relative line (inf when it never closes)."""
    w2 = dvn * dvn + dve * dve
    if dpn * dvn + dpe * dve >= 0.0:
        return math.hypot(dpn, dpe)
    t = -(dpn * dvn + dpe * dve) / w2
    return math.hypot(dpn + dvn * t, dpe + dve * t)


coord = st.floats(-3000.0, 3000.0, allow_nan=False)
speed = st.floats(-100.0, 100.0, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(coord, coord, speed, speed)
def test_the_cone_value_is_nonnegative_exactly_when_the_straight_line_misses_the_disk(dpn, dpe, dvn, dve):
    c = _c(0.0)
    D = 7.5
    ok, ct, cn, b, h, lat = cone_row(c, dpn, dpe, dvn, dve, D, 0.0, 1.0, 0.0)
    if not ok:
        assert math.hypot(dvn, dve) < 5.0 or math.hypot(dpn, dpe) <= D
        return
    m = _miss(dpn, dpe, dvn, dve)
    if abs(m - D) > 1e-3 * max(1.0, math.hypot(dpn, dpe) / 100.0):   # away from the boundary's rounding
        assert (h >= 0.0) == (m >= D), (h, m)
    assert lat in (1.0, -1.0)


@settings(max_examples=200, deadline=None)
@given(st.floats(200.0, 3000.0), st.floats(-60.0, 60.0), st.floats(-math.pi, math.pi), st.floats(20.0, 100.0),
       st.floats(-3.0, 3.0), st.floats(-3.0, 3.0), st.floats(-math.pi, math.pi))
def test_the_cone_constraint_is_the_values_time_derivative(rng, off, phi, w, at, an, psi):
    """d h / dt over a small step with agent i accelerating by ``(a_t, a_n)`` (the traffic
    straight) equals ``ct a_t + cn a_n - (b + gamma h)``: the half-plane is ``dh/dt >= -gamma h``."""
    c = _c(0.0)
    D = 7.5
    dpn, dpe = -rng * math.cos(phi) - off * math.sin(phi), -rng * math.sin(phi) + off * math.cos(phi)
    dvn, dve = w * math.cos(phi), w * math.sin(phi)          # closing along phi, offset ``off``
    tn, te = math.cos(psi), math.sin(psi)
    ok, ct, cn, b, h, _ = cone_row(c, dpn, dpe, dvn, dve, D, 0.0, tn, te)
    if not ok or abs(off) <= D + 0.5:
        return
    an_, ae_ = at * tn - an * te, at * te + an * tn         # (a_t, a_n) in NE (a_n to the right)
    eps = 1e-4

    def h_at(dt):                     # the value after dt with the acceleration held (both sides: a central difference)
        return cone_row(c, dpn + dvn * dt + 0.5 * an_ * dt ** 2, dpe + dve * dt + 0.5 * ae_ * dt ** 2,
                        dvn + an_ * dt, dve + ae_ * dt, D, 0.0, tn, te)[4]
    hdot = (h_at(eps) - h_at(-eps)) / (2 * eps)
    assert hdot == pytest.approx(ct * at + cn * an - (b + c["gamma"] * h), rel=1e-3, abs=1e-5)


def test_a_head_on_intruder_is_passed_on_the_side_the_agent_is_on():
    """Exactly on the line (lateral offset 0) the cone's disk is moved ``cone_bias`` away: the
    constraint then asks for a turn to the right (the side taken on a tie), and a latched side is
    kept even when the geometry says the other."""
    c = _c(2.0)
    args = (-2000.0, 0.0, 80.0, 0.0, 7.5)                    # intruder 2 km dead ahead, closing at 80 m/s
    ok, ct, cn, b, h, lat = cone_row(c, *args, 0.0, 1.0, 0.0)
    assert ok and lat == 1.0 and cn > 0.0 and h < 0.0       # inside the cone: steer right
    ok, ct, cn, b, h, lat = cone_row(c, -2000.0, 0.5, 80.0, 0.0, 7.5, -1.0, 1.0, 0.0)
    assert lat == -1.0 and cn < 0.0                          # latched left: 0.5 m right of the line, steer left
    # what it asks is small this far out: well inside the bank-limited lateral authority
    assert b / cn < 0.5


def _falsified_head_on():
    """The flight the faults falsifier found at 0.93 m with the braking-distance barrier alone: ten
    aircraft in a ring at 42 m/s, an intruder head-on at 36 m/s 2 m above them, ADS-B at 1 Hz,
    a ten-aircraft change and a partition after it."""
    from tools.campaign.falsify import scenario
    case = {"n": 10, "start": "places", "bursts": 0, "part": 1, "sense": "rules", "fault": "intruder", "fault_agent": 7,
            "t_change": 43.13658105443584, "sigma_pos": 3.1635954022022292, "sigma_psi": 0.004111911686032571,
            "loss": 0.04171597461517544, "delay": 0.034961673723130936, "part_t0": 4.005748318782558,
            "fault_t": 10.629111807144547, "fault_s": 9.943932813785072, "int_angle": 180.0,
            "int_speed": 35.920471725011694, "int_alt": 1.959572978100445, "int_miss": 5.363986895868502}
    keys = [1.1484060714905975, 3.0, -1.893459199358311, 3.0, -1.0758920794306928, 1.8871067227177853,
            0.7105521993677048, -0.8265939627192574, -0.3624027681049468, -3.0]
    case.update({f"key{k}": x for k, x in enumerate(keys)})
    return scenario(case, "faults")


def test_a_fast_head_on_intruder_no_longer_breaks_the_formation_into_a_collision():
    """With the braking-distance barrier alone, a head-on intruder (closing 78 m/s) makes every
    aircraft brake from 2 km away (along the line, its only authority is the 1.5 m/s^2 of
    deceleration), the ring folds and two members meet at 0.93 m. With the cone, the aircraft near
    the intruder's line side-step it and the ring holds."""
    from tools.sim.engine import simulate
    scn = _falsified_head_on()
    cone = simulate(scn, seed=653, record_dt=1.0)
    brake = simulate(scn.override({"safety.traffic_cone": False, "safety.traffic_vertical": False,
                                   "safety.predict_turn": False}), seed=653, record_dt=1.0)
    assert brake.metrics()["mdba"][0] < R_P
    m, q = cone.metrics()["mdba"][0], cone.traffic_min[0]
    assert m >= R_P + 2.0 and q >= SCN.safety.d_safe
    # the fleet no longer brakes for it: the slowest aircraft keeps near the formation's 42 m/s
    k = np.searchsorted(cone.rt, 40.0)
    assert cone.rec["v"][0, :k].min() > 35.0 > brake.rec["v"][0, :k].min()


@settings(max_examples=100, deadline=None)
@given(st.floats(5.0, 80.0), st.floats(-math.pi, math.pi), st.floats(-0.3, 0.3), st.floats(-30.0, 30.0),
       st.floats(0.05, 2.5))
def test_an_intruder_row_flies_a_level_turn_at_constant_speed(speed, chi, w, tau, gap):
    """agent/traffic.py: the row's position changes by its velocity (finite difference), its
    speed stays, the turn rate two samples give back is the row's, and a zero rate is the
    straight line."""
    from agent.traffic import ROW, intruder_states, turn_rate
    row = np.zeros(ROW)
    row[0:3], row[3:5], row[6], row[8] = (10.0, -20.0, -100.0), (speed * math.cos(chi), speed * math.sin(chi)), 50.0, w
    x = intruder_states(row[None], np.array([50.0 + tau, 50.0 + tau + 1e-4, 50.0 + tau + gap]))[:, 0]
    assert np.linalg.norm(x[:, 3:5], axis=-1) == pytest.approx([speed] * 3, rel=1e-9)
    assert (x[1, 0:2] - x[0, 0:2]) / 1e-4 == pytest.approx(x[0, 3:5], abs=2e-3 * speed)
    assert turn_rate(x[0, 3], x[0, 4], 0.0, x[2, 3], x[2, 4], gap) == pytest.approx(w, abs=1e-9)
    row[8] = 0.0
    y = intruder_states(row[None], np.array([50.0 + tau]))[0, 0]
    assert y[0:2] == pytest.approx(row[0:2] + row[3:5] * tau)


def test_an_orbiting_intruder_is_predicted_on_its_turn():
    """An intruder orbiting at 12 deg/s (190 m radius at 40 m/s) through the paper's formation,
    head-on at its closest: predicted on a straight line it comes to 2.81 m of an aircraft; predicted
    on its turn (``predict_turn``) it is kept beyond d_safe (9.74 m)."""
    from tools.sim.engine import simulate
    scn = SCN.override({"network.adsb_rate": 2.0, "duration": 150.0,
                        "intruders": [{"t_cpa": 100.0, "angle": 180.0, "speed": 40.0, "turn": 12.0}]})
    turn = simulate(scn, record_dt=1.0)
    line = simulate(scn.override({"safety.predict_turn": False}), record_dt=1.0)
    assert line.traffic_min[0] < R_P
    assert turn.traffic_min[0] >= SCN.safety.d_safe and turn.metrics()["mdba"][0] >= R_P + 2.0


def test_a_slow_intruder_the_fleet_overtakes_is_stepped_over_vertically():
    """The faults falsifier's worst flight with the horizontal barriers alone: nine aircraft at
    42 m/s overtake an intruder at 28 m/s cutting across their course at 19 deg, at their
    altitude; the aircraft nearest it is boxed in by its neighbours (the fleet's pairs first)
    and comes within 4.31 m. With the encounter's vertical barrier (``traffic_vertical``) it steps
    v_sep over or under the intruder."""
    from tools.campaign.falsify import scenario
    from tools.sim.engine import simulate
    case = {"n": 9, "start": "places", "bursts": 1, "part": 4, "sense": "decpomdp", "fault": "intruder", "fault_agent": 4,
            "t_change": 103.38543764473576, "sigma_pos": 3.5579672020147433, "sigma_psi": 0.007050000221671212,
            "loss": 0.052956716522566324, "delay": 0.0313368279157907, "part_t0": -2.6099595140427967,
            "fault_t": -11.474037565116134, "fault_s": 7.189351732004422, "int_angle": -19.185793695452872,
            "int_speed": 28.153896099809817, "int_alt": 0.021541970966417245, "int_miss": -9.150663502777348}
    keys = [1.1747465265751549, -2.290194325210274, -0.9262899188889102, -1.8497627540381112, -0.051997791905830704,
            0.8410261210339001, 0.2810628493470906, 0.6676573337281286, 1.0744180476102045]
    case.update({f"key{k}": x for k, x in enumerate(keys)})
    case["key9"] = 1.952010034387959
    scn = scenario(case, "faults")
    on = simulate(scn, seed=204694, record_dt=1.0)
    off = simulate(scn.override({"safety.traffic_vertical": False}), seed=204694, record_dt=1.0)
    assert off.traffic_min[0] < R_P
    assert on.traffic_min[0] >= SCN.safety.d_safe and on.metrics()["mdba"][0] >= R_P + 2.0


def test_the_latched_vertical_sense_is_kept_from_the_wrong_side():
    """``vertical_row`` with a latched sense: 1 m below the traffic but latched to stay above it,
    the separation counts -1 m, so the barrier asks for a climb (``cz = +1``, ``bz > 0``) of
    more than it would from 1 m above; the geometry's own sense asks for nothing there."""
    from agent.records import INPUT, PEER, empty
    from agent.safe.barrier import vertical_row
    c = CFG.record[0]
    inp, peers = empty(INPUT, 1), empty(PEER, (1, 1))
    inp["t"], inp["pos"][0], inp["vel"][0] = 10.0, (0.0, 0.0, -99.0), (40.0, 0.0, 0.0)
    peers["pos"][0, 0], peers["vel"][0, 0], peers["stamp"], peers["valid"], peers["traffic"] = \
        (100.0, 0.0, -100.0), (-40.0, 0.0, 0.0), 10.0, True, True
    cz, bz, hv, inside = vertical_row(c, inp[0], peers[0, 0], True, False, 1.0)
    assert cz == 1.0 and bz > 0.0 and inside and hv < 0.0
    inp["pos"][0, 2] = -101.0                                     # 1 m above: the same latch
    cz2, bz2, hv2, _ = vertical_row(c, inp[0], peers[0, 0], True, False, 1.0)
    assert cz2 == 1.0 and 0.0 < bz2 < bz and hv2 > hv
    inp["pos"][0, 2] = -99.0
    assert vertical_row(c, inp[0], peers[0, 0], True, False, 0.0)[0] == -1.0   # unlatched: below it
