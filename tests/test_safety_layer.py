"""The safe guidance's blocks (docs/safety.md): the exact QP, the barrier filter, the rules of
the air, the advisory words, the look-ahead law and the plan of a reconfiguration."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, example, given, settings, strategies as st

from agent.safe import sense as S
from agent.safe.barrier import barrier_values, filter_row
from agent.guidance import GuidanceConfig
from agent.jit import njit
from agent.safe.qp2 import _bits, _margin, _perm, solve, solve_enumerate
from agent.safe.reconfig import plan, plan_change
from agent.scenario import load_scenario
from agent.safe.tracking import lookahead_row
from simplant.airframes import make_airframe

SCN = load_scenario("paper-collision")
CFG = GuidanceConfig.from_scenario(SCN)


# ------------------------------------------------------------------------------ the QP
finite = st.floats(-20, 20, allow_nan=False)


def _quadprog(u0, lo0, lo1, hi0, hi1, ax, ay, b):
    """quadprog's optimum of the filter's QP (None when it finds the constraints inconsistent)."""
    quadprog = pytest.importorskip("quadprog")
    C = np.vstack([np.column_stack([ax, ay]).reshape(-1, 2), np.eye(2), -np.eye(2)]).T
    bb = np.concatenate([b, [lo0, lo1, -hi0, -hi1]])
    try:
        return quadprog.solve_qp(np.eye(2), np.asarray(u0, float), C, bb)[0]
    except ValueError:                               # "constraints are inconsistent"
        return None


def _least_violation_lp(lo0, lo1, hi0, hi1, ax, ay, b):
    """The largest smallest normalised margin over the box, by HiGHS: max t s.t.
    a_k . u / |a_k| - t >= b_k / |a_k| (to HiGHS's tolerances, 1e-7; it drops coefficients
    below 1e-9, so a row (1, 3e-10) is (1, 0) to it)."""
    from scipy.optimize import linprog

    nrm = np.hypot(ax, ay)
    A = np.column_stack([-ax / nrm, -ay / nrm, np.ones(len(ax))])
    r = linprog([0.0, 0.0, -1.0], A_ub=A, b_ub=-b / nrm, bounds=[(lo0, hi0), (lo1, hi1), (None, None)],
                method="highs")
    assert r.status == 0, r.message
    return -r.fun


def check_qp(u0, lo0, lo1, hi0, hi1, ax, ay, b):
    """The incremental solver against the enumeration (the same point to 1e-9; bit for bit is
    the rule, not asserted) and both against quadprog (1e-9) when feasible; when not, the same
    least violation (smallest normalised margin) as the enumeration's exact search (1e-9) and
    HiGHS's (1e-7, its tolerance); the result always inside the box. Returns ``feasible``."""
    n = len(ax)
    x, y, ok = solve(u0[0], u0[1], lo0, lo1, hi0, hi1, ax, ay, b, n)
    xe, ye, oke = solve_enumerate(u0[0], u0[1], lo0, lo1, hi0, hi1, ax, ay, b, n)
    for px, py in ((x, y), (xe, ye)):
        assert lo0 - 1e-9 <= px <= hi0 + 1e-9 and lo1 - 1e-9 <= py <= hi1 + 1e-9   # always inside the box
    ref = _quadprog(u0, lo0, lo1, hi0, hi1, ax, ay, b)
    viol = max([0.0] + [b[k] - ax[k] * x - ay[k] * y for k in range(n)])
    if ref is None:                                  # infeasible, or degenerate within round-off
        assert not ok or viol <= 1e-7, (x, y, viol)
        if ok != oke:                                # degenerate: infeasible by round-off (a row's b ~ 1e-12
            #                                          against a corner), which the two may call either way;
            #                                          then both points meet every row to round-off
            viol_e = max([0.0] + [b[k] - ax[k] * xe - ay[k] * ye for k in range(n)])
            assert max(viol, viol_e) <= 1e-9, (x, y, xe, ye, viol, viol_e)
            return ok
    else:
        assert ok and oke and viol <= 1e-7
        np.testing.assert_allclose([x, y], ref, rtol=0, atol=1e-9)
    assert ok == oke
    if ok:
        np.testing.assert_allclose([x, y], [xe, ye], rtol=0, atol=1e-9)
    elif n:
        worst = _margin(ax, ay, b, n, x, y)
        assert worst == pytest.approx(_margin(ax, ay, b, n, xe, ye), abs=1e-9)
        assert worst == pytest.approx(_least_violation_lp(lo0, lo1, hi0, hi1, ax, ay, b), abs=1e-7)
    return ok


@settings(max_examples=300, deadline=None)
@given(u0=st.tuples(finite, finite), box=st.tuples(st.floats(0.1, 5), st.floats(0.1, 5), st.floats(0.1, 5),
                                                st.floats(0.1, 5)),
       rows=st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-6, 6)), min_size=0, max_size=9))
@example(u0=(0.0, 0.0), box=(1.0, 1.0, 1.0, 1.0),           # infeasible by 1.8e-12 at a corner: degenerate
         rows=[(-1.0, 0.5, 0.0), (0.0, -1.0, 0.0), (0.75, 0.0, 1.3499192429410946e-12)])
def test_qp_is_exact_against_quadprog(u0, box, rows):
    """Seidel's solver returns quadprog's optimum (1e-9) and the enumeration's when the QP is
    feasible, says infeasible when quadprog does, and then the least violation (check_qp)."""
    lo0, lo1, hi0, hi1 = -box[0], -box[1], box[2], box[3]
    rows = [r for r in rows if math.hypot(r[0], r[1]) > 1e-3]
    ax, ay, b = (np.array([r[k] for r in rows], float) for k in range(3))
    check_qp(u0, lo0, lo1, hi0, hi1, ax, ay, b)


