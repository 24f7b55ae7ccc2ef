"""Wind and turbulence (``[wind]``, simplant/wind.py): the Dryden gusts have the model's variance
and correlation, the air mass carries the aircraft, calm air changes nothing, and the safe
guidance flies the paper's swap and tracking in wind (docs/safety.md, "Wind")."""
from __future__ import annotations

import math

import numpy as np
import pytest

from agent.scenario import load_scenario
from agent.scenario_schema import ScenarioError
from agent.scenario_specs import WindSpec
from simplant.wind import GUST_DT, drift_rows, dryden_params, gust_rows, mean_wind, turbulence
from tools.sim.engine import simulate

R_P = 5.0


def _gusts(level: str, rows: int = 400, steps: int = 1200, dt: float = 0.02, V: float = 42.0, seed: int = 0,
           spacing: float = 1e9, per_run: int = 1):
    """Gusts of ``rows`` aircraft in runs of ``per_run`` (``spacing`` apart), heading north: one
    row per gust sample (every ``GUST_DT`` = 0.1 s of guidance steps ``dt``)."""
    rng = np.random.default_rng(seed)
    R = rows // per_run
    air = turbulence(WindSpec(0.0, 0.0, level, spacing), rows, V, 100.0, dt, rng.standard_normal((R, (per_run + 1) * 5)),
                     rows_per_run=per_run)
    W, psi = np.zeros((rows, 3)), np.zeros(rows)                 # heading north: u = N, v = E, w = D
    out = np.empty((steps, rows, 3))
    for k in range(steps):
        gust_rows(air, psi, rng.standard_normal((R, (per_run + 1) * 5)), W)
        out[k] = W
    return out


def _corr(x: np.ndarray, lag: int) -> float:
    return float(np.mean(x[:-lag] * x[lag:]) / np.mean(x * x))


@pytest.mark.parametrize("level", ["light", "moderate", "severe"])
def test_the_gusts_have_the_dryden_variance_and_correlation(level):
    """MIL-HDBK-1797 low altitude at 100 m (328 ft): sigma_w = 0.1 W20, sigma_u = sigma_v =
    sigma_w / (0.177 + 0.000823 h)^0.4, L_u = L_v = h / (0.177 + 0.000823 h)^1.2, L_w = h (ft).
    The sampled gusts (400 aircraft x 120 s at 10 Hz, started stationary) match the variances within 5 %
    and the correlations ``exp(-V tau / L_u)`` (longitudinal) and ``(1 - V tau / 2 L) exp(-V tau
    / L)`` (lateral, vertical) within 0.03."""
    su, sw, Lu, Lw = dryden_params(level, 100.0)
    assert sw == pytest.approx(0.1 * {"light": 15, "moderate": 30, "severe": 45}[level] * 0.514444)
    assert Lw == pytest.approx(100.0, rel=1e-9) and Lu == pytest.approx(262.8, abs=0.5)
    g = _gusts(level)
    sd = g.reshape(-1, 3).std(axis=0)
    assert sd == pytest.approx([su, su, sw], rel=0.05)
    V, dt = 42.0, GUST_DT
    assert turbulence(WindSpec(0.0, 0.0, level, 20.0), 1, V, 100.0, 0.02).every == 5    # 50 Hz guidance, 10 Hz gusts
    for tau in (0.5, 2.0, 5.0):
        lag = int(round(tau / dt))
        x = V * tau
        assert _corr(g[:, :, 0], lag) == pytest.approx(math.exp(-x / Lu), abs=0.03)
        assert _corr(g[:, :, 1], lag) == pytest.approx((1 - x / (2 * Lu)) * math.exp(-x / Lu), abs=0.03)
        assert _corr(g[:, :, 2], lag) == pytest.approx((1 - x / (2 * Lw)) * math.exp(-x / Lw), abs=0.03)


def test_neighbours_share_the_gusts_as_dryden_correlates_them_at_their_spacing():
    """Pairs 20 m apart (``gust_spacing``): each keeps the Dryden variance, and the two gusts
    correlate as ``exp(-s / L_u)`` (longitudinal) and ``(1 - s / 2L) exp(-s / L)`` (vertical)."""
    su, sw, Lu, Lw = dryden_params("moderate", 100.0)
    g = _gusts("moderate", rows=400, steps=600, spacing=20.0, per_run=2)
    a, b = g[:, 0::2], g[:, 1::2]
    assert g.reshape(-1, 3).std(axis=0) == pytest.approx([su, su, sw], rel=0.06)
    c = [float(np.mean(a[..., k] * b[..., k]) / np.sqrt(np.mean(a[..., k] ** 2) * np.mean(b[..., k] ** 2))) for k in range(3)]
    assert c[0] == pytest.approx(math.exp(-20.0 / Lu), abs=0.02)
    assert c[2] == pytest.approx((1 - 20.0 / (2 * Lw)) * math.exp(-20.0 / Lw), abs=0.02)


