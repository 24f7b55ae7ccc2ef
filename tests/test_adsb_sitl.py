"""A silent aircraft is still an aircraft (docs/sitl.md "ADS-B"): the paper's swap (paper-collision,
swap at 150 s) flown in lockstep by separate world and agent processes, agent 1's process killed
with SIGKILL at t = 140 s (fleet time, watched on the world's ground-station stream). Vehicle 1
goes to its CRUISE failsafe and flies on; its ADS-B Out keeps it in the surviving agents' peer
tables. The agents' silence timeout is 30 s: the world waits its 10 s barrier timeout for the
dead agent before it flies on without it. Every pair must stay >= r_p for the whole flight (truth: the world's tlogs, the run's
truth.csv). Also measured without ADS-B (``--adsb-rate 0``), the issue's 1.09 m case: printed,
not asserted (a dead agent's aircraft is then invisible; its outcome is luck)."""
from __future__ import annotations

import itertools
import json
import os
import signal
import socket
import time

import numpy as np
import pytest

from agent.geo import DEFAULT_HOME, geodetic_to_ned
from agent.link.dialect import mavlink
from agent.scenario import load_scenario
from tests.agent_helpers import assert_all_gone, start_fleet
from tools.launch import procs
from tools.launch.runfolder import collect, write_csvs

T_KILL, DURATION = 140.0, 175.0


def fly_with_kill(tmp, adsb_rate: float) -> dict:
    """Fly, kill agent 1 at T_KILL; returns the minimum pair separation and when/which."""
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.settimeout(0.5)
    world, agents, _ = start_fleet(tmp, 3, lockstep=True, duration=DURATION, gcs=gcs.getsockname()[1],
                                   scenario="paper-collision", extra_agent=["--silence-timeout", "30"],
                                   extra_world=["--adsb-rate", str(adsb_rate), "--tcp-base-port", "0"])
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    killed_at = None
    try:
        deadline = time.monotonic() + 900
        while killed_at is None:
            assert time.monotonic() < deadline and world.poll() is None, world.stderr_text()[-2000:]
            try:
                data = gcs.recv(65536)
            except socket.timeout:
                continue
            for m in parser.parse_buffer(data) or []:
                if m.get_type() == "GLOBAL_POSITION_INT" and m.get_srcSystem() == 1 and \
                        m.time_boot_ms >= T_KILL * 1000:
                    os.kill(agents[0].pid, signal.SIGKILL)
                    killed_at = m.time_boot_ms * 1e-3
                    break
        gcs.close()
        assert world.p.wait(timeout=900) == 0, world.stderr_text()[-2000:]
        assert agents[0].p.wait(timeout=15) == -signal.SIGKILL
        for c in agents[1:]:
            assert c.p.wait(timeout=15) == 0, c.stderr_text()[-2000:]
    finally:
        gcs.close()
        procs.stop_all([world, *agents], grace=2)
    assert_all_gone([world, *agents])
    summary = json.loads(world.out_path.read_text().strip().splitlines()[-1])
    scn = load_scenario("paper-collision")
    home = tuple(scn.home) if getattr(scn, "home", None) else DEFAULT_HOME
    data = collect(tmp, 3, lambda la, lo, al: geodetic_to_ned(la, lo, al, home), scn.guidance_dt)
    write_csvs(tmp, data)
    t, pos = data["t"], data["pos"]
    assert t[-1] >= DURATION - 0.2 and t[0] <= 0.1, (t[0], t[-1])
    best = (np.inf, None, None)
    for a, b in itertools.combinations(range(3), 2):
        d = np.linalg.norm(pos[:, a] - pos[:, b], axis=1)
        k = int(np.argmin(d))
        if d[k] < best[0]:
            best = (float(d[k]), (a + 1, b + 1), float(t[k]))
    agent_json = [json.loads((tmp / "agents" / f"agent{i}.json").read_text()) for i in (2, 3)]
    for a in agent_json:                               # the survivors flew to the end
        assert a["t_last"] >= DURATION - 0.1 and a["exit_code"] == 0, a
    return {"min_sep": best[0], "pair": best[1], "t_min": best[2], "killed_at": killed_at,
            "vehicles": summary["vehicles"], "adsb": summary["adsb"],
            "agents_adsb": [a["adsb"] for a in agent_json]}


@pytest.mark.slow
def test_killed_agent_aircraft_stays_visible_through_adsb(tmp_path):
    r = fly_with_kill(tmp_path, 2.0)
    print("ADS-B 2 Hz:", json.dumps(r))
    assert T_KILL <= r["killed_at"] <= T_KILL + 1.0
    v1 = r["vehicles"][0]
    assert v1["failsafe_events"] >= 1                  # vehicle 1 flew on in its failsafe
    assert r["adsb"]["forwarded"] > 0
    for a in r["agents_adsb"]:                         # the survivors flew on vehicle 1's ADS-B
        assert a["accepted"] > 0 and a["filled_adsb"] > 0
        assert a["unknown_icao"] == a["own_icao"] == a["bad_value"] == 0
    assert r["min_sep"] >= load_scenario("paper-collision").formation.r_p, r


@pytest.mark.slow
def test_killed_agent_without_adsb_is_measured(tmp_path):
    """The same flight with ``--adsb-rate 0``: no ADS-B anywhere; the separation is reported."""
    r = fly_with_kill(tmp_path, 0.0)
    print("ADS-B off:", json.dumps(r))
    assert T_KILL <= r["killed_at"] <= T_KILL + 1.0
    assert r["adsb"] is None
    for a in r["agents_adsb"]:
        assert a["accepted"] == 0 and a["filled_adsb"] == 0
