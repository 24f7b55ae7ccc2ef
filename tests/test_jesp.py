"""JESP (Nair et al. 2003) and the extended-belief DP best response."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from policy_solver.evaluate import evaluate
from policy_solver.extended_belief import View, fill_last_level, history_probabilities, policy_value
from policy_solver.formation import paper_model
from policy_solver.jesp import (JespError, best_response, initial_policy, restart_rng, solve_jesp)
from policy_solver.model import DecPOMDP
from policy_solver.policy import JointPolicy, PolicyTree


@pytest.fixture(autouse=True)
def _skip_slow_unless_selected(request):
    """Tests marked ``slow`` run only with ``-m slow``."""
    if request.node.get_closest_marker("slow") and "slow" not in (request.config.getoption("markexpr") or ""):
        pytest.skip("slow test: run with -m slow")


def random_model(seed: int, n_agents=2, S=3, A=(2, 3), Z=(2, 2), state_reward=False, obs_dep=True) -> DecPOMDP:
    rng = np.random.default_rng(seed)
    nA, nZ = int(np.prod(A)), int(np.prod(Z))
    T = rng.dirichlet(np.ones(S), size=(nA, S))
    O = rng.dirichlet(np.ones(nZ), size=(nA if obs_dep else 1, S))
    R = rng.normal(size=(1 if state_reward else nA, S))
    b0 = rng.dirichlet(np.ones(S))
    acts = tuple(tuple(f"a{k}" for k in range(a)) for a in A)
    obs = tuple(tuple(f"z{k}" for k in range(z)) for z in Z)
    return DecPOMDP(n_agents, tuple(f"s{k}" for k in range(S)), acts, obs, T, O, R, b0, 0.95, name=f"rand{seed}")


def random_policy(model, h, seed) -> JointPolicy:
    rng = np.random.default_rng(seed)
    return JointPolicy([PolicyTree.random(model.n_obs[k], h, model.n_actions[k], rng) for k in range(model.n_agents)])


def dectiger():
    bm = pytest.importorskip("policy_solver.benchmarks")
    return bm.dectiger()


def tiny_models():
    return [random_model(1), random_model(2, state_reward=True), random_model(3, obs_dep=False, Z=(3, 2)),
            random_model(4, state_reward=True, obs_dep=False)]


# ------------------------------------------------------------------ exact values
@pytest.mark.parametrize("h", [1, 2, 3])
def test_factored_value_equals_dense_evaluate_on_paper_model(h):
    m = paper_model(3)
    for seed in range(3):
        p = random_policy(m, h, seed)
        assert policy_value(m, p) == pytest.approx(evaluate(m.dense(), p), abs=1e-9)


@pytest.mark.parametrize("h", [1, 2, 3, 4])
def test_value_equals_evaluate_on_random_models(h):
    for m in tiny_models():
        p = random_policy(m, h, h)
        assert policy_value(m, p) == pytest.approx(evaluate(m, p), abs=1e-9)


def test_paper_model_h3_jesp_value_equals_evaluate():
    m = paper_model(3)
    r = solve_jesp(m, 3, restarts=3, seed=5)
    assert r.value == pytest.approx(evaluate(m.dense(), r.policy), abs=1e-9)
    assert r.value == max(r.stats["values"])
    assert len(r.stats["values"]) == len(r.stats["rounds"]) == 3
    # reward depends on the state only: the last level is the documented parent rule
    for tree in r.policy.trees:
        np.testing.assert_array_equal(tree.actions[2], np.repeat(tree.actions[1], 8))


def test_paper_model_h4_single_restart_value_equals_evaluate():
    m = paper_model(3)
    r = solve_jesp(m, 4, restarts=1, seed=1)
    assert r.value == pytest.approx(evaluate(m.dense(), r.policy), abs=1e-8)


def test_five_agents_h3_best_response_consistent():
    m = paper_model(5)
    view = View(m)
    p = initial_policy(view, 3, restart_rng(0, 0))
    v0 = policy_value(view, p)
    tree, v = best_response(view, p, 2)
    q = JointPolicy([tree if k == 2 else t for k, t in enumerate(p.trees)])
    assert v >= v0 - 1e-9
    assert policy_value(view, q) == pytest.approx(v, abs=1e-9)


@pytest.mark.parametrize("n", [4, 10])
def test_h2_value_is_the_one_step_formula_up_to_ten_agents(n):
    """h = 2 under R(s): only level 0 decides, value = R(s0) + gamma sum_s' T(a0)[s0, s'] R(s').
    The solver must get there without listing the others' 8^(N-1) joint observations (N = 10
    once needed a 9 GiB table); checked against the factored Eq. 4 directly, for the JESP
    result and for random joint policies."""
    from policy_solver.formation import default_thetas
    m = paper_model(n, thetas=default_thetas(n))
    view = View(m)
    R = view.R_state
    s0 = int(np.argmax(view.b0))

    def formula(p):
        a0 = np.array([[int(t.actions[0][0]) for t in p.trees]])
        return float(R[s0] + m.discount * m.transition(a0)[0, s0] @ R)

    r = solve_jesp(m, 2, restarts=2, seed=0)
    assert r.value == pytest.approx(formula(r.policy), abs=1e-9)
    for seed in range(3):
        p = random_policy(m, 2, seed)
        assert policy_value(view, p) == pytest.approx(formula(p), abs=1e-9)
    # JESP's result is an equilibrium: no single agent's level-0 action does better
    a0 = [int(t.actions[0][0]) for t in r.policy.trees]
    for i in range(n):
        for b in range(9):
            ja = np.array([a0[:i] + [b] + a0[i + 1:]])
            assert R[s0] + m.discount * m.transition(ja)[0, s0] @ R <= r.value + 1e-9


# --------------------------------------------------------------- best responses
@pytest.mark.parametrize("h", [1, 2, 3])
def test_dp_and_exhaustive_best_responses_agree(h):
    models = tiny_models() + ([dectiger()] if h <= 3 else [])
    if h <= 2:
        models.append(paper_model(3))
    for m in models:
        for seed in range(2):
            p = random_policy(m, h, 100 + seed)
            for i in range(m.n_agents):
                _, v_dp = best_response(m, p, i, "dp")
                _, v_ex = best_response(m, p, i, "exhaustive")
                assert v_dp == pytest.approx(v_ex, abs=1e-9), (m.name, h, i)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), h=st.integers(1, 4), which=st.integers(0, 3), agent=st.integers(0, 1))
def test_best_response_never_decreases_value(seed, h, which, agent):
    m = tiny_models()[which]
    p = random_policy(m, h, seed)
    tree, v = best_response(m, p, agent)
    q = JointPolicy([tree if k == agent else t for k, t in enumerate(p.trees)])
    assert v >= evaluate(m, p) - 1e-9
    assert evaluate(m, q) == pytest.approx(v, abs=1e-9)


def test_exhaustive_refuses_large_trees():
    with pytest.raises(JespError, match="candidate trees"):
        solve_jesp(paper_model(3), 3, best_response="exhaustive", restarts=1)


@pytest.mark.parametrize("kw", [dict(horizon=0), dict(restarts=0), dict(seed=-1), dict(best_response="x")])
def test_bad_arguments_raise(kw):
    args = dict(horizon=2, restarts=1, seed=0, best_response="dp") | kw
    with pytest.raises(JespError):
        solve_jesp(random_model(1), args.pop("horizon"), **args)


# ------------------------------------------------------------------------ JESP
def test_same_seed_same_result_and_restart_prefix():
    m = random_model(7, state_reward=True)
    a = solve_jesp(m, 3, restarts=6, seed=11)
    b = solve_jesp(m, 3, restarts=6, seed=11)
    assert a.policy == b.policy and a.value == b.value and a.stats["values"] == b.stats["values"]
    c = solve_jesp(m, 3, restarts=3, seed=11)             # restart r depends only on (seed, r)
    assert c.stats["values"] == a.stats["values"][:3]


def test_jesp_converges_to_equilibrium():
    m = random_model(9)
    r = solve_jesp(m, 3, restarts=2)
    for i in range(m.n_agents):
        _, v = best_response(m, r.policy, i)
        assert v <= r.value + 1e-9


def test_jesp_never_exceeds_bruteforce():
    bf = pytest.importorskip("policy_solver.bruteforce")
    cases = [(m, 2) for m in tiny_models()] + [(random_model(5, A=(2, 2)), 3), (paper_model(3), 2)]
    for m, h in cases:
        opt = bf.solve_bruteforce(m, h)
        r = solve_jesp(m, h, restarts=4)
        assert r.value <= opt.value + 1e-9
        r_ex = solve_jesp(m, h, restarts=2, best_response="exhaustive")
        assert r_ex.value <= opt.value + 1e-9
    # the h = 2 paper model: only root actions matter and JESP with restarts finds the optimum
    assert solve_jesp(paper_model(3), 2, restarts=10).value == pytest.approx(
        bf.solve_bruteforce(paper_model(3), 2).value, abs=1e-9)


@pytest.mark.parametrize("h,published", [(2, -4.0), (3, 5.190812)])
def test_dectiger_reaches_published_optimum(h, published):
    m = dectiger()                                        # discount 1, as the published optima
    assert m.discount == 1.0
    r = solve_jesp(m, h, restarts=10, seed=0)
    assert r.value == pytest.approx(published, abs=1e-5)
    assert r.value == pytest.approx(evaluate(m, r.policy), abs=1e-9)


def test_history_probabilities_sum_to_one():
    m = paper_model(3)
    p = random_policy(m, 3, 0)
    probs = history_probabilities(m, p, 1, 2)
    assert [len(x) for x in probs] == [1, 8, 64]
    for x in probs:
        assert x.sum() == pytest.approx(1.0, abs=1e-12)


def test_fill_last_level_rule():
    t = PolicyTree.random(3, 3, 4, np.random.default_rng(0))
    f = fill_last_level(t, True)
    np.testing.assert_array_equal(f.actions[2], np.repeat(t.actions[1], 3))
    assert fill_last_level(t, False) == t
    assert fill_last_level(PolicyTree.random(3, 1, 4, np.random.default_rng(0)), True).actions[0][0] == 0


def test_time_limit_stops_new_restarts_and_progress_is_called():
    calls = []
    r = solve_jesp(random_model(2), 3, restarts=50, time_limit=1e-9, progress=lambda d, t: calls.append((d, t)))
    assert r.stats["restarts_done"] == 1 == len(r.stats["values"])
    assert calls == [(1, 50)]


@pytest.mark.parametrize("model, h", [
    pytest.param(random_model(9, state_reward=True, A=(2, 3), Z=(3, 2)), 4, id="R(s)-h4"),
    pytest.param(random_model(7, A=(2, 3), Z=(2, 2)), 4, id="R(s,a)-obs-dep-h4", marks=pytest.mark.slow),
    pytest.param(random_model(8, A=(2, 2), Z=(2, 3), obs_dep=False), 4, id="R(s,a)-h4", marks=pytest.mark.slow),
])
def test_two_level_tail_best_response_equals_exhaustive(model, h):
    """L >= 2: the best response sums the others' last observation into the level-(L-1) functionals
    (extended_belief, item 5); its value is the exhaustive optimum and the exact value of its tree."""
    p = random_policy(model, h, 5)
    tree, v = best_response(model, p, 0, "dp")
    _, v_ex = best_response(model, p, 0, "exhaustive")
    assert v == pytest.approx(v_ex, abs=1e-9)
    assert evaluate(model, JointPolicy([tree] + p.trees[1:])) == pytest.approx(v, abs=1e-9)


# ------------------------------------------------------------------ budgets (anytime)
class _TableCap:
    """A budget that refuses any single table above ``cap`` bytes (deterministic, unlike RSS)."""

    def __init__(self, cap, time_limit=None):
        from policy_solver.budget import Budget
        self.b = Budget(time_limit=time_limit)
        self.cap = cap

    def __getattr__(self, name):
        return getattr(self.b, name)

    def need(self, nbytes, what):
        from policy_solver.budget import OverBudget
        if nbytes > self.cap:
            raise OverBudget(f"{what} needs {nbytes} bytes (cap {self.cap})")

    def need_floats(self, n, what):
        self.need(8 * n, what)


def test_memory_budget_stops_with_the_best_policy_so_far():
    """h = 4 (L = 2): a best response needs larger tables than an evaluation; under a cap between the
    two JESP returns the first restart's random policy, exactly valued, with stopped = 'memory'."""
    m = paper_model(3)
    r = solve_jesp(m, 4, restarts=5, budget=_TableCap(8_000_000))
    assert r.stopped == "memory" and "needs" in r.stats["stop_reason"]
    assert r.stats["restarts_done"] == 1 and r.stats["best_responses"] == 0
    assert r.value == pytest.approx(evaluate(m.dense(), r.policy), abs=1e-9)
    assert r.value == r.stats["initial_values"][0]


