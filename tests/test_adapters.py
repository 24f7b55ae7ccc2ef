"""Autopilot adapters: pure mappings (ArduPlane roll/speed/altitude, PX4 path) and short lockstep
flights of the paper's scenario against each simplant personality, held to the scenario's
targets and to the generic SITL path (the same lockstep fleet with the generic adapter).

Loopback only, free ports, every child in its own process group, bounded in time.
"""
from __future__ import annotations

import json
import math
import os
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


def test_ardupilot_roll_only_attitude_and_speed_at_the_guidance_rate():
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
    # next step, nothing changed: only the attitude target
    assert [m.get_type() for m in ad.messages(Command(20, 70.0, 0.1, 100.0), ST)] == ["SET_ATTITUDE_TARGET"]
    # default speed channel: every change of >= 0.01 m/s goes at once, at the guidance rate
    # (ArduPlane has no rate limit of its own on GUIDED_CHANGE_SPEED)
    out = ad.messages(Command(40, 59.99, 0.0, 100.0), ST)
    assert [m.get_type() for m in out] == ["COMMAND_INT", "SET_ATTITUDE_TARGET"]
    assert out[0].command == mavlink.MAV_CMD_GUIDED_CHANGE_SPEED and out[0].param2 == pytest.approx(59.99)
    out = ad.messages(Command(60, 59.98, 0.0, 100.0), ST)
    assert out[0].command == mavlink.MAV_CMD_GUIDED_CHANGE_SPEED and out[0].param2 == pytest.approx(59.98)
    # below the quantum (cm/s): nothing; the unchanged value is refreshed after 2 s (a lost command heals)
    assert [m.get_type() for m in ad.messages(Command(80, 59.982, 0.0, 100.0), ST)] == ["SET_ATTITUDE_TARGET"]
    out = ad.messages(Command(2060, 59.98, 0.0, 100.0), ST)
    assert [m.command for m in out[:-1]] == [mavlink.MAV_CMD_GUIDED_CHANGE_SPEED, mavlink.MAV_CMD_GUIDED_CHANGE_ALTITUDE]
    # a lighter link (docs/hardware.md, link budget): a 0.1 m/s quantum and >= 0.1 s between commands
    held = make_adapter("ardupilot", 1, limits=lim, speed_quantum=0.1, speed_interval=0.1)
    held.messages(Command(0, 50.0, 0.0, 100.0), ST)
    assert [m.get_type() for m in held.messages(Command(20, 50.05, 0.0, 100.0), ST)] == ["SET_ATTITUDE_TARGET"]
    assert [m.get_type() for m in held.messages(Command(40, 50.5, 0.0, 100.0), ST)] == ["SET_ATTITUDE_TARGET"]
    out = held.messages(Command(120, 50.5, 0.0, 100.0), ST)
    assert out[0].command == mavlink.MAV_CMD_GUIDED_CHANGE_SPEED and out[0].param2 == 50.5
    # roll limited to the vehicle's limit; ArduPlane refuses altitude 0 (asks the floor instead)
    assert bank_for_turn(42.0, 5.0, math.radians(45)) == pytest.approx(math.radians(45))
    ad2 = make_adapter("ardupilot", 1, limits=Limits(alt_min=10.0))
    assert ad2.messages(Command(0, 40.0, 0.0, 0.0), ST)[1].z == 10.0


def test_speed_rule_options_reach_the_adapter_from_the_command_line():
    """--speed-quantum / --speed-interval (uav-agent) set the airspeed re-send rule of the
    ArduPlane and PX4 adapters; unset, each keeps its own default; bad values are refused."""
    import argparse

    from agent.adapters.control import HardwareControl
    from agent.adapters.options import add_hardware_options, hardware_from_args

    def control(*argv, kind):
        p = argparse.ArgumentParser()
        add_hardware_options(p)
        opts = hardware_from_args(p.parse_args(["--autopilot", kind, *argv]))
        return HardwareControl(opts, 1, link=None, say=lambda s: None).adapter.speed_rl

    rl = control("--speed-quantum", "0.1", "--speed-interval", "0.1", kind="ardupilot")
    assert (rl.quantum, rl.min_interval) == (0.1, 0.1)
    rl = control(kind="ardupilot")
    assert (rl.quantum, rl.min_interval) == (0.01, 0.0)
    rl = control("--speed-interval", "1", kind="px4")
    assert (rl.quantum, rl.min_interval) == (0.1, 1.0)
    p = argparse.ArgumentParser()
    add_hardware_options(p)
    for bad in (["--speed-quantum", "-1"], ["--speed-interval", "nan"]):
        with pytest.raises(SystemExit):
            p.parse_args(bad)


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
def fly(tmp_path, autopilot, path, duration):
    out = tmp_path / f"run_{autopilot}"
    r = subprocess.run([sys.executable, "-m", "tools.fleet_launch", "--n", "3", "--lockstep", "--duration",
                        str(duration), "--scenario", str(path), "--autopilot", autopilot, "--out", str(out),
                        "--json", "--quiet", "--free-ports", "--no-figures", "--wall-timeout", "300"],
                       capture_output=True, text=True, timeout=320, env={**os.environ, **ENV})   # bounds
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads(r.stdout.strip().splitlines()[-1])
    for name, pid in res["pids"].items():
        assert not procs.alive(pid), f"{name} (pid {pid}) left behind"
    # a clean flight, flown by this adapter's messages (the agents picked it from HEARTBEAT)
    assert res["failure"] is None and res["samples"] == int(duration / 0.02)
    assert all(v["failsafe_events"] == 0 and v["rejected"] == 0 for v in res["world"]["vehicles"])
    err = "".join((out / f"agent{i}.err").read_text() for i in (1, 2, 3))
    assert err.count(f"autopilot {autopilot}") == 3, err[-1500:]
    assert err.count("in control") == 3
    return res


