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


#: the scale falsifier's flight below r_p (safety-campaign --falsify --variant scale, 600 flights,
#: seed 0; docs/fleet.md "Fleets beyond ten"): N = 50 from a line abreast, the change of places at
#: 60 s while the join-up (t_go 69.7 s: 200 m layers) is still climbing, agent 11 partitioned
#: from 69.3 s for 20 s, 3.9 m of position noise, 25 % loss
SCALE_WORST = (134, {**{'n': 50, 'start': 'abreast', 'bursts': 0, 'part': 11, 'sense': 'decpomdp', 't_change': 10.0, 'sigma_pos': 3.9339, 'sigma_psi': 0.0083, 'loss': 0.2481, 'delay': 0.0094, 'part_t0': 9.3058},
                     **{f"key{k}": x for k, x in enumerate([-3.0, 1.8778, 0.6328, -1.4518, -2.1667, 1.756, -2.1659, -1.4177, -2.0175, -2.7639, -1.8228, 3.0, -2.8468, -3.0, 1.2988, 3.0, 1.4407, -3.0, -3.0, 2.7851, 1.3004, 1.4618, 0.1423, -1.313, 3.0, 1.2624, -0.7651, -3.0, -2.2087, 3.0, 1.3066, 1.3908, 2.607, 2.0193, -3.0, 0.8525, -2.4439, 0.7766, -0.3965, 1.5851, 1.0465, -0.8975, 1.2196, -0.5822, -2.5576, -0.6899, 0.9976, 1.1971, 0.4979, -1.2037])}})


def test_a_change_during_an_unfinished_join_up_waits_for_it_and_keeps_a_partitioned_mover_clear():
    """Ordered at 60 s, the change would take every mover to start from its place, which the
    join-up has not brought it to (170-240 m off): agent 13 descends from its join-up layer
    (+56 m) to its new one (-48 m) through the altitude of agent 11, which it cannot hear and
    predicts climbing on its old column, and they meet below r_p. Deferred until the plan has the
    join-up's movers settled (``safety.defer``, t_go + settle_after = 129.7 s), the flight keeps
    every pair >= 8 m."""
    from agent.safe.reconfig import change_delays
    from tools.campaign import falsify as F
    seed, case = SCALE_WORST
    scn = F.scenario(case, "scale")
    (ordered, in_force), = change_delays(scn)
    assert ordered == 60.0 and in_force == pytest.approx(3.0 + 200.0 / 3.0 + 60.0)   # the join-up: climb_margin + 200 m / climb_rate, then settle_after
    assert scn.duration >= in_force + 70.0                     # the falsifier flies the deferred change through
    assert simulate(scn, seed=seed, record_dt=1.0).d.min() >= 7.5
    assert simulate(scn.override({"safety.defer": False}), seed=seed, record_dt=1.0).d.min() < scn.formation.r_p
