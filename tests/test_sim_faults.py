"""Faults in the in-process simulator (``[[faults]]``, ``fleet-sim --fault``) and its ADS-B
channel (``network.adsb_rate``): a dead or frozen agent's aircraft flies on (its last setpoint,
then the autopilot's CRUISE failsafe) and stays visible through its transponder."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, strategies as st

from agent.scenario import load_scenario
from agent.scenario_specs import FAULT_KINDS, parse_fault
from tools.sim import cli
from tools.sim.engine import simulate

R_P = 5.0
SAFE = load_scenario("paper-collision").override({"guidance.method": "safe"})


def fly(over: dict, **kw):
    return simulate(SAFE.override(over), record_dt=0.5, **kw)


def test_a_killed_agents_aircraft_flies_cruise_and_is_avoided_through_adsb():
    """Agent 1 killed at 140 s, before the paper's swap: without ADS-B its peers lose it and one
    flies into it; with ADS-B at 2 Hz every pair stays beyond r_p (SITL: 8.22 m,
    tests/test_adsb_sitl.py)."""
    kill = [{"kind": "kill", "agent": 1, "t": 140.0}]
    blind, seen = fly({"faults": kill}), fly({"faults": kill, "network.adsb_rate": 2.0})
    assert blind.metrics()["mdba"][0] < R_P
    assert seen.metrics()["mdba"][0] >= R_P
    # the dead agent's aircraft holds its course in CRUISE: no guidance flies (mode -1) ...
    k = np.searchsorted(seen.gt, 145.0)
    k0 = np.searchsorted(seen.gt, 100.0)
    assert (seen.mode[0, k:, 0] == -1).all() and (seen.mode[0, k0:k0 + 1500, 0] >= 0).all()
    # ... and it is no longer broadcast: only ADS-B reports of it reach the others
    assert seen.net_stats["delivered"] < fly({"network.adsb_rate": 2.0}).net_stats["delivered"]
    psi = seen.rec["psi"][0, :, 0]
    kk = np.searchsorted(seen.rt, 142.0)
    assert np.ptp(psi[kk:]) < 0.02


def test_a_frozen_agent_resumes_and_the_fleet_reforms():
    """Agent 1 frozen for 15 s across the swap (past the world's 10 s lockstep timeout): every
    pair beyond r_p; resumed, it flies its guidance again and the formation re-forms."""
    res = fly({"faults": [{"kind": "freeze", "agent": 1, "t": 140.0, "duration": 15.0}], "network.adsb_rate": 2.0})
    m = res.metrics()
    assert m["mdba"][0] >= R_P
    assert (res.mode[0, np.searchsorted(res.gt, 156.0):, 0] >= 0).all()
    assert m["sse"][0].max() < 1.0


def test_a_killed_agent_restarted_takes_control_again():
    res = fly({"faults": [{"kind": "kill", "agent": 1, "t": 140.0}, {"kind": "restart", "agent": 1, "t": 170.0}],
               "network.adsb_rate": 2.0})
    m = res.metrics()
    assert m["mdba"][0] >= R_P and m["sse"][0].max() < 1.0


def test_without_faults_or_adsb_nothing_changes_and_adsb_losses_batch_alike():
    """ADS-B losses are drawn per (run, step, receiver, sender): a batch of runs flies exactly as
    its runs flown one by one."""
    over = {"network.adsb_rate": 1.0, "network.adsb_loss": 0.3, "network.loss": 0.2,
            "faults": [{"kind": "kill", "agent": 2, "t": 100.0}]}
    both = fly(over, runs=2, seed=4)
    one = fly(over, runs=1, seed=4, first_run=1)
    assert np.array_equal(both.d[1], one.d[0])
    assert 0 < both.net_stats["adsb_heard"] < 2 * 2 * 6 * 300


def test_fleet_sim_fault_flag_reports_and_shades_the_fault(tmp_path, capsys):
    out = tmp_path / "run"
    rc = cli.main(["paper-collision", "--method", "safe", "--fault", "kill:1@140", "--fault", "restart:1@170",
                   "--set", "network.adsb_rate=2", "--duration", "200", "--out", str(out), "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0 and doc["faults"] == ["kill:1@140", "restart:1@170"] and doc["network"]["adsb_taken"] > 0
    assert doc["metrics"]["mdba"][0] >= R_P
    assert (out / "figures" / "distances.png").stat().st_size > 10_000


@pytest.mark.parametrize("bad", ["kil:1@140", "kill:1", "freeze:1@10", "kill:x@1", "kill:1@nan", "restart:1@5"])
def test_bad_faults_get_one_line_errors(bad, capsys):
    rc = cli.main(["paper-collision", "--fault", bad, "--duration", "5"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "fault" in err[0]


@given(st.text(max_size=30))
def test_the_fault_parser_never_crashes(text):
    try:
        f = parse_fault(text)
    except ValueError as e:
        assert "--fault" in str(e)
    else:
        assert f["kind"] in FAULT_KINDS and math.isfinite(f["t"])


def test_an_intruder_is_heard_by_adsb_only_and_its_distance_measured():
    """An intruder crossing the formation (``[[intruders]]``): its ADS-B reports fill a traffic
    slot of every agent's peer table at its 1 Hz rate; the fleet's distance to it is measured at
    the plant rate, and it is no formation member (the fleet's own flight is unchanged while it
    is far away)."""
    from agent.traffic import intruder_positions
    over = {"duration": 120.0, "intruders": [{"t_cpa": 60.0, "angle": 90.0, "speed": 40.0, "alt": 30.0}]}
    res = fly(over)
    plain = fly({"duration": 120.0})
    assert res.dq.shape == (1, res.t.size, 3, 1)
    assert res.net_stats["adsb_taken"] == 3 * 120                # 1 Hz (t = 0, 1, .. 119 s), three receivers
    # 30 m above everyone: nothing to avoid, the fleet flies exactly as without it
    assert np.array_equal(res.d, plain.d)
    q = intruder_positions(np.array([[0.0] * 9]), np.array([0.0]))
    assert q.shape == (1, 1, 3)
    k = np.searchsorted(res.t, 60.0)
    assert abs(res.dq[0, k].min() - 30.0) < 25.0 and res.traffic_min[0] >= 29.0


def test_one_aircraft_flying_the_pid_guidance_is_avoided_with_the_whole_responsibility():
    """``fleet.methods``: aircraft 1 of the paper's swap flies the PID guidance (no filter, no
    plan, no advisories) while 2 and 3 fly the safe guidance. Its peers know it from the
    scenario (CONFIG ``uncoop``) and take the whole responsibility for their pairs with it; the
    swap stays beyond r_p, where the whole fleet on PID collides."""
    from agent.guidance import GuidanceConfig, uncoop_mask
    mixed = SAFE.override({"fleet.methods": ["pid", "", ""]})
    assert mixed.methods == ("pid", "safe", "safe") and uncoop_mask(mixed) == 0b001
    assert GuidanceConfig.from_scenario(mixed, "safe").record[0]["uncoop"] == 1
    res = simulate(mixed, runs=3, seed=3, sigma_pos=np.array([0.0, 0.5, 2.0]), record_dt=0.5)
    assert np.min(res.metrics()["mdba"]) >= R_P + 2.0
    assert fly({"fleet.methods": ["pid"] * 3}).metrics()["mdba"][0] < R_P
    # the PID aircraft flies no filter: its mode is the PID's throughout, its safety bits never set
    assert (res.mode[0, :, 0] == 0).all() and not res.safety[0, :, 0].any() and res.safety[0, :, 1:].any()


def test_fleet_methods_are_checked_with_one_line_errors(capsys):
    from agent.scenario_schema import ScenarioError
    for bad, field in ((["pid", ""], "fleet.methods"), (["pid", "fly", ""], "fleet.methods[1]")):
        with pytest.raises(ScenarioError) as e:
            SAFE.override({"fleet.methods": bad})
        assert field in str(e.value)
    for item in ("4=pid", "1=fly", "pid"):
        assert cli.main(["paper-collision", "--method-of", item, "--json"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"--method-of {item!r}" in err
    assert cli.main(["paper-collision", "--method-of", "2=pid", "--duration", "5", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["methods"] == ["safe", "pid", "safe"]


def test_a_mover_holds_its_layer_over_a_dead_aircraft_on_its_new_place():
    """Agent 3 killed at 150 s, the moment the paper's swap starts: its aircraft flies CRUISE on
    its old place, agent 1's new one. Agent 1 arrives on its layer and, heard through ADS-B, the
    dead aircraft is in its descent column (agent/safe/reconfig.py ``descent_clear``): it holds
    its layer 8 m above for the rest of the flight instead of descending into it. Without ADS-B
    the dead aircraft is unheard, and agent 1 descends onto it."""
    kill = {"faults": [{"kind": "kill", "agent": 3, "t": 150.0}]}
    seen, blind = fly({**kill, "network.adsb_rate": 2.0}), fly(kill)
    pos = seen.rec["pos"][0]
    k = np.searchsorted(seen.rt, 200.0)
    assert seen.metrics()["mdba"][0] >= R_P + 2.0 and blind.metrics()["mdba"][0] < R_P
    up = -(pos[k:, 0, 2] - pos[k:, 2, 2])                           # agent 1 above the dead aircraft
    horiz = np.linalg.norm(pos[k:, 0, :2] - pos[k:, 2, :2], axis=-1)
    assert horiz.max() < 3.0 and up.min() > SAFE.safety.layer_h - 1.0
