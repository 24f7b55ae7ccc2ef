"""reproduce-paper: end-to-end tiny run, claim logic, resume after a kill, Dask = local pool.

Tiny settings throughout (``--profile tiny``: 8-10 s flights started on their places, 2-point
sweeps); the full/quick sizes are exercised by bench/bench_reproduce.py.
"""
from __future__ import annotations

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
from tools.reproduce.store import Store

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
    headline claim that fails is an xfail below, so it shows in every test summary. The tiny
    flights are 10 s with the swap at 3 s: PID only and the hybrid fly it, the heuristic and
    Dec-POMDP only do not reach their new places in 7 s, so their claims are not tested."""
    out, _ = e2e
    got = {c["id"]: c for c in json.loads((out / "summary.json").read_text())["claims"]}
    for cid in ("T6-pid", "T5-sse", "T5-vs-dec", "T8-coll", "F11-rd", "F17-rd"):
        assert got[cid]["status"] == C.HOLDS, got[cid]
    for cid in ("T6-heuristic", "T6-decpomdp"):
        assert got[cid]["status"] == C.UNTESTED and "never came within r_d = 7 m" in got[cid]["checked"], got[cid]
    assert "reached their new places" in got["T6-pid"]["checked"]
    assert got["S51-value"]["status"] == C.FAILS          # recomputed values -55.7 / 12.2, never 0
    assert all(c["status"] in (C.HOLDS, C.FAILS, C.UNTESTED, C.NA) and c["evidence"] for c in got.values())


def test_paper_claim_hybrid_avoids_the_swap_is_reported_not_reproduced(e2e):
    """docs/findings.md: the noise-free swap is mirror-symmetric, agents 1 and 3 reach the axis
    together and collide (paper: no collision): the report says so."""
    out, _ = e2e
    got = {c["id"]: c for c in json.loads((out / "summary.json").read_text())["claims"]}
    assert got["T6-hybrid"]["status"] == C.FAILS, got["T6-hybrid"]


# ---- claim logic on constructed data ----------------------------------------------------
SWAPPED = {"swap_moved": np.array([True, False, True]), "swap_arrival": np.array([2.5, np.nan, 2.5]),
           "swap_miss": np.array([0.4, np.nan, 0.4]), "swap_t": np.array([150.0, np.nan, 150.0])}
#: the abeam stall: agents 1 and 3 stay on their old places, 15 sqrt(2) m from the new ones
STALLED = {**SWAPPED, "swap_arrival": np.array([np.nan, np.nan, np.nan]),
           "swap_miss": np.array([21.213, np.nan, 21.213])}


def _r(**kw):
    base = {"sse": np.array([1.0, 1.0, 1.0]), "mse": np.array([2.0, 2.0, 2.0]), "settling_time": np.array([5.0] * 3),
            "mdba": 10.0, "collision": 0.0, "danger_time_max": 0.0, "sigma_pos": 0.0, "rep": 0,
            "decpomdp_longest": np.array([0.2, 0.0, 0.3]), "decpomdp_activations": np.array([1, 0, 1]),
            "scenario": "paper-collision", "method": "hybrid", "formed_time": np.array([60.0, 50.0, 60.0]),
            "sse_start": 250.0, **SWAPPED}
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
    assert C.grows_with_sigma("fig10", "hybrid")({"fig10": {"hybrid": flat}}, "hybrid").status == C.FAILS


def test_a_stalled_swap_makes_its_claims_not_tested():
    """A flight whose swapping agents never reached their new places says nothing about the
    swap: its claims read "not tested" with the reason, never "holds" / "does not hold"."""
    t6 = {"pid": [_r(method="pid", mdba=21.213, **STALLED)], "heuristic": [_r(method="heuristic", mdba=0.05, collision=1.0)],
          "decpomdp": [_r(method="decpomdp", mdba=3.2)], "hybrid": [_r(mdba=4.0)]}
    got = {c["id"]: c for c in C.evaluate({"table6": t6})}
    assert got["T6-pid"]["status"] == C.UNTESTED
    assert "pid: agents 1, 3 never came within r_d = 7 m of their new places after the swap at 150 s " \
           "(closest 21.2 / 21.2 m)" == got["T6-pid"]["checked"]
    assert got["T6-hybrid"]["status"] == C.HOLDS and got["T6-heuristic"]["status"] == C.HOLDS
    # the hybrid's MDBA beats the three tested... but PID's stalled flight could change that
    assert got["T6-mdba"]["status"] == C.UNTESTED and "pid could change that" in got["T6-mdba"]["evidence"]
    t6["heuristic"] = [_r(method="heuristic", mdba=5.0)]            # a tested method beats the hybrid: decided
    assert {c["id"]: c["status"] for c in C.evaluate({"table6": t6})}["T6-mdba"] == C.FAILS
    # the hybrid's own stalled swap: every claim about it is not tested
    t6["hybrid"] = [_r(mdba=21.213, **STALLED)]
    got = {c["id"]: c["status"] for c in C.evaluate({"table6": t6})}
    assert got["T6-hybrid"] == got["T6-mdba"] == got["T6-danger"] == got["F14-stints"] == C.UNTESTED
    # a row without the event record (an older runs.csv) is not tested either, and says why
    old = {k: v for k, v in _r().items() if k not in ("swap_moved", "swap_arrival")}
    o = C.collision_is("table6", "hybrid", False)({"table6": {"hybrid": [old]}}, "hybrid")
    assert o.status == C.UNTESTED and "older version" in o.checked


def test_sweep_claims_decide_only_what_the_untested_points_cannot_change():
    def sweep(coll, stalled):
        return [_r(sigma_pos=float(s), collision=float(c), **(STALLED if st else {})) for s, c, st in
                zip(np.linspace(0, 2, len(coll)), coll, stalled)]
    rare = C.collision_rate("fig15", "hybrid", 2 / 101)
    strict = C.collision_rate("fig16", "pid", 1.0, strict=True)
    n = 101
    # 4 of 101 collide among the tested points: > 2 % whatever the 97 untested do
    assert rare({"fig15": {"hybrid": sweep([1] * 4 + [0] * 97, [0] * 4 + [1] * 97)}}, "hybrid").status == C.FAILS
    # 1 collision, 97 untested: could be 1 % or 97 %: not tested
    assert rare({"fig15": {"hybrid": sweep([1] + [0] * 100, [0] * 4 + [1] * 97)}}, "hybrid").status == C.UNTESTED
    assert rare({"fig15": {"hybrid": sweep([1] + [0] * 100, [0] * n)}}, "hybrid").status == C.HOLDS
    # every tested point collides but most were not tested: "at every point" is not known
    o = strict({"fig16": {"pid": sweep([1] * n, [0] * 5 + [1] * 96)}}, "pid")
    assert o.status == C.UNTESTED and "96 not tested" in o.evidence and o.checked == "swap flown at 5 of 101 points"
    assert strict({"fig16": {"pid": sweep([1] * 4 + [0] + [1] * 96, [0] * 5 + [1] * 96)}}, "pid").status == C.FAILS
    assert strict({"fig16": {"pid": sweep([1] * n, [0] * n)}}, "pid").status == C.HOLDS
    assert strict({"fig16": {"pid": sweep([1] * 3, [1] * 3)}}, "pid").status == C.UNTESTED


def test_claims_about_the_proposed_method_are_judged_for_another_variant():
    """evaluate(data, proposed=label) puts another method in the hybrid's place (one more column
    of the report); claims about the baselines do not change."""
    t6 = {"pid": [_r(method="pid", mdba=0.3, collision=1.0)], "heuristic": [_r(method="heuristic", mdba=1.1, collision=1.0)],
          "decpomdp": [_r(method="decpomdp", mdba=3.2)], "hybrid": [_r(mdba=0.04, collision=1.0)],
          "other": [_r(method="other", mdba=6.0)]}
    a = {c["id"]: c for c in C.evaluate({"table6": t6})}
    b = {c["id"]: c for c in C.evaluate({"table6": t6}, proposed="other")}
    assert a["T6-hybrid"]["status"] == a["T6-mdba"]["status"] == C.FAILS
    assert b["T6-hybrid"]["status"] == b["T6-mdba"]["status"] == C.HOLDS and b["T6-hybrid"]["method"] == "other"
    assert "hybrid 0.040 m" in b["T6-mdba"]["evidence"]           # judged against all four of the paper's methods
    t6["hybrid"] = [_r(mdba=7.0)]
    assert {c["id"]: c for c in C.evaluate({"table6": t6}, proposed="other")}["T6-mdba"]["status"] == C.FAILS
    assert a["T6-pid"] == b["T6-pid"] and not b["T6-pid"]["proposed"]
    from tools.reproduce.report import claims_table
    lines = claims_table({"hybrid": list(a.values()), "other": list(b.values())},
                         (("in our runs", "hybrid"), ("ours: other", "other")))
    row = next(ln for ln in lines if ln.startswith("| T6-hybrid "))
    assert "**does not hold**" in row and "**holds**" in row
    assert next(ln for ln in lines if ln.startswith("| T6-pid ")).count("| — |") == 1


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
            assert b.raw["formation"].get("swaps", []) == a.raw["formation"].get("swaps", [])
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


def _stall_profile(ahead: float):
    """Table 6's PID flight started ``ahead`` m ahead of the places (negative: behind), swap at 30 s."""
    from agent.scenario import load_scenario
    from tools.launch.scaled import places_start
    pos = places_start(load_scenario("paper-collision").raw)["fleet.positions"]
    return replace(TINY, start_on_places=False, flights={"paper-collision": {
        "duration": 40.0, "formation.swaps": [{"t": 30.0, "agents": [1, 3]}],
        "fleet.positions": [[p[0] + ahead, p[1], p[2]] for p in pos], "fleet.headings": [0.0] * 3}})


