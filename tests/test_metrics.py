"""tools.sim.metrics on constructed trajectories with hand-computed answers."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tools.sim import metrics as M


def test_formation_error_is_horizontal():
    x_bar = np.array([[[3.0, 4.0, -100.0], [0.0, 0.0, 0.0]]])
    x = np.array([[[0.0, 0.0, -50.0], [1.0, 1.0, 7.0]]])
    assert np.allclose(M.formation_error(x_bar, x), [[5.0, math.sqrt(2.0)]])


def test_pair_distances_order_and_values():
    pos = np.array([[0.0, 0.0, 0.0], [3.0, 4.0, 0.0], [0.0, 0.0, 2.0]])
    assert M.pairs(3) == [(0, 1), (0, 2), (1, 2)]
    assert np.allclose(M.pair_distances(pos), [5.0, 2.0, math.sqrt(29.0)])


def test_sse_mse_settling_on_a_ramp():
    t = np.arange(11.0)                              # 0..10 s, 1 s samples
    e = np.stack([10.0 - t, np.full(11, 3.0)], axis=-1)[None]   # (1, 11, 2)
    # SSE over the last 2 s: samples t = 8, 9, 10
    assert np.allclose(M.sse(t, e, 2.0), [[(2 + 1 + 0) / 3, 3.0]])
    assert np.allclose(M.mse(t, e), [[sum(k * k for k in range(11)) / 11, 9.0]])
    assert np.allclose(M.mse(t, e, t_start=9.0), [[(1 + 0) / 2, 9.0]])
    st = M.settling_time(t, e, band=2.0)
    assert st[0, 0] == 8.0                           # last sample above 2 m is t = 7 (e = 3)
    assert np.isnan(st[0, 1])                        # 3 m at the end: never settles
    assert M.settling_time(t, e, band=20.0)[0, 0] == 0.0


def test_settling_after_a_late_excursion():
    t = np.arange(0, 10.01, 0.5)
    e = np.zeros((t.size, 1))
    e[t == 6.0] = 5.0
    assert M.settling_time(t, e, 1.0)[0] == 6.5


def test_runs_and_activations():
    m = np.array([[0, 1, 1, 0, 1, 1, 1, 0], [1, 1, 0, 0, 0, 0, 0, 1]], bool)
    assert list(M.longest_run(m)) == [3, 2]
    assert list(M.count_runs(m)) == [2, 2]
    assert M.longest_run(np.zeros((2, 0), bool)).tolist() == [0, 0]


def head_on(dt=0.01, T=10.0, lateral=1.0):
    """Agents 1 and 2 fly head-on along North at 10 m/s each, ``lateral`` m apart in East;
    agent 3 far away. Closest approach at t = 5 s, distance = lateral."""
    t = np.arange(0.0, T + dt / 2, dt)
    pos = np.zeros((t.size, 3, 3))
    pos[:, 0, 0] = -50 + 10 * t
    pos[:, 1, 0] = 50 - 10 * t
    pos[:, 1, 1] = lateral
    pos[:, 2, 1] = 1000.0
    return t, pos


def test_collision_metrics_on_head_on_pass():
    t, pos = head_on()
    d = M.pair_distances(pos)[None]                   # (1, T, 3)
    n_g = t.size // 2
    s_s = np.ones((1, n_g, 3), np.int8)
    s_s[0, 240:262, 0] = -1                           # 22 guidance steps = 0.44 s
    s_s[0, 300:305, 0] = -1                           # a second, 0.10 s activation
    e = np.zeros((1, t.size, 3))
    mode = np.where(s_s == -1, 1, 0)
    mode[0, 300:305, 0] = 2                           # the second stretch flown by the heuristic
    out = M.summarize(t, e, d, s_s, 0.01, 0.02, M.MetricParams(r_p=5.0, r_s=3.0), mode=mode)
    assert out["flying_policy"][0].tolist() == pytest.approx([0.44, 0.0, 0.0])
    assert out["flying_heuristic"][0].tolist() == pytest.approx([0.10, 0.0, 0.0])
    assert out["flying_pid"][0, 1] == pytest.approx(n_g * 0.02)
    assert out["mdba"][0] == pytest.approx(1.0, abs=1e-9)
    assert out["mdba_pair"][0, 0] == pytest.approx(1.0, abs=1e-9)
    assert bool(out["collision"][0])
    # danger: sqrt((100 - 20 t)^2 + 1) < 5  <=>  |t - 5| < sqrt(24) / 20 = 0.24495 s
    # samples 4.76 .. 5.24 -> 49 samples of 0.01 s
    assert out["danger_time_max"][0] == pytest.approx(0.49, abs=1e-9)
    assert out["danger_time_agent"][0].tolist() == pytest.approx([0.49, 0.49, 0.0])
    assert out["decpomdp_time"][0, 0] == pytest.approx(0.54)
    assert out["decpomdp_longest"][0, 0] == pytest.approx(0.44)
    assert out["decpomdp_activations"][0].tolist() == [2, 0, 0]
    assert out["pid_time"][0, 1] == pytest.approx(n_g * 0.02)
    # passing 4.2 m apart: danger (4.2 < 5) but no collision (4.2 > 3)
    t, pos = head_on(lateral=4.2)
    out = M.summarize(t, e, M.pair_distances(pos)[None], s_s, 0.01, 0.02, M.MetricParams())
    assert out["mdba"][0] == pytest.approx(4.2) and not bool(out["collision"][0])
    # |t - 5| < sqrt(25 - 4.2^2) / 20 = 0.1357 s: samples 4.87 .. 5.13 -> 27 samples
    assert out["danger_time_max"][0] == pytest.approx(0.27, abs=1e-9)


def test_events_swap_arrival_and_formation_on_constructed_errors():
    """events(): agents 1 and 3 swap at t = 4 s; agent 1 reaches its new place (e <= r_d = 7 m)
    at t = 6 s, agent 3 never (it stays 21 m away: the abeam stall); agent 2 is never moved.
    Before the swap every agent reaches its place at t = 1 / 0 / 2 s."""
    t = np.arange(0.0, 10.01, 0.5)
    e = np.zeros((1, t.size, 3))
    e[0, :, 0] = np.where(t < 1.0, 20.0, 1.0)
    e[0, :, 2] = np.where(t < 2.0, 20.0, 1.0)
    e[0, t >= 4.0, 0] = np.clip(21.0 - 7.0 * (t[t >= 4.0] - 4.0), 1.0, None)   # 21 m at the swap, 7 m at 6 s
    e[0, t >= 4.0, 2] = 21.0
    ev = M.events(t, e, M.MetricParams(r_d=7.0, sse_window=3.0), swaps=[(4.0, (1, 3))])
    assert ev["formed_time"][0].tolist() == [1.0, 0.0, 2.0]
    assert ev["swap_moved"][0].tolist() == [True, False, True]
    assert ev["swap_arrival"][0, 0] == pytest.approx(2.0)
    assert np.isnan(ev["swap_arrival"][0, 1]) and np.isnan(ev["swap_arrival"][0, 2])
    assert ev["swap_miss"][0, 0] == pytest.approx(1.0) and ev["swap_miss"][0, 2] == pytest.approx(21.0)
    assert ev["swap_t"][0, 0] == ev["swap_t"][0, 2] == 4.0 and np.isnan(ev["swap_t"][0, 1])
    assert ev["sse_start"][0] == pytest.approx(7.0)
    # a second swap back at 8 s: agent 1's worst arrival is the second one, which never comes
    e[0, t >= 8.0, 0] = 21.0
    ev = M.events(t, e, M.MetricParams(r_d=7.0), swaps=[(4.0, (1, 3)), (8.0, (1, 3))])
    assert np.isnan(ev["swap_arrival"][0, 0]) and ev["swap_miss"][0, 0] == pytest.approx(21.0)
    assert ev["swap_t"][0, 0] == 8.0
    # a swap after the end of the flight: no window, nothing arrives
    ev = M.events(t, e, M.MetricParams(r_d=7.0), swaps=[(20.0, (1, 3))])
    assert np.isnan(ev["swap_arrival"][0, 0]) and np.isnan(ev["swap_miss"][0, 0])
    # no swap at all
    ev = M.events(t, e, M.MetricParams(r_d=7.0))
    assert not ev["swap_moved"].any() and np.isnan(ev["swap_arrival"]).all()
    assert np.isnan(M.first_within(t, e[..., :1], 0.5)).all()          # agent 1 never within 0.5 m
    assert M.first_within(t, e[..., :1], 7.0, t0=4.0)[0, 0] == 6.0


def test_json_and_table_render():
    t, pos = head_on()
    d = M.pair_distances(pos)[None]
    e = np.full((1, t.size, 3), 9.0)                 # never within the 2 m band
    out = M.summarize(t, e, d, np.ones((1, 10, 3)), 0.01, 0.02, M.MetricParams(settle_band=2.0))
    js = M.to_jsonable(out, M.MetricParams(settle_band=2.0))
    text = json.dumps(js, allow_nan=False)
    assert json.loads(text)["settling_time"] == [[None, None, None]]
    assert js["params"]["band"] == 2.0
    tab = M.table(out)
    assert "collision yes" in tab and tab.count("\n") == 4   # no mode: no "time flying" row


def test_hybrid_tracking_settles_within_r_d():
    """Sec. 5.2 with the shipped guidance and policy, sigma = 0: every agent settles (2 m band of
    the scenario) and its SSE is below r_d = 7 m; no collision. (Here rather than in
    test_simulator.py to keep each file's run time down: a 200 s flight.)"""
    pytest.importorskip("agent.guidance", reason="guidance core absent")
    from agent.scenario import load_scenario
    from tools.sim.engine import simulate

    scn = load_scenario("paper-tracking")
    m = simulate(scn, method="hybrid", record_dt=1.0).metrics()
    assert np.all(m["settled"][0]), m["settling_time"]
    assert np.all(m["sse"][0] < scn.formation.r_d), m["sse"]
    assert not bool(m["collision"][0])


def test_reform_time_is_the_worst_agents_settling_after_the_change():
    from tools.sim.metrics import reform_time
    t = np.arange(0.0, 10.0, 1.0)
    e = np.zeros((3, t.size, 2))
    e[0, 4:7, 1] = 5.0                 # run 0: agent 1 out until t = 6 -> back for good at 7
    e[1, :, 0] = 5.0                   # run 1: never back
    e[2, 1, :] = 5.0                   # run 2: out only before the change
    rt = reform_time(t, e, r_d=2.0, t_change=3.0)
    assert rt[0] == 4.0 and np.isnan(rt[1]) and rt[2] == 0.0
    assert np.isnan(reform_time(t, e, 2.0, 20.0)).all()      # a change after the flight
