"""The complementary navigation filter of simplant/sensors.py (beyond the paper): no lag,
the noise figures its docstring states, batch = runs one by one, bad parameters refused,
and what it does to the Sec. 5.2.1 noise claim."""
from __future__ import annotations

import math

import numpy as np
import pytest

from simplant.sensors import RunStreams, Sensors

DT = 0.02


def fly_filter(s: Sensors, rng, traj: np.ndarray) -> np.ndarray:
    """Filter outputs along ``traj`` (T, B, 3) sampled every DT (one fix per call)."""
    held, out = None, []
    for k, pos in enumerate(traj):
        ph, _, held = s.measure(rng, k * DT, pos, np.zeros(pos.shape[0]), held)
        out.append(ph.copy())
    return np.array(out)


def test_no_noise_means_no_lag_even_in_a_turn():
    t = np.arange(0, 30, DT)
    ang = 0.2 * t                                     # 42 m/s on a 210 m circle, climbing
    traj = np.stack([210 * np.sin(ang), 210 * (1 - np.cos(ang)), -100 - 0.5 * t], axis=-1)[:, None, :]
    s = Sensors(sigma_pos=0.0, sigma_vel=0.0, nav_filter="complementary", filter_tau=1.0)
    est = fly_filter(s, np.random.default_rng(0), traj)
    assert np.max(np.abs(est - traj)) < 1e-9


@pytest.mark.parametrize("tau", [0.5, 1.0, 3.0])
def test_fix_noise_is_reduced_by_sqrt_k_over_2_minus_k(tau):
    B, T = 4000, int(10 * tau / DT) + 200             # >> tau: stationary statistics
    traj = np.broadcast_to(np.array([5.0, -3.0, -100.0]), (T, B, 3))
    s = Sensors(sigma_pos=1.0, sigma_vel=0.0, nav_filter="complementary", filter_tau=tau)
    err = fly_filter(s, np.random.default_rng(1), traj)[-100:] - traj[-100:]
    k = DT / tau
    want = math.sqrt(k / (2 - k))                     # 0.1005 at tau = 1 s
    assert err.std() == pytest.approx(want, rel=0.03)
    assert abs(err.mean()) < 4 * want / math.sqrt(B)


def test_velocity_noise_gives_the_stated_random_walk():
    B, tau = 4000, 1.0
    T = int(10 * tau / DT) + 200
    traj = np.broadcast_to(np.zeros(3), (T, B, 3))
    s = Sensors(sigma_pos=0.0, sigma_vel=0.5, nav_filter="complementary", filter_tau=tau)
    err = fly_filter(s, np.random.default_rng(2), traj)[-100:]
    k = DT / tau
    want = (1 - k) * 0.5 * DT / math.sqrt(k * (2 - k))   # docstring: ~ sigma_vel sqrt(dt tau / 2)
    assert err.std() == pytest.approx(want, rel=0.03)
    assert want == pytest.approx(0.5 * math.sqrt(DT * tau / 2), rel=0.03)


def test_filter_off_returns_the_raw_fixes():
    traj = np.broadcast_to(np.array([1.0, 2.0, -3.0]), (20, 5, 3))
    raw = fly_filter(Sensors(sigma_pos=1.0), np.random.default_rng(4), traj)
    again = fly_filter(Sensors(sigma_pos=1.0, nav_filter="none", sigma_vel=3.0), np.random.default_rng(4), traj)
    assert np.array_equal(raw, again)
    assert np.std(raw - traj) == pytest.approx(1.0, rel=0.2)


def test_batch_equals_runs_one_by_one_with_the_filter():
    sig = [0.0, 1.0, 2.0]
    traj = np.cumsum(np.full((60, 6, 3), 0.84), axis=0)         # 42 m/s diagonal, 6 rows

    def streams(runs):
        return RunStreams([np.random.default_rng(np.random.SeedSequence(9, spawn_key=(r,))) for r in runs], 2, 16)

    batch = fly_filter(Sensors(sigma_pos=np.repeat(sig, 2), sigma_vel=0.2, nav_filter="complementary"),
                       streams(range(3)), traj)
    for r, sg in enumerate(sig):
        one = fly_filter(Sensors(sigma_pos=np.array([sg, sg]), sigma_vel=0.2, nav_filter="complementary"),
                         streams([r]), traj[:, 2 * r:2 * r + 2])
        assert np.array_equal(one, batch[:, 2 * r:2 * r + 2])


@pytest.mark.parametrize("kw, field", [({"nav_filter": "kalman"}, "nav_filter"),
                                       ({"filter_tau": 0.0}, "filter_tau"),
                                       ({"filter_tau": float("nan")}, "filter_tau"),
                                       ({"sigma_vel": -0.1}, "sigma_vel")])
def test_bad_filter_parameters_are_refused_by_name(kw, field):
    with pytest.raises(ValueError, match=field):
        Sensors(**kw)


def test_scenario_keys_reach_the_sensors_and_are_checked():
    from agent.scenario import ScenarioError, load_scenario
    scn = load_scenario("paper-tracking").override({"sensors.nav_filter": "complementary",
                                                    "sensors.filter_tau": 2.0, "sensors.sigma_vel": 0.3})
    s = Sensors.from_spec(scn.sensors)
    assert (s.nav_filter, s.filter_tau, s.sigma_vel) == ("complementary", 2.0, 0.3)
    with pytest.raises(ScenarioError, match=r"sensors\.nav_filter = 'ekf'"):
        load_scenario("paper-tracking").override({"sensors.nav_filter": "ekf"})


def test_with_the_filter_the_hybrid_tracks_within_r_d_up_to_sigma_2m():
    """Sec. 5.2.1 / Fig. 10 says the hybrid stays within r_d = 7 m for sigma up to 2 m. With the
    paper's literal x̂ = x + n it does not (docs/findings.md §3(e): SSE > r_d from 0.06 m); with
    the navigation filter it does (measured 1.57 / 2.00 / 2.29 / 2.26 / 2.36 m worst-agent SSE at
    sigma = 0 / 0.5 / 1 / 1.5 / 2 m, the scenario's 200 s)."""
    from agent.scenario import load_scenario
    from tools.sim.engine import simulate
    scn = load_scenario("paper-tracking").override({"sensors.nav_filter": "complementary"})
    r = simulate(scn, method="hybrid", runs=2, sigma_pos=np.array([1.0, 2.0]))
    sse = np.asarray(r.metrics()["sse"])                       # (runs, agents)
    assert np.all(sse < 4.0), sse                              # r_d = 7 m, with margin
    assert not np.any(r.metrics()["collision"])
