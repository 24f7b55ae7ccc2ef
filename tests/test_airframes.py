"""simplant: RK4 order, airframe step responses against their documented parameters, sensors."""
from __future__ import annotations

import math

import numpy as np
import pytest

from simplant.airframes import G, make_airframe, wrap_pi
from simplant.integrators import euler_step, integrate, rk4_step
from simplant.sensors import RunStreams, Sensors


def oscillator(X, U):
    """x'' = -x: exact solution from (1, 0) is (cos t, -sin t)."""
    return np.stack([X[:, 1], -X[:, 0]], axis=1)


@pytest.mark.parametrize("step, order", [(rk4_step, 4), (euler_step, 1)])
def test_integrator_convergence_order(step, order):
    X0 = np.array([[1.0, 0.0]])
    errs = []
    for n in (10, 20, 40, 80):
        X = integrate(oscillator, X0, None, 1.0 / n, n, step)
        errs.append(abs(X[0, 0] - math.cos(1.0)))
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(np.abs(rates - order) < 0.15), rates


def fly(af, X, U, seconds, dt=0.01):
    n = int(round(seconds / dt))
    hist = [X]
    for _ in range(n):
        X = af.step(X, U, dt)
        hist.append(X)
    return np.array(hist)  # (n+1, B, nx)


def yf22_level(v=42.0, psi=0.0, B=1):
    af = make_airframe({"model": "yf22"})
    return af, af.init_state(np.tile([0.0, 0.0, -100.0], (B, 1)), np.full(B, psi), np.full(B, v))


def test_yf22_speed_time_constant_and_accel_limits():
    af, X0 = yf22_level()
    tau = af.params["tau_v"]
    # small step: inside the acceleration limit, pure first-order lag
    H = fly(af, X0, np.array([[44.0, 0.0, 100.0]]), 3 * tau)
    i = int(round(tau / 0.01))
    assert H[i, 0, 4] - 42.0 == pytest.approx(2.0 * (1 - math.exp(-1.0)), abs=1e-4)
    assert H[-1, 0, 4] - 42.0 == pytest.approx(2.0 * (1 - math.exp(-3.0)), abs=1e-4)
    # big step up: thrust-limited at a_max for the first second
    H = fly(af, X0, np.array([[60.0, 0.0, 100.0]]), 1.0)
    assert H[-1, 0, 4] == pytest.approx(42.0 + af.params["a_max"] * 1.0, abs=1e-6)
    # big step down below v_min: drag-limited at a_min, and never below v_min
    H = fly(af, X0, np.array([[0.0, 0.0, 100.0]]), 1.0)
    assert H[-1, 0, 4] == pytest.approx(42.0 + af.params["a_min"] * 1.0, abs=1e-6)
    H = fly(af, X0, np.array([[0.0, 0.0, 100.0]]), 30.0)
    assert H[-1, 0, 4] == pytest.approx(af.params["v_min"], abs=1e-3)


def test_yf22_bank_limit_gives_turn_rate_limit():
    af, X0 = yf22_level(v=42.0)
    H = fly(af, X0, np.array([[42.0, 0.5, 100.0]]), 10.0)
    y = af.outputs(H[-1])
    phi_max = af.params["phi_max"]
    assert y["phi"][0] == pytest.approx(phi_max, abs=1e-6)
    assert y["omega"][0] == pytest.approx(G * math.tan(phi_max) / 42.0, rel=1e-6)
    assert af.turn_rate_limit(42.0) == pytest.approx(G * math.tan(phi_max) / 42.0)
    # left turn: symmetric
    H = fly(af, X0, np.array([[42.0, -0.5, 100.0]]), 10.0)
    assert af.outputs(H[-1])["omega"][0] == pytest.approx(-G * math.tan(phi_max) / 42.0, rel=1e-6)


