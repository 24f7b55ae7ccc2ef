"""``safety-campaign --falsify`` (tools/campaign/falsify.py), run as a user would: the search
finds the paper's hybrid colliding within a small budget, resumes from its CSV, writes worst
cases that fly again to the same separation, a summary and a figure."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from tools.campaign import falsify


def _run(out, *args):
    p = subprocess.run([sys.executable, "-m", "tools.campaign.cli", "--falsify", "--out", str(out), "--jobs", "2",
                        "--no-progress", "--json", *args], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(p.stdout[p.stdout.find("{"):])


def test_falsifier_finds_the_hybrid_collision_resumes_and_writes_reproducible_worst_cases(tmp_path):
    s = _run(tmp_path, "--variant", "hybrid", "--budget", "40", "--pop", "20")
    assert s["flights"] == 40 and s["budget"] == 40 and s["below_rs"] >= 1 and s["min_distance"] < 3.0
    assert (tmp_path / "figures" / "falsify.png").stat().st_size > 10_000
    rows = falsify.read_rows(tmp_path / "falsify.csv")
    assert len(rows) == 40
    again = _run(tmp_path, "--variant", "hybrid", "--budget", "40", "--pop", "20")    # resumed: nothing new flown
    assert again["min_distance"] == s["min_distance"] and len(falsify.read_rows(tmp_path / "falsify.csv")) == 40
    w = s["worst"][0]
    p = subprocess.run([sys.executable, "-m", "tools.sim.cli", w["file"], "--seed", str(w["seed"]), "--json"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-1000:]
    mdba = json.loads(p.stdout[p.stdout.find("{"):])["metrics"]["mdba"][0]
    assert abs(mdba - w["min_distance"]) < 1e-6


def test_cross_entropy_refit_moves_toward_the_elites_and_keeps_exploring():
    rng = np.random.default_rng(0)
    sm = falsify.Sampler.initial("default")
    elites = [dict(sm.draw(rng), n=7, t_change=40.0) for _ in range(10)]
    for _ in range(8):
        sm.refit(elites)
    assert sm.probs["n"][falsify.CATS["n"].index(7)] > 0.8 and min(sm.probs["n"]) >= 0.01 / 1.1
    assert abs(sm.mean["t_change"] - 40.0) < 1.0 and sm.std["t_change"] >= 0.05 * 140.0 - 1e-9
    hy = falsify.Sampler.initial("hybrid")
    assert all(hy.draw(rng)["n"] in (3, 4, 5) for _ in range(50))           # the joint policy's sizes


def test_case_overrides_are_valid_scenarios_for_every_variant():
    rng = np.random.default_rng(1)
    sm = falsify.Sampler.initial("default")
    for k in range(30):
        case = sm.draw(rng)
        scn = falsify.scenario(case, list(falsify.VARIANTS)[k % len(falsify.VARIANTS)])
        ch = scn.formation.changes[0]
        assert sorted(ch.places) != list(ch.places) or scn.n_agents == 1     # never the identity
        if case["start"] == "abreast":
            assert ch.t >= 60.0
        p = scn.network.partition
        assert p is None or (1 <= p[0] <= scn.n_agents and abs(p[2] - p[1] - 20.0) < 1e-9)


def test_the_faults_variant_searches_dead_frozen_agents_and_intruders():
    """``--variant faults``: every draw carries a fault dimension; its overrides kill and
    restart, freeze, or send an intruder across, with every aircraft's ADS-B on."""
    from tools.campaign import falsify as F
    s = F.Sampler.initial("faults")
    rng = np.random.default_rng(0)
    seen = set()
    for _ in range(60):
        case = s.draw(rng)
        over = F.overrides(case, "faults")
        seen.add(case["fault"])
        assert over["network.adsb_rate"] == 2.0
        if case["fault"] == "kill":
            assert [f["kind"] for f in over["faults"]] == ["kill", "restart"]
        elif case["fault"] == "freeze":
            assert 5.0 <= over["faults"][0]["duration"] <= 20.0
        elif case["fault"] == "intruder":
            assert 25.0 <= over["intruders"][0]["speed"] <= 60.0
        elif case["fault"] == "pid":
            assert sorted(over["fleet.methods"]).count("pid") == 1
        F.scenario(case, "faults")                          # a valid scenario every time
    assert seen == {"none", "kill", "freeze", "intruder", "pid"}
    assert "fault" not in F.Sampler.initial("default").draw(rng)
    # the same search with traffic kept by the braking-distance barrier alone
    case = F.Sampler.initial("faults-braking").draw(rng)
    sf = F.scenario(case, "faults-braking").safety
    assert "fault" in case and not (sf.traffic_cone or sf.traffic_vertical or sf.predict_turn)
    # the default's search in wind: every draw flies a wind of 0-15 m/s and a turbulence level of
    # the envelope (up to moderate); wind-severe flies severe turbulence alone
    for variant, want in (("wind", {"none", "light", "moderate"}), ("wind-severe", {"severe"})):
        levels = set()
        for _ in range(40):
            case = F.Sampler.initial(variant).draw(rng)
            w = F.scenario(case, variant).wind
            assert 0.0 <= w.speed <= 15.0 and 0.0 <= w.from_deg <= 360.0 and "fault" not in case
            levels.add(w.turbulence)
        assert levels == want, variant