def test_qp_least_violation_on_random_infeasible_programs():
    """Random infeasible programs (up to 50 half-planes that mostly demand more than the box
    holds): the fallback's smallest margin is the linear program's optimum (HiGHS, 1e-9), as
    is the enumeration's; and feasible random programs of the same sizes agree as above."""
    rng = np.random.default_rng(25)
    kinds = {True: 0, False: 0}
    for it in range(400):
        n = int(rng.integers(1, 51 if it % 4 == 0 else 12))
        ax, ay = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
        b = rng.uniform(-6.0, 6.0 if it % 2 else 1.0, n)
        box = rng.uniform(0.1, 5.0, 4)
        kinds[check_qp(rng.uniform(-20, 20, 2), -box[0], -box[1], box[2], box[3], ax, ay, b)] += 1
    assert min(kinds.values()) > 100, kinds            # both kinds well represented


def test_qp_handles_the_filters_unconstrained_rows_and_degenerate_lines():
    """Rows ``0 . u >= -inf`` (a pair the filter does not constrain) are met; the same line
    twice, and a line with its opposite (an equality), solve as one; 0 . u >= 1 is infeasible."""
    inf = np.inf
    x, y, ok = solve(3.0, -3.0, -2.0, -2.0, 2.0, 2.0, np.array([0.0, 1.0, 0.0]), np.array([0.0, 1.0, 0.0]),
                     np.array([-inf, 1.0, -inf]), 3)
    assert ok and (x, y) == (2.0, -1.0)                 # the corner (2, -2) violates x + y >= 1
    ax, ay, b = np.array([1.0, 2.0, -1.0]), np.array([1.0, 2.0, -1.0]), np.array([1.0, 2.0, -1.0])
    x, y, ok = solve(0.0, 0.0, -2.0, -2.0, 2.0, 2.0, ax, ay, b, 3)
    assert ok and (x, y) == pytest.approx((0.5, 0.5), abs=1e-12)
    x, y, ok = solve(0.0, 0.0, -2.0, -2.0, 2.0, 2.0, np.array([0.0, 1.0]), np.array([0.0, 0.0]),
                     np.array([1.0, 0.5]), 2)
    assert not ok and x >= 0.5 - 1e-12                  # the row with a normal still counts


def test_qp_order_is_a_permutation():
    """The processing order visits every constraint once for every size (cycle walking)."""
    for n in range(1, 300):
        m = _bits(n)
        assert sorted(_perm(i, n, m) for i in range(n)) == list(range(n))


# --------------------------------------------------------------------- the barrier filter
@njit
def _filter_all(cfg, inp, peers, pairs, cmd, out):
    """cmd (B, 5) = v, omega, bias_t, bias_n, alt; out (B, 5) = v, omega, binding, alt, feasible."""
    c = cfg[0]
    for b in range(inp.shape[0]):
        v, w, alt, binding, _, ok, _ = filter_row(c, inp[b], peers[b], pairs[b], cmd[b, 0], cmd[b, 1], cmd[b, 4],
                                                  cmd[b, 2], cmd[b, 3], 0)
        out[b, 0], out[b, 1], out[b, 3] = v, w, alt
        out[b, 2] = 1.0 if binding else 0.0
        out[b, 4] = 1.0 if ok else 0.0


def _rows(pos, vel, peer_pos, peer_vel):
    from agent.records import INPUT, PAIR, PEER, empty
    B, M = peer_pos.shape[:2]
    inp, peers = empty(INPUT, B), empty(PEER, (B, M))
    inp["pos"], inp["vel"] = pos, vel
    inp["psi"] = np.arctan2(vel[:, 1], vel[:, 0])
    peers["pos"], peers["vel"], peers["valid"] = peer_pos, peer_vel, True
    return inp, peers, empty(PAIR, (B, M))


def _check_filter_qp(pairs, v, cmd):
    """check_qp on the half-planes the filter wrote for its pairs, with its box and its
    unfiltered input (the filter's own arithmetic, agent/safe/barrier.py filter_row)."""
    r = CFG.record[0]
    v = max(v, r["v_min"])
    a_lat = min(9.80665 * math.tan(r["bank_max"]), v * r["omega_max"])
    lo_t = max(-r["a_dec"], (r["v_min"] - v) / r["tau_v"])
    hi_t = min(r["a_acc"], (r["v_max"] - v) / r["tau_v"])
    u0 = (min(max((cmd[0] - v) / r["tau_v"], lo_t), hi_t) + cmd[2], min(max(cmd[1] * v, -a_lat), a_lat) + cmd[3])
    use = pairs["b"] > -np.inf
    check_qp(u0, lo_t, -a_lat, hi_t, a_lat, *(np.ascontiguousarray(pairs[k][use]) for k in ("ct", "cn", "b")))


@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_filter_never_leaves_the_airframe_limits(data):
    """Whatever the geometry and the upstream command (and an advisory bias), the filtered
    command lies in [v_min, v_max] and within the bank-limited turn rate."""
    M = data.draw(st.integers(1, 9))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**31)))
    pos = np.array([[0.0, 0.0, -100.0]])
    v, psi = rng.uniform(25, 60), rng.uniform(-np.pi, np.pi)
    vel = np.array([[v * math.cos(psi), v * math.sin(psi), 0.0]])
    peer_pos = pos[:, None, :] + np.concatenate([rng.uniform(-30, 30, (1, M, 2)), np.zeros((1, M, 1))], axis=2)
    pv, pp = rng.uniform(25, 60, M), rng.uniform(-np.pi, np.pi, M)
    peer_vel = np.stack([pv * np.cos(pp), pv * np.sin(pp), np.zeros(M)], axis=-1)[None]
    peer_pos[..., 2] += rng.uniform(-12, 12, (1, M))               # peers above and below too
    cmd = np.array([[rng.uniform(CFG.v_min, CFG.v_max), rng.uniform(-CFG.omega_max, CFG.omega_max),
                     rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(60, 140)]])
    out = np.empty((1, 5))
    rows = _rows(pos, vel, peer_pos, peer_vel)
    _filter_all(CFG.record, *rows, cmd, out)
    _check_filter_qp(rows[2][0], v, cmd[0])
    # the altitude command asks for a climb rate within the box the hold can fly
    sf = SCN.safety
    assert abs(sf.k_h * (out[0, 3] - 100.0)) <= sf.climb_rate + 1e-9 or out[0, 3] == cmd[0, 4]
    w_lim = min(9.80665 * math.tan(SCN.safety.bank_max), v * CFG.omega_max) / v
    assert CFG.v_min - 1e-9 <= out[0, 0] <= CFG.v_max + 1e-9
    # the bank-limited turn rate whenever the filter changed the command (the upstream
    # command, itself within omega_max, only when it passed through unchanged)
    assert abs(out[0, 1]) <= max(w_lim, abs(cmd[0, 1])) + 1e-9


