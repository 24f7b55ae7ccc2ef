"""The paper's formation Dec-POMDP (Section 4.1, Table 2, Eqs. 3-5, Appendix A.1, docs/paper.md §1)."""
from __future__ import annotations

from math import comb

import numpy as np
import pytest

from policy_solver.evaluate import evaluate
from policy_solver.formation import appendix_matrices, paper_model
from policy_solver.model import mixed_radix_decode, mixed_radix_encode
from policy_solver.policy import JointPolicy, PolicyTree

NOOP = 0.8 * np.eye(8) + (0.2 / 7) * (np.ones((8, 8)) - np.eye(8))   # A.1: every "(0)" matrix
CLASS = [0, 1, 1, 1, 1, 2, 2, 3]                                     # Table 2 columns
TABLE2 = {1: [0.01, 0.05, 0.1, 0.05], 2: [0.09, 0.15, 0.2, 0.1], 3: [0.9, 0.8, 0.7, 0.85]}


def _dense_obs_columns(m):
    return m.O[0].sum(axis=1)                                       # sum over z for every s'


@pytest.mark.parametrize("n", [2, 3, 4, 5])
def test_dense_rows_and_columns_are_distributions(n):
    d = paper_model(n).dense()
    assert d.T.shape == (9 ** n, 8, 8) and d.O.shape == (1, 8, 8 ** n)
    assert np.abs(d.T.sum(axis=2) - 1).max() < 1e-12
    assert np.abs(_dense_obs_columns(d) - 1).max() < 1e-12
    assert d.T.min() >= 0 and d.O.min() >= 0


@pytest.mark.parametrize("n", [6, 7, 8, 9, 10])
def test_factored_rows_and_columns_are_distributions(n):
    m = paper_model(n)
    rng = np.random.default_rng(n)
    ja = rng.integers(0, 9, size=(200, n))
    T = m.transition(ja)
    assert T.shape == (200, 8, 8) and np.abs(T.sum(axis=2) - 1).max() < 1e-12
    # column sums over all 8**n joint observations, grouped by the count n' of agents seeing s'
    col = sum(comb(n, k) * 7 ** (n - k) * m.obs_by_count[k] for k in range(n + 1))
    assert np.abs(col - 1).max() < 1e-12
    # obs_prob on random joint observations agrees with the count-based value
    z = rng.integers(0, 8, size=(500, n))
    z[:50] = rng.integers(0, 8, size=(50, 1))                      # include all-agree observations
    counts = (z[:, :, None] == np.arange(8)).sum(axis=1)
    assert np.allclose(m.obs_prob(z), m.obs_by_count[counts, np.arange(8)])


def test_factored_columns_exhaustive_for_six_agents():
    m = paper_model(6)
    jo = mixed_radix_decode(np.arange(8 ** 6), (8,) * 6)
    total = np.zeros(8)
    for chunk in np.array_split(jo, 8):
        total += m.obs_prob(chunk).sum(axis=0)
    assert np.abs(total - 1).max() < 1e-12


def test_repaired_appendix_rows_are_as_in_the_notes():
    mats = appendix_matrices()
    tw1 = mats[("w", 1, -1)]
    assert tw1[5].tolist() == [0, 0, 0, 0, 0, 0.2, 0.1, 0.7]      # printed
    assert tw1[6].tolist() == [0, 0, 0, 0, 0, 0.1, 0.2, 0.7]      # repaired: mirror of row 5
    assert tw1[7].tolist() == [0, 0, 0, 0, 0, 0.3, 0.3, 0.4]
    tw2 = mats[("w", 2, -1)]
    assert tw2[4].tolist() == [0, 0, 0, 0, 0.2, 0, 0.8, 0]
    assert tw2[5].tolist() == [0, 0, 0, 0, 0, 0.3, 0, 0.7]
    assert tw2[6].tolist() == [0, 0, 0, 0, 0, 0, 0.3, 0.7]
    assert tw2[7].tolist() == [0, 0, 0, 0, 0, 0.3, 0.3, 0.4]
    for key, M in mats.items():
        assert M.shape == (8, 8), key
        assert np.abs(M.sum(axis=1) - 1).max() < 1e-12, key


def test_tw1_minus_one_mirrors_odd_and_even_states():
    tw1 = appendix_matrices()[("w", 1, -1)]
    swap = [0, 2, 1, 4, 3, 6, 5, 7]                               # N <-> S states swapped
    for r1, r2 in ((1, 2), (3, 4), (5, 6)):
        assert np.allclose(tw1[r2], tw1[r1][swap])


