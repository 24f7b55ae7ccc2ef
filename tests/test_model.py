"""DecPOMDP validation (policy_solver.model) and the mixed-radix joint indexing."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from policy_solver.benchmarks import dectiger
from policy_solver.model import DecPOMDP, ModelError, mixed_radix_decode, mixed_radix_encode


def _random_model(rng, n_actions=(2, 3), n_obs=(2, 2), S=3, **over) -> dict:
    """Keyword arguments of a valid random DecPOMDP (rows drawn from a Dirichlet)."""
    A, Z = int(np.prod(n_actions)), int(np.prod(n_obs))
    kw = dict(n_agents=len(n_actions), states=[f"s{i}" for i in range(S)],
              actions=[[f"a{j}" for j in range(n)] for n in n_actions],
              observations=[[f"o{j}" for j in range(n)] for n in n_obs],
              T=rng.dirichlet(np.ones(S), size=(A, S)), O=rng.dirichlet(np.ones(Z), size=(A, S)),
              R=rng.normal(size=(A, S)), b0=rng.dirichlet(np.ones(S)), discount=0.9)
    kw.update(over)
    return kw


@pytest.fixture
def kw():
    return _random_model(np.random.default_rng(7))


def test_valid_model_builds(kw):
    m = DecPOMDP(**kw)
    assert m.n_joint_actions == 6 and m.n_joint_obs == 4 and m.n_states == 3
    assert m.R_full.shape == (6, 3)


def _bad(kw, **over):
    return {**kw, **over}


def _with(arr, index, value):
    arr = arr.copy()
    arr[index] = value
    return arr


@pytest.mark.parametrize("make, pattern", [
    (lambda k: _bad(k, n_agents=0, actions=[], observations=[]), r"n_agents must be >= 1, got 0"),
    (lambda k: _bad(k, actions=k["actions"][:1]), r"actions: expected one list per agent \(2\), got 1"),
    (lambda k: _bad(k, observations=k["observations"] * 2), r"observations: expected one list per agent \(2\), got 4"),
    (lambda k: _bad(k, actions=[k["actions"][0], []]), r"actions: agent 1 has no actions"),
    (lambda k: _bad(k, observations=[[], k["observations"][1]]), r"observations: agent 0 has no observations"),
    (lambda k: _bad(k, T=k["T"][:5]), r"T: expected shape \(6, 3, 3\), got \(5, 3, 3\)"),
    (lambda k: _bad(k, O=k["O"][:, :, :3]), r"O: expected shape \(6, 3, 4\) or \(1, 3, 4\), got \(6, 3, 3\)"),
    (lambda k: _bad(k, R=k["R"][:, :2]), r"R: expected shape \(6, 3\) or \(1, 3\), got \(6, 2\)"),
    (lambda k: _bad(k, b0=np.ones(4) / 4), r"start: expected 3 probabilities, got shape \(4,\)"),
    (lambda k: _bad(k, discount=0.0), r"discount must be in \(0, 1\], got 0.0"),
    (lambda k: _bad(k, discount=1.5), r"discount must be in \(0, 1\], got 1.5"),
    (lambda k: _bad(k, R=_with(k["R"], (4, 1), np.nan)), r"R: non-finite entry at index \(4, 1\)"),
    (lambda k: _bad(k, T=_with(k["T"], (2, 1, 0), np.inf)), r"T: non-finite entry at index \(2, 1, 0\)"),
    (lambda k: _bad(k, O=_with(k["O"], (3, 2, 1), -0.25)), r"O: negative probability -0.25 at index \(3, 2, 1\)"),
    (lambda k: _bad(k, b0=np.array([0.5, 0.6, 0.0])), r"start: probabilities sum to 1.1, not 1"),
])
def test_malformed_model_names_the_problem(kw, make, pattern):
    with pytest.raises(ModelError, match=pattern):
        DecPOMDP(**make(kw))


def test_transition_row_error_names_joint_action_and_state(kw):
    T = kw["T"].copy()
    T[4, 2] *= 0.5                       # joint action 4 = 1 * 3 + 1 = (a1, a1), last agent fastest
    with pytest.raises(ModelError, match=r"T: row for joint action 4 \(+a1, a1\)+, state 2 \(s2\) sums to 0.5"):
        DecPOMDP(**_bad(kw, T=T))


def test_observation_error_names_joint_action_and_state(kw):
    O = kw["O"].copy()
    O[5, 0] *= 2
    with pytest.raises(ModelError, match=r"O: distribution for joint action 5, next state 0 \(s0\) sums to 2"):
        DecPOMDP(**_bad(kw, O=O))


def test_action_independent_tables_are_accepted(kw):
    m = DecPOMDP(**_bad(kw, O=kw["O"][:1], R=kw["R"][:1]))
    assert not m.obs_depends_on_action and not m.reward_depends_on_action
    assert np.array_equal(m.obs_matrix(5), kw["O"][0]) and np.array_equal(m.reward_vector(3), kw["R"][0])


def test_fingerprint_changes_with_the_tables(kw):
    a, b = DecPOMDP(**kw), DecPOMDP(**kw)
    assert a.fingerprint() == b.fingerprint()
    R = kw["R"].copy()
    R[0, 0] += 1e-6
    assert DecPOMDP(**_bad(kw, R=R)).fingerprint() != a.fingerprint()
    assert a.with_discount(1.0).fingerprint() != a.fingerprint()


def test_joint_policy_count_matches_published_dectiger_numbers():
    # README of the benchmark set: 9, 729, 4,782,969 joint policies for h = 1..3.
    m = dectiger()
    assert [round(m.n_joint_policies(h)) for h in (1, 2, 3)] == [9, 729, 4_782_969]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(1, 9), min_size=1, max_size=6).flatmap(
    lambda r: st.tuples(st.just(tuple(r)), st.lists(st.integers(0, int(np.prod(r)) - 1), min_size=1, max_size=20))))
def test_mixed_radix_round_trip(args):
    radices, indices = args
    idx = np.array(indices)
    parts = mixed_radix_decode(idx, radices)
    assert parts.shape == (len(idx), len(radices))
    assert np.all(parts >= 0) and np.all(parts < np.array(radices))
    assert np.array_equal(mixed_radix_encode(parts, radices), idx)
    # last agent fastest == C order, the same as numpy's unravel_index
    assert np.array_equal(parts, np.stack(np.unravel_index(idx, radices), axis=-1))


@settings(max_examples=100, deadline=None)
@given(st.lists(st.integers(1, 6), min_size=2, max_size=5), st.data())
def test_last_agent_varies_fastest(radices, data):
    radices = tuple(radices)
    parts = np.array([data.draw(st.integers(0, r - 1)) for r in radices])
    j = int(mixed_radix_encode(parts, radices))
    if parts[-1] < radices[-1] - 1:
        nxt = parts.copy()
        nxt[-1] += 1
        assert int(mixed_radix_encode(nxt, radices)) == j + 1
    stride0 = int(np.prod(radices[1:]))
    if parts[0] < radices[0] - 1:
        nxt = parts.copy()
        nxt[0] += 1
        assert int(mixed_radix_encode(nxt, radices)) == j + stride0
