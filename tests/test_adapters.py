"""Autopilot adapters: pure mappings (ArduPlane roll/speed/altitude, PX4 path) and short lockstep
flights of the paper's scenario against each simplant personality, held to the generic path's
targets (the in-process simulator = the generic lockstep path, tests/test_agent_process.py).

Loopback only, free ports, every child in its own process group, bounded in time.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from agent.adapters import Command, Limits, State, autopilot_kind, make_adapter, mavlink
from agent.adapters.ardupilot import ROLL_ONLY_MASK, bank_for_turn, quaternion_roll
from agent.adapters.generic import SETPOINT_TYPE_MASK
from agent.adapters.px4 import PATH_MASK, arc_point
from tools.launch import procs
from tools.launch.scaled import on_place_scenario

ENV = {"OMP_NUM_THREADS": "1"}
ST = State(pos=(10.0, -5.0, -100.0), psi=0.3, speed=42.0, alt_amsl=684.0)


# ---------------------------------------------------------------- pure mappings
def test_autopilot_from_heartbeat():
    assert autopilot_kind(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA) == "ardupilot"
    assert autopilot_kind(mavlink.MAV_AUTOPILOT_PX4) == "px4"
    assert autopilot_kind(mavlink.MAV_AUTOPILOT_GENERIC) == "generic"
    with pytest.raises(ValueError):
        make_adapter("inav", 1)


def test_generic_is_the_old_velocity_yawrate_setpoint():
    (m,) = make_adapter("generic", 2).messages(Command(1234, 40.0, 0.1, 120.0), ST)
    assert m.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and m.type_mask == SETPOINT_TYPE_MASK == 1507
    assert m.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED and m.time_boot_ms == 1234
    assert (m.target_system, m.target_component) == (2, 1)
    assert math.isclose(math.hypot(m.vx, m.vy), 40.0) and math.isclose(math.atan2(m.vy, m.vx), 0.3)
    assert m.z == -120.0 and m.yaw_rate == 0.1


def test_ardupilot_roll_only_attitude_and_rate_limited_commands():
    lim = Limits(v_min=25.0, v_max=60.0, roll_max=math.radians(45))
    ad = make_adapter("ardupilot", 1, limits=lim)
    assert ROLL_ONLY_MASK == 198          # pitch-rate, yaw-rate, throttle, attitude ignored
    out = ad.messages(Command(0, 70.0, 0.1, 100.0), ST)
    kinds = [m.get_type() for m in out]
    assert kinds == ["COMMAND_INT", "COMMAND_INT", "SET_ATTITUDE_TARGET"]
    spd, alt, att = out
    assert spd.command == mavlink.MAV_CMD_GUIDED_CHANGE_SPEED and spd.param1 == mavlink.SPEED_TYPE_AIRSPEED
    assert spd.param2 == 60.0                                       # clamped into AIRSPEED_MIN..MAX
    assert alt.command == mavlink.MAV_CMD_GUIDED_CHANGE_ALTITUDE and alt.z == 100.0
    assert alt.frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
    assert att.type_mask == 198 and att.time_boot_ms == 0
    assert math.isclose(quaternion_roll(att.q), math.atan(42.0 * 0.1 / 9.80665), rel_tol=1e-6)
    # next step, nothing changed: only the attitude target (commands are rate-limited)
    assert [m.get_type() for m in ad.messages(Command(20, 70.0, 0.1, 100.0), ST)] == ["SET_ATTITUDE_TARGET"]
    # a speed change inside the minimum interval waits; after it, goes
    assert [m.get_type() for m in ad.messages(Command(40, 50.0, 0.0, 100.0), ST)] == ["SET_ATTITUDE_TARGET"]
    out = ad.messages(Command(120, 50.0, 0.0, 100.0), ST)
    assert out[0].command == mavlink.MAV_CMD_GUIDED_CHANGE_SPEED and out[0].param2 == 50.0
    # roll limited to the vehicle's limit; ArduPlane refuses altitude 0 (asks the floor instead)
    assert bank_for_turn(42.0, 5.0, math.radians(45)) == pytest.approx(math.radians(45))
    ad2 = make_adapter("ardupilot", 1, limits=Limits(alt_min=10.0))
    assert ad2.messages(Command(0, 40.0, 0.0, 0.0), ST)[1].z == 10.0


def test_px4_path_setpoint_point_tangent_curvature():
    ad = make_adapter("px4", 3, limits=Limits(home_alt=584.0), lookahead=1.0)
    out = ad.messages(Command(500, 45.0, 0.2, 110.0), ST)
    assert [m.get_type() for m in out] == ["PARAM_SET", "SET_POSITION_TARGET_LOCAL_NED"]
    assert out[0].param_id == "FW_AIRSPD_TRIM" and out[0].param_value == 45.0
    sp = out[1]
    assert sp.type_mask == PATH_MASK == 3072 and sp.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
    n, e, chi = arc_point(10.0, -5.0, 0.3, 42.0, 0.2, 1.0)
    assert (sp.x, sp.y) == pytest.approx((n, e)) and sp.z == pytest.approx(-110.0)
    assert math.atan2(sp.vy, sp.vx) == pytest.approx(chi) and sp.vz == 0.0 and sp.afz == 0.0
    v = np.array([sp.vx, sp.vy])
    a = np.array([sp.afx, sp.afy])
    # curvature PX4 derives: |a_n| / |v|^2 = omega / v; to the right for omega > 0
    assert np.linalg.norm(a) / v.dot(v) == pytest.approx(0.2 / 42.0)
    assert v[0] * a[1] - v[1] * a[0] > 0
    # the point is a point of the commanded circle: distance to its centre = v / omega
    R = 42.0 / 0.2
    c = np.array([10.0, -5.0]) + R * np.array([-math.sin(0.3), math.cos(0.3)])
    assert np.linalg.norm(np.array([sp.x, sp.y]) - c) == pytest.approx(R)
    # in PX4's local frame (LOCAL_POSITION_NED offset) instead of ours
    st = State(pos=ST.pos, psi=ST.psi, speed=42.0, alt_amsl=684.0, local_ned=(110.0, 95.0, -3.0))
    sp2 = ad.messages(Command(520, 45.0, 0.2, 110.0), st)[-1]
    assert (sp2.x - sp.x, sp2.y - sp.y) == pytest.approx((100.0, 100.0)) and sp2.z == pytest.approx(-13.0)


# ---------------------------------------------------------------- flights
def generic_reference(path, duration):
    """Final formation error and minimum separation of the generic path (in-process simulator)."""
    from agent.navigation import formation_offsets
    from agent.reference import reference_trajectory
    from agent.scenario import load_scenario
    from tools.sim.engine import simulate
    from tools.sim.metrics import formation_error, pair_distances
    scn = load_scenario(str(path))
    res = simulate(str(path), duration=duration, record_dt=scn.guidance_dt)
    t, pos = np.asarray(res.rec["t"] if "t" in res.rec else res.gt), res.rec["pos"][0]
    t = t[:pos.shape[0]]
    ref = reference_trajectory(scn, t)
    f = formation_offsets(np.asarray(scn.thetas_at(t)), ref.psi[:, None], np.full((t.size, 3), scn.formation.r_r))
    e = formation_error(ref.pos[:, None, :2] + f, pos)
    return e[-1], float(pair_distances(pos).min()), e


def fly(tmp_path, autopilot, path, duration):
    out = tmp_path / f"run_{autopilot}"
    r = subprocess.run([sys.executable, "-m", "tools.fleet_launch", "--n", "3", "--lockstep", "--duration",
                        str(duration), "--scenario", str(path), "--autopilot", autopilot, "--out", str(out),
                        "--json", "--quiet", "--free-ports", "--no-figures", "--wall-timeout", "100"],
                       capture_output=True, text=True, timeout=110, env={**__import__("os").environ, **ENV})
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads(r.stdout.strip().splitlines()[-1])
    for name, pid in res["pids"].items():
        assert not procs.alive(pid), f"{name} (pid {pid}) left behind"
    return res, out


ARDUPLANE_TURN = pytest.mark.xfail(strict=True, reason=(
    "measured 2026-12-14: on the turning reference (40 s, omega_r sine from 25 s) the ArduPlane "
    "adapter ends at 2.3 / 7.1 / 9.1 m, min separation 11.8 m (in-process generic 2.1 / 1.7 / 5.3 m, "
    "21.0 m). Not the turn: roll = atan(v omega / g) is undone exactly by the personality and the airframe "
    "(same 45 deg bank saturation and roll lag as the generic path). The speed channel: v_cmd dithers "
    "0.22 m/s rms step to step and the 10 Hz / 0.1 m/s GUIDED_CHANGE_SPEED rate limit holds it (0.19 m/s "
    "rms); the generic adapter with that same hold ends at 2.1 / 7.0 / 11.8 m, the ArduPlane adapter "
    "sending speed every step at 2.9 / 0.9 / 2.0 m but min separation 6.6 m, and generic lockstep at "
    "3.0 / 1.6 / 2.5 m, 9.1 m: the turning case is sensitive to 0.1 m/s command perturbations, no "
    "adapter rate makes it meet the in-process targets; open in issue 7"))


@pytest.mark.parametrize("autopilot,scenario,duration", [
    ("ardupilot", "paper-collision", 15.0), ("px4", "paper-collision", 15.0),
    pytest.param("ardupilot", "paper-tracking", 40.0, marks=ARDUPLANE_TURN), ("px4", "paper-tracking", 40.0)])
def test_adapter_flies_the_paper_scenario_like_the_generic_path(tmp_path, autopilot, scenario, duration):
    """paper-tracking for 40 s includes 15 s of the turning reference (omega_r = 0.05 sin(0.23 t), t > 25 s)."""
    path = on_place_scenario(scenario, tmp_path / "on_place.toml")
    e_gen, d_gen, _ = generic_reference(path, duration)
    res, out = fly(tmp_path, autopilot, path, duration)
    assert res["failure"] is None and res["samples"] == int(duration / 0.02)
    world = res["world"]
    assert all(v["failsafe_events"] == 0 and v["rejected"] == 0 for v in world["vehicles"])
    # the vehicles were flown by this adapter's messages (agents picked it from HEARTBEAT)
    err = "".join((out / f"agent{i}.err").read_text() for i in (1, 2, 3))
    assert err.count(f"autopilot {autopilot}") == 3, err[-1500:]
    assert err.count("in control") == 3
    e = np.array(res["final_error"])
    r_d, r_s = 7.0, 3.0
    assert res["formation_achieved"] and e.max() < r_d
    assert e.max() <= max(e_gen.max(), 1.0) + 2.0, (e, e_gen)          # the generic path's target
    assert not res["collision"] and res["mdba"] > r_s
    assert res["mdba"] >= 0.8 * d_gen, (res["mdba"], d_gen)
