"""Policy file format v1: round trip, every rejection, the shipped default policies."""
from __future__ import annotations

import json

import pytest

from policy_solver.defaults import DEFAULT_SETTINGS, default_policy_path, load_default_policy, solve_default
from policy_solver.evaluate import evaluate
from policy_solver.formation import paper_model
from policy_solver.jesp import solve_jesp
from policy_solver.policy_file import FORMAT, PolicyFileError, load_policy, save_policy


@pytest.fixture(scope="module")
def solved():
    m = paper_model(3)
    return m, solve_jesp(m, 2, restarts=2, seed=3)


@pytest.fixture
def saved(tmp_path, solved):
    m, r = solved
    path = save_policy(tmp_path / "p.json", r, m)
    return path, json.loads(path.read_text())


def write(path, doc):
    path.write_text(json.dumps(doc))
    return path


def test_round_trip(saved, solved):
    m, r = solved
    path, doc = saved
    pol, meta = load_policy(path, m)
    assert pol == r.policy
    assert meta["value"] == r.value and meta["horizon"] == 2 and meta["solver"] == "jesp"
    assert meta["format"] == FORMAT and meta["version"] == 1 and meta["seed"] == 3
    assert meta["model"]["kind"] == "formation" and meta["model"]["fingerprint"] == m.fingerprint()
    assert meta["settings"]["restarts"] == 2
    assert "agents" not in meta
    pol2, _ = load_policy(path)                           # without a model: sizes from the file
    assert pol2 == r.policy


def test_round_trip_dpomdp_model(tmp_path):
    bm = pytest.importorskip("policy_solver.benchmarks")
    m = bm.dectiger()
    r = solve_jesp(m, 3, restarts=2)
    path = save_policy(tmp_path / "t.json", r, m)
    pol, meta = load_policy(path, m)
    assert pol == r.policy and meta["model"]["kind"] == "dpomdp"
    assert evaluate(m, pol) == pytest.approx(meta["value"], abs=1e-9)


def test_atomic_write_leaves_no_temporary(tmp_path, solved):
    m, r = solved
    save_policy(tmp_path / "p.json", r, m)
    save_policy(tmp_path / "p.json", r, m)                # overwrite
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.json"]


def test_other_model_rejected(saved):
    path, _ = saved
    with pytest.raises(PolicyFileError, match=r"model\.fingerprint"):
        load_policy(path, paper_model(3, discount=0.95))


@pytest.mark.parametrize("mutate,field", [
    (lambda d: d.update(version=2), "version"),
    (lambda d: d.update(format="other"), "format"),
    (lambda d: d.pop("agents"), "agents"),
    (lambda d: d.update(horizon=-1), "horizon"),
    (lambda d: d.update(value="x"), "value"),
    (lambda d: d["model"].update(kind="pomdp"), "model.kind"),
    (lambda d: d["agents"][1]["levels"][1].pop(), r"agents\[1\]\.levels\[1\]"),
    (lambda d: d["agents"][0]["levels"].pop(), r"agents\[0\]\.levels"),
    (lambda d: d["agents"][2]["levels"][1].__setitem__(3, 9), r"agents\[2\]\.levels\[1\]\[3\]: action 9"),
    (lambda d: d["agents"][2]["levels"][0].__setitem__(0, -1), r"action -1 out of range"),
    (lambda d: d["agents"][0]["levels"][0].__setitem__(0, 1.5), r"action 1.5"),
    (lambda d: d["agents"].pop(), "agents: 2 trees"),
    (lambda d: d["agents"][0].update(n_obs=7), r"agents\[0\]\.n_obs"),
])
def test_rejections_name_the_field(tmp_path, saved, mutate, field):
    path, doc = saved
    mutate(doc)
    bad = write(tmp_path / "bad.json", doc)
    with pytest.raises(PolicyFileError, match=field) as e:
        load_policy(bad, paper_model(3))
    assert "\n" not in str(e.value)


def test_out_of_range_without_model(tmp_path, saved):
    path, doc = saved
    doc["agents"][0]["levels"][1][0] = doc["agents"][0]["n_actions"]
    with pytest.raises(PolicyFileError, match="out of range 0..8"):
        load_policy(write(tmp_path / "b.json", doc))


@pytest.mark.parametrize("text", ["", "{\"format\": \"hybrid-formation-policy\", \"vers", "garbage", "[1, 2]"])
def test_truncated_or_garbage(tmp_path, text):
    p = tmp_path / "g.json"
    p.write_text(text)
    with pytest.raises(PolicyFileError) as e:
        load_policy(p)
    assert "\n" not in str(e.value) and str(p) in str(e.value)
    assert "at at" not in str(e.value), str(e.value)     # json's "Unterminated string starting at"


def test_truncated_real_file(tmp_path, saved):
    path, _ = saved
    text = path.read_text()
    p = tmp_path / "t.json"
    p.write_text(text[: len(text) // 2])
    with pytest.raises(PolicyFileError, match="not valid JSON"):
        load_policy(p)


def test_missing_file(tmp_path):
    with pytest.raises(PolicyFileError, match="file not found"):
        load_policy(tmp_path / "nope.json")


def test_policy_file_error_is_value_error():
    assert issubclass(PolicyFileError, ValueError)


# ------------------------------------------------------------- shipped policies
def test_shipped_h3_equals_fresh_solve():
    pol, meta = load_default_policy(3, 3)
    assert meta["solver"] == DEFAULT_SETTINGS["solver"] and meta["seed"] == DEFAULT_SETTINGS["seed"]
    assert meta["settings"]["restarts"] == DEFAULT_SETTINGS["restarts"]
    assert meta["settings"]["best_response"] == DEFAULT_SETTINGS["best_response"]
    result, model = solve_default(3, 3)
    assert result.policy == pol
    assert result.value == pytest.approx(meta["value"], abs=1e-12)
    assert evaluate(model.dense(), pol) == pytest.approx(meta["value"], abs=1e-9)


def test_shipped_h2_loads_and_evaluates():
    pol, meta = load_default_policy(3, 2)
    assert pol.horizon == 2
    assert evaluate(paper_model(3).dense(), pol) == pytest.approx(meta["value"], abs=1e-9)


def test_default_path_unknown():
    assert default_policy_path().name == "paper_N3_h3.json"
    with pytest.raises(FileNotFoundError, match="N=4, h=7"):
        default_policy_path(4, 7)