@settings(max_examples=100, deadline=None)
@given(m=st.integers(10, 49), seed=st.integers(0, 2**31), closing=st.booleans())
def test_filter_qp_is_exact_with_many_peers(m, seed, closing):
    """Up to 49 peers around the agent (a random crowd, or all flying at it): the filter's QP
    by Seidel's algorithm agrees with the enumeration and quadprog (check_qp)."""
    rng = np.random.default_rng(seed)
    v = rng.uniform(25, 60)
    pos, vel = np.array([[0.0, 0.0, -100.0]]), np.array([[v, 0.0, 0.0]])
    ang, r = rng.uniform(-np.pi, np.pi, m), rng.uniform(8, 60, m)
    peer_pos = np.stack([r * np.cos(ang), r * np.sin(ang), np.full(m, -100.0)], axis=-1)[None]
    pv, pp = rng.uniform(25, 60, m), (ang + np.pi if closing else rng.uniform(-np.pi, np.pi, m))
    peer_vel = np.stack([pv * np.cos(pp), pv * np.sin(pp), np.zeros(m)], axis=-1)[None]
    cmd = np.array([[rng.uniform(CFG.v_min, CFG.v_max), rng.uniform(-CFG.omega_max, CFG.omega_max), 0.0, 0.0,
                     100.0]])
    rows = _rows(pos, vel, peer_pos, peer_vel)
    out = np.empty((1, 5))
    _filter_all(CFG.record, *rows, cmd, out)
    _check_filter_qp(rows[2][0], v, cmd[0])


def test_filter_passes_formation_flight_through_unchanged():
    """Peers 21 m abeam at the same velocity: nothing binds, the command comes back bit for bit."""
    pos = np.array([[0.0, 0.0, -100.0]])
    vel = np.array([[42.0, 0.0, 0.0]])
    out = np.empty((1, 5))
    cmd = np.array([[42.123456789, 0.0123456789, 0.0, 0.0, 108.123456789]])
    _filter_all(CFG.record, *_rows(pos, vel, np.array([[[0.0, 21.2, -100.0]]]), vel[:, None, :]), cmd, out)
    assert out[0, 0] == cmd[0, 0] and out[0, 1] == cmd[0, 1] and out[0, 3] == cmd[0, 4] and out[0, 2] == 0.0


def _pair_scenario(p1, p2, h1, h2, v1, v2, sense="none", method="pid"):
    """Two agents whose places are exchanged at t = 0 (each aims through the other), exact
    fresh data (range 5 km), no layers: what the barrier alone must keep apart."""
    return SCN.override({
        "formation.thetas": [0.3, 0.3 + math.pi], "formation.swaps": [],
        "formation.changes": [{"t": 0.0, "places": [2, 1]}], "formation.r_c": 5000.0,
        "fleet.positions": [list(p1), list(p2)], "fleet.headings": [h1, h2], "fleet.speeds": [v1, v2],
        "duration": 20.0, "guidance.method": method, "safety.filter_all_methods": True,
        "safety.layers": False, "safety.sense": sense})


@settings(max_examples=25, deadline=None)
@given(d0=st.floats(9.0, 40.0), ang=st.floats(-math.pi, math.pi), h1=st.floats(-math.pi, math.pi),
       h2=st.floats(-math.pi, math.pi), v1=st.floats(30, 55), v2=st.floats(30, 55),
       method=st.sampled_from(["pid", "heuristic", "safe"]))
def test_a_pair_that_starts_safe_stays_safe(d0, ang, h1, h2, v1, v2, method):
    """Exact, fresh peer data and the guaranteed accelerations: a pair with h >= 0 at the start
    never comes closer than D_s less 0.5 m (the roll lag), whatever the upstream command (PID and
    heuristic aim through each other here)."""
    from tools.sim.engine import simulate

    p1 = np.array([-30.0, 0.0, -100.0])
    p2 = p1 + d0 * np.array([math.cos(ang), math.sin(ang), 0.0])
    V1, V2 = (v * np.array([math.cos(h), math.sin(h), 0.0]) for v, h in ((v1, h1), (v2, h2)))
    scn = _pair_scenario(p1, p2, h1, h2, v1, v2, method=method)
    h0 = barrier_values(GuidanceConfig.from_scenario(scn), np.stack([p1, p2]), np.stack([V1, V2]),
                        np.stack([p2, p1]), np.stack([V2, V1]))[:, 3]
    assume(h0.min() >= 0)                                # starts unsafe: nothing is promised
    d = simulate(scn, record_dt=1.0).d[0, :, 0]
    assert d.min() >= SCN.safety.d_safe - 0.5, (d.min(), h0)


@pytest.mark.xfail(strict=True, reason="a fresh hypothesis draw (2026-12-25): the pair's promise D_s - 0.5 m "
                                       "is missed by 0.07 m (pid upstream) and 0.40 m (safe)")
