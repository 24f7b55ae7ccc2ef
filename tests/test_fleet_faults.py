"""Faults a user injects with ``fleet-launch --fault`` (docs/fleet.md, Faults): the world and the
agents are separate processes; a killed agent's aircraft flies its CRUISE failsafe and stays
visible through its ADS-B (2 Hz), a frozen one resumes and takes control again, a restarted one
asks for GUIDED and re-forms. Every pair must stay beyond r_p for the whole flight."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import types

import pytest

from agent.adapters.control import HardwareControl, HardwareOptions

ENV = {**os.environ, "OMP_NUM_THREADS": "1"}
R_P, R_D = 5.0, 7.0


def launch(tmp_path, *args, timeout=600):
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "tools.fleet_launch", "--n", "3", *args, "--out", str(out),
                        "--json", "--quiet", "--free-ports", "--no-figures"],
                       capture_output=True, text=True, timeout=timeout, env=ENV)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout), out


def test_a_killed_agent_restarted_in_lockstep(tmp_path):
    """Agent 1 killed at 140 s (before the paper's swap) and restarted at 170 s: its aircraft
    flies CRUISE, seen through its ADS-B; restarted, it asks for GUIDED and re-forms."""
    res, out = launch(tmp_path, "--lockstep", "--duration", "200", "--fault", "kill:1@140", "--fault", "restart:1@170")
    assert [(f["event"], f["agent"]) for f in res["faults"]] == [("kill", 1), ("restart", 1)]
    assert all(abs(f["t_fleet"] - f["t_planned"]) < 2.0 for f in res["faults"]), res["faults"]
    assert res["failure"] is None and res["mdba"] >= R_P, res["mdba"]
    assert max(res["final_error"]) <= R_D, res["final_error"]          # everyone back on its place
    assert res["world"]["barrier_rejoins"] >= 1
    assert all(a.get("exit_code") == 0 for a in res["agents"]), res["agents"]
    assert (out / "agents" / "agent1-life1.csv").stat().st_size > 0      # the first life's log kept


def test_a_15_s_lockstep_freeze_across_the_swap(tmp_path):
    """Agent 1 frozen for 15 s from 140 s (past the world's 10 s lockstep barrier timeout): it
    re-attaches, asks for GUIDED, takes control again and the fleet re-forms."""
    res, out = launch(tmp_path, "--lockstep", "--duration", "175", "--fault", "freeze:1@140:15")
    assert [(f["event"], f["agent"]) for f in res["faults"]] == [("freeze", 1), ("resume", 1)]
    assert res["failure"] is None and res["mdba"] >= R_P, res["mdba"]
    assert max(res["final_error"]) <= R_D and res["world"]["barrier_rejoins"] >= 1, res["final_error"]
    err = (out / "agent1.err").read_text()
    assert "re-attaching" in err and err.rindex("in control") > err.index("re-attaching")


@pytest.mark.slow
def test_a_real_time_freeze_of_10_s_across_the_swap(tmp_path):
    """Agent 1 stopped (SIGSTOP) for 10 s of real time across the paper's swap (0.88 m before)."""
    res, _ = launch(tmp_path, "--duration", "175", "--fault", "freeze:1@140:10", timeout=400)
    assert res["mdba"] >= R_P and max(res["final_error"]) <= R_D, (res["mdba"], res["final_error"])


def _hw(state: str):
    hw = HardwareControl(HardwareOptions(autopilot="generic"), 1, types.SimpleNamespace(send=lambda m: None),
                         lambda text: None)
    hw.state = state
    hw.obs.armed, hw.obs.custom_mode = True, 4
    return hw


@pytest.mark.parametrize("state, after", [("control", "waiting"), ("streaming", "waiting"),
                                          ("released", "released"), ("waiting", "waiting")])
def test_reattach_after_a_stall_forgets_the_old_mode(state, after):
    """After a stall the mode heard before it is old: the agent waits for a fresh HEARTBEAT; an
    agent someone else took (released) stays released."""
    hw = _hw(state)
    hw.reattach(11.0)
    assert hw.state == after
    if state in ("control", "streaming"):
        assert hw.obs.custom_mode is None and "stalled 11.0 s: re-attaching" in hw.events
    else:
        assert hw.obs.custom_mode == 4


def test_an_intruder_in_sitl_is_heard_by_adsb_and_avoided(tmp_path):
    """A scenario's intruder in the world (simplant/adsb.py IntruderTraffic): its ADSB_VEHICLE
    reaches every agent, which holds it in a traffic slot and its turn rate from two reports;
    crossing the formation at its altitude, 40 m/s from the right while turning at 6 deg/s, it
    passes every aircraft beyond r_p."""
    import copy
    from agent.scenario import load_scenario
    from tools.launch.scaled import dumps_toml, on_place_scenario
    base = on_place_scenario("paper-collision", tmp_path / "on_place.toml")
    raw = copy.deepcopy(load_scenario(str(base)).raw)
    raw["formation"]["swaps"] = []
    raw["intruders"] = [{"t_cpa": 30.0, "angle": -90.0, "speed": 40.0, "alt": 0.0, "miss": 0.0, "adsb_rate": 1.0,
                         "turn": 6.0}]
    path = tmp_path / "intruder.toml"
    path.write_text(dumps_toml(raw))
    res, out = launch(tmp_path, "--scenario", str(path), "--lockstep", "--duration", "60")
    assert res["world"]["intruders"]["reports"] >= 59
    assert res["traffic_min"] >= R_P and res["mdba"] >= R_P, (res["traffic_min"], res["mdba"])
    for a in res["agents"]:
        assert a["adsb"]["filled_traffic"] > 0, a["adsb"]


def test_one_aircraft_on_the_pid_guidance_in_a_launched_fleet(tmp_path):
    """``fleet-launch --method-of 1=pid``: agent 1 flies the PID guidance through the paper's
    swap, agents 2 and 3 the safe guidance, each its own process reading who flies what from the
    run folder's scenario.toml; its peers take the whole responsibility (in-process: 10.68 m)."""
    import tomllib
    res, out = launch(tmp_path, "--lockstep", "--duration", "175", "--method-of", "1=pid")
    assert res["methods"] == ["pid", "safe", "safe"]
    assert tomllib.loads((out / "scenario.toml").read_text())["fleet"]["methods"] == ["pid", "", ""]
    assert res["failure"] is None and res["mdba"] >= R_P + 2.0, res["mdba"]
    assert all(a.get("exit_code") == 0 for a in res["agents"]), res["agents"]
