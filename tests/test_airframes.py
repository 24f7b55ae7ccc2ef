"""simplant: RK4 order, airframe step responses against their documented parameters, the
compiled airframe kernels against the generic RK4 and against their own pure-Python run,
sensors."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from simplant.airframes import G, Airframe, make_airframe, wrap_pi
from simplant.integrators import euler_step, integrate, rk4_step
from simplant.sensors import RunStreams, Sensors

ROOT = Path(__file__).resolve().parents[1]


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


def test_jsbsim_plant_equals_the_autopilot_by_property_name():
    """The plant's bound nodes and compiled autopilot fly bit for bit as the module docstring's
    autopilot written with JSBSim's look-ups by name on a twin set of aircraft (300 steps,
    three aircraft turning, climbing and descending at different speeds)."""
    pytest.importorskip("jsbsim")
    from agent.geo import geodetic_to_ned
    from simplant.jsbsim_plant import FT

    def twin_step(af, fdms, vint, hint, U, dt):
        p = af.params
        for b, f in enumerate(fdms):
            if abs(f.get_delta_t() - dt) > 1e-12:
                f.set_dt(dt)
            thr0, th0 = af._ap[b, 0], af._ap[b, 1]
            v = f["velocities/vt-fps"] * FT
            phi, theta = f["attitude/phi-rad"], f["attitude/theta-rad"]
            h, hdot = f["position/h-sl-ft"] * FT, f["velocities/h-dot-fps"] * FT
            v_c = min(max(float(U[b, 0]), p["v_min"]), p["v_max"])
            w_c = min(max(float(U[b, 1]), -p["omega_max"]), p["omega_max"])
            phi_c = min(max(math.atan(v * w_c / 9.80665), -p["phi_max"]), p["phi_max"])
            sat = lambda x, lim=1.0: min(max(x, -lim), lim)   # noqa: E731
            f["fcs/aileron-cmd-norm"] = sat(p["k_phi"] * (phi_c - phi) - p["k_p"] * f["velocities/p-rad_sec"])
            hint[b] = sat(hint[b] + (float(U[b, 2]) - h) * dt, p["theta_max"] / p["k_ih"])
            th_c = th0 + sat(p["k_h"] * (float(U[b, 2]) - h) + p["k_ih"] * hint[b] - p["k_hd"] * hdot, p["theta_max"])
            f["fcs/elevator-cmd-norm"] = sat(-p["k_theta"] * (th_c - theta) + p["k_q"] * f["velocities/q-rad_sec"])
            vint[b] = min(max(vint[b] + (v_c - v) * dt, -20.0), 20.0)
            f["fcs/throttle-cmd-norm"] = min(max(thr0 + p["k_v"] * (v_c - v) + p["k_iv"] * vint[b], 0.0), 1.0)
            f.run()
        X = np.empty((len(fdms), 7))
        X[:, 0:3] = geodetic_to_ned([f["position/lat-geod-deg"] for f in fdms],
                                    [f["position/long-gc-deg"] for f in fdms],
                                    [f["position/h-sl-ft"] * FT for f in fdms], af._home)
        X[:, 3:7] = [[f["attitude/psi-rad"], f["velocities/vt-fps"] * FT, f["attitude/phi-rad"],
                      f["velocities/h-dot-fps"] * FT] for f in fdms]
        return X, np.array([f["velocities/psidot-rad_sec"] for f in fdms])

    pos = np.array([[0.0, 0.0, -100.0], [30.0, 20.0, -110.0], [-20.0, 40.0, -90.0]])
    psi, v = np.array([0.0, 1.0, -2.0]), np.array([42.0, 40.0, 45.0])
    U = np.array([[45.0, 0.05, 105.0], [38.0, -0.3, 100.0], [55.0, 0.0, 80.0]])
    af, twin = make_airframe({"model": "jsbsim"}), make_airframe({"model": "jsbsim"})
    X, Y = af.init_state(pos, psi, v), twin.init_state(pos, psi, v)
    assert np.array_equal(X, Y)
    vint, hint = np.zeros(3), np.zeros(3)
    for _ in range(300):
        X = af.step(X, U, 0.01)
        Y, omega = twin_step(twin, twin._fdms, vint, hint, U, 0.01)
        assert np.array_equal(X, Y)
        assert np.array_equal(af.outputs(X)["omega"], omega)
    # it followed the commands: faster, climbing, turning right; banked left, descending; descending
    assert X[0, 4] > 43.0 and X[0, 2] < -101.0 and X[0, 3] > 0.05
    assert X[1, 5] < -0.3 and X[1, 2] > -105.0 and X[2, 2] > -88.0


# ---- compiled kernels (simplant/airframes.py docstring) --------------------------------
def mixed_flight(model):
    """Four rows of one model in varied flight (turning, climbing, descending, fast, slow)
    with commands that saturate some limits and not others."""
    af = make_airframe(model)
    v0 = 42.0 if model == "yf22" else 8.0
    pos = np.array([[0.0, 0.0, -100.0], [50.0, -20.0, -120.0], [-30.0, 10.0, -80.0],
                    [5.0, 5.0, -100.0]])
    X = af.init_state(pos, np.array([0.3, 3.1, -2.9, 1.0]), np.array([v0, v0 + 4, v0 - 3, v0]))
    X[:, 5] = [0.1, -0.2, 0.05, 0.0]     # bank (yf22) / turn rate (zhang)
    X[:, 6] = [1.0, -0.5, 0.0, 0.3]      # climb rate
    U = np.array([[v0 + 2.0, 0.05, 105.0],      # inside every limit
                  [v0 + 30.0, 0.9, 200.0],      # speed, turn-rate, climb limits
                  [0.0, -0.9, 20.0],            # v_min, left limit, descent limit
                  [v0, 0.0, 100.0]])            # hold
    return af, X, U


@pytest.mark.parametrize("model", ["yf22", "zhang"])
def test_compiled_fly_equals_steps_and_generic_rk4(model):
    """``fly`` over n steps = n calls of ``step`` (bit for bit, with the positions after every
    step) = the generic Python ``integrate(af.derivatives, ...)`` RK4 to 1e-12 relative."""
    af, X0, U = mixed_flight(model)
    n, dt = 300, 0.01
    X = X0.copy()
    pos = np.full((n + 5, 4, 3), np.nan)
    assert af.fly(X, U, dt, n, pos) is None
    Xs, ps = X0, []
    for _ in range(n):
        Xs = af.step(Xs, U, dt)
        ps.append(Xs[:, 0:3])
    assert np.array_equal(X, Xs)
    assert np.array_equal(pos[:n], np.array(ps))
    assert np.all(np.isnan(pos[n:]))                 # rows beyond nsteps untouched
    ref = integrate(af.derivatives, X0, U, dt, n)
    assert np.abs(X - ref).max() <= 1e-12 * np.abs(ref).max()
    assert np.allclose(X, ref, rtol=1e-12, atol=1e-12)
    assert not np.array_equal(X, X0)                 # it flew: 3 s at 8..45 m/s
    assert np.abs(X[:, 0:2] - X0[:, 0:2]).max() > 20.0


@pytest.mark.parametrize("model", ["yf22", "zhang"])
def test_step_and_held_step_are_new_arrays_with_the_same_numbers(model):
    af, X0, U = mixed_flight(model)
    keep = X0.copy()
    a = af.step(X0, U, 0.01)
    f = af.held_step(U, 0.01)
    b = f(X0)
    assert np.array_equal(X0, keep)                  # neither modifies its input
    assert a is not X0 and b is not X0 and np.array_equal(a, b)
    for _ in range(20):
        a, b = af.step(a, U, 0.01), f(b)
    assert np.array_equal(a, b)
    # a single command row is broadcast over the batch (as the numpy laws did)
    one = af.step(X0, U[3:4], 0.01)
    assert np.array_equal(one, af.step(X0, np.repeat(U[3:4], 4, axis=0), 0.01))


@pytest.mark.parametrize("model", ["yf22", "zhang"])
def test_batch_equals_its_rows_flown_one_by_one(model):
    af, X0, U = mixed_flight(model)
    X = X0.copy()
    pos = np.empty((50, 4, 3))
    af.fly(X, U, 0.01, 50, pos)
    for b in range(4):
        Xb, pb = X0[b:b + 1].copy(), np.empty((50, 1, 3))
        af.fly(Xb, U[b:b + 1], 0.01, 50, pb)
        assert np.array_equal(Xb[0], X[b]) and np.array_equal(pb[:, 0], pos[:, b])
    y, y1 = af.outputs(X), af.outputs(X[1:2])
    assert all(np.array_equal(np.asarray(y[k])[1:2], y1[k]) for k in y)


def test_outputs_values_from_the_kernel():
    af, X, _ = mixed_flight("yf22")
    X[:, 3] = [0.3, 3.5, -7.0, 2 * math.pi]
    y = af.outputs(X)
    assert sorted(y) == ["omega", "phi", "pos", "psi", "v"]
    assert np.array_equal(y["pos"], X[:, 0:3]) and np.array_equal(y["v"], X[:, 4])
    assert np.array_equal(y["phi"], X[:, 5])
    assert y["psi"] == pytest.approx([0.3, 3.5 - 2 * math.pi, -7.0 + 2 * math.pi, 0.0], abs=1e-15)
    assert y["omega"] == pytest.approx(G * np.tan(X[:, 5]) / X[:, 4], rel=1e-15)
    y["pos"][0, 0] = 1e9                              # a fresh array, not a view of X
    assert X[0, 0] == 0.0
    az, Z, _ = mixed_flight("zhang")
    yz = az.outputs(Z)
    assert np.array_equal(yz["omega"], Z[:, 5])
    assert yz["phi"] == pytest.approx(np.arctan(Z[:, 4] * Z[:, 5] / G), rel=1e-15)
    assert yz["phi"][1] == pytest.approx(math.atan(12.0 * -0.2 / G), rel=1e-15)


finite = st.floats(allow_nan=False, allow_infinity=False, min_value=-1e12, max_value=1e12)


@settings(max_examples=300, deadline=None)
@given(psi=st.one_of(finite, st.sampled_from([math.pi, -math.pi, 3 * math.pi, 0.0, -0.0])),
       rest=st.lists(st.floats(-1e3, 1e3), min_size=6, max_size=6),
       model=st.sampled_from(["yf22", "zhang"]))
@example(psi=math.nextafter(math.pi, 4.0), rest=[0.0, 0.0, -100.0, 42.0, 0.1, 0.0],
         model="yf22")
def test_outputs_psi_is_in_minus_pi_pi(psi, rest, model):
    """For any finite state psi is wrapped into (-pi, pi], the same as ``wrap_pi``. The
    formula pi - ((pi - a) mod 2 pi) alone gives -pi for a = the double after pi (the mod
    rounds up to 2 pi): that value is mapped to +pi."""
    af = make_airframe(model)
    X = np.array([[rest[0], rest[1], rest[2], psi, rest[3], rest[4], rest[5]]])
    out = af.outputs(X)["psi"][0]
    assert -math.pi < out <= math.pi
    assert out == wrap_pi(np.array([psi]))[0] == wrap_pi(psi)
    if abs(psi) < 1e6:
        assert math.isclose(math.cos(out), math.cos(psi), abs_tol=1e-9)
        assert math.isclose(math.sin(out), math.sin(psi), abs_tol=1e-9)


def test_wrap_pi_edge_after_pi():
    a = math.nextafter(math.pi, 4.0)
    assert np.pi - np.mod(np.pi - a, 2 * np.pi) == -math.pi     # the bare formula's edge
    assert wrap_pi(a) == math.pi and wrap_pi(np.array([a, -math.pi]))[0] == math.pi


_FLY_SCRIPT = """
import json, numpy as np
from simplant.airframes import make_airframe
out = {}
for m, v0 in (("yf22", 42.0), ("zhang", 8.0)):
    af = make_airframe(m)
    X = af.init_state(np.array([[0, 0, -100.0], [30, 5, -90]]), np.array([3.1, -2.0]),
                      np.full(2, v0))
    U = np.array([[v0 + 3, 0.2, 110.0], [v0 - 30, -0.9, 80.0]])
    pos = np.empty((40, 2, 3))
    for _ in range(5):
        af.fly(X, U, 0.01, 40, pos)
    y = af.outputs(X)
    out[m] = [X.tolist(), pos.tolist(),
              np.column_stack([np.reshape(y[k], (2, -1)) for k in sorted(y)]).tolist(),
              af.derivatives(X, U).tolist()]
