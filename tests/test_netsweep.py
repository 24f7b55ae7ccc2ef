"""net-sweep (tools/netsweep) and the paper's network guideline (Sec. 5.6: <= 10 % loss, <= 5 ms).

Engines used: the guideline tests fly the **in-process simulator** (``--engine sim``,
tools/sim/engine.py + tools/sim/network.py: Bernoulli loss and the lockstep delay rule), 20
seeds per scenario, because 20 lockstep SITL flights of 150-260 s take ~20 min on a shared
machine; the lockstep SITL equals the simulator step for step on the same settings
(tests/test_agent_process.py), and one SITL flight at the guideline settings is flown here too
(``--engine sitl``, short) to check the sweep's SITL path. The CLI tests use ``--quick``.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from tools.netsweep import sweep as sw
from tools.netsweep.cli import main as netsweep_main

ENV = {**os.environ, "OMP_NUM_THREADS": "1"}
SEEDS = 20
# formation is reached after 75-200 s; tracking: 150 s is past every seed's settling in the
# nominal runs; collision: the swap is at 150 s, 250 s leaves 100 s to re-form
DUR = {"paper-tracking": 150.0, "paper-collision": 250.0}


@pytest.fixture(scope="module")
def guideline():
    from tools.sim.engine import prepare_scenario, simulate
    out = {}
    for name, dur in DUR.items():
        scn = prepare_scenario(name, duration=dur).override({"network.loss": 0.10, "network.delay": 0.005})
        for method in ("safe", "hybrid"):
            res = simulate(scn, method=method, runs=SEEDS, seed=0, record_dt=1.0)
            m = res.metrics()
            e_end = res.e[:, -1, :].astype(float)
            out[name, method] = {"formed": np.all(e_end <= scn.formation.r_d, axis=1), "e_end": e_end.max(axis=1),
                                 "collision": m["collision"], "mdba": m["mdba"], "r_d": scn.formation.r_d,
                                 "r_s": scn.formation.r_s, "r_p": scn.formation.r_p}
    return out


@pytest.mark.parametrize("method", ["safe", "hybrid"])
@pytest.mark.parametrize("name", list(DUR))
def test_guideline_formation_achieved_20_seeds(guideline, name, method):
    g = guideline[name, method]
    assert g["formed"].all(), (f"{name} at 10 % loss / 5 ms: formation missed in "
                               f"{(~g['formed']).sum()} of {SEEDS} seeds, final errors {np.round(g['e_end'], 2)}")


@pytest.mark.parametrize("method", ["safe", "hybrid"])
def test_guideline_no_collision_paper_tracking(guideline, method):
    g = guideline["paper-tracking", method]
    assert not g["collision"].any(), f"MDBA per seed {np.round(g['mdba'], 2)}"


def test_guideline_no_collision_paper_collision_safe_default(guideline):
    """The Sec. 5.6 guideline (10 % loss, 5 ms) on the swap with the default (safe): no seed comes
    within r_p."""
    g = guideline["paper-collision", "safe"]
    assert not g["collision"].any() and np.all(g["mdba"] >= g["r_p"]), np.round(g["mdba"], 2)


def test_guideline_paper_hybrid_collides_on_the_swap(guideline):
    """Finding (docs/findings.md, docs/network.md): at the guideline the paper-literal hybrid
    still collides on the swap in most seeds, as the noise-free swap does in all of them."""
    g = guideline["paper-collision", "hybrid"]
    assert g["collision"].sum() >= SEEDS // 2, np.round(g["mdba"], 2)


# ---------------------------------------------------------------- the command
def test_quick_sim_sweep_csv_resumable_json_figures(tmp_path, capsys):
    out = tmp_path / "sw"
    argv = ["--engine", "sim", "--quick", "--scenarios", "paper-tracking", "--kinds", "loss,delay,burst,jitter",
            "--duration", "4", "--seeds", "2", "--out", str(out), "--json"]
    assert netsweep_main(argv) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    rows = (out / "sweep.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 5 * 2                        # 2 loss + 2 delay + 1 burst points x 2 seeds
    assert res["skipped"] == ["paper-tracking/jitter=0.02"]   # the sim engine has no jitter
    assert {(p["kind"], p["value"]) for p in res["points"]} == {("loss", 0.0), ("loss", 0.3),
                                                               ("delay", 0.0), ("delay", 0.1), ("burst", 0.2)}
    assert set(res["breaking_points"]["sim"]["paper-tracking"]) == {"loss", "delay", "burst"}
    assert all(os.path.isfile(f) for f in res["figures"]) and len(res["figures"]) == 3
    # resumable: a rerun flies nothing new and appends nothing
    assert netsweep_main(argv) == 0
    capsys.readouterr()
    assert (out / "sweep.csv").read_text().strip().splitlines() == rows


def test_sitl_point_through_fleet_launch(tmp_path):
    """One lockstep SITL flight at the guideline settings, through the sweep's SITL path."""
    p = sw.make_point("paper-collision", "loss", 0.1)
    p = sw.Point(**{**p.__dict__, "delay": 0.005})
    row = sw.run_sitl(p, seed=1, duration=6.0, timeout=110)
    assert row["error"] == "", row
    assert row["duration"] == pytest.approx(6.0, abs=0.05)
    assert 0.85 < row["peer_delivery"] < 0.95            # ~10 % of the peer packets lost
    assert row["mdba"] > 5 and not row["collision"]