def test_a_pair_closing_from_behind_on_converging_headings_keeps_d_safe_less_the_roll_lag():
    """The draw of ``test_a_pair_that_starts_safe_stays_safe`` that misses its bound: agent 1 10 m
    behind agent 2, 45 against 37 m/s, headings converging by 0.25 rad, each aiming through the
    other; h_H = 2.41 m/s >= 0 at the start. The pair comes to 6.93 m (pid and heuristic
    upstream) and 6.60 m (the safe method) against the promised 7.0 m: still 1.6 m beyond r_p.
    Why the roll-lag allowance is short here is not yet pinned."""
    from tools.sim.engine import simulate
    p1 = np.array([-30.0, 0.0, -100.0])
    p2 = p1 + np.array([10.0, 0.0, 0.0])
    for method in ("pid", "safe"):
        d = simulate(_pair_scenario(p1, p2, 0.125, -0.125, 45.0, 37.0, method=method), record_dt=1.0).d[0, :, 0]
        assert d.min() >= SCN.safety.d_safe - 0.5, (method, d.min())


def _separation_3d(res, D, V):
    """Per recorded step the worst pair's margin ``max(d_h - D, |dz| - V)`` (m; >= 0 separated)."""
    pos = res.rec["pos"][0].astype(float)                  # (T, N, 3)
    i, j = np.triu_indices(pos.shape[1], 1)
    dh = np.hypot(*(pos[:, i, :2] - pos[:, j, :2]).transpose(2, 0, 1))
    dz = np.abs(pos[:, i, 2] - pos[:, j, 2])
    return np.min(np.maximum(dh - D, dz - V), axis=1)


@settings(max_examples=20, deadline=None)
@given(n=st.integers(2, 3), seed=st.integers(0, 2**31), method=st.sampled_from(["pid", "heuristic", "safe"]))
def test_a_fleet_that_starts_separated_in_3d_stays_so(n, seed, method):
    """Exact, fresh data, the YF-22's real climb limits: two or three aircraft stacked close
    above one another (horizontally 0-25 m, vertically 7-14 m apart, so some pairs start
    separated only vertically), whose upstream commands aim each at a place beyond the other
    *and* at one common altitude (the formation's), never leave the 3-D separation set: at every
    step each pair is horizontally beyond D_s or vertically beyond v_sep, less 1 m: the lags
    (the barrier predicts the pair t_pred ahead at constant velocity, but an aircraft already
    banked toward its peer keeps turning through the roll lag; measured 0.94 m inside D at the
    worst example found, docs/safety.md). The altitude command is filtered, not only the
    horizontal one, and every pair stays beyond r_p. Three aircraft can
    ask more than any command meets (pairwise barriers in conflict: the program is infeasible
    and says so); then every pair stays beyond r_p, and the set is left only while the filter
    reports its least-violation fallback."""
    from tools.sim.engine import simulate

    rng = np.random.default_rng(seed)
    base = np.array([-30.0, 0.0, -100.0])
    pos = [base]
    for k in range(1, n):
        ang = rng.uniform(-np.pi, np.pi)
        p = pos[-1] + np.array([*(rng.uniform(0, 25) * np.array([math.cos(ang), math.sin(ang)])),
                                -rng.choice([-1, 1]) * rng.uniform(7.0, 14.0)])
        pos.append(p)
    pos = np.array(pos)
    hdg = rng.uniform(-0.6, 0.6, n)
    spd = rng.uniform(35, 50, n)
    th = [0.3 + 2 * math.pi * k / n for k in range(n)]
    scn = SCN.override({
        "formation.thetas": th, "formation.r_r": 15.0, "formation.swaps": [],
        "formation.changes": [{"t": 0.0, "places": [(k + 1) % n + 1 for k in range(n)]}], "formation.r_c": 5000.0,
        "fleet.positions": pos.tolist(), "fleet.headings": hdg.tolist(), "fleet.speeds": spd.tolist(),
        "duration": 25.0, "guidance.method": method, "safety.filter_all_methods": True,
        "safety.layers": False, "safety.sense": "none"})
    vel = np.column_stack([spd * np.cos(hdg), spd * np.sin(hdg), np.zeros(n)])
    i, j = np.triu_indices(n, 1)
    hv = barrier_values(GuidanceConfig.from_scenario(scn), np.concatenate([pos[i], pos[j]]),
                        np.concatenate([vel[i], vel[j]]), np.concatenate([pos[j], pos[i]]),
                        np.concatenate([vel[j], vel[i]]))
    assume(np.all(np.maximum(hv[:, 3], hv[:, 6]) >= 0))           # starts in the safe set ...
    dh0, dz0 = np.hypot(*(pos[i, :2] - pos[j, :2]).T), np.abs(pos[i, 2] - pos[j, 2])
    assume(np.all((dh0 >= SCN.safety.d_safe) | (dz0 >= SCN.safety.v_sep)))   # ... and separated in 3-D
    res = simulate(scn, record_dt=0.02)
    sf = SCN.safety
    margin = _separation_3d(res, sf.d_safe - 1.0, sf.v_sep - 1.0)
    infeasible = (res.safety[0] & 4).any(axis=1)                  # (Tg,) some agent's fallback acted
    assert res.metrics()["mdba"][0] >= SCN.formation.r_p
    if n == 2:
        assert margin.min() >= 0.0, (margin.min(), int(np.argmin(margin)))
    else:
        out = np.flatnonzero(margin < 0.0)
        assert out.size == 0 or infeasible[: out.max() + 1].any(), (margin.min(), out[:5])
    assert np.abs(np.diff(res.rec["pos"][0][:, :, 2], axis=0)).max() / 0.02 <= 5.0 + 1e-3   # the climb limit


