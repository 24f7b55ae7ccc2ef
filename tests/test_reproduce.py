"""reproduce-paper: end-to-end tiny run, claim logic, resume after a kill, Dask = local pool.

Tiny settings throughout (``--profile tiny``: 8-10 s flights started on their places, 2-point
sweeps); the full/quick sizes are exercised by bench/bench_reproduce.py.
"""
from __future__ import annotations

import csv
import json
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tools.reproduce import claims as C
from tools.reproduce import cli, executors, plan, specs, stats
from tools.reproduce.runner import Interrupted, Runner
from tools.reproduce.store import DIALECT, Store

TINY = specs.PROFILES["tiny"]
METRICS = ("sse", "mse", "mdba", "collision", "danger_time_max", "settling_time")


@pytest.fixture(scope="module")
def e2e(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro")
    code = cli.main(["--profile", "tiny", "--out", str(out), "--jobs", "2", "--no-progress", "--json"])
    return out, code


def _same(a, b) -> bool:
    return all(np.allclose(np.asarray(a[m], float), np.asarray(b[m], float), rtol=0, atol=1e-9, equal_nan=True)
               for m in METRICS)


# ---- end to end -------------------------------------------------------------------------
def test_end_to_end_writes_report_tables_and_figures(e2e, capsys):
    out, code = e2e
    assert code == 0
    rep = (out / "REPORT.md").read_text()
    for head in ("## Claims", "## Table 5", "## Table 6", "## Table 7", "## Table 8", "## Sec. 5.1", "## Sweeps",
                 "## Beyond the paper", "## Differences that matter"):
        assert head in rep
    assert "| 0.92 |" in rep and "3.99" in rep                      # paper values beside ours
    figs = {p.name for p in (out / "figures").iterdir()}
    for name in ("fig10_tracking_sigma.png", "fig11_tracking_rr.png", "fig15_collision_sigma.png",
                 "fig16_methods_sigma.png", "fig18_zhang_sigma.png", "fig20_horizon_sigma.png",
                 "agents_N.png", "seeds_table6.png", "solver_jesp.png", "fig10_tracking_sigma_navfilter.png",
                 "fig15_collision_sigma_navfilter.png", "fig18_zhang_sigma_navfilter.png"):
        assert name in figs and (out / "figures" / name).stat().st_size > 5000
    for d in ("table5-hybrid", "table6-pid", "table6-hybrid", "table7-hybrid", "table8-collision-h2"):
        assert {p.name for p in (out / "figures" / d).iterdir()} >= {"trajectories.png", "distances.png",
                                                                     "formation_error.png", "selecting_signal.png"}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stats"]["points"] == summary["stats"]["flown"] > 20
    assert len(summary["claims"]) == len(C.CLAIMS)
    assert (out / "tables" / "table6.csv").is_file()
    idx = json.loads((out / "policies" / "index.json").read_text())
    assert [v["horizon"] for v in idx.values() if v["n_agents"] == 4] == [3]


def test_claims_on_the_tiny_run_match_the_current_system(e2e):
    """What the current system supports (docs/metrics.md findings), asserted; the paper's
    headline claim that fails is an xfail below, so it shows in every test summary."""
    out, _ = e2e
    got = {c["id"]: c for c in json.loads((out / "summary.json").read_text())["claims"]}
    for cid in ("T6-pid", "T6-heuristic", "T6-decpomdp", "T5-sse", "T5-vs-dec", "T8-coll", "F11-rd", "F17-rd"):
        assert got[cid]["status"] == C.HOLDS, got[cid]
    assert got["S51-value"]["status"] == C.FAILS          # recomputed values -55.7 / 12.2, never 0
    assert all(c["status"] in (C.HOLDS, C.FAILS, C.NA) and c["evidence"] for c in got.values())


@pytest.mark.xfail(strict=False, reason="docs/metrics.md finding 1: the noise-free swap is mirror-symmetric, "
                                        "agents 1 and 3 reach the axis together and collide (paper: no collision)")
def test_paper_claim_hybrid_avoids_the_swap_collision(e2e):
    out, _ = e2e
    got = {c["id"]: c for c in json.loads((out / "summary.json").read_text())["claims"]}
    assert got["T6-hybrid"]["status"] == C.HOLDS, got["T6-hybrid"]["evidence"]


# ---- claim logic on constructed data ----------------------------------------------------
def _r(**kw):
    base = {"sse": np.array([1.0, 1.0, 1.0]), "mse": np.array([2.0, 2.0, 2.0]), "settling_time": np.array([5.0] * 3),
            "mdba": 10.0, "collision": 0.0, "danger_time_max": 0.0, "sigma_pos": 0.0, "rep": 0,
            "decpomdp_longest": np.array([0.2, 0.0, 0.3]), "decpomdp_activations": np.array([1, 0, 1])}
    base.update(kw)
    return base


def test_claim_checks_follow_the_data():
    t6 = {"pid": [_r(mdba=0.3, collision=1.0, danger_time_max=0.9)], "heuristic": [_r(mdba=1.1, collision=1.0, danger_time_max=2.3)],
          "decpomdp": [_r(mdba=3.2, danger_time_max=1.6)], "hybrid": [_r(mdba=4.0, danger_time_max=0.4)]}
    sweep = [_r(sigma_pos=s, sse=np.array([1 + s, 1 + s, 1 + s])) for s in np.linspace(0, 2, 11)]
    data = {"table6": t6, "fig10": {"hybrid": sweep}, "solver": {"h2": {"value": -55.7}, "h3": {"value": 12.2}}}
    got = {c["id"]: c["status"] for c in C.evaluate(data)}
    assert got["T6-hybrid"] == got["T6-pid"] == got["T6-mdba"] == got["T6-danger"] == got["F14-stints"] == C.HOLDS
    assert got["F10-grow"] == got["F10-rd"] == C.HOLDS
    assert got["S51-value"] == C.FAILS and got["T5-sse"] == C.NA
    t6["hybrid"] = [_r(mdba=0.04, collision=1.0, danger_time_max=0.38)]
    data["fig10"]["hybrid"] = [_r(sigma_pos=s, sse=np.array([1 + 100 * s] * 3)) for s in np.linspace(0, 2, 11)]
    got = {c["id"]: c["status"] for c in C.evaluate(data)}
    assert got["T6-hybrid"] == got["T6-mdba"] == C.FAILS and got["T6-danger"] == C.HOLDS
    assert got["F10-grow"] == C.HOLDS and got["F10-rd"] == C.FAILS
    flat = [_r(sigma_pos=s) for s in np.linspace(0, 2, 11)]
    assert C.grows_with_sigma("fig10", "hybrid")({"fig10": {"hybrid": flat}})[0] == C.FAILS


def test_intervals():
    m, lo, hi = stats.t_interval([1.0, 2.0, 3.0, 4.0])
    assert m == 2.5 and math.isclose(hi - m, 3.182446305 * np.std([1, 2, 3, 4], ddof=1) / 2, rel_tol=1e-6)
    assert stats.t_interval([5.0]) == (5.0, 5.0, 5.0)
    p, lo, hi = stats.wilson(0, 20)
    assert p == 0 and lo == 0 and math.isclose(hi, 0.1611, abs_tol=1e-4)
    assert math.isclose(stats.wilson(10, 20)[1], 0.2993, abs_tol=1e-4)


# ---- keys, chunks, store ----------------------------------------------------------------
def test_keys_change_with_the_scenario_and_not_with_chunking():
    exp = specs.by_name(["fig15"])[0]
    a = plan.resolve(plan.build_config(exp, specs.HYBRID, None, TINY))
    b = plan.resolve(plan.build_config(replace(exp, overrides={"guidance.kp_v": 0.031}), specs.HYBRID, None, TINY))
    assert a.config_hash != b.config_hash
    assert plan.point_key(a.config_hash, 0, a.points[1]) != plan.point_key(b.config_hash, 0, b.points[1])
    assert plan.chunks([5, 0, 1, 2, 7, 8, 9, 10], 3) == [[0, 1, 2], [5], [7, 8, 9], [10]]


def test_quick_profile_flies_the_full_profiles_flights():
    """--quick answers the full profile's questions with fewer points: every Table 5-8 flight
    and every seed replicate is the full profile's (same config hash and random streams), the
    sweeps are subsets of the full values, and no experiment starts on its places that does not
    in the full profile. Tiny flies other (short) flights and says so."""
    full, quick = specs.PROFILES["full"], specs.PROFILES["quick"]
    for name in ("table5", "table6", "table7", "table8-tracking", "table8-collision", "seeds"):
        exp = specs.by_name([name])[0]
        for var in exp.variants:
            a = plan.resolve(plan.build_config(exp, var, None, full))
            b = plan.resolve(plan.build_config(exp, var, None, quick))
            assert a.config_hash == b.config_hash, (name, var.label)
            keys = {plan.point_key(a.config_hash, 0, p) for p in a.points}
            assert {plan.point_key(b.config_hash, 0, p) for p in b.points} <= keys
            assert b.raw["formation"]["swaps"] == a.raw["formation"]["swaps"]
    for exp in specs.EXPERIMENTS:
        if exp.sweep is not None:
            assert set(exp.sweep.values("quick")) <= set(exp.sweep.values("full")), exp.name
    assert not quick.flights and not quick.start_on_places
    notes = " ".join(specs.profile_notes(quick))
    assert "the full profile's flights" in notes and "11 values instead of 101" in notes
    assert "started on their formation places" in " ".join(specs.profile_notes(TINY))


def test_every_variant_names_its_method():
    """No experiment relies on the scenario file's default method (it may change): each variant
    names one, and the flown scenario document carries it."""
    for exp in specs.EXPERIMENTS:
        for var in exp.variants:
            cfg = plan.build_config(exp, var, exp.sweep.values("tiny")[0] if exp.sweep and not exp.sweep.batched
                                    else None, TINY)
            assert cfg.raw["guidance"]["method"] == cfg.method == var.method, (exp.name, var.label)
    with pytest.raises(ValueError, match="method must be named"):
        specs.Variant("x", None)
    with pytest.raises(ValueError, match="name its variants"):
        specs.Experiment("x", "x", "paper-collision", "x")


def test_store_reads_the_extra_metrics_back_as_row_keys(tmp_path):
    """events() and any metric summarize adds later go to the ``extra`` column (JSON) and come
    back as keys of the row like the columns: NaN stays NaN, bool lists stay bool."""
    from tools.reproduce.store import metric_cells
    summary = {"mdba": np.array([21.2]), "swap_arrival": np.array([[np.nan, np.nan, 2.5]]),
               "swap_moved": np.array([[True, False, True]]), "sse_start": np.array([250.0])}
    s = Store(tmp_path / "r.csv")
    s.append([{"key": "a", "wall_s": "0.1", **metric_cells(summary, 0)}])
    for row in (s.rows["a"], Store(tmp_path / "r.csv").rows["a"]):
        assert row["mdba"] == 21.2 and row["sse_start"] == 250.0
        assert np.isnan(row["swap_arrival"][:2]).all() and row["swap_arrival"][2] == 2.5
        assert row["swap_moved"].dtype == bool and row["swap_moved"].tolist() == [True, False, True]


def test_store_ignores_a_torn_last_line(tmp_path):
    s = Store(tmp_path / "r.csv")
    s.append([{"key": "a", "sse": "[1.0, 2.0]", "mdba": "0.5", "wall_s": "0.1"}])
    with (tmp_path / "r.csv").open("a") as f:
        f.write("b,deadbeef,paper-coll")                 # killed mid-write
    s2 = Store(tmp_path / "r.csv")
    assert list(s2.rows) == ["a"] and s2.rows["a"]["sse"].tolist() == [1.0, 2.0]
    s2.append([{"key": "c", "mdba": "1.5", "wall_s": "0.1"}])
    assert sorted(Store(tmp_path / "r.csv").rows) == ["a", "c"]


# ---- resume after a kill ----------------------------------------------------------------
def test_killed_sweep_resumes_without_redoing_finished_points(tmp_path):
    exps = specs.by_name(["fig16"])                       # 3 methods x 2 sigma points
    prof = replace(TINY, flights={"paper-collision": {"duration": 3.0}}, chunk=1)
    done = []

    def kill_after_two(task, res):
        done.extend(r["key"] for r in res.get("rows", []))
        if len(done) >= 2:
            raise KeyboardInterrupt

    r1 = Runner(tmp_path, exps, prof, executors.Serial(), progress=False, solver=False, on_result=kill_after_two)
    with pytest.raises(Interrupted):
        r1.run()
    kept = Store(tmp_path / "runs.csv").rows
    assert sorted(kept) == sorted(done) and len(kept) == 2
    flown = []
    r2 = Runner(tmp_path, exps, prof, executors.Serial(), progress=False, solver=False,
                on_result=lambda t, res: flown.extend(r["key"] for r in res.get("rows", [])))
    st = r2.run()
    assert st.points == 6 and st.flown == 4 and not set(flown) & set(done)
    assert len(Store(tmp_path / "runs.csv").rows) == 6


# ---- Dask == local pool -----------------------------------------------------------------
def test_dask_local_cluster_gives_the_local_pool_rows(e2e, tmp_path):
    distributed = pytest.importorskip("dask.distributed", reason="dask not installed: pip install '.[dask]'")
    out, _ = e2e
    with distributed.LocalCluster(processes=False, n_workers=1, threads_per_worker=2,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        st = Runner(tmp_path, specs.by_name(["fig15"]), TINY, executors.DaskPool(client), progress=False,
                    solver=False, chunk=1).run()
    assert st.flown == 4                     # 2 sigma points x (hybrid, hybrid-navfilter)
    local, dask_rows = Store(out / "runs.csv").rows, Store(tmp_path / "runs.csv").rows
    assert set(dask_rows) <= set(local)
    assert all(_same(dask_rows[k], local[k]) for k in dask_rows)


def test_bad_options_exit_2(capsys, tmp_path):
    for argv in (["--jobs", "0"], ["--only", "nosuch"], ["--quick", "--profile", "full"], ["--bogus"],
                 ["--scheduler", "nohost"]):
        assert cli.main(argv + ["--out", str(tmp_path)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("reproduce-paper: error:")


@given(st.integers(min_value=1, max_value=2000), st.data())
@settings(max_examples=300, deadline=None)
def test_wilson_interval_contains_the_rate(n, data):
    """The Wilson interval is inside [0, 1] and contains k/n (it fed matplotlib's yerr, which must be >= 0)."""
    from tools.reproduce.stats import wilson
    k = data.draw(st.integers(min_value=0, max_value=n))
    p, lo, hi = wilson(k, n)
    assert 0.0 <= lo <= p <= hi <= 1.0