from simplant import yf22
out["compiled"] = hasattr(yf22.fly, "py_func")     # a numba dispatcher, not the plain function
print(json.dumps(out))
"""


def _run_fly_script(**env):
    r = subprocess.run([sys.executable, "-c", _FLY_SCRIPT], capture_output=True, text=True,
                       cwd=ROOT, env={**os.environ, **env}, timeout=300)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_disable_jit_runs_the_same_source_to_the_same_numbers():
    """NUMBA_DISABLE_JIT=1 runs the kernels as plain Python: same numbers to 1e-12."""
    compiled = _run_fly_script()
    python = _run_fly_script(NUMBA_DISABLE_JIT="1")
    assert compiled["compiled"] and not python["compiled"]
    for m in ("yf22", "zhang"):
        for a, b in zip(compiled[m], python[m]):
            a, b = np.array(a), np.array(b)
            assert a.shape == b.shape
            assert np.allclose(a, b, rtol=1e-12, atol=1e-12), (m, np.abs(a - b).max())
        X = np.array(compiled[m][0])                             # flew 2 s
        assert np.hypot(X[:, 0] - [0.0, 30.0], X[:, 1] - [0.0, 5.0]).min() > 10.0


def test_kernels_are_cached_on_disk(tmp_path):
    """Every kernel is cacheable (no 'dynamic globals': the higher-order helpers are inlined),
    so a second process loads them instead of compiling."""
    probe = ("import warnings, numpy as np\n"
             "warnings.simplefilter('error', category=__import__('numba').NumbaWarning)\n"
             "from simplant import yf22, zhang\n"
             "from simplant.airframes import make_airframe\n"
             "for m in ('yf22', 'zhang'):\n"
             "    af = make_airframe(m)\n"
             "    X = af.init_state(np.zeros((2, 3)), np.zeros(2), np.full(2, 10.0))\n"
             "    U = np.tile([12.0, 0.1, 5.0], (2, 1))\n"
             "    af.fly(X, U, 0.01, 2, np.empty((2, 2, 3))); af.outputs(X)\n"
             "    af.derivatives(X, U)\n"
             "print(sum(len(f.stats.cache_hits) for mod in (yf22, zhang)\n"
             "          for f in (mod.fly, mod.outputs, mod.deriv)))\n")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    hits = []
    for _ in range(2):
        r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                           cwd=ROOT, env=env, timeout=300)
        assert r.returncode == 0, r.stderr
        hits.append(int(r.stdout.split()[-1]))
    assert hits == [0, 6]


def test_params_record_and_kernel_contract():
    af = make_airframe({"model": "yf22", "params": {"tau_v": 3.0}})
    p = af.params_record
    assert p.shape == (1,) and set(type(af).DEFAULTS) <= set(p.dtype.names) and not p.flags.writeable
    assert [float(p[k][0]) for k in type(af).DEFAULTS] == [af.params[k] for k in type(af).DEFAULTS]
    assert np.isnan(p["tau_w"][0])                     # a zhang field: not the yf22's
    assert p["tau_v"][0] == 3.0
    fly, outputs = af.kernels
    X = af.init_state(np.zeros((2, 3)), np.zeros(2), np.full(2, 40.0))
    U = np.array([[40.0, 0.0, 0.0], [40.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="pos_out"):
        fly(X, U, p, 0.01, 3, np.empty((2, 2, 3)))
    with pytest.raises(ValueError, match="U"):
        fly(X, U[:1], p, 0.01, 1, np.empty((1, 2, 3)))
    with pytest.raises(ValueError, match="out"):
        outputs(X, np.empty((3, 7)))
    fly(X, U, p, 0.01, 0, np.empty((0, 2, 3)))        # nsteps = 0: nothing to do
    assert np.array_equal(X, af.init_state(np.zeros((2, 3)), np.zeros(2), np.full(2, 40.0)))


class _Stepper(Airframe):
    """A plant without compiled kernels (like the JSBSim one): only ``step``."""

    name = "stepper"
    nx = 7
    DEFAULTS = {"v_min": 1.0, "v_max": 2.0}

    def step(self, X, U, dt):
        Y = np.array(X, dtype=float)
        Y[:, 0] += dt * U[:, 0]
        return Y


def test_fly_of_a_plant_without_kernels_loops_its_step():
    af = _Stepper()
    assert af.kernels is None and af.params_record.tolist() == [(1.0, 2.0)]
    X, pos = np.zeros((2, 7)), np.empty((3, 2, 3))
    af.fly(X, np.array([[1.0, 0, 0], [2.0, 0, 0]]), 0.5, 3, pos)
    assert list(X[:, 0]) == [1.5, 3.0] and list(pos[:, 1, 0]) == [1.0, 2.0, 3.0]
    assert list(af.held_step(np.array([[1.0, 0, 0], [2.0, 0, 0]]), 0.5)(X)[:, 0]) == [2.0, 4.0]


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