def test_the_safety_model_is_no_more_optimistic_than_the_plant():
    """[safety] of each shipped scenario against its airframe's parameters."""
    for name in ("paper-collision", "paper-tracking", "zhang"):
        scn = load_scenario(name)
        sf, af = scn.safety, make_airframe(scn.airframe)
        p = af.params
        assert sf.a_acc <= p["a_max"], name
        assert sf.a_dec <= -p.get("a_min", -p["a_max"]), name
        assert sf.tau_v == p["tau_v"], name
        lat = min(9.80665 * math.tan(p["phi_max"]), af.v_min * p["omega_max"]) if "phi_max" in p else \
            af.v_min * p["omega_max"]
        assert sf.a_lat <= lat + 1e-9, name
        if "phi_max" in p:
            assert sf.bank_max <= p["phi_max"] + 1e-12, name
        assert sf.d_safe > scn.formation.r_p > scn.formation.r_s, name
        assert sf.v_sep > scn.formation.r_p and sf.layer_h > sf.v_sep, name
        assert sf.climb_rate <= p["hdot_max"] and sf.k_h == p["k_h"] and sf.tau_h == p["tau_h"], name
        assert sf.a_vert <= p["hdot_max"] / p["tau_h"], name


# ----------------------------------------------------------------- the rules of the air
def _code(p_i, v_i, p_j, v_j):
    d = np.subtract(p_i, p_j)
    w = np.subtract(v_i, v_j)
    return S.rule_code(CFG.record[0], d[0], d[1], w[0], w[1])


@settings(max_examples=200, deadline=None)
@given(st.tuples(*[st.floats(-50, 50)] * 8))
def test_the_rule_is_the_same_decision_for_both_agents(x):
    """L is symmetric in the pair, so both agents take the same sense from the same data."""
    p_i, v_i, p_j, v_j = x[0:2], x[2:4], x[4:6], x[6:8]
    assert _code(p_i, v_i, p_j, v_j) == _code(p_j, v_j, p_i, v_i)


def _advised(peer_rel, codes, h):
    """advisory_row of agent 0 at 100 m heading North against peers at ``peer_rel`` (N, E, up
    offsets), with latched advisories ``codes`` and last-step 3-D barrier values ``h``."""
    from agent.records import INPUT, PAIR, PEER, empty
    M = len(peer_rel)
    inp, peers, pairs = empty(INPUT, 1), empty(PEER, (1, M)), empty(PAIR, (1, M))
    inp["pos"][0] = (0.0, 0.0, -100.0)
    inp["vel"][0] = (42.0, 0.0, 0.0)
    for m, (dn, de, up) in enumerate(peer_rel):
        peers["pos"][0, m] = (dn, de, -100.0 - up)
        peers["vel"][0, m] = (42.0, 0.0, 0.0)
    peers["valid"] = True
    pairs["alert"], pairs["advisory"] = True, codes
    pairs["h"], pairs["hv"] = h, -np.inf
    return S.advisory_row(CFG.record[0], 0, pairs[0], inp[0], peers[0])


def test_advisories_compose_across_peers_most_constraining_first():
    """Two peers ask opposite altitude changes: the one with the smaller barrier value (the more
    urgent) decides, ties to the lower fleet index, and never toward a third peer's band."""
    L, h = S.LAYER, SCN.safety.layer_h
    # peer 1 (slot 0) 2 m above asks me down; peer 2 (slot 1) 2 m below, 18 m away, asks me up
    above, below = (5.0, 3.0, 2.0), (-15.0, -10.0, -2.0)
    assert _advised([above, below], [L, L], [0.5, 3.0])[3] == -h       # the peer above is more urgent
    far_above, near_below = (15.0, 10.0, 2.0), (-5.0, -3.0, -2.0)
    assert _advised([far_above, near_below], [L, L], [3.0, 0.5])[3] == +h     # the peer below is more urgent
    assert _advised([(15.0, 10.0, 2.0), below], [L, L], [1.0, 1.0])[3] == -h  # a tie: the lower index (slot 0)
    # both close (each direction moves toward the other's band): no offset, the filter arbitrates
    assert _advised([above, (-5.0, -3.0, -2.0)], [L, L], [0.5, 3.0])[3] == 0.0
    # descending toward a third peer 6 m below (within clear_range) is dropped: the filter decides
    third = (8.0, -4.0, -6.0)
    assert _advised([above, third], [L, S.CLEAR], [0.5, 20.0])[3] == 0.0
    # a third peer far away horizontally does not stop it
    assert _advised([above, (80.0, 0.0, -6.0)], [L, S.CLEAR], [0.5, 20.0])[3] == -h


