"""Any fleet size from a scenario (issue: the default flies N = 2..10 without a hand-made policy;
the paper's methods solve theirs for a scenario's own places on first use)."""
from __future__ import annotations

import numpy as np
import pytest

from agent.guidance import load_policy
from agent.scenario import ScenarioError, load_scenario
from tools.campaign.plan import Flight, scenario
from tools.launch.scaled import scaled_scenario
from tools.sim.engine import simulate


def test_hybrid_policy_for_other_places_is_solved_once_and_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("HF_POLICY_CACHE", str(tmp_path / "cache"))
    scn = load_scenario(scaled_scenario(load_scenario("paper-tracking"), 4, tmp_path / "s.toml")).override(
        {"guidance.method": "hybrid", "guidance.horizon": 2, "duration": 5.0})
    said = []
    table = load_policy(scn, say=said.append)
    assert table.n_agents == 4 and table.horizon == 2 and len(said) == 1 and "N = 4, h = 2" in said[0]
    (cached,) = (tmp_path / "cache").glob("paper_N4_h2_*.json")
    again = load_policy(scn, say=said.append)
    assert len(said) == 1 and np.array_equal(again.flat, table.flat)      # from the cache, not solved again
    assert simulate(scn, record_dt=1.0).metrics()["mdba"][0] > 0
    # the shipped N = 3 file is used as it is for the paper's own places: nothing is said
    assert load_policy(load_scenario("paper-collision").override({"guidance.method": "hybrid"}),
                       say=said.append).n_agents == 3 and len(said) == 1


@pytest.mark.parametrize("n", [2, 6, 10])
def test_safe_default_flies_any_fleet_size_without_a_policy(n):
    """The campaign's mirror swap of N agents: no policy needed, no pair below r_p, re-formed."""
    scn = scenario(Flight(n, "mirror", 0, "ideal", "rules"))
    assert load_policy(scn) is None
    m = simulate(scn, record_dt=1.0).metrics()
    assert m["mdba"][0] >= scn.formation.r_p and m["reform_time"][0] <= 60.0, (m["mdba"], m["reform_time"])


@pytest.mark.parametrize("n, kind, reform_s", [(15, "mirror", 50.0), (20, "mirror", 65.0), (20, "rperm", 70.0),
                                               (50, "rperm", None)])
def test_safe_default_flies_fleets_beyond_ten(n, kind, reform_s):
    """Past the ten aircraft the advisories once limited (they are addressed per peer now): every
    pair beyond r_p; re-formed within ``reform_s`` of the change where the flight is long enough
    (N = 20: 60.4 s and 63.7 s measured, the layers' climbs and descents; N = 50 does not re-form
    within its flight, docs/fleet.md)."""
    scn = scenario(Flight(n, kind, 0, "ideal", "rules"))
    m = simulate(scn, record_dt=1.0).metrics()
    assert m["mdba"][0] >= scn.formation.r_p, m["mdba"]
    if reform_s is not None:
        assert m["reform_time"][0] <= reform_s, m["reform_time"]


def test_safe_refuses_more_agents_than_its_bit_masks_carry(tmp_path):
    with pytest.raises(ScenarioError, match="at most 63"):
        load_scenario(scaled_scenario(load_scenario("paper-tracking"), 64, tmp_path / "s.toml"))


def test_scaled_scenario_widens_the_circle_for_the_safe_method(tmp_path):
    scn = load_scenario(scaled_scenario(load_scenario("paper-tracking"), 10, tmp_path / "s.toml", spacing=20.0))
    th = np.sort(scn.formation.thetas)
    chord = 2 * scn.formation.r_r * np.sin(np.diff(th).min() / 2)
    assert chord >= 20.0 - 1e-9


def test_policy_solve_scenario_solves_for_the_scenarios_own_places(tmp_path):
    """``policy-solve --scenario FILE`` gives the policy a scenario with its own places accepts
    (the agents check the file's model fingerprint against their scenario's)."""
    from tools.policy_solve import main as solve
    from policy_solver.policy_file import PolicyFileError

    path = scaled_scenario(load_scenario("paper-tracking"), 4, tmp_path / "s.toml")
    out = tmp_path / "p.json"
    assert solve([ "--scenario", str(path), "--horizon", "2", "-o", str(out), "--json", "--no-progress"]) == 0
    scn = load_scenario(path).override({"guidance.method": "hybrid", "guidance.policy": str(out), "guidance.horizon": 2})
    assert load_policy(scn).n_agents == 4
    other = tmp_path / "q.json"
    assert solve(["--agents", "4", "--horizon", "2", "-o", str(other), "--json", "--no-progress"]) == 0
    with pytest.raises(PolicyFileError):                  # the default places of --agents 4 differ
        load_policy(scn.override({"formation.thetas": [0.1, 1.7, 3.3, 4.9]}).override({"guidance.policy": str(out)}))


def test_a_scaled_fleet_of_fifty_fits_its_radio_range(tmp_path):
    """Resized for the safe method, the ring widens (neighbours 20 m apart) and the radio's range
    with it (r_c >= 4 r_r), so a fleet of 50 loads (fleet-launch --n 50)."""
    scn = load_scenario(scaled_scenario(load_scenario("paper-collision"), 50, tmp_path / "s.toml", spacing=20.0))
    assert scn.n_agents == 50 and scn.formation.r_r > 150.0 and scn.formation.r_c >= 4 * scn.formation.r_r
