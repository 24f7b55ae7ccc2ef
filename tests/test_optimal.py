"""Exact planners: brute force, heuristics (Q_MDP >= Q_POMDP >= Q_BG >= optimum), GMAA*-ICE."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from policy_solver.bayesian_game import OrderedBG, solve_best, solve_best_bnb
from policy_solver.benchmarks import broadcast_channel, dectiger
from policy_solver.bruteforce import count_policies, solve_bruteforce
from policy_solver.clustering import cluster
from policy_solver.evaluate import evaluate
from policy_solver.formation import paper_model
from policy_solver.heuristics import Heuristic, upper_bound
from policy_solver.model import DecPOMDP
from policy_solver.optimal import solve_optimal


@pytest.fixture(autouse=True)
def _skip_slow_unless_selected(request):
    """Tests marked ``slow`` run only with ``-m slow``."""
    if request.node.get_closest_marker("slow") and "slow" not in (request.config.getoption("markexpr") or ""):
        pytest.skip("slow test: run with -m slow")


def random_model(seed: int, n_agents: int = 2, S: int = 2, A: int = 2, Z: int = 2,
                 state_only: bool = False, obs_dep: bool = True, sparse: bool = False) -> DecPOMDP:
    """A random Dec-POMDP; ``sparse`` zeroes some probabilities (zero-probability histories)."""
    rng = np.random.default_rng(seed)
    JA, JZ = A ** n_agents, Z ** n_agents

    def dist(shape):
        x = rng.random(shape)
        if sparse:
            x = x * (rng.random(shape) < 0.6)
            x[..., 0] += 1e-3 * (x.sum(axis=-1) == 0)
        return x / x.sum(axis=-1, keepdims=True)

    T = dist((JA, S, S))
    O = dist((JA if obs_dep else 1, S, JZ))
    R = rng.normal(size=(1 if state_only else JA, S)) * 10
    b0 = dist((S,))
    names = lambda n, p: tuple(f"{p}{i}" for i in range(n))
    return DecPOMDP(n_agents, names(S, "s"), (names(A, "a"),) * n_agents, (names(Z, "z"),) * n_agents,
                    T, O, R, b0, 1.0 if seed % 3 else 0.9, name=f"random{seed}")


# ------------------------------------------------------------------ brute force vs GMAA*-ICE
@pytest.mark.parametrize("h", [2, 3])
def test_dectiger_bruteforce_matches_optimal(h):
    m = dectiger()
    bf, op = solve_bruteforce(m, h), solve_optimal(m, h)
    assert bf.value == pytest.approx(op.value, abs=1e-9)
    assert bf.value == pytest.approx({2: -4.0, 3: 5.1908125}[h], abs=1e-9)


CASES = [dict(seed=s, state_only=s % 2 == 0, obs_dep=s % 4 < 2, sparse=s % 3 == 0) for s in range(12)]


@pytest.mark.parametrize("h", [2, 3])
@pytest.mark.parametrize("case", CASES, ids=lambda c: f"seed{c['seed']}")
def test_random_tiny_bruteforce_matches_optimal(case, h):
    m = random_model(**case)
    bf = solve_bruteforce(m, h)
    for kind in ("qbg", "qpomdp", "qmdp"):
        op = solve_optimal(m, h, heuristic=kind)
        assert op.optimal and op.value == pytest.approx(bf.value, abs=1e-8), kind
        assert op.upper_bound == pytest.approx(op.value, abs=1e-8)
        assert evaluate(m, op.policy, h) == pytest.approx(op.value, abs=1e-10)
    nc = solve_optimal(m, h, cluster_types=False)
    assert nc.value == pytest.approx(bf.value, abs=1e-8)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10 ** 6), S=st.integers(2, 3), A=st.integers(2, 3), h=st.integers(2, 3),
       state_only=st.booleans(), obs_dep=st.booleans(), sparse=st.booleans())
def test_random_models_hypothesis(seed, S, A, h, state_only, obs_dep, sparse):
    if A == 3 and h == 3 and not state_only:
        A = 2                                           # keep brute force at <= 16384 policies
    m = random_model(seed, S=S, A=A, state_only=state_only, obs_dep=obs_dep, sparse=sparse)
    bf = solve_bruteforce(m, h)
    op = solve_optimal(m, h, heuristic=("qbg", "qpomdp", "qmdp")[seed % 3])
    assert op.optimal and op.value == pytest.approx(bf.value, abs=1e-8)
    assert op.stats["heuristic_misses"] == 0


@pytest.mark.parametrize("seed", [20, 21, 22])
def test_random_three_agents(seed):
    m = random_model(seed, n_agents=3, state_only=seed == 21, sparse=seed == 22)
    bf = solve_bruteforce(m, 2)
    assert solve_optimal(m, 2).value == pytest.approx(bf.value, abs=1e-8)


def test_state_only_reward_last_level_is_action_zero():
    m = random_model(4, state_only=True)
    assert count_policies(m, 3) == (2 ** 3) ** 2           # levels 0..1 only
    for res in (solve_bruteforce(m, 3), solve_optimal(m, 3)):
        assert all(np.all(t.actions[-1] == 0) for t in res.policy.trees)


# ------------------------------------------------------------------ published optima
PUBLISHED = [
    ("dectiger", 2, -4.000000, 1e-6), ("dectiger", 3, 5.190812, 1e-6), ("dectiger", 4, 4.802755, 1e-6),
    ("broadcast", 2, 2.00, 5e-3), ("broadcast", 3, 2.99, 5e-3), ("broadcast", 4, 3.89, 5e-3),
    ("dectiger0.9", 2, -3.8, 1e-6), ("dectiger0.9", 3, 3.644558, 1e-6),
]


@pytest.mark.parametrize("name,h,value,tol", PUBLISHED)
def test_published_optimum(name, h, value, tol):
    m = {"dectiger": dectiger(), "broadcast": broadcast_channel(),
         "dectiger0.9": dectiger().with_discount(0.9)}[name]
    if name != "dectiger0.9":
        m = m.with_discount(1.0)
    res = solve_optimal(m, h)
    assert res.optimal and res.value == pytest.approx(value, abs=tol)
    assert res.value == pytest.approx(evaluate(m, res.policy, h), abs=1e-10)
    assert res.stats["heuristic_misses"] == 0
    assert res.upper_bound == pytest.approx(res.value, abs=1e-9)


@pytest.mark.parametrize("fname,h,value,tol", [("GridSmall", 2, 0.91, 5e-3), ("GridSmall", 3, 1.550444, 1e-6),
                                               ("recycling", 2, 7.0, 1e-6), ("recycling", 3, 10.660125, 1e-6)])
def test_published_optimum_shared(shared_dpomdp, fname, h, value, tol):
    from policy_solver.dpomdp_io import read_dpomdp
    m = read_dpomdp(shared_dpomdp / f"{fname}.dpomdp").with_discount(1.0)
    res = solve_optimal(m, h)
    assert res.optimal and res.value == pytest.approx(value, abs=tol)
    assert res.value == pytest.approx(evaluate(m, res.policy, h), abs=1e-10)


def test_dectiger_h5_optimal():
    res = solve_optimal(dectiger(), 5)
    assert res.optimal and res.value == pytest.approx(7.026451, abs=1e-6)
    # lossless clustering: 16 observation histories per agent at stage 4, far fewer types
    assert max(res.stats["max_types"][4]) < 16


@pytest.mark.slow
def test_dectiger_h6_optimal():
    assert solve_optimal(dectiger(), 6).value == pytest.approx(10.381625, abs=1e-6)


# ------------------------------------------------------------------ heuristics
@pytest.mark.parametrize("h", [1, 2, 3, 4])
@pytest.mark.parametrize("which", ["dectiger", "broadcast", "random1", "random2", "random9"])
def test_heuristic_order(which, h):
    m = {"dectiger": dectiger(), "broadcast": broadcast_channel()}.get(which)
    if m is None:
        m = random_model(int(which[6:]), sparse=which == "random9")
    opt = solve_optimal(m, h).value
    ub = {k: upper_bound(m, h, k) for k in ("qmdp", "qpomdp", "qbg")}
    assert ub["qmdp"] >= ub["qpomdp"] - 1e-9 >= ub["qbg"] - 2e-9 >= opt - 3e-9


def test_heuristic_values_dectiger():
    m = dectiger()
    assert upper_bound(m, 2, "qbg") == pytest.approx(-4.0)      # Q_BG is exact at h = 2
    assert upper_bound(m, 2, "qmdp") == pytest.approx(18.0)     # listen, then open the right door
    assert upper_bound(m, 3, "qpomdp") == pytest.approx(13.015487, abs=1e-6)
    with pytest.raises(ValueError, match="unknown heuristic"):
        Heuristic(m, 2, "qfoo")


def test_heuristic_upper_bounds_every_joint_history():
    """Every joint type weight of a GMAA* stage BG bounds the value reachable from it."""
    m = random_model(5, sparse=True)
    H = Heuristic(m, 3, "qbg")
    assert H.misses == 0 and H.n_beliefs() == [1, len(H.beliefs[1])]
    root = H.root_values()
    assert root.max() == pytest.approx(upper_bound(m, 3, "qbg"))
    assert root.max() >= solve_bruteforce(m, 3).value - 1e-9


# ------------------------------------------------------------------ Bayesian games, clustering
def test_ordered_bg_lists_all_solutions_best_first():
    rng = np.random.default_rng(3)
    W = rng.normal(size=(2 * 3, 3 * 2))
    vals = [v for v, _ in iter(lambda bg=OrderedBG(W, (2, 3), (3, 2)): bg.pop(), None)]
    assert len(vals) == 3 ** 2 * 2 ** 3 and np.all(np.diff(vals) <= 1e-12)
    best, rule, done = solve_best(W, (2, 3), (3, 2))
    assert done and best == pytest.approx(vals[0])
    assert solve_best_bnb(W, (2, 3), (3, 2))[0] == pytest.approx(vals[0])
    assert solve_best_bnb(W, (2, 3), (3, 2), threshold=vals[0] + 1)[1] is None


def test_cluster_merges_equivalent_and_drops_zero_types():
    P = np.zeros((3, 2, 2))
    P[0, 0] = [0.1, 0.1]
    P[1, 0] = [0.2, 0.2]          # proportional to type 0 -> same cluster
    P[0, 1] = [0.05, 0.05]
    P[1, 1] = [0.1, 0.1]
    P[2, :] = 0.0                 # probability zero -> dropped
    Pc, maps = cluster(P)
    assert Pc.shape == (1, 1, 2) and list(maps[0]) == [0, 0, -1]
    assert Pc.sum() == pytest.approx(P.sum())


# ------------------------------------------------------------------ API
def test_time_limit_returns_bound_and_incumbent():
    m = dectiger()
    res = solve_optimal(m, 4, heuristic="qmdp", time_limit=0.0)
    assert not res.optimal and res.upper_bound >= 4.802755 - 1e-6 and res.value <= 4.802755 + 1e-6
    assert res.value == pytest.approx(evaluate(m, res.policy, 4))


def test_time_limit_mid_search_keeps_a_sound_bound():
    res = solve_optimal(dectiger(), 6, time_limit=0.3)
    assert not res.optimal and res.upper_bound >= 10.381625 - 1e-6 and res.value <= 10.381625 + 1e-6


def test_bnb_deadline_returns_best_so_far():
    import time
    W = np.random.default_rng(1).normal(size=(10 * 10, 3 * 3))
    v, rule, complete = solve_best_bnb(W, (10, 10), (3, 3), deadline=time.perf_counter() - 1)
    assert not complete
    v2, _, complete2 = solve_best_bnb(W, (10, 10), (3, 3))
    assert complete2 and v2 >= v and v2 == pytest.approx(solve_best(W, (10, 10), (3, 3))[0])


def test_progress_and_stats():
    seen = []
    res = solve_optimal(dectiger(), 4, progress=seen.append)
    assert seen and {"expanded", "lower", "upper", "open", "seconds"} <= set(seen[-1])
    assert res.stats["nodes_expanded"] >= 4 and len(res.stats["max_types"]) == 4
    assert res.solver == "gmaa-ice-qbg" and res.horizon == 4


def test_paper_model_accepts_dense_method():
    f = paper_model()
    res = solve_optimal(f, 2, heuristic="qpomdp")
    assert res.optimal and res.value == pytest.approx(solve_bruteforce(f, 2).value, abs=1e-9)
    assert res.value == pytest.approx(-55.696100547856915, abs=1e-9)
    assert solve_optimal(f, 1).value == pytest.approx(-100.0)


def test_bruteforce_refuses_large():
    with pytest.raises(ValueError, match="would enumerate"):
        solve_bruteforce(dectiger(), 4)
    with pytest.raises(ValueError, match="horizon must be"):
        solve_optimal(dectiger(), 0)


def test_incumbent_and_set_aside_bayesian_games():
    """A given incumbent is the first lower bound; a node whose BG is over max_outer is set aside:
    its f stays in the bound, the result says stopped = 'memory' and the value is exact."""
    from policy_solver.jesp import solve_jesp
    m = dectiger()
    first = solve_jesp(m, 4, restarts=2, seed=0)
    res = solve_optimal(m, 4, incumbent=first.policy)
    assert res.optimal and res.value == pytest.approx(4.802755, abs=1e-6) and res.stopped is None
    capped = solve_optimal(m, 4, incumbent=first.policy, max_outer=4)
    assert capped.stats["set_aside"] > 0 and not capped.optimal and capped.stopped == "memory"
    assert "outer policies" in capped.stats["stop_reason"]
    assert first.value - 1e-9 <= capped.value <= 4.802755 + 1e-6
    assert capped.upper_bound >= 4.802755 - 1e-6
    assert capped.value == pytest.approx(evaluate(m, capped.policy, 4), abs=1e-9)