def test_rules_of_the_air():
    """Head-on and the mirror swap are ties: ROT_NEG, in which the left agent of the swap slows
    (passes behind) and the right one speeds up; a pair already passing the other way keeps it."""
    c = CFG.record[0]
    # the swap in the leader's frame: agent 1 west moving east, agent 3 east moving west
    assert _code((0, -10), (0, 5), (0, 10), (0, -5)) == S.ROT_NEG
    dp = np.subtract((0, -10), (0, 10))
    bt1, _, _, _ = S.bias_row(c, S.ROT_NEG, dp[0], dp[1], 20.0, 1.0, 0.0, 0.0, True)       # agent 1 heads North
    bt3, _, _, _ = S.bias_row(c, S.ROT_NEG, -dp[0], -dp[1], 20.0, 1.0, 0.0, 0.0, False)    # agent 3 heads North
    assert bt1 < 0 < bt3
    # head-on, both heading at each other on one line: both turn right
    dp = np.subtract((0, 0), (40, 0))
    _, bn_i, _, _ = S.bias_row(c, S.ROT_NEG, dp[0], dp[1], 40.0, 1.0, 0.0, 0.0, True)      # i heads North
    _, bn_j, _, _ = S.bias_row(c, S.ROT_NEG, -dp[0], -dp[1], 40.0, -1.0, 0.0, 0.0, False)   # j heads South
    assert bn_i > 0 and bn_j > 0
    # already passing with positive L well beyond the tie: kept
    assert _code((0, -10), (10, 5), (0, 10), (0, -5)) == S.ROT_POS
    # layer: the higher climbs, the lower descends; a tie goes up for the lower index
    assert S.bias_row(c, S.LAYER, 0.0, 5.0, 5.0, 1.0, 0.0, -2.0, False)[3] == SCN.safety.layer_h
    assert S.bias_row(c, S.LAYER, 0.0, -5.0, 5.0, 1.0, 0.0, 2.0, True)[3] == -SCN.safety.layer_h
    assert S.bias_row(c, S.LAYER, 0.0, 5.0, 5.0, 1.0, 0.0, 0.0, True)[3] == SCN.safety.layer_h


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 63), st.data())
def test_each_receiver_holds_the_advisory_its_sender_addressed_to_it(n, data):
    """Any fleet size up to the safe guidance's 63: sender i's advisories ``(peer slot, code)``
    reach each receiver j as the code addressed to j (PEER ``advisory``), none (0) when none was."""
    from agent.records import ADV_SLOTS, INPUT, OUTPUT, empty
    from tools.sim.network import PeerNetwork

    net = PeerNetwork(1, n, r_c=1e9, guidance_dt=0.02)
    inp, out = empty(INPUT, n), empty(OUTPUT, n)
    want = np.zeros((n, n), np.int64)                 # want[receiver, sender]
    for i in range(n):
        slots = data.draw(st.lists(st.integers(0, n - 2), unique=True, max_size=min(ADV_SLOTS, n - 1)))
        out["n_adv"][i] = len(slots)
        for e, m in enumerate(slots):
            code = data.draw(st.integers(1, 7))
            out["adv_slot"][i, e], out["adv_code"][i, e] = m, code
            want[net.link.peer_index[i, m], i] = code
    from tools.sim.network import deliver, send
    send(0, 0.0, net.link, inp, out, np.zeros((n, 3)), net.uniforms(1), 0)
    deliver(net.link.lag, net.link)
    for j in range(n):
        for m in range(n - 1):
            assert net.link.table["advisory"][j, m] == want[j, net.link.peer_index[j, m]]


# ------------------------------------------------------------------- tracking and plan
def test_lookahead_law_cannot_stall_abeam():
    """Place exactly abeam (the e_d <= 0 stall of Algorithm 1): the look-ahead law still turns."""
    e_d, e_psi = lookahead_row(0.0, 21.2, 0.0, 0.0, 25.0)
    assert e_d == 0.0 and e_psi == pytest.approx(math.atan2(21.2, 25.0))
    e_d, e_psi = lookahead_row(-10.0, -5.0, 0.1, 0.0, 25.0)
    assert e_d == -10.0 and e_psi < 0


def test_paper_swap_plan_puts_the_crossing_on_two_layers():
    join, swap = plan(SCN)                      # the join-up from the line abreast, then the swap
    assert join.t == 0.0 and join.movers.all() and sorted(join.layer.tolist()) == [-8.0, 8.0, 16.0]
    assert swap.t == 150.0 and swap.layer.tolist() == [8.0, 0.0, -8.0]
    assert swap.t_go == pytest.approx(150.0 + SCN.safety.climb_margin + 8.0 / SCN.safety.climb_rate)


@settings(max_examples=100, deadline=None)
@given(n=st.integers(2, 10), seed=st.integers(0, 2**31))
def test_plan_gives_every_mover_an_altitude_of_its_own(n, seed):
    """Random permutations of n places on a circle: no two movers share a layer and no mover
    transits at the stayers' altitude (the plan is separated by construction); a mover's
    blockers are the movers on its side below it; the band is +-ceil(M / 2) layer_h."""
    rng = np.random.default_rng(seed)
    th = np.sort(rng.uniform(-np.pi, np.pi, n))
    places = 15.0 * np.stack([np.cos(th), np.sin(th)], axis=1)
    old, new = np.arange(n), rng.permutation(n)
    tr = plan_change(10.0, places[old], places[new], SCN.safety, movers=old != new)
    mv = np.flatnonzero(old != new)
    lay = tr.layer[mv]
    assert len(set(lay.tolist())) == mv.size and np.all(lay != 0.0)
    assert np.all(tr.layer[old == new] == 0.0)
    h = SCN.safety.layer_h
    assert np.max(np.abs(tr.layer), initial=0.0) <= math.ceil(mv.size / 2) * h
    for i in mv:
        below = {int(j) for j in mv if tr.layer[j] * tr.layer[i] > 0 and abs(tr.layer[j]) < abs(tr.layer[i])}
        assert {j for j in range(n) if (tr.blockers[i] >> j) & 1} == below


def test_a_change_ordered_before_the_previous_one_settles_comes_into_force_when_it_has():
    """Two changes of the paper's fleet 20 s apart: the second comes into force once the plan has
    the first's movers settled (t_go + settle_after), the places switch then (``places_in_force``,
    the formation error's reference), and the metrics' change times are the in-force ones. The
    paper's methods fly no plan, and ``safety.defer`` off keeps the scenario's times; changes
    ordered at one time are one change (both swaps' agents move)."""
    from agent.navigation import formation_places
    from agent.safe.reconfig import change_times, places_in_force
    from tools.sim.metrics import change_times as metric_times
    changes = [{"t": 150.0, "places": [3, 1, 2]}, {"t": 170.0, "places": [2, 3, 1]}]
    scn = SCN.override({"guidance.method": "safe", "formation.swaps": [], "formation.changes": changes})
    first = [x for x in plan(scn) if x.ordered is not None][0]
    settle = first.t_go + scn.safety.settle_after
    assert change_times(scn) == [(150.0, 150.0), (170.0, pytest.approx(settle))] and settle > 200.0
    assert metric_times(scn) == (150.0, pytest.approx(settle))
    t = np.array([160.0, 171.0, settle - 0.1, settle + 0.1])
    got, ordered = places_in_force(scn, t, np.zeros(4)), formation_places(scn.formation, t, np.zeros(4))
    assert np.array_equal(got[[0, 3]], ordered[[0, 3]]) and np.array_equal(got[1], got[0]) and np.array_equal(got[2], got[0])
    assert not np.allclose(got[1], ordered[1])
    for over in ({"guidance.method": "hybrid"}, {"safety.defer": False}):
        assert change_times(scn.override(over)) == [(150.0, 150.0), (170.0, 170.0)]
    two = SCN.override({"guidance.method": "safe", "formation.swaps": [{"t": 150.0, "agents": [1, 2]},
                                                                        {"t": 150.0, "agents": [2, 3]}]})
    swaps = [x for x in plan(two) if x.ordered is not None]
    assert len(swaps) == 1 and swaps[0].movers.all() and len(set(swaps[0].layer.tolist())) == 3