def test_calm_air_draws_nothing_and_the_mean_wind_blows_from_where_it_says():
    g = _gusts("none", rows=3, steps=10)
    assert not g.any()
    assert mean_wind(10.0, 270.0) == pytest.approx([0.0, 10.0, 0.0], abs=1e-12)     # from the west: toward the east
    assert mean_wind(5.0, 0.0) == pytest.approx([-5.0, 0.0, 0.0], abs=1e-12)


def test_the_air_mass_carries_the_aircraft_and_the_receiver_sees_ground_velocity():
    """An aircraft flying north at 42 m/s airspeed in a 10 m/s wind from the west: 20 s later it
    is 200 m east of where calm air would have it, its receiver reports (42, 10) m/s over the
    ground, and the safe guidance, told the wind, holds its place (the formation's ground track)."""
    X = np.zeros((1, 7))
    pos = np.zeros((5, 1, 3))
    drift_rows(X, np.array([[0.0, 10.0, 0.0]]), 0.01, 5, pos)
    assert pos[:, 0, 1] == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5]) and X[0, 1] == pytest.approx(0.5)
    base = load_scenario("paper-collision").override({"formation.swaps": [], "duration": 60.0})
    calm = simulate(base, record_dt=0.5)
    windy = simulate(base.override({"wind.speed": 10.0, "wind.from_deg": 270.0}), record_dt=0.5)
    assert windy.e[0, -1].max() < 1.0 and calm.e[0, -1].max() < 1.0
    psi = windy.rec["psi"][0, -1]
    assert np.all(psi < -0.2)                                # crabbed into the wind: heading west of north
    assert simulate(base.override({"wind.speed": 0.0, "wind.from_deg": 123.0}), record_dt=0.5).d.tobytes() == calm.d.tobytes()


def test_the_swap_in_a_10_m_s_crosswind_with_moderate_turbulence():
    """The paper's swap in a 10 m/s wind from the right of the track with moderate turbulence,
    5 seeds: the safe guidance keeps every pair beyond r_p; the paper's hybrid, which flies
    the heading and ground speed as if in calm air, is measured beside it."""
    scn = load_scenario("paper-collision").override({"wind.speed": 10.0, "wind.from_deg": 90.0, "wind.turbulence": "moderate"})
    safe = simulate(scn, runs=5, seed=11).metrics()
    hybrid = simulate(scn.override({"guidance.method": "hybrid"}), runs=5, seed=11).metrics()
    assert np.min(safe["mdba"]) >= R_P and np.max(safe["sse"]) < 3.0
    assert np.min(hybrid["mdba"]) < R_P and np.max(hybrid["sse"]) > 20.0


@pytest.mark.parametrize("from_deg", [0.0, 90.0, 225.0])
def test_tracking_in_a_12_m_s_wind_with_light_turbulence(from_deg):
    """paper-tracking (the weaving reference) in 12 m/s of wind with light turbulence, 3 seeds:
    the safe guidance's worst SSE <= 2 m (calm: 0.80 m); the paper's hybrid drifts off."""
    scn = load_scenario("paper-tracking").override({"wind.speed": 12.0, "wind.from_deg": from_deg, "wind.turbulence": "light"})
    safe = simulate(scn, runs=3, seed=5).metrics()
    hybrid = simulate(scn.override({"guidance.method": "hybrid"}), runs=1, seed=5).metrics()
    assert np.max(safe["sse"]) <= 2.0 and np.min(safe["mdba"]) >= R_P
    assert np.max(hybrid["sse"]) > 10.0


def test_wind_tables_are_checked_with_one_line_errors():
    scn = load_scenario("paper-collision")
    for key, bad in (("wind.speed", -1.0), ("wind.turbulence", "gale"), ("wind.gusty", 1)):
        with pytest.raises(ScenarioError) as e:
            scn.override({key: bad})
        assert key.split(".")[1] in str(e.value) and "\n" not in str(e.value)


