"""The .dpomdp reader/writer (policy_solver.dpomdp_io) and the shipped benchmarks."""
from __future__ import annotations

import functools
import os
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from policy_solver.benchmarks import broadcast_channel, dectiger, load_problem
from policy_solver.dpomdp_io import DpomdpError, dumps_dpomdp, parse_dpomdp, read_dpomdp, write_dpomdp
from policy_solver.formation import paper_model
from policy_solver.model import DecPOMDP

BENCHMARKS = ["dectiger", "broadcastChannel", "GridSmall", "recycling", "boxPushingUAI07",
              "fireFighting_2_3_3", "Mars", "Grid3x3corners"]
DECTIGER_TEXT = (load_problem.__globals__["PROBLEM_DIR"] / "dectiger.dpomdp").read_text()


@functools.lru_cache(maxsize=None)
def _read_shared(path) -> DecPOMDP:
    return read_dpomdp(path)


def _header_count(text: str, key: str) -> int:
    """Number of items declared on a header line, read independently of the parser."""
    m = re.search(rf"^{key}:[ \t]*(.*)$", text, re.M)
    toks = m.group(1).split()
    return int(toks[0]) if len(toks) == 1 and toks[0].isdigit() else len(toks)


# ------------------------------------------------------------ real files
@pytest.mark.parametrize("name", BENCHMARKS)
def test_benchmark_file_round_trip(shared_dpomdp, name):
    path = shared_dpomdp / f"{name}.dpomdp"
    text = path.read_text()
    m = _read_shared(path)
    assert m.n_agents == _header_count(text, "agents")
    assert m.n_states == _header_count(text, "states")
    assert np.allclose(m.T.sum(axis=2), 1) and np.allclose(m.O.sum(axis=2), 1)
    m2 = parse_dpomdp(dumps_dpomdp(m), name="round-trip")
    assert m2.fingerprint() == m.fingerprint()
    assert m2.T.shape == m.T.shape and m2.O.shape == m.O.shape and m2.R.shape == m.R.shape


def test_mars_parses(shared_dpomdp):
    """The largest shared benchmark (its parse time is a bench figure, bench/bench_dpomdp_io.py, not a test)."""
    m = read_dpomdp(shared_dpomdp / "Mars.dpomdp")
    assert m.n_states == 256 and m.n_joint_actions == 36
    assert np.allclose(m.T.sum(axis=-1), 1) and np.allclose(m.O.sum(axis=-1), 1)


def test_constructions_equal_madp_files(shared_dpomdp):
    assert read_dpomdp(shared_dpomdp / "dectiger.dpomdp").fingerprint() == dectiger().fingerprint()
    assert read_dpomdp(shared_dpomdp / "broadcastChannel.dpomdp").fingerprint() == broadcast_channel().fingerprint()


def test_madp_dectiger_entries(shared_dpomdp):
    m = read_dpomdp(shared_dpomdp / "dectiger.dpomdp")
    li, ol, orr = 0, 1, 2
    ja = lambda a, b: a * 3 + b            # noqa: E731  last agent fastest
    assert m.R[ja(ol, ol), 0] == -50 and m.R[ja(ol, ol), 1] == 20 and m.R[ja(li, ol), 1] == 9
    assert m.O[ja(li, li), 0].tolist() == [0.7225, 0.1275, 0.1275, 0.0225]
    assert np.array_equal(m.T[ja(orr, li)], np.full((2, 2), 0.5))


def test_fire_fighting_start_include(shared_dpomdp):
    m = _read_shared(shared_dpomdp / "fireFighting_2_3_3.dpomdp")
    starts = [i for i, s in enumerate(m.states) if s.endswith("_start_start")]
    assert len(starts) == 27
    assert np.allclose(m.b0[starts], 1 / 27) and m.b0.sum() == pytest.approx(1)