def test_a_silent_peer_is_predicted_where_the_plan_holds_it():
    """A peer never heard (stamp -inf): with ``plan_on`` the barrier keeps d_safe + silent_radius
    from its planned place, with the whole responsibility; without, nothing constrains."""
    from agent.records import INPUT, PEER, PAIR, empty
    c = CFG.record[0]
    inp, peers, pairs = empty(INPUT, 1), empty(PEER, (1, 1)), empty(PAIR, (1, 1))
    inp["pos"][0], inp["vel"][0], inp["psi"][0], inp["t"][0] = (0.0, 0.0, -100.0), (42.0, 0.0, 0.0), 0.0, 50.0
    peers["stamp"] = -np.inf
    peers["plan_pos"][0, 0], peers["plan_vel"][0, 0] = (30.0, 0.0, -100.0), (42.0 - 10.0, 0.0, 0.0)   # 30 m ahead, closing 10 m/s
    from agent.safe.barrier import pair_row, vertical_row
    for on in (True, False):
        peers["plan_on"] = on
        use, ct, cn, b, h, inside, _ = pair_row(c, inp[0], peers[0, 0], 1.0, 0.0, 42.0)
        assert use == on
        if on:
            D = SCN.safety.d_safe + SCN.safety.silent_radius
            A = min(c["a_dec"], (42.0 - c["v_min"]) / c["tau_v"])          # only I brake (the whole responsibility)
            # closing 10 m/s over t_pred: the prediction of the pair ahead of the roll lag
            d = 30.0 - 10.0 * c["t_pred"]
            assert h == pytest.approx(math.sqrt(2 * A * (d - D)) - 10.0)
            cz, bz, hv, in_v = vertical_row(c, inp[0], peers[0, 0], True)
            assert in_v and hv < 0.0                              # at its altitude: the horizontal barrier must hold


def test_the_plan_holds_stayers_on_their_places_and_movers_after_settle_after():
    """``settled``: agent 2 of the paper's swap stays on its place throughout; the movers 1 and 3
    are not predicted on a place from the swap until ``settle_after`` past the transits' start."""
    from agent.safe.reconfig import plan_rows
    scn = SCN.override({"guidance.method": "safe"})
    tr = [x for x in plan(scn) if x.t > 0.0][0]
    t = np.array([tr.t - 1.0, tr.t, tr.t_go + 59.0, tr.t_go + 60.0])
    rows = plan_rows(scn, t, np.zeros(t.size))
    assert rows.settled[:, 1].all()
    assert rows.settled[:, [0, 2]].tolist() == [[True, True], [False, False], [False, False], [True, True]]


def test_an_unheard_movers_layer_is_kept_clear_everywhere():
    """A fleet member unheard in a transit of its own (``plan_on`` False, ``plan_layer`` set) may
    be anywhere along its transit: its layer (the formation's altitude + ``plan_layer``) is kept
    ``v_sep`` clear over the whole plane (agent/safe/barrier.py ``layer_row``). An aircraft 2 m
    below that band climbing at 3 m/s is stopped short of it, from any horizontal distance; with
    ``layer_keep`` off, or the mover heard, or settled, nothing constrains."""
    from agent.records import INPUT, PAIR, PEER, empty
    from agent.safe.barrier import filter_row, silent_mover
    inp, peers, pairs = empty(INPUT, 1), empty(PEER, (1, 1)), empty(PAIR, (1, 1))
    v_sep = SCN.safety.v_sep
    inp["pos"][0], inp["vel"][0], inp["psi"][0], inp["t"][0] = (0.0, 0.0, -(124.0 - v_sep - 2.0)), (42.0, 0.0, -3.0), 0.0, 50.0
    peers["stamp"], peers["plan_on"], peers["plan_layer"] = -np.inf, False, 24.0
    peers["plan_pos"][0, 0] = (500.0, 900.0, -100.0)                 # its place, far away: the layer counts anyway
    for keep, heard, on, held in ((True, False, False, True), (False, False, False, False), (True, True, False, False),
                                  (True, False, True, False)):
        cfg = GuidanceConfig.from_scenario(SCN.override({"guidance.method": "safe", "safety.layer_keep": keep}))
        c = cfg.record[0]
        peers["stamp"] = 49.9 if heard else -np.inf
        peers["pos"][0, 0] = (500.0, 900.0, -124.0)
        peers["plan_on"] = on
        assert silent_mover(c, inp[0], peers[0, 0]) == held
        v, w, alt, binding, h_min, ok, _ = filter_row(c, inp[0], peers[0], pairs[0], 42.0, 0.0, 130.0, 0.0, 0.0, 0)
        z = -inp["pos"][0, 2]
        w_c = c["k_h"] * (alt - z)                      # the climb rate the altitude hold is commanded
        if held:
            assert binding and ok and h_min < 0.0 and w_c < 0.5, (binding, ok, alt, w_c, h_min)   # stops climbing toward the band
            assert pairs["enforce"][0, 0] == 2 and pairs["cz"][0, 0] == -1.0
        else:
            assert alt == 130.0 and not binding