def test_burst_and_partition_points():
    b = sw.make_point("paper-tracking", "burst", 0.2)
    from agent.impairment import ImpairmentConfig
    cfg = ImpairmentConfig(burst_enter=b.burst_enter, burst_exit=b.burst_exit, burst_loss=b.burst_loss)
    assert cfg.mean_loss == pytest.approx(0.2) and 1 / b.burst_exit == sw.BURST_LEN
    p = sw.make_point("paper-tracking", "partition", 5.0)
    assert p.partition == "2=60.0:65.0" and p.sim_ok
    assert p.sim_overrides()["network.partition"] == [2, 60.0, 65.0]
    assert not sw.make_point("paper-tracking", "jitter", 0.02).sim_ok
    assert sw.make_point("paper-tracking", "partition", 0.0).partition == ""


def test_sim_partitions_of_2_to_20_s_never_collide_with_the_safe_default():
    """net-sweep's partition points (agent 2 cut off from every peer from t = 60 s for 2-20 s)
    on the swap scenario, 5 seeds each, the default (safe) method: no collision, no pair below
    r_p (docs/network.md)."""
    for v in (2.0, 5.0, 10.0, 20.0):
        rows = sw.run_sim(sw.make_point("paper-collision", "partition", v), list(range(5)), 200.0)
        assert all(not r["collision"] and r["mdba"] >= 5.0 for r in rows), [round(r["mdba"], 2) for r in rows]
    # across the swap itself: agent 3 silent from 145 s to 165 s; the plan (common knowledge)
    # keeps the crossing on two layers while the filter has no data
    from tools.sim.engine import prepare_scenario, simulate
    scn = prepare_scenario("paper-collision", duration=200.0).override({"network.partition": [3, 145.0, 165.0]})
    m = simulate(scn, runs=5, sigma_psi=1e-3, record_dt=1.0).metrics()
    assert np.all(m["mdba"] >= 5.0), m["mdba"]


def test_breaking_point_logic():
    rows = []
    for v, formed in ((0.0, True), (0.1, True), (0.2, False), (0.3, True)):
        for s in range(3):
            rows.append({"engine": "sim", "scenario": "x", "kind": "loss", "value": v, "seed": s,
                         "formation_achieved": formed, "collision": False, "final_error_max": 1.0,
                         "mdba": 10.0, "danger_time_max": 0.0, "error": ""})
    agg = sw.aggregate(rows)
    assert sw.breaking_points(agg) == {"sim": {"x": {"loss": 0.2}}}
    print(sw.table(agg))


def test_console_script_bad_option():
    r = subprocess.run([sys.executable, "-m", "tools.netsweep.cli", "--seeds", "0"], capture_output=True,
                       text=True, timeout=60, env=ENV)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--seeds" in r.stderr