# -------------------------------------------------------- shipped / paper
def test_shipped_problems_load_without_shared():
    assert load_problem("dectiger").fingerprint() == dectiger().fingerprint()
    assert load_problem("broadcastChannel").fingerprint() == broadcast_channel().fingerprint()
    with pytest.raises(DpomdpError, match=r"'tiger'.*broadcastChannel, dectiger"):
        load_problem("tiger")


def test_load_problem_accepts_a_path(tmp_path):
    p = write_dpomdp(broadcast_channel(), tmp_path / "bc.dpomdp")
    assert load_problem(p).fingerprint() == broadcast_channel().fingerprint()
    assert load_problem(str(p)).b0.tolist() == [0, 0, 0, 1]


def test_paper_model_round_trip(tmp_path):
    m = paper_model(3).dense()
    back = read_dpomdp(write_dpomdp(m, tmp_path / "paper.dpomdp"))
    assert back.fingerprint() == m.fingerprint()
    assert back.O.shape == (1, 8, 512) and back.R.shape == (1, 8)
    assert np.array_equal(back.T, m.T) and np.array_equal(back.O, m.O)   # repr-exact floats


def test_dectiger_construction_numbers():
    m = dectiger()
    assert m.O[0, 1].tolist() == pytest.approx([0.15 ** 2, 0.15 * 0.85, 0.85 * 0.15, 0.85 ** 2])
    assert sorted(set(m.R.ravel().tolist())) == [-101, -100, -50, -2, 9, 20]


# ------------------------------------------------------- format features
HEAD = """agents: 2
discount: 0.95
values: reward
states: a b c
start: uniform
actions:
x y
2
observations:
p q
1
"""


def _tiny(body: str, head: str = HEAD) -> DecPOMDP:
    return parse_dpomdp(head + "T: * :\nidentity\nO: * :\nuniform\n" + body, name="tiny.dpomdp")


def test_wildcards_names_indices_and_overwrite():
    m = _tiny("T: x * : a :\n0 0.5 0.5\nT: 3 : * :\n0 0 1\nT: 3 : b : b : 1\nT: 3 : b : c : 0\n"
              "R: * : * : * : * : 1\nR: y 0 : b : * : * : 7 # inline comment\nR: 0 * : c : * : * : -3\n")
    # joint actions: (x,0)=0 (x,1)=1 (y,0)=2 (y,1)=3
    assert m.T[0, 0].tolist() == [0, 0.5, 0.5] and m.T[1, 0].tolist() == [0, 0.5, 0.5]
    assert m.T[2, 0].tolist() == [1, 0, 0]
    assert m.T[3].tolist() == [[0, 0, 1], [0, 1, 0], [0, 0, 1]]
    assert m.R.tolist() == [[1, 1, -3], [1, 1, -3], [1, 7, 1], [1, 1, 1]]
    assert m.discount == 0.95 and m.actions[1] == ("0", "1") and m.n_obs == (2, 1)


def test_reward_on_next_state_and_observation_is_expected():
    head = "agents: 1\ndiscount: 1\nvalues: cost\nstates: 2\nstart: 1\nactions:\n1\nobservations:\n2\n"
    body = "T: 0 :\n0.25 0.75\n1 0\nO: * : 0 :\n0.5 0.5\nO: * : 1 : 0 : 0.2\nO: * : 1 : 1 : 0.8\n"
    m = parse_dpomdp(head + body + "R: * : 0 : * : * : 1\nR: * : 0 : 1 : 1 : 10\n")
    assert m.R.tolist() == [pytest.approx([-(1 + 0.75 * 0.8 * 9), 0])]     # cost -> negated
    m = parse_dpomdp(head + body + "R: * : 0 : 1 : 1 : 10\nR: * : 0 : * : * : 1\n")
    assert m.R.tolist() == [[-1, 0]]                                       # later line overwrites
    assert m.b0.tolist() == [0, 1] and m.O.shape == (1, 2, 2)