def test_a_mover_holds_its_layer_over_a_peer_last_heard_off_its_place():
    """``descent_clear``: a peer unheard now (and no blocker) counts as on its place only if it was
    last heard within ``silent_radius`` of it (its report carried on at the formation's
    velocity); last heard 12 m off, the mover holds its layer (agent/safe/reconfig.py
    ``off_place``)."""
    from agent.records import INPUT, PEER, empty
    from agent.safe.reconfig import descent_clear
    c = GuidanceConfig.from_scenario(SCN.override({"guidance.method": "safe"})).record[0]
    inp, peers = empty(INPUT, 1), empty(PEER, (1, 1))
    inp["pos"][0], inp["vel"][0], inp["t"][0], inp["layer"][0] = (0.0, 0.0, -108.0), (42.0, 0.0, 0.0), 60.0, 8.0
    inp["ref_pos"][0] = (0.0, 0.0, -100.0)
    peers["plan_on"], peers["plan_vel"][0, 0] = True, (42.0, 0.0, 0.0)
    peers["plan_pos"][0, 0] = (0.0, 20.0, -100.0)                  # its place, 20 m to my right
    for off, clear in ((2.0, True), (12.0, False)):
        peers["stamp"] = 50.0                                       # 10 s ago: unheard now
        peers["pos"][0, 0] = (-420.0, 20.0 - off, -100.0)            # then: 10 s back along the track, `off` toward me
        peers["vel"][0, 0] = (42.0, 0.0, 0.0)
        assert descent_clear(c, inp[0], peers[0], 0) == clear, off


def test_the_envelope_refuses_a_tailwind_that_leaves_no_airspeed_margin_and_severe_turbulence():
    """The places of paper-collision move at 42 m/s: a 15 m/s tailwind needs 27 m/s of airspeed,
    2 m/s above the YF-22's v_min (one-line error naming wind.speed); 12 m/s from behind is the
    edge (42 - 25 - 5), 13 m/s ahead the other (60 - 5 - 42); the paper's pipeline and
    ``safety.envelope = false`` fly it."""
    from agent.safe.rough_air import airspeed_span, max_wind
    from agent.scenario_schema import ScenarioError
    with pytest.raises(ScenarioError) as e:
        SCN.override({"guidance.method": "safe", "wind.speed": 15.0, "wind.from_deg": 180.0})
    msg = str(e.value)
    assert msg.startswith("wind.speed = 15.0: ") and "27.0 m/s" in msg and "at most 12.0" in msg and "\n" not in msg
    safe = SCN.override({"guidance.method": "safe"})
    assert max_wind(safe, 180.0) == pytest.approx(12.0, abs=0.02)
    assert max_wind(safe, 0.0) == pytest.approx(13.0, abs=0.02)
    assert airspeed_span(safe, 10.0, 90.0) == pytest.approx((math.hypot(42.0, 10.0),) * 2)
    SCN.override({"guidance.method": "hybrid", "wind.speed": 15.0, "wind.from_deg": 180.0})
    SCN.override({"guidance.method": "safe", "wind.speed": 15.0, "wind.from_deg": 180.0, "safety.envelope": False})
    # severe turbulence is outside the envelope too (the falsifier: pairs below r_p at the widened spacing)
    with pytest.raises(ScenarioError, match=r"^wind.turbulence = 'severe': outside the safe guidance's envelope"):
        SCN.override({"guidance.method": "safe", "wind.turbulence": "severe"})
    SCN.override({"guidance.method": "hybrid", "wind.turbulence": "severe"})


def test_an_unheard_mover_is_predicted_on_its_old_place_until_the_transits_start():
    """Before ``t_go`` an unheard mover climbs to its layer on its old place (agent/safe/reconfig.py
    phases): that column is kept ``d_safe + silent_radius`` clear horizontally whatever the
    altitude (only the horizontal barrier, enforce = 1), the whole responsibility; from ``t_go``
    on its layer is kept instead (``layer_row``)."""
    from agent.records import INPUT, PAIR, PEER, empty
    from agent.safe.barrier import climbing, filter_row, pair_row
    c = GuidanceConfig.from_scenario(SCN.override({"guidance.method": "safe"})).record[0]
    inp, peers, pairs = empty(INPUT, 1), empty(PEER, (1, 1)), empty(PAIR, (1, 1))
    inp["pos"][0], inp["vel"][0], inp["psi"][0], inp["t"][0], inp["t_go"][0] = (0.0, 0.0, -130.0), (42.0, 0.0, 0.0), 0.0, 50.0, 60.0
    peers["stamp"], peers["plan_on"], peers["plan_layer"] = -np.inf, False, 16.0
    peers["plan_old"][0, 0], peers["plan_old_vel"][0, 0] = (30.0, 0.0, -100.0), (32.0, 0.0, 0.0)   # its old place, 30 m ahead, closing 10 m/s
    peers["plan_pos"][0, 0] = (30.0, 300.0, -100.0)
    assert climbing(c, inp[0], peers[0, 0])
    use, ct, cn, b, h, inside, _ = pair_row(c, inp[0], peers[0, 0], 1.0, 0.0, 42.0)
    D = SCN.safety.d_safe + SCN.safety.silent_radius
    A = min(c["a_dec"], (42.0 - c["v_min"]) / c["tau_v"])
    assert use and h == pytest.approx(math.sqrt(2 * A * (30.0 - 10.0 * c["t_pred"] - D)) - 10.0)
    filter_row(c, inp[0], peers[0], pairs[0], 42.0, 0.0, 130.0, 0.0, 0.0, 0)
    assert pairs["enforce"][0, 0] == 1                      # 30 m above its old place: still its column
    inp["t"][0] = 61.0
    assert not climbing(c, inp[0], peers[0, 0]) and not pair_row(c, inp[0], peers[0, 0], 1.0, 0.0, 42.0)[0]