def test_appendix_symmetry_identities():
    m = appendix_matrices()
    eq = lambda a, b: np.array_equal(m[a], m[b])                   # noqa: E731
    assert eq(("v", 2, -1), ("v", 1, 1)) and eq(("v", 2, 1), ("v", 1, -1))
    assert all(eq(("v", 3, b), ("v", 1, b)) for b in (-1, 0, 1))
    assert eq(("w", 2, 1), ("w", 2, -1))
    assert eq(("w", 3, -1), ("w", 1, 1)) and eq(("w", 3, 1), ("w", 1, -1))
    for kind in "vw":
        for role in (1, 2, 3):
            assert np.allclose(m[(kind, role, 0)], NOOP)
    assert m[("v", 1, 0)][0, 0] == 0.8 and m[("v", 1, 0)][0, 1] == pytest.approx(0.2 / 7)


def test_individual_factor_is_normalised_product_eq3():
    m = paper_model(3)
    mats = appendix_matrices()
    for role_index, role in enumerate((1, 2, 3)):
        for a in range(9):
            bv, bw = a % 3 - 1, a // 3 - 1                        # Table 4
            p = mats[("v", role, bv)] * mats[("w", role, bw)]
            assert p.sum(axis=1).min() > 0
            assert np.allclose(m.factors[role_index, a], p / p.sum(axis=1, keepdims=True))


@pytest.mark.parametrize("n", [2, 3, 4, 5])
def test_no_joint_action_row_is_all_zero_before_normalisation(n):
    f = paper_model(n).factors                                      # (n, 9, 8, 8), Eq. 3
    prod = f[0]
    for k in range(1, n):
        prod = (prod[:, None] * f[k][None]).reshape(-1, 8, 8)       # Eq. 4 before normalising
    assert prod.shape[0] == 9 ** n
    assert prod.sum(axis=2).min() > 0


def test_table2_reproduced_for_three_agents():
    m = paper_model(3)
    D = {j: comb(3, j) * 7 ** (3 - j) for j in (1, 2, 3)}           # Eq. 5
    assert D == {1: 147, 2: 21, 3: 1}
    for j in (1, 2, 3):
        assert np.allclose(m.q[j], TABLE2[j])
        assert np.allclose(m.obs_by_count[j], np.array(TABLE2[j])[CLASS] / D[j])
    assert np.all(m.obs_by_count[0] == 0)
    O = m.dense().O[0]
    jo = lambda *z: int(mixed_radix_encode(np.array(z), (8, 8, 8)))  # noqa: E731
    assert O[0, jo(0, 0, 0)] == pytest.approx(0.9)
    assert O[0, jo(0, 5, 0)] == pytest.approx(0.09 / 21)
    assert O[0, jo(3, 4, 0)] == pytest.approx(0.01 / 147)
    assert O[0, jo(3, 4, 5)] == 0
    assert O[7, jo(1, 2, 7)] == pytest.approx(0.05 / 147)
    assert O[5, jo(5, 5, 6)] == pytest.approx(0.2 / 21)
    assert O[3, jo(3, 3, 3)] == pytest.approx(0.8)


@pytest.mark.parametrize("n", [2, 3, 4])
def test_factored_accessors_agree_with_dense(n):
    m = paper_model(n)
    d = m.dense()
    rng = np.random.default_rng(100 + n)
    parts = rng.integers(0, 9, size=(64, n))
    assert np.allclose(m.transition(parts), d.T[mixed_radix_encode(parts, d.n_actions)])
    z = rng.integers(0, 8, size=(128, n))
    assert np.allclose(m.obs_prob(z), d.O[0][:, mixed_radix_encode(z, d.n_obs)].T)


@pytest.mark.parametrize("n", [2, 3, 4])
def test_individual_obs_marginal_equals_dense_marginal(n):
    m = paper_model(n)
    O = m.dense().O[0].reshape((8,) + (8,) * n)                    # (s', z_1, ..., z_n)
    marg = m.individual_obs_marginal()
    for k in range(n):
        other = tuple(1 + j for j in range(n) if j != k)
        assert np.allclose(O.sum(axis=other), marg), k
    assert np.allclose(marg.sum(axis=1), 1)


def test_every_horizon_one_policy_is_worth_minus_100():
    d = paper_model(3).dense()
    assert d.b0 @ d.R[0] == -100                                   # Table 1, b0 = state 0
    values = set()
    for ja in range(9 ** 3):
        acts = mixed_radix_decode(ja, (9, 9, 9))
        pol = JointPolicy([PolicyTree(8, [np.array([a])]) for a in acts])
        values.add(evaluate(d, pol))
    assert values == {-100.0}


def test_horizon_two_value_ignores_the_last_action():
    d = paper_model(3).dense()
    rng = np.random.default_rng(3)
    root = rng.integers(0, 9, 3)
    vals = {round(evaluate(d, JointPolicy([PolicyTree(8, [np.array([r]), rng.integers(0, 9, 8)]) for r in root])), 12)
            for _ in range(5)}
    expected = -100 + 0.9 * d.T[mixed_radix_encode(root, (9, 9, 9))][0] @ d.R[0]
    assert vals == {round(float(expected), 12)}
