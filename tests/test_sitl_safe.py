"""The safe default in SITL (docs/safety.md): the Sec. 5.3 swap flown by separate agent
processes over MAVLink, lockstep, with the guideline's 10 % loss / 5 ms on the peer link
(generic autopilot) and against the ArduPlane and PX4 personalities: no pair below r_p, no time
in the danger zone, every agent back within r_d within 60 s of the swap. The swap comes at 20 s
(the fleet starts on its places) instead of 150 s to keep the flights short."""
from __future__ import annotations

import copy
import json
import os
import subprocess
import sys

import pytest

from agent.scenario import load_scenario
from tools.launch import procs
from tools.launch.scaled import dumps_toml, places_start

T_SWAP, DURATION = 20.0, 85.0


def swap_scenario(path):
    raw = copy.deepcopy(load_scenario("paper-collision").raw)
    for key, value in places_start(raw).items():
        section, field = key.split(".")
        raw[section][field] = value
    raw["formation"]["swaps"] = [{"t": T_SWAP, "agents": [1, 3]}]
    raw["name"] = "paper-collision-swap-at-20"
    path.write_text(dumps_toml(raw))
    return path


@pytest.mark.parametrize("autopilot, link", [("generic", ["--loss", "0.1", "--delay", "5ms"]),
                                             ("ardupilot", []), ("px4", [])])
def test_sitl_safe_default_flies_the_swap(tmp_path, autopilot, link):
    scn = swap_scenario(tmp_path / "swap.toml")
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "tools.fleet_launch", "--n", "3", "--lockstep", *link,
                        "--duration", str(DURATION), "--scenario", str(scn), "--autopilot", autopilot,
                        "--out", str(out), "--json", "--quiet", "--free-ports", "--no-figures",
                        "--wall-timeout", "400"],
                       capture_output=True, text=True, timeout=420, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads(r.stdout.strip().splitlines()[-1])
    for name, pid in res["pids"].items():
        assert not procs.alive(pid), f"{name} (pid {pid}) left behind"
    assert res["failure"] is None and res["samples"] == int(DURATION / 0.02)
    s = load_scenario(scn)
    fm = s.formation
    assert not res["collision"] and res["mdba"] >= fm.r_p, res["mdba"]
    m = res["metrics"]
    assert m["danger_time_max"][0] == 0.0
    # back within r_d for good within 60 s of the swap (truth from the tlogs)
    assert m["reform_time"][0] is not None and m["reform_time"][0] <= 60.0, m["reform_time"]
    if link:
        for a in res["agents"]:
            imp = a["impairment"]
            assert 0.05 < imp["lost"] / imp["submitted"] < 0.15