def test_memory_budget_too_small_to_evaluate_is_refused():
    with pytest.raises(JespError, match="memory budget"):
        solve_jesp(paper_model(3), 4, budget=_TableCap(1_000_000))


def test_time_limit_cuts_a_running_restart():
    calls = []
    m = paper_model(3)
    r = solve_jesp(m, 4, restarts=3, time_limit=0.0, progress=lambda d, t: calls.append(d))
    assert r.stopped == "time" and "restart 0" in r.stats["stop_reason"]
    assert r.stats["restarts_done"] == 1 and r.stats["best_responses"] == 0 and calls == [1]
    assert r.value == pytest.approx(evaluate(m.dense(), r.policy), abs=1e-9)
    full = solve_jesp(m, 4, restarts=1)
    assert full.stopped is None and full.stats["stop_reason"] is None and full.value >= r.value


def test_counted_observation_sum_equals_the_full_sum():
    """h = 3 on the formation model: the sum over the others' joint observations by their count of
    agents seeing s' (extended_belief, item 3) gives the trees and values of the full sum."""
    from policy_solver.extended_belief import solve_agent
    m = paper_model(4)
    counted, full = View(m), View(m)
    full.count_law = None
    assert counted.count_law is not None
    for seed in range(2):
        p = random_policy(m, 3, seed)
        for i in (0, 3):
            t1, v1 = solve_agent(counted, p.trees, i, 3)
            t2, v2 = solve_agent(full, p.trees, i, 3)
            assert t1 == t2 and v1 == pytest.approx(v2, abs=1e-10)
        assert policy_value(counted, p) == pytest.approx(policy_value(full, p), abs=1e-10)


def test_informed_start():
    """N = 5, h = 3: random restarts end in poor equilibria (1.63); the Q_MDP-greedy open-loop start
    climbs to 25.016 (Q_POMDP bound 25.0187). At N = 3 a random restart that ties it wins, so the
    shipped trees do not move."""
    m = paper_model(5)
    plain = solve_jesp(m, 3, restarts=3, seed=0)
    r = solve_jesp(m, 3, restarts=3, seed=0, informed=True)
    assert r.stats["best_restart"] == -1 and r.value > plain.value + 20
    assert r.value == pytest.approx(r.stats["informed"]["value"]) and r.value <= 25.018724189764754 + 1e-9
    assert r.stats["informed"]["qmdp_bound"] == pytest.approx(25.018764896, abs=1e-8)
    assert r.stats["values"] == plain.stats["values"]                       # random restarts unchanged
    assert r.value == pytest.approx(policy_value(m, r.policy), abs=1e-9)
    m3 = paper_model(3)
    a, b = solve_jesp(m3, 3, restarts=20, seed=0), solve_jesp(m3, 3, restarts=20, seed=0, informed=True)
    assert b.policy == a.policy and b.stats["best_restart"] == a.stats["best_restart"] >= 0