def test_a_flown_stalled_swap_reads_not_tested(tmp_path):
    """End to end (flight -> runs.csv -> claim): PID only, fleet 1 m ahead of its places, swaps
    agents 1 and 3 sideways and never leaves (docs/findings.md, the abeam stall): T6-pid is not
    tested. The same flight from 1 m behind flies the swap, collides, and T6-pid holds."""
    from tools.reproduce.report import collect
    exp = replace(specs.by_name(["table6"])[0], variants=(specs.PID,), figures=False)
    got = {}
    for ahead in (1.0, -1.0):
        r = Runner(tmp_path / f"a{ahead:g}", (exp,), _stall_profile(ahead), executors.Serial(), progress=False,
                   solver=False)
        r.run()
        data = collect(r)
        again = Store(tmp_path / f"a{ahead:g}" / "runs.csv").rows                # the events survive the CSV
        assert list(again.values())[0]["swap_miss"].tolist()[::2] == pytest.approx(data["table6"]["pid"][0]["swap_miss"][::2])
        got[ahead] = next(c for c in C.evaluate(data) if c["id"] == "T6-pid")
    assert got[1.0]["status"] == C.UNTESTED and "never came within r_d = 7 m" in got[1.0]["checked"]
    assert "MDBA 21.21" in got[1.0]["evidence"]
    assert got[-1.0]["status"] == C.HOLDS and "reached their new places" in got[-1.0]["checked"]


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
    exps = specs.by_name(["fig16"])                       # 4 methods x 2 sigma points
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
    assert st.points == 8 and st.flown == 6 and not set(flown) & set(done)
    assert len(Store(tmp_path / "runs.csv").rows) == 8


# ---- Dask == local pool -----------------------------------------------------------------
def test_dask_local_cluster_gives_the_local_pool_rows(e2e, tmp_path):
    distributed = pytest.importorskip("dask.distributed", reason="dask not installed: pip install '.[dask]'")
    out, _ = e2e
    with distributed.LocalCluster(processes=False, n_workers=1, threads_per_worker=2,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        st = Runner(tmp_path, specs.by_name(["fig15"]), TINY, executors.DaskPool(client), progress=False,
                    solver=False, chunk=1).run()
    assert st.flown == 6                     # 2 sigma points x (hybrid, hybrid-navfilter, safe)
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