def test_reward_row_and_matrix_forms():
    text = ("agents: 1\nstates: 2\nactions:\nu v\nobservations:\n2\nT: * :\nidentity\nO: * :\nuniform\n"
            "R: u : 0 :\n1 2\n3 4\nR: v : 1 : 1 :\n10\n20\n")
    m = parse_dpomdp(text)
    # identity T: s' = s; uniform O: each observation 1/2
    assert m.R.tolist() == [[1.5, 0], [0, 15]]
    assert m.discount == 1 and m.b0.tolist() == [0.5, 0.5]


@pytest.mark.parametrize("start, expected", [
    ("start: b", [0, 1, 0]), ("start: 2", [0, 0, 1]), ("start:\n0.2 0.3 0.5", [0.2, 0.3, 0.5]),
    ("start include: a c", [0.5, 0, 0.5]), ("start exclude: a", [0, 0.5, 0.5]), ("start:\nuniform", [1 / 3] * 3)])
def test_start_forms(start, expected):
    m = _tiny("", HEAD.replace("start: uniform", start))
    assert m.b0.tolist() == pytest.approx(expected)


def test_action_independent_tables_are_compressed_and_agent_names_kept():
    m = _tiny("O: x 0 : * :\n0.5 0.5\nR: * : a : * : * : 4\n", HEAD.replace("agents: 2", "agents: one, two"))
    assert m.O.shape == (1, 3, 2) and m.R.shape == (1, 3) and m.R[0].tolist() == [4, 0, 0]
    assert m.meta["agent_names"] == ("one", "two")
    assert read_dpomdp(dumps_dpomdp(m)).meta["agent_names"] == ("one", "two")
    m = _tiny("O: x 0 : * : 0 0 : 1\nO: x 0 : * : 1 0 : 0\n")
    assert m.O.shape == (4, 3, 2) and m.O[0, :, 0].tolist() == [1, 1, 1] and m.O[1, 2].tolist() == [0.5, 0.5]


# ----------------------------------------------------------------- errors
def _replace_line(text: str, lineno: int, new: str) -> str:
    lines = text.splitlines()
    lines[lineno - 1] = new
    return "\n".join(lines) + "\n"


def _line_of(text: str, prefix: str) -> int:
    return next(i for i, ln in enumerate(text.splitlines(), 1) if ln.startswith(prefix))


@pytest.mark.parametrize("prefix, new, token", [
    ("T: 0 0 :", "T: 0 0 : tiger-middle :", "tiger-middle"),
    ("T: 0 0 :", "T: 0 0 0 :", "0 0 0"),
    ("T: 0 0 :", "T: 0 9 :", "'9'"),
    ("discount:", "discount: 1.5", "1.5"),
    ("values:", "values: utility", "utility"),
    ("states:", "states: tiger-left tiger-left", "tiger-left"),
    ("agents:", "agents: 0", "'0'"),
    ("R: 0 0", "R: 0 0 : 0 : * : * : -2x", "-2x"),
    ("R: 0 0", "R: 0 0 : 0 : * : * : nan", "nan"),
    ("R: 0 0", "R: 0 0 : 0 : * : * : 1 2", "expected 1 value, got 2"),
    ("R: 0 0", "R: 0 0 : 0 : * : 0 0 0 : 1", "joint observation '0 0 0'"),
    ("actions:", "actions: x", "expected 2 lines"),
    ("T: 0 0 :", "Q: 0 0 :", "unknown key 'Q'"),
])
def test_errors_name_line_and_token(prefix, new, token):
    ln = _line_of(DECTIGER_TEXT, prefix)
    with pytest.raises(DpomdpError) as e:
        parse_dpomdp(_replace_line(DECTIGER_TEXT, ln, new), name="bad.dpomdp")
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith("bad.dpomdp:")
    assert re.search(rf"bad\.dpomdp:{ln}:", msg) or prefix == "actions:", msg
    assert token in msg, msg


def test_bad_value_in_a_row_names_its_own_line():
    ln = _line_of(DECTIGER_TEXT, "O: 0 0 : 0 :") + 1
    with pytest.raises(DpomdpError, match=rf"x:{ln}: O: probability '1.5' outside"):
        parse_dpomdp(_replace_line(DECTIGER_TEXT, ln, "0.7225 1.5 0.1275 0.0225"), name="x")
    with pytest.raises(DpomdpError, match=rf"x:{ln}: O: '0.1x' is not a number"):
        parse_dpomdp(_replace_line(DECTIGER_TEXT, ln, "0.7225 0.1275 0.1x 0.0225"), name="x")