def test_the_autopilot_reports_wind_as_arduplane_and_px4_do_and_the_agent_reads_it():
    """simplant/vehicle_telemetry.py in wind: GLOBAL_POSITION_INT carries the ground velocity,
    VFR_HUD the airspeed and the ground speed, WIND (ArduPilot) where the wind blows from and
    WIND_COV (PX4) its NED components; the agent reads either back (agent/process_input.py
    ``wind_of``), and refuses a hostile one."""
    from types import SimpleNamespace
    from agent.link.dialect import mavlink
    from agent.process_input import wind_of
    from simplant.vehicle_telemetry import Telemetry, VehicleState
    w = tuple(mean_wind(10.0, 270.0))                                    # from the west: (0, 10, 0)
    st = VehicleState(np.zeros(3), 0.0, 42.0, 0.0, 0.0, 0.0, 0, 0, 100000, 100000, wind=w)
    tel = Telemetry()
    tel.mav, tel.state, tel.t_us, tel.sysid = mavlink.MAVLink(None, 1, 1), st, 1_000_000, 1
    enc = lambda m: tel.mav.decode(bytearray(m.pack(tel.mav)))            # noqa: E731
    gpi = enc(tel.message(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT))
    assert (gpi.vx, gpi.vy) == (4200, 1000)
    hud = enc(tel.message(mavlink.MAVLINK_MSG_ID_VFR_HUD))
    assert hud.airspeed == pytest.approx(42.0) and hud.groundspeed == pytest.approx(math.hypot(42.0, 10.0), rel=1e-6)
    for mid in (mavlink.MAVLINK_MSG_ID_WIND, mavlink.MAVLINK_MSG_ID_WIND_COV):
        assert wind_of(enc(tel.message(mid))) == pytest.approx((0.0, 10.0, 0.0), abs=1e-4)
    assert wind_of(SimpleNamespace(get_type=lambda: "WIND", direction=float("nan"), speed=3.0)) is None
    assert wind_of(SimpleNamespace(get_type=lambda: "WIND_COV", wind_x=1e9, wind_y=0.0)) is None


def test_a_launched_fleet_flies_its_places_in_a_crosswind(tmp_path):
    """``fleet-launch --wind 10@90 --turbulence light`` (lockstep, 60 s, the paper's places):
    the world's air carries the aircraft 600 m sideways, the agents read the autopilots' WIND
    and hold their places over the ground (final errors a few metres); the run folder's
    scenario.toml says what was flown. A malformed ``--wind`` is a one-line error."""
    import json
    import os
    import subprocess
    import sys
    import tomllib
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "tools.fleet_launch", "--wind", "10@90", "--turbulence", "light", "--lockstep",
                        "--duration", "60", "--out", str(out), "--json", "--quiet", "--free-ports", "--no-figures"],
                       capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(r.stdout)
    assert res["failure"] is None and res["mdba"] >= R_P and max(res["final_error"]) < 4.0, res["final_error"]
    assert tomllib.loads((out / "scenario.toml").read_text())["wind"] == {"speed": 10.0, "from_deg": 90.0, "turbulence": "light"}
    bad = subprocess.run([sys.executable, "-m", "tools.fleet_launch", "--wind", "10", "--out", str(tmp_path / "bad")],
                         capture_output=True, text=True, timeout=120, env=env)
    assert bad.returncode == 2 and "--wind '10': expected SPEED@FROM_DEG" in bad.stderr