@pytest.fixture(scope="module")
def generic_sitl(tmp_path_factory):
    """The generic SITL path (the same lockstep fleet, generic adapter), flown once per
    (scenario, duration) and shared by every adapter's parametrisation."""
    cache = {}

    def get(scenario, duration):
        if (scenario, duration) not in cache:
            tmp = tmp_path_factory.mktemp(f"generic-{scenario}-{duration:g}s")
            res = fly(tmp, "generic", on_place_scenario(scenario, tmp / "on_place.toml"), duration)
            assert res["formation_achieved"] and not res["collision"], res["final_error"]
            cache[scenario, duration] = res
        return cache[scenario, duration]
    return get


@pytest.mark.parametrize("autopilot,scenario,duration", [
    ("ardupilot", "paper-collision", 15.0), ("px4", "paper-collision", 15.0),
    ("ardupilot", "paper-tracking", 40.0), ("px4", "paper-tracking", 40.0)])
def test_adapter_flies_the_paper_scenario_like_the_generic_path(tmp_path, generic_sitl, autopilot, scenario,
                                                                 duration):
    """paper-tracking for 40 s includes 15 s of the turning reference (omega_r = 0.05 sin(0.23 t), t > 25 s).

    The reference is the generic SITL path, not the in-process simulator: started exactly on
    its places the in-process fleet sits on an equilibrium that the hybrid's lateral loop does
    not hold (measured: in-process with agents 1 and 3 moved 1 cm off their places, a mirror
    cross-track oscillation of up to 7.4 m, min separation 10.2 m instead of 21.2 m). Every SITL
    path is kicked off it within seconds (GLOBAL_POSITION_INT's 1 cm quantisation, the
    adapter's own mapping), generic included (up to 9.0 m error, min separation 9.1 m at
    t = 12 s, straight flight). Which excursion a flight shows at a given instant depends on
    centimetre-level differences (the ArduPlane adapter with a 0.01 / 0.02 / 0.05 / 0.1 m/s
    speed quantum: min separation 6.6 / 6.6 / 11.2 / 21.1 m). So:
    - scenario targets, absolute: formation achieved with every final error < r_d; no
      collision (MDBA > r_s);
    - relative to the generic SITL path, on quantities that average over or bound the
      excursion rather than sample its phase: the worst agent's mean formation error over
      the flight (the scenario's SSE, its 50 s window covers these flights) within the
      scenario's settle band (2 m) of the generic path's worst; and no agent in the danger zone
      (MDBA > r_p) when the generic path keeps out of it, else >= 0.8 x the generic MDBA.
      The final error is not compared with the generic path's: a phase sample (PX4 on the
      turning flight ends at 5.3 m against generic 3.0 m with the lower mean error, 1.6 vs 2.2 m).
    """
    gen = generic_sitl(scenario, duration)
    res = fly(tmp_path, autopilot, on_place_scenario(scenario, tmp_path / "on_place.toml"), duration)
    par = res["metrics"]["params"]
    assert par["sse_window"] >= duration          # the SSE is the mean over the whole flight
    e, sse = np.array(res["final_error"]), np.array(res["metrics"]["sse"][0])
    sse_gen = np.array(gen["metrics"]["sse"][0])
    why = (f"{autopilot}: final {np.round(e, 2)} sse {np.round(sse, 2)} mdba {res['mdba']:.2f}; generic SITL: "
           f"final {np.round(gen['final_error'], 2)} sse {np.round(sse_gen, 2)} mdba {gen['mdba']:.2f}")
    assert res["formation_achieved"] and e.max() < par["r_d"], why
    assert not res["collision"] and res["mdba"] > par["r_s"], why
    assert sse.max() <= sse_gen.max() + par["settle_band"], why
    floor = par["r_p"] if gen["mdba"] > par["r_p"] else 0.8 * gen["mdba"]
    assert res["mdba"] > floor, why
