"""policy-solve under --memory and --time-limit: the best policy so far is written with its exact
value, a sound bound and "stopped"; a budget too small for any policy is refused with one line."""
from __future__ import annotations

import json

import pytest

from policy_solver.budget import current_rss, parse_size
from policy_solver.cli import main
from policy_solver.evaluate import evaluate
from policy_solver.formation import paper_model
from policy_solver.policy_file import load_policy


def run(capsys, *argv):
    code = main(list(argv) + ["--no-progress", "--json"])
    out, err = capsys.readouterr()
    return code, out, err


def _check_file(path, doc, stopped):
    m = paper_model(3)
    pol, meta = load_policy(path, m)
    assert meta["stopped"] == stopped and meta["optimal"] is False
    assert meta["value"] == doc["value"] and meta["upper_bound"] == doc["bound"]
    assert meta["bound_kind"] == doc["bound_kind"]
    assert evaluate(m.dense(), pol) == pytest.approx(doc["value"], abs=1e-9)
    assert doc["bound"] >= doc["value"] - 1e-9


def test_small_memory_budget_writes_the_best_policy_so_far(tmp_path, capsys):
    """GMAA*-ICE at h = 4: its stage-1 Bayesian game needs ~330 MiB; with 100 MiB to spare the search
    stops there and writes its first incumbent (JESP) with the open bound."""
    mib = (current_rss() >> 20) + 100
    out_file = tmp_path / "p.json"
    code, out, err = run(capsys, "--horizon", "4", "--solver", "optimal", "--heuristic", "qmdp",
                         "--memory", f"{mib}M", "-o", str(out_file))
    assert code == 0, err
    doc = json.loads(out)
    assert doc["stopped"] == "memory" and doc["optimal"] is False and "needs" in doc["stop_reason"]
    assert doc["memory_budget"] == parse_size(f"{mib}M")
    assert doc["bound"] == pytest.approx(81.540563, abs=1e-6)          # the root's Q_MDP bound
    _check_file(out_file, doc, "memory")


@pytest.mark.parametrize("argv", [
    ["--horizon", "4", "--solver", "optimal", "--heuristic", "qmdp", "--time-limit", "2"],
    ["--horizon", "4", "--restarts", "1000", "--time-limit", "1", "--memory", "2G"],     # as in the README
])
def test_time_limit_writes_the_best_policy_so_far(tmp_path, capsys, argv):
    out_file = tmp_path / "p.json"
    code, out, err = run(capsys, *argv, "-o", str(out_file))
    assert code == 0, err
    doc = json.loads(out)
    assert doc["stopped"] == "time" and doc["optimal"] is False and doc["stop_reason"]
    assert doc["wall_seconds"] < 2 * float(argv[argv.index("--time-limit") + 1]) + 2
    _check_file(out_file, doc, "time")


def test_memory_budget_too_small_for_any_policy_is_refused(tmp_path, capsys):
    mib = (current_rss() >> 20) + 2
    code, out, err = run(capsys, "--horizon", "4", "--memory", f"{mib}M", "-o", str(tmp_path / "p.json"))
    assert code == 2 and out == "", err
    assert len(err.strip().splitlines()) == 1 and "memory budget" in err and "Traceback" not in err
    assert not (tmp_path / "p.json").exists()


@pytest.mark.parametrize("value", ["lots", "0", "-5G", "10"])
def test_bad_memory_value_exits_2(tmp_path, capsys, value):
    code, out, err = run(capsys, "--memory", value, "-o", str(tmp_path / "p.json"))
    assert code == 2 and "--memory" in err and len(err.strip().splitlines()) == 1


def test_jesp_reports_the_strongest_bound_that_fits(tmp_path, capsys):
    """h = 4: Q_POMDP (81.401296), not the looser Q_MDP (81.540563); Q_BG is skipped with its reason."""
    code, out, err = run(capsys, "--horizon", "4", "--restarts", "2", "-o", str(tmp_path / "p.json"))
    doc = json.loads(out)
    assert doc["bound_kind"] == "qpomdp" and doc["bound"] == pytest.approx(81.40129623, abs=1e-6)
    assert "qbg" in doc["bound_note"] and "outer policies" in doc["bound_note"]
    assert doc["stopped"] is None and doc["stop_reason"] is None