def test_the_world_takes_its_wind_from_the_command_line(capsys):
    """``simplant-world --wind SPEED@FROM_DEG --turbulence LEVEL`` override the scenario's
    ``[wind]``; a malformed one is a one-line error naming the option."""
    from simplant.world_cli import build_parser, main, make_world
    w = make_world(build_parser().parse_args(["--wind", "12@45", "--turbulence", "moderate", "--no-radio"]))
    assert (w.scn.wind.speed, w.scn.wind.from_deg, w.scn.wind.turbulence) == (12.0, 45.0, "moderate")
    assert np.linalg.norm(w.W[0] - mean_wind(12.0, 45.0)) < 10.0 and w.gusty        # the mean plus its gusts
    for bad in ("12", "x@45", "-3@10"):
        assert main([f"--wind={bad}", "--duration", "1"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"--wind {bad!r}" in err


# ---- rough air (agent/safe/rough_air.py, docs/safety.md "Rough air") ---------------------------
def test_the_spacing_widens_with_the_briefed_turbulence_and_calm_air_keeps_every_value():
    from agent.safe.rough_air import spaced
    base = load_scenario("paper-collision")
    sf = base.safety
    assert spaced(sf, "none", 100.0) is sf
    for level in ("light", "moderate", "severe"):
        scn = base.override({"wind.turbulence": level, "safety.envelope": level != "severe"})
        su, sw, _, _ = dryden_params(level, 100.0)
        f = 1.0 + sf.rough_v * sw / sf.v_sep
        assert scn.safety.v_sep == pytest.approx(sf.v_sep * f) and scn.safety.layer_h == pytest.approx(sf.layer_h * f)
        assert scn.safety.d_safe == pytest.approx(sf.d_safe + sf.rough_h * su)
        assert scn.safety.v_sep > sf.v_sep and scn.safety.layer_h - scn.safety.v_sep > sf.layer_h - sf.v_sep
        off = base.override({"wind.turbulence": level, "safety.rough_air": False, "safety.envelope": False}).safety
        assert (off.v_sep, off.layer_h, off.d_safe) == (sf.v_sep, sf.layer_h, sf.d_safe)
    assert base.override({"wind.turbulence": "severe", "safety.envelope": False}).safety.v_sep == pytest.approx(9.0, abs=0.02)   # +3 m


#: flights the falsifier found in moderate turbulence with a rule of "Rough air" (docs/safety.md)
#: switched off (safety-campaign --falsify --variant wind-spacing-off / wind-layers-open, 3000
#: flights each): line-abreast join-ups with one agent partitioned; (seed, case, the rule's switch)
ROUGH_AIR_FLIGHTS = {
    # neighbours gusted into each other's 2 m headroom (layers 8 m, v_sep 6 m): 4.34 m; the spacing
    # widened for moderate turbulence (10.7 m, 8.0 m). Its change (60 s) comes before the plan has
    # the join-up settled: deferred (safety.defer) it keeps 7.09 m even without the widening, so the
    # flight the search found is the one with both off
    "spacing": (512, {"n": 7, "start": "abreast", "bursts": 0, "part": 5, "sense": "rules", "turbulence": "moderate",
        "t_change": 10.0, "sigma_pos": 2.1459, "sigma_psi": 0.01, "loss": 0.2026, "delay": 0.0142, "part_t0": 7.9051,
        "key0": -1.7163, "key1": 1.1083, "key2": 0.4733, "key3": -0.6421, "key4": 0.3102, "key5": -0.4397, "key6": 0.4257,
        "key7": 0.5858, "key8": -0.1458, "key9": 0.8334, "wind_speed": 2.2495, "wind_from": 105.6468},
        {"safety.rough_air": False, "safety.defer": False}),
    # a mover squeezed off its layer into that of a partitioned mover it cannot hear: 1.36 m; the
    # unheard mover's layer kept clear (layer_keep)
    "layer_keep": (1158, {"n": 6, "start": "abreast", "bursts": 1, "part": 6, "sense": "decpomdp", "turbulence": "moderate",
        "t_change": 150.0, "sigma_pos": 3.5299, "sigma_psi": 0.0018, "loss": 0.1839, "delay": 0.0826, "part_t0": 15.1956,
        "key0": -2.673, "key1": -1.2266, "key2": 1.2191, "key3": -3.0, "key4": -2.6171, "key5": -0.955, "key6": -0.7492,
        "key7": -2.4334, "key8": -1.9748, "key9": 2.641, "wind_speed": 9.0358, "wind_from": 144.0213},
        {"safety.layer_keep": False}),
}


@pytest.mark.parametrize("name", list(ROUGH_AIR_FLIGHTS))
def test_the_falsifiers_rough_air_flights_stay_beyond_r_p(name):
    from tools.campaign import falsify as F
    seed, case, off = ROUGH_AIR_FLIGHTS[name]
    scn = F.scenario(case, "wind-moderate")
    assert simulate(scn, seed=seed, record_dt=1.0).d.min() >= R_P + 2.0
    assert simulate(scn.override(off), seed=seed, record_dt=1.0).d.min() < R_P     # the flight the search found


def test_the_moderate_turbulence_worst_case_stays_beyond_r_p():
    """The one flight of 3000 (``--variant wind-moderate``) that came below r_p before
    ``stale_plan``: N = 5 on its places, agent 3 partitioned from 0.3 s before the change, 3.8 m
    of position noise, a 14 m/s wind from 239 deg, moderate turbulence. Its neighbours' stale
    reports grew to 18-22 m about places 20 m apart, its program went infeasible and its least
    violation pushed it 37 m off its place, and its neighbour (agent 2, whose reports of agent 3
    grew alike) 23 m off its own: they met at 1.60 m. With the plan's prediction replacing a
    report grown past it, agent 2 holds its place within 7 m and the flight keeps 9.1 m."""
    from tools.campaign import falsify as F
    case = {"n": 5, "start": "places", "bursts": 1, "part": 8, "sense": "rules", "turbulence": "moderate",
            "t_change": 107.7501, "sigma_pos": 3.8442, "sigma_psi": 0.0082, "loss": 0.1645, "delay": 0.0432,
            "part_t0": -0.2826, "key0": 0.6118, "key1": 0.2493, "key2": 0.3803, "key3": -1.5272, "key4": 0.5799,
            "key5": 0.8026, "key6": -1.2396, "key7": -0.9769, "key8": 1.1871, "key9": 0.2983, "wind_speed": 13.9509,
            "wind_from": 238.8876}
    scn = F.scenario(case, "wind-moderate")
    on = simulate(scn, seed=2497, record_dt=1.0)
    off = simulate(scn.override({"safety.stale_plan": False}), seed=2497, record_dt=1.0)
    after = (on.t > 107.75) & (on.t < 140.0)
    assert on.d.min() >= R_P + 2.0 and off.d.min() < R_P                  # the flight the search found
    assert on.e[0][after][:, 1].max() < 10.0 < 20.0 < off.e[0][after][:, 1].max()   # the heard stayer held its place


# ---- JSBSim's own air, the cross-check (simplant/jsbsim_plant.py ``set_air``) -----------------
def test_jsbsim_flies_its_own_wind_and_its_gusts_match_ours():
    """A c172p in a 10 m/s wind from the east weathervanes into it (sideslip < 1 deg): its ground
    velocity is its air velocity plus the wind it reports. JSBSim's own Dryden turbulence
    (MIL-F-8785C "Milspec", W20 of the level) at 100 m has our intensities within 10 % and the
    longitudinal correlation at 2 s within 0.05 (simplant/wind.py)."""
    pytest.importorskip("jsbsim")
    from simplant.airframes import make_airframe
    from simplant.jsbsim_plant import FT
    af = make_airframe({"model": "jsbsim"})
    af.set_air(mean_wind(10.0, 90.0), "none", [1])
    X = af.init_state(np.array([[0.0, 0.0, -100.0]]), np.zeros(1), np.full(1, 42.0))
    for _ in range(3000):
        X = af.step(X, np.array([[42.0, 0.0, 100.0]]), 0.01)
    f = af._fdms[0]
    g = np.array([f["velocities/v-north-fps"], f["velocities/v-east-fps"]]) * FT
    air = X[0, 4] * np.array([math.cos(X[0, 3]), math.sin(X[0, 3])])
    assert af.wind()[0] == pytest.approx([0.0, -10.0, 0.0], abs=1e-9)
    assert abs(f["aero/beta-deg"]) < 1.0 and np.linalg.norm(g - air - af.wind()[0, :2]) < 0.5
    n, level = 4, "moderate"
    af = make_airframe({"model": "jsbsim"})
    af.set_air(np.zeros(3), level, list(range(1, n + 1)))
    X = af.init_state(np.column_stack([np.arange(n) * 50.0, np.zeros(n), np.full(n, -100.0)]), np.zeros(n), np.full(n, 42.0))
    U, W = np.tile([42.0, 0.0, 100.0], (n, 1)), []
    for k in range(11000):
        X = af.step(X, U, 0.01)
        if k >= 1000 and k % 10 == 0:
            W.append(af.wind())
    W = np.array(W)
    su, sw, Lu, _ = dryden_params(level, 100.0)
    assert W.reshape(-1, 3).std(axis=0) == pytest.approx([su, su, sw], rel=0.10)
    assert _corr(W[:, :, 0], 20) == pytest.approx(math.exp(-42.0 * 2.0 / Lu), abs=0.05)


def test_the_simulator_flies_jsbsim_in_its_own_wind():
    """fleet-sim with ``airframe.model = "jsbsim"`` and ``[wind]``: no drift or gusts of ours are
    added; the air data report JSBSim's air, and the safe guidance crabs the c172p into a 10 m/s
    wind from the east (headings asin(10 / 42) = 14 deg east of north on the straight reference, on
    average over the aircraft and the last 10 s) and keeps the pairs."""
    pytest.importorskip("jsbsim")
    scn = load_scenario("paper-collision").override({"airframe.model": "jsbsim", "wind.speed": 10.0,
                                                     "wind.from_deg": 90.0, "duration": 60.0})
    r = simulate(scn, record_dt=1.0)
    psi = r.rec["psi"][0, -10:]
    assert float(psi.mean()) == pytest.approx(math.asin(10.0 / 42.0), abs=0.06) and r.d.min() >= R_P
