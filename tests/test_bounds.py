"""Upper bounds for policy-solve (policy_solver.bounds) and the exact reductions of the heuristics."""
from __future__ import annotations

import numpy as np
import pytest

from policy_solver.benchmarks import broadcast_channel, dectiger
from policy_solver.bounds import best_bound, qmdp_bound, reach_bound
from policy_solver.budget import Budget
from policy_solver.formation import paper_model
from policy_solver.heuristics import Heuristic, lumped_observations, pareto_columns, upper_bound
from policy_solver.optimal import solve_optimal
from test_optimal import random_model


def _models():
    return [(dectiger(), 4), (broadcast_channel(), 4), (paper_model(3), 3),
            (random_model(1, S=3, A=2, Z=2), 3), (random_model(9, S=3, sparse=True, obs_dep=False), 4),
            (random_model(4, S=3, state_only=True, obs_dep=False, Z=3), 4)]


@pytest.mark.parametrize("i", range(6))
def test_reduced_and_pruned_qpomdp_equal_the_plain_recursion(i):
    m, h = _models()[i]
    plain = Heuristic(m, h, "qpomdp", reduce=False).root_values()
    full = Heuristic(m, h, "qpomdp").root_values()
    pruned = Heuristic(m, h, "qpomdp", prune=True)
    np.testing.assert_allclose(full, plain, atol=1e-9)
    assert pruned.root_values().max() == pytest.approx(plain.max(), abs=1e-9)
    assert np.all(pruned.root_values() >= plain - 1e-9)               # pruned entries: Q_MDP, still bounds
    assert pruned.stats["pairs"] <= Heuristic(m, h, "qpomdp").stats["pairs"]


@pytest.mark.parametrize("i", [0, 1, 3, 4, 5])
def test_pruned_qbg_root_equals_the_full_one(i):
    m, h = _models()[i]
    assert (Heuristic(m, h, "qbg", prune=True).root_values().max()
            == pytest.approx(Heuristic(m, h, "qbg").root_values().max(), abs=1e-9))


def test_lumped_observations_and_pareto_columns():
    m = paper_model(3).dense()
    Ol, cls = lumped_observations(m)
    assert Ol.shape == (1, 8, 120) and len(set(cls.tolist())) == 120        # multisets of 3 of 8 states
    np.testing.assert_allclose(Ol.sum(axis=2), 1.0, atol=1e-12)
    rng = np.random.default_rng(0)
    Q = rng.normal(size=(5, 400))
    Q[:, 3] = Q.max() + 1                                                  # dominates every column
    Q[:, 7] = Q[:, 3]                                                      # a duplicate
    keep = pareto_columns(Q)
    assert keep.tolist() == [3]
    Q[:, 3] = Q[:, 7] = 0.0
    keep = pareto_columns(Q)
    assert 7 not in keep
    Y = rng.random((1000, 5))
    np.testing.assert_allclose((Y @ Q).max(axis=1), (Y @ Q[:, keep]).max(axis=1))
    dominated = [j for j in range(400) if j not in keep and j != 7]
    assert all(np.any(np.all(Q[:, keep] >= Q[:, [j]], axis=0)) for j in dominated)


@pytest.mark.parametrize("i", range(6))
def test_streamed_qmdp_equals_the_table(i):
    m, h = _models()[i]
    assert qmdp_bound(m, h) == pytest.approx(upper_bound(m, h, "qmdp"), abs=1e-9)
    assert reach_bound(m, h) >= qmdp_bound(m, h) - 1e-9


def test_factored_qmdp_equals_the_dense_one():
    for n in (2, 4):
        m = paper_model(n)
        for h in (1, 2, 3, 4):
            assert qmdp_bound(m, h) == pytest.approx(qmdp_bound(m.dense(), h), abs=1e-9)


def test_order_of_bounds_and_notes():
    opt = solve_optimal(dectiger(), 3).value
    b = best_bound(dectiger(), 3)
    assert b.kind == "qbg" and b.value >= opt - 1e-9 and b.notes == []
    b = best_bound(paper_model(3), 3)
    assert b.kind == "qpomdp" and "outer policies" in b.note()
    assert b.value == pytest.approx(12.357395571, abs=1e-8) and b.value >= 12.215989955 - 1e-9
    b = best_bound(paper_model(7), 2)                 # no dense model: streamed Q_MDP, exact at h = 2
    assert b.kind == "qmdp" and "dense tables" in b.note()


def test_bounds_give_way_to_the_budget():
    tiny = Budget(memory=1 << 20)          # smaller than the process: every table refused; the streamed
    b = best_bound(paper_model(3), 4, tiny)          # Q_MDP needs blocks only
    assert b.kind == "qmdp" and "qpomdp" in b.note() and "memory budget" in b.note()
    b = best_bound(paper_model(3), 4, Budget(time_limit=0.0))
    assert b.kind == "reach" and "time limit" in b.note()


def test_five_agents_bound_within_a_small_budget():
    """N = 5, h = 3 used to try Q_BG first and allocate a 32768 x 59049 float table (15 GB); now Q_BG
    is skipped by counting its Bayesian game, and Q_POMDP fits 400 MiB over what the process holds."""
    from policy_solver.budget import current_rss
    b = best_bound(paper_model(5), 3, Budget(memory=current_rss() + (400 << 20)))
    assert b.kind == "qpomdp" and b.value == pytest.approx(25.018724189764754, abs=1e-8)
    assert "outer policies" in b.note()