def test_yf22_small_turn_rate_is_tracked_with_roll_lag():
    af, X0 = yf22_level(v=42.0)
    w = 0.05
    phi_ss = math.atan(42.0 * w / G)
    tau = af.params["tau_phi"]
    H = fly(af, X0, np.array([[42.0, w, 100.0]]), 10 * tau)
    i = int(round(tau / 0.01))
    assert H[i, 0, 5] == pytest.approx(phi_ss * (1 - math.exp(-1.0)), rel=1e-3)
    assert af.outputs(H[-1])["omega"][0] == pytest.approx(w, rel=1e-3)


def test_yf22_altitude_hold_and_climb_limit():
    af, X0 = yf22_level()
    H = fly(af, X0, np.array([[42.0, 0.0, 110.0]]), 40.0)
    h, hdot = -H[:, 0, 2], H[:, 0, 6]
    assert h[-1] == pytest.approx(110.0, abs=0.01)
    assert hdot.max() <= af.params["hdot_max"] + 1e-9
    assert hdot.max() > 0.5 * af.params["hdot_max"]
    # k_h = 0.5, tau_h = 1: damping 1/sqrt(2), linear overshoot 4.3 % of the step
    assert h.max() - 110.0 < 0.1 * 10.0


def test_straight_flight_kinematics_and_heading_wrap():
    af, X0 = yf22_level(v=42.0, psi=math.pi / 2)
    H = fly(af, X0, np.array([[42.0, 0.0, 100.0]]), 10.0)
    assert H[-1, 0, 1] == pytest.approx(420.0, rel=1e-9)
    assert abs(H[-1, 0, 0]) < 1e-9
    assert wrap_pi(np.array([3 * math.pi / 2, -math.pi, math.pi]))[0] == pytest.approx(-math.pi / 2)
    assert np.all(wrap_pi(np.array([-math.pi, math.pi])) == math.pi)


def test_yf22_rk4_order_on_smooth_manoeuvre():
    """Where no limit is active the closed loop is smooth and RK4 converges at 4th order."""
    af, X0 = yf22_level()
    U = np.array([[43.0, 0.03, 101.0]])
    T = 2.0
    ref = integrate(af.derivatives, X0, U, T / 3200, 3200)
    errs = [np.abs(integrate(af.derivatives, X0, U, T / n, n) - ref).max() for n in (25, 50, 100)]
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(rates > 3.7), rates


def test_zhang_lags_and_saturations():
    af = make_airframe({"model": "zhang", "params": {"tau_v": 1.0, "tau_w": 0.5}})
    X0 = af.init_state(np.zeros((1, 3)), np.zeros(1), np.full(1, 2.0))
    H = fly(af, X0, np.array([[3.0, 0.1, 0.0]]), 5.0)
    assert H[100, 0, 4] - 2.0 == pytest.approx(1 - math.exp(-1.0), abs=1e-4)
    assert H[50, 0, 5] == pytest.approx(0.1 * (1 - math.exp(-1.0)), abs=1e-5)
    H = fly(af, X0, np.array([[12.0, 9.0, 0.0]]), 1.0)
    assert H[-1, 0, 4] == pytest.approx(2.0 + af.params["a_max"], abs=1e-6)
    H = fly(af, X0, np.array([[12.0, 9.0, 0.0]]), 10.0)
    assert H[-1, 0, 5] == pytest.approx(af.params["omega_max"], abs=1e-6)


def test_make_airframe_rejects_bad_specs():
    with pytest.raises(ValueError, match="unknown"):
        make_airframe({"model": "cessna"})
    with pytest.raises(ValueError, match="tau_vv"):
        make_airframe({"model": "yf22", "params": {"tau_vv": 1.0}})
    with pytest.raises(ValueError, match="v_min"):
        make_airframe({"model": "yf22", "v_min": 50.0, "v_max": 40.0})
    with pytest.raises(ValueError, match="phi_max"):
        make_airframe({"model": "yf22", "params": {"phi_max": 2.0}})


