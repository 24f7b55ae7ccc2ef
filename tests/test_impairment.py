"""agent.impairment: seeded per-packet loss, delay, jitter, duplication, reordering, bursts."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from agent.impairment import (DRAWS_PER_PACKET, ImpairmentConfig, Impairer, parse_duration,
                              parse_probability)


def run(cfg: ImpairmentConfig, n: int, seed: int, period: float = 0.02):
    """Submit n packets (payload = index) every `period` s; return [(sent, due, idx)]."""
    imp = Impairer(cfg, np.random.default_rng(seed))
    sent = {}
    got = []
    for k in range(n):
        t = k * period
        sent[k] = t
        imp.submit(k, t)
        got += [(sent[p], due, p) for due, p in imp.pop_due_timed(t)]
    got += [(sent[p], due, p) for due, p in imp.pop_due_timed(math.inf)]
    return imp, got


def binom_tol(p: float, n: int) -> float:
    """Five standard deviations of a binomial proportion, plus a floor."""
    return 5.0 * math.sqrt(max(p * (1 - p), 1e-4) / n) + 1e-3


@settings(max_examples=25, deadline=None)
@given(loss=st.floats(0.0, 0.6), seed=st.integers(0, 2**31))
def test_bernoulli_loss_rate_matches_setting(loss, seed):
    n = 4000
    imp, got = run(ImpairmentConfig(loss=loss), n, seed)
    measured = 1.0 - len(got) / n
    assert abs(measured - loss) < binom_tol(loss, n)
    assert imp.counters.lost == n - len(got)


@settings(max_examples=20, deadline=None)
@given(enter=st.floats(0.005, 0.2), exit_=st.floats(0.1, 0.9), good_loss=st.floats(0.0, 0.1),
       seed=st.integers(0, 2**31))
def test_gilbert_elliott_mean_loss_and_burstiness(enter, exit_, good_loss, seed):
    cfg = ImpairmentConfig(loss=good_loss, burst_enter=enter, burst_exit=exit_, burst_loss=1.0)
    n = 20000
    _, got = run(cfg, n, seed)
    measured = 1.0 - len(got) / n
    # a Markov chain's proportions vary more than binomial ones: widen by the burst length factor
    corr = (1 + (1 - enter - exit_)) / max(1e-9, 1 - (1 - enter - exit_))
    assert abs(measured - cfg.mean_loss) < binom_tol(cfg.mean_loss, n) * math.sqrt(max(corr, 1.0))


def test_bursts_are_longer_than_independent_losses():
    n = 20000
    cfg = ImpairmentConfig(burst_enter=0.02, burst_exit=0.2)  # mean loss 0.0909, mean burst 5
    delivered = {p for _, _, p in run(cfg, n, 3)[1]}
    lost = np.array([k not in delivered for k in range(n)])
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, lost.astype(int), 0])))[::2]
    assert abs(lost.mean() - cfg.mean_loss) < 0.02
    assert 4.0 < runs.mean() < 6.0            # geometric burst of mean 1 / burst_exit = 5
    iid = {p for _, _, p in run(ImpairmentConfig(loss=cfg.mean_loss), n, 3)[1]}
    lost_iid = np.array([k not in iid for k in range(n)])
    runs_iid = np.diff(np.flatnonzero(np.diff(np.r_[0, lost_iid.astype(int), 0])))[::2]
    assert runs_iid.mean() < 1.3


def impairments(**ranges) -> st.SearchStrategy:
    """Configurations with each named setting drawn from its ``(lo, hi)``, the others default."""
    return st.builds(ImpairmentConfig, **{k: st.floats(lo, hi) for k, (lo, hi) in ranges.items()})


@settings(max_examples=30, deadline=None)
@given(cfg=impairments(delay=(0.0, 0.05), jitter=(0.0, 0.02), reorder=(0.0, 0.5), reorder_extra=(0.0, 0.05)),
       seed=st.integers(0, 2**31))
def test_delays_within_bounds(cfg, seed):
    _, got = run(cfg, 500, seed)
    assert len(got) == 500
    lat = np.array([due - sent for sent, due, _ in got])
    assert lat.min() >= cfg.min_delay - 1e-12
    assert lat.max() <= cfg.max_delay + 1e-12
    if cfg.jitter > 0.005:
        assert lat.max() - lat.min() > 0.5 * cfg.jitter    # jitter actually spreads delays


@settings(max_examples=30, deadline=None)
@given(cfg=impairments(loss=(0.0, 0.5), delay=(0.0, 0.03), jitter=(0.0, 0.03), reorder=(0.0, 1.0)),
       seed=st.integers(0, 2**31))
def test_no_duplicates_unless_enabled(cfg, seed):
    imp, got = run(cfg, 400, seed)
    ids = [p for _, _, p in got]
    assert len(ids) == len(set(ids))
    assert imp.counters.duplicated == 0
    assert imp.counters.delivered == len(ids) == imp.counters.submitted - imp.counters.lost


@settings(max_examples=20, deadline=None)
@given(dup=st.floats(0.05, 1.0), seed=st.integers(0, 2**31))
def test_duplication_rate(dup, seed):
    n = 3000
    imp, got = run(ImpairmentConfig(duplicate=dup), n, seed)
    ids = [p for _, _, p in got]
    extra = len(ids) - len(set(ids))
    assert set(ids) == set(range(n))
    assert max(ids.count(k) for k in set(ids[:50])) <= 2
    assert abs(extra / n - dup) < binom_tol(dup, n)
    assert extra == imp.counters.duplicated


def test_reordering_happens_and_jitter_free_link_keeps_order():
    _, got = run(ImpairmentConfig(delay=0.005), 300, 1)
    assert [p for _, _, p in got] == list(range(300))
    _, got = run(ImpairmentConfig(delay=0.005, reorder=0.2, reorder_extra=0.05), 300, 1)
    order = [p for _, _, p in sorted(got, key=lambda g: (g[1], g[0]))]
    assert sorted(order) == list(range(300))
    assert sum(a > b for a, b in zip(order, order[1:])) > 20


def test_null_config_delivers_everything_immediately_and_same_seed_same_result():
    imp, got = run(ImpairmentConfig(), 100, 0)
    assert ImpairmentConfig().is_null
    assert [(s, d, p) for s, d, p in got] == [(k * 0.02, k * 0.02, k) for k in range(100)]
    cfg = ImpairmentConfig(loss=0.2, delay=0.01, jitter=0.004, duplicate=0.1, reorder=0.1,
                           burst_enter=0.05, burst_exit=0.3)
    assert run(cfg, 500, 42)[1] == run(cfg, 500, 42)[1]
    assert run(cfg, 500, 42)[1] != run(cfg, 500, 43)[1]


def test_fixed_draws_per_packet_keep_streams_aligned():
    rng = np.random.default_rng(5)
    imp = Impairer(ImpairmentConfig(loss=0.3, duplicate=0.4), rng)
    for k in range(10):
        imp.submit(k, 0.0)
    ref = np.random.default_rng(5)
    ref.random(DRAWS_PER_PACKET * 10)
    assert rng.random() == ref.random()


def test_injected_clock_and_errors():
    now = [0.0]
    imp = Impairer(ImpairmentConfig(delay=0.01), np.random.default_rng(0), clock=lambda: now[0])
    imp.submit("a")
    assert imp.pop_due() == [] and imp.next_due() == pytest.approx(0.01)
    now[0] = 0.0100001
    assert imp.pop_due() == ["a"] and imp.pending() == 0
    with pytest.raises(ValueError):
        Impairer(ImpairmentConfig(), np.random.default_rng(0)).submit("x")
    for bad in (dict(loss=1.5), dict(loss=-0.1), dict(delay=-1.0), dict(jitter=math.nan),
                dict(burst_enter=0.1, burst_exit=0.0)):
        with pytest.raises(ValueError):
            ImpairmentConfig(**bad)


def test_parsers():
    assert parse_duration("5ms") == pytest.approx(0.005)
    assert parse_duration("1.5 ms") == pytest.approx(0.0015)
    assert parse_duration("200us") == pytest.approx(2e-4)
    assert parse_duration("0.01") == pytest.approx(0.01)
    assert parse_duration("2s") == 2.0
    assert parse_probability("10%") == pytest.approx(0.1)
    assert parse_probability("0.25") == 0.25
    for bad in ("5 parsecs", "-1ms", "abc", ""):
        with pytest.raises(ValueError, match="duration"):
            parse_duration(bad, "--delay")
    for bad in ("1.5", "-0.1", "x"):
        with pytest.raises(ValueError):
            parse_probability(bad, "--loss")