def test_row_count_error_points_at_header_line():
    ln = _line_of(DECTIGER_TEXT, "T: 0 1 : 0 :")
    bad = _replace_line(DECTIGER_TEXT, ln + 1, "0.5 0.5 0.5")
    with pytest.raises(DpomdpError, match=rf":{ln}: T: expected 2 values, got 3"):
        parse_dpomdp(bad, name="x")


def test_non_stochastic_model_and_missing_header():
    ln = _line_of(DECTIGER_TEXT, "T: 0 1 : 0 :")
    with pytest.raises(DpomdpError, match=r"x: T: row for joint action 1 .* sums to 0.8"):
        parse_dpomdp(_replace_line(DECTIGER_TEXT, ln + 1, "0.5 0.3"), name="x")
    with pytest.raises(DpomdpError, match=r"x:2: header key 'states:' is missing"):
        parse_dpomdp("agents: 1\nT: * :\nidentity\n", name="x")
    with pytest.raises(DpomdpError, match=r"no\.such: cannot read file"):
        read_dpomdp("no.such")


def test_writer_rejects_unwritable_names():
    m = dectiger()
    bad = DecPOMDP(2, ("tiger left", "tiger-right"), m.actions, m.observations, m.T, m.O, m.R, m.b0)
    with pytest.raises(DpomdpError, match="state name 'tiger left'"):
        dumps_dpomdp(bad)


_MUT_CHARS = st.sampled_from(list(" :*#\n0123456789.-e") + ["listen", "uniform", "identity", "T:", "O:"])


@settings(max_examples=int(os.environ.get('DPOMDP_FUZZ_EXAMPLES', 300)), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_mutated_dectiger_raises_only_dpomdp_error(data):
    text = DECTIGER_TEXT
    for _ in range(data.draw(st.integers(1, 4), label="n_mutations")):
        kind = data.draw(st.sampled_from(["truncate", "delete_line", "replace", "insert"]))
        pos = data.draw(st.integers(0, max(len(text) - 1, 0)))
        if kind == "truncate":
            text = text[:pos]
        elif kind == "delete_line":
            lines = text.splitlines()
            if lines:
                del lines[pos % len(lines)]
            text = "\n".join(lines)
        elif kind == "replace":
            text = text[:pos] + data.draw(_MUT_CHARS) + text[pos + 1:]
        else:
            text = text[:pos] + data.draw(_MUT_CHARS) + text[pos:]
    try:
        m = parse_dpomdp(text, name="mut")
    except DpomdpError as e:
        assert str(e).startswith("mut") and "\n" not in str(e)
        assert "cannot read this line" not in str(e), str(e)     # not the defensive catch-all
    else:
        assert isinstance(m, DecPOMDP) and np.allclose(m.T.sum(axis=2), 1)


@pytest.mark.parametrize("prefix, skip", [("T: 0 1 : 0 :", 1), ("R: 0 0", 0), ("T: 0 0 :", 1)])
def test_stray_line_is_named_not_the_record_before_it(prefix, skip):
    """A line that follows a complete T/O/R record is reported on its own line number (it used to
    be blamed on the record before it as "expected n values, got n+1")."""
    ln = _line_of(DECTIGER_TEXT, prefix) + skip          # the last line of a complete record
    lines = DECTIGER_TEXT.splitlines()
    lines.insert(ln, "listen hello")
    with pytest.raises(DpomdpError) as e:
        parse_dpomdp("\n".join(lines) + "\n", name="x")
    msg = str(e.value)
    assert msg.startswith(f"x:{ln + 1}: "), msg
    assert "'listen hello'" in msg and "expected" not in msg.split(":", 2)[2].split("(")[0], msg