def test_jsbsim_plant_optional():
    """6-DoF cross-check (extra `jsbsim`): the autopilot holds speed and altitude and turns."""
    pytest.importorskip("jsbsim")
    af = make_airframe({"model": "jsbsim"})
    with pytest.raises(NotImplementedError):
        af.derivatives(None, None)
    X = af.init_state(np.array([[0.0, 0.0, -100.0]]), np.zeros(1), np.full(1, 42.0))
    H = fly(af, X, np.array([[45.0, 0.0, 100.0]]), 30.0)
    assert H[-1, 0, 4] == pytest.approx(45.0, abs=0.3)
    assert np.max(np.abs(H[:, 0, 2] + 100.0)) < 5.0
    assert H[-1, 0, 0] > 30 * 42.0                       # flew North
    H = fly(af, H[-1], np.array([[45.0, 0.1, 100.0]]), 20.0)
    assert af.outputs(H[-1])["omega"][0] == pytest.approx(0.1, rel=0.2)
    assert H[-1, 0, 4] == pytest.approx(45.0, abs=0.5)


# ---- sensors ---------------------------------------------------------------------------
def test_sensor_noise_statistics_match_sigma():
    s = Sensors(sigma_pos=1.5, sigma_psi=0.02, rate=None)
    rng = np.random.default_rng(1)
    B = 50_000
    pos, psi = np.tile([10.0, -5.0, -100.0], (B, 1)), np.full(B, 0.3)
    ph, hh, _ = s.measure(rng, 0.0, pos, psi)
    err = ph - pos
    tol = 4 * 1.5 / math.sqrt(B)
    assert np.all(np.abs(err.mean(axis=0)) < tol)
    assert np.allclose(err.std(axis=0), 1.5, rtol=0.02)
    assert np.std(hh - psi) == pytest.approx(0.02, rel=0.02)
    assert abs(np.corrcoef(err[:, 0], err[:, 1])[0, 1]) < 0.02


def test_heading_noise_is_separate_and_wrapped():
    s = Sensors(sigma_pos=2.0, sigma_psi=0.0)
    ph, hh, _ = s.measure(np.random.default_rng(0), 0.0, np.zeros((100, 3)), np.full(100, 4.0))
    assert np.all(hh == wrap_pi(np.full(100, 4.0)))
    assert np.std(ph) > 1.0


def test_sensor_zero_order_hold_between_fixes():
    s = Sensors(sigma_pos=1.0, rate=10.0)
    rng = np.random.default_rng(3)
    held, vals = None, []
    for k in range(101):                         # 1 s at 100 Hz
        ph, _, held = s.measure(rng, k * 0.01, np.zeros((1, 3)), np.zeros(1), held)
        vals.append(ph[0, 0])
    vals = np.array(vals)
    changes = np.flatnonzero(np.diff(vals) != 0) + 1
    assert list(changes) == [10 * j for j in range(1, 11)]      # new fix every 0.1 s
    assert held.n_fix == 11


def test_per_row_sigma_and_run_streams_match_single_runs():
    gens = [np.random.default_rng(np.random.SeedSequence(7, spawn_key=(r,))) for r in range(3)]
    streams = RunStreams(gens, rows_per_run=2, block=16)
    s = Sensors(sigma_pos=np.repeat([0.0, 1.0, 2.0], 2), sigma_psi=0.0)
    batch = [s.measure(streams, k * 0.01, np.zeros((6, 3)), np.zeros(6))[0] for k in range(40)]
    for r, sig in enumerate([0.0, 1.0, 2.0]):
        one = RunStreams([np.random.default_rng(np.random.SeedSequence(7, spawn_key=(r,)))], 2, 16)
        s1 = Sensors(sigma_pos=np.array([sig, sig]))
        for k in range(40):
            single = s1.measure(one, k * 0.01, np.zeros((2, 3)), np.zeros(2))[0]
            assert np.array_equal(single, batch[k][2 * r:2 * r + 2])
    assert np.all(batch[5][0:2] == 0.0) and np.any(batch[5][4:6] != 0.0)


def test_sensor_rejects_bad_parameters():
    with pytest.raises(ValueError, match="sigma_pos"):
        Sensors(sigma_pos=-1.0)
    with pytest.raises(ValueError, match="rate"):
        Sensors(rate=-5.0)
