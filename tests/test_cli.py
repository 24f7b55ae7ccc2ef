"""policy-solve, run in-process through cli.main()."""
from __future__ import annotations

import json

import pytest

from policy_solver.cli import main
from policy_solver.evaluate import evaluate
from policy_solver.formation import paper_model
from policy_solver.policy_file import load_policy

FIELDS = {"value", "bound", "seconds", "solver", "horizon", "output"}


def run(capsys, *argv):
    code = main(list(argv) + ["--no-progress"])
    out, err = capsys.readouterr()
    return code, out, err


def test_json_output_is_one_object(tmp_path, capsys):
    out_file = tmp_path / "p.json"
    code, out, err = run(capsys, "--agents", "3", "--horizon", "2", "-o", str(out_file), "--json")
    assert code == 0
    assert len(out.strip().splitlines()) == 1
    doc = json.loads(out)
    assert FIELDS <= set(doc)
    assert doc["solver"] == "jesp" and doc["horizon"] == 2 and doc["output"] == str(out_file)
    pol, meta = load_policy(out_file, paper_model(3))
    assert meta["value"] == doc["value"]
    assert evaluate(paper_model(3).dense(), pol) == pytest.approx(doc["value"], abs=1e-9)
    if doc["bound"] is not None:
        assert doc["bound"] >= doc["value"] - 1e-9


def test_no_arguments_writes_policy_json_equal_to_shipped(tmp_path, capsys, monkeypatch):
    from policy_solver.defaults import load_default_policy
    monkeypatch.chdir(tmp_path)
    code, out, _ = run(capsys)
    assert code == 0
    assert "value:" in out and "bound:" in out and "time:" in out
    pol, meta = load_policy(tmp_path / "policy.json", paper_model(3))
    shipped, smeta = load_default_policy(3, 3)
    assert pol == shipped and meta["value"] == pytest.approx(smeta["value"], abs=1e-12)


def test_dectiger_run_and_plot(tmp_path, capsys):
    pytest.importorskip("policy_solver.benchmarks")
    png = tmp_path / "tree.png"
    code, out, _ = run(capsys, "dectiger", "--horizon", "2", "-o", str(tmp_path / "t.json"),
                       "--plot", str(png), "--json", "--restarts", "5")
    assert code == 0
    doc = json.loads(out)
    from policy_solver.benchmarks import dectiger
    pol, _ = load_policy(tmp_path / "t.json", dectiger())
    assert doc["value"] == pytest.approx(evaluate(dectiger(), pol), abs=1e-9)
    assert png.stat().st_size > 1000 and png.read_bytes()[:4] == b"\x89PNG"


def test_bruteforce_solver_on_dectiger(tmp_path, capsys):
    pytest.importorskip("policy_solver.bruteforce")
    code, out, _ = run(capsys, "dectiger", "--horizon", "2", "--solver", "bruteforce", "--json",
                       "-o", str(tmp_path / "b.json"))
    assert code == 0
    bf = json.loads(out)
    code, out, _ = run(capsys, "dectiger", "--horizon", "2", "--json", "-o", str(tmp_path / "j.json"))
    assert json.loads(out)["value"] <= bf["value"] + 1e-9


def test_formation_plot_h3(tmp_path, capsys):
    png = tmp_path / "f.png"
    code, _, _ = run(capsys, "--horizon", "3", "--restarts", "2", "-o", str(tmp_path / "f.json"), "--plot", str(png))
    assert code == 0 and png.stat().st_size > 1000


@pytest.mark.parametrize("argv,needle", [
    (["--horizon", "-1"], "--horizon"),
    (["--horizon", "0"], "--horizon"),
    (["--horizon", "x"], "--horizon"),
    (["--solver", "foo"], "unknown solver"),
    (["no_such_file.dpomdp"], "no_such_file"),
    (["--bogus"], "--bogus"),
    (["--discount", "1.5"], "--discount"),
    (["--restarts", "0"], "--restarts"),
    (["dectiger", "--agents", "3"], "--agents"),
    (["--solver", "jesp-exhaustive", "--horizon", "3"], "candidate trees"),
])
def test_bad_arguments_exit_2_with_one_line(tmp_path, capsys, argv, needle):
    code, out, err = run(capsys, *argv, "-o", str(tmp_path / "x.json"))
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in err
    assert not (tmp_path / "x.json").exists()


@pytest.mark.parametrize("argv, needle", [
    (["--agents", "1000", "--horizon", "2"], "at most 19 agents"),
    (["--agents", "20", "--horizon", "2"], "at most 19 agents"),
    (["--agents", "8", "--horizon", "3", "--solver", "optimal"], "limit 4e+07"),
    (["--agents", "7", "--horizon", "2", "--solver", "bruteforce"], "limit 4e+07"),
])
def test_sizes_the_model_cannot_hold_are_refused_with_one_line(tmp_path, capsys, argv, needle):
    """No numpy warnings, no 'all-zero transition row', no 'out of memory': one line naming the limit."""
    import warnings
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code, out, err = run(capsys, *argv, "-o", str(tmp_path / "x.json"))
    assert code == 2 and out == "", err
    assert len(err.strip().splitlines()) == 1 and needle in err and "all-zero" not in err, err
    assert not [w for w in caught if issubclass(w.category, RuntimeWarning)]
    assert not (tmp_path / "x.json").exists()


def test_malformed_dpomdp_exit_2(tmp_path, capsys):
    pytest.importorskip("policy_solver.dpomdp_io")
    bad = tmp_path / "bad.dpomdp"
    bad.write_text("agents: 2\ndiscount: 1\nvalues: reward\nstates: 2\nstart: uniform\nactions:\n2\n")
    code, out, err = run(capsys, str(bad), "-o", str(tmp_path / "x.json"))
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert "bad.dpomdp" in err


def test_help_exits_0(capsys):
    assert main(["--help"]) == 0
