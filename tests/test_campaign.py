"""``safety-campaign`` as a user runs it (docs/safety.md, "Campaign"): the tiny profile, its
outputs, resuming, bad options, and the plan's situations."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from tools.campaign import plan as P
from tools.campaign.cli import main


def test_tiny_campaign_writes_its_report_and_resumes(tmp_path, capsys):
    out = tmp_path / "c"
    assert main(["--profile", "tiny", "--out", str(out), "--jobs", "1", "--json", "--no-progress"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["flights"] == len(P.flights("tiny")) * len(P.SIGMAS) == 12
    v = res["verdicts"]
    assert v["below_rs"]["k"] == 0 and v["below_rp"]["k"] == 0 and v["reformed"]["rate"] == 1.0
    assert (out / "REPORT.md").read_text().startswith("# Safety campaign")
    png = (out / "figures" / "campaign.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20000
    rows = (out / "flights.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 12
    # again: nothing flown, the same rows
    assert main(["--profile", "tiny", "--out", str(out), "--jobs", "1", "--json", "--no-progress"]) == 0
    again = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert again["meta"]["flown"] == 0 and again["flights"] == 12
    assert (out / "flights.csv").read_text().strip().splitlines() == rows


def test_bad_options_one_line_exit_2(tmp_path):
    for argv, needle in ((["--profile", "huge"], "--profile"), (["--jobs", "0"], "--jobs 0")):
        r = subprocess.run([sys.executable, "-m", "tools.campaign.cli", *argv, "--out", str(tmp_path / "x")],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and needle in r.stderr, r.stderr


@pytest.mark.parametrize("n", [3, 5, 8, 10])
def test_situations(n):
    mirror = P.situation(n, "mirror", 0)["formation.changes"][0]["places"]
    assert sorted(mirror) == list(range(1, n + 1)) and mirror != list(range(1, n + 1))
    assert all(mirror[mirror[i] - 1] == i + 1 for i in range(n))            # an involution: pairs exchange
    perm = P.situation(n, "perm", 3)["formation.changes"][0]["places"]
    assert sorted(perm) == list(range(1, n + 1)) and perm != list(range(1, n + 1))
    st = P.situation(n, "start", 1)
    assert st["formation.changes"] == []
    pos = np.array(st["fleet.positions"])
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)[np.triu_indices(n, 1)]
    assert d.min() >= 15.0
    th = np.sort(np.array(P.situation(n, "pairs", 0)["formation.thetas"]))
    assert 2 * P.formation_radius(n) * np.sin(np.diff(th).min() / 2) >= P.SPACING - 1e-9


def test_reproduce_paper_flies_the_campaign_as_an_experiment(tmp_path, capsys):
    from tools.reproduce.cli import main as reproduce

    out = tmp_path / "r"
    assert reproduce(["--profile", "tiny", "--only", "table6", "--campaign", "--out", str(out), "--jobs", "1",
                      "--no-progress", "--no-solver", "--json"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["campaign"]["flights"] == 12 and res["campaign"]["verdicts"]["below_rp"]["k"] == 0
    assert (out / "campaign" / "REPORT.md").is_file() and "safety campaign" in (out / "REPORT.md").read_text()


def test_the_faults_profile_flies_dead_frozen_and_intruded_fleets():
    """The ``faults`` kinds: a kill and restart or a freeze of one agent about its change, an
    intruder heard by ADS-B only crossing at a random angle, speed and altitude; each flight's
    separation counts the fleet's distance to the intruder too."""
    from tools.campaign.run import fly
    kinds = {}
    for seed in range(6):
        f = P.situation(6, "fault", seed)
        kinds[f["faults"][0]["kind"]] = f
        assert f["network.adsb_rate"] == 2.0 and f["formation.changes"]
    assert set(kinds) == {"kill", "freeze"} and kinds["kill"][
        "faults"][1]["kind"] == "restart"
    x = P.situation(6, "intruder", 0)
    it = x["intruders"][0]
    assert x["formation.changes"] == [] and 25 <= it["speed"] <= 60 and abs(it["alt"]) <= 10
    fl = P.Flight(4, "intruder", 0, "ideal", "decpomdp")
    rows = fly({"key": fl.key, "flight": vars(fl)})["rows"]
    assert len(rows) == len(P.SIGMAS)
    for r in rows:
        assert r["mdba"] == min(r["mdba"], r["traffic_min"]) and np.isfinite(r["traffic_min"])
        assert r["below_rp"] == int(r["mdba"] < 5.0)


def test_a_folder_of_an_earlier_version_resumes_with_its_rows(tmp_path):
    """flights.csv written before a column existed: opened to resume, it is rewritten under
    today's header, its rows kept (the new column read as inf), and new rows append cleanly."""
    import csv
    from tools.campaign.run import FIELDS, Store, read_rows
    old = [f for f in FIELDS if f != "traffic_min"]
    row = {f: "1" for f in old} | {"key": "k1", "kind": "rperm", "link": "ideal", "sense": "rules"}
    with open(tmp_path / "flights.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=old)
        w.writeheader()
        w.writerow(row)
    st = Store(tmp_path)
    st.add([{**row, "key": "k2", "traffic_min": 9.5}])
    st.close()
    rows = read_rows(tmp_path / "flights.csv")
    assert [r["key"] for r in rows] == ["k1", "k2"]
    assert rows[0]["traffic_min"] == float("inf") and rows[1]["traffic_min"] == 9.5


def test_the_wind_profiles_fly_permutations_and_join_ups_in_wind():
    """``--profile wind``: 2112 flights (N = 3..10, a random permutation or a join-up, 11 seeds,
    two links, two senses, three noise levels), each in a wind of 0-15 m/s from anywhere and
    turbulence none, light or moderate; ``wind-severe`` the same in severe turbulence."""
    assert len(P.flights("wind")) * len(P.SIGMAS) == 2112 == len(P.flights("wind-severe")) * len(P.SIGMAS)
    levels = set()
    for seed in range(12):
        for kind in P.WINDS:
            x = P.situation(7, kind, seed)
            assert 0.0 <= x["wind.speed"] <= 15.0 and 0.0 <= x["wind.from_deg"] <= 360.0 and x["formation.changes"]
            levels.add(x["wind.turbulence"])
        assert P.situation(7, "swind", seed)["wind.turbulence"] == "severe"
    assert levels == {"none", "light", "moderate"}
    assert P.scenario(P.Flight(5, "wjoin", 2, "ideal", "rules")).wind.speed == P.situation(5, "wjoin", 2)["wind.speed"]
