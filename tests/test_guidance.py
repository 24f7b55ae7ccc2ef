"""PID (Eq. 6), integrator (Eq. 2), policy executor, multiplexer, heuristic and guidance_step."""
from __future__ import annotations

import math

import numpy as np
import pytest

from agent import multiplexer as mx
from agent.guidance import GuidanceConfig, GuidanceInputs, guidance_step, init_guidance
from agent.heuristic import heuristic_command, turn_direction
from agent.integrator import action_accelerations, integrator_step
from agent.pid import PIDGains, init_pid, pid_step
from agent.policy_executor import compile_policy, executor_step, init_executor
from agent.scenario import load_scenario
from policy_solver.policy import JointPolicy, PolicyTree

AWB = 2 * math.pi / 100


# ------------------------------------------------------------------------------------ PID
def run_pid(gains, errors, dt, **kw):
    st, ys = init_pid(errors.shape[1]), []
    for e in errors:
        st, y = pid_step(gains, st, e, dt, **kw)
        ys.append(y)
    return st, np.array(ys)


def test_pi_step_response():
    # K_P = 2, K_I = 0.5, unit step: y_k = 2 + 0.5 (k + 1) dt (backward Euler); after 1 s: 2.5
    g = PIDGains(kp=(2.0, 2.0), ki=(0.5, 0.5), kd=(0.0, 0.0))
    _, y = run_pid(g, np.ones((100, 1, 2)), 0.01)
    assert y[0, 0, 0] == pytest.approx(2.005)
    assert y[-1, 0, 0] == pytest.approx(2.5)
    assert y[-1, 0, 1] == pytest.approx(2.5)


def test_filtered_derivative_step_response():
    # D = K_D N s/(s + N), backward Euler: D_0 = K_D N/(1 + N dt) = 50 at dt = 0.01, N = 100,
    # then x 1/(1 + N dt) = 0.5 per step; its area is K_D x step height (= 3 here).
    g = PIDGains(kp=(0.0, 0.0), ki=(0.0, 0.0), kd=(1.0, 3.0), n=100.0)
    e = np.zeros((200, 1, 2))
    e[1:] = 1.0
    _, y = run_pid(g, e, 0.01)
    assert y[0, 0, 0] == 0.0                                  # no kick on the first call
    assert y[1, 0, 0] == pytest.approx(50.0) and y[2, 0, 0] == pytest.approx(25.0)
    assert y[1, 0, 1] == pytest.approx(150.0)
    assert y[:, 0, 0].sum() * 0.01 == pytest.approx(1.0, rel=1e-9)
    assert y[:, 0, 1].sum() * 0.01 == pytest.approx(3.0, rel=1e-9)


def test_filtered_derivative_matches_continuous_filter_on_a_ramp():
    # ramp e = t into K_D N s/(s+N): D(t) = K_D (1 - exp(-N t)); at t = 0.05 s, N = 100: 0.99326
    dt = 1e-4
    g = PIDGains(kp=(0.0, 0.0), ki=(0.0, 0.0), kd=(1.0, 1.0), n=100.0)
    t = np.arange(0, 0.05 + dt / 2, dt)
    _, y = run_pid(g, np.repeat(t[:, None, None], 2, axis=2), dt)
    assert y[-1, 0, 0] == pytest.approx(1 - math.exp(-5.0), abs=2e-3)
    assert y[100, 0, 0] == pytest.approx(1 - math.exp(-100 * t[100]), abs=2e-3)


def test_derivative_filter_attenuates_white_noise():
    # 100 Hz white noise: pure backward difference std = sqrt(2)/dt; the filter (a = 1/(1+N dt),
    # b = N a) gives std = b sqrt(2/(1+a)). Ratio sqrt(1+a)(1+N dt)/(N dt) = sqrt(1.5) * 2 = 2.449.
    rng = np.random.default_rng(1)
    dt, n = 0.01, 100.0
    w = rng.standard_normal((2_000, 100, 2))               # 2000 steps x 100 independent rows
    g = PIDGains(kp=(0.0, 0.0), ki=(0.0, 0.0), kd=(1.0, 1.0), n=n)
    _, y = run_pid(g, w, dt)
    pure = np.diff(w, axis=0) / dt
    ratio = pure[50:].std() / y[51:].std()                  # after the filter's start-up
    a = 1 / (1 + n * dt)
    assert ratio == pytest.approx(math.sqrt(1 + a) / (n * a * dt), rel=0.02)
    assert ratio == pytest.approx(2.449, rel=0.02)


def test_clamping_anti_windup_bounds_the_integral():
    # K_I = 1, e = 0.5, output limit 1: the integral stops at the limit (<= 1, >= 1 - K_I e dt);
    # without anti-windup it would reach 0.5 x 20 s = 10 and take 18 s of e = -0.5 to unwind.
    g = PIDGains(kp=(0.0, 0.0), ki=(1.0, 1.0), kd=(0.0, 0.0), anti_windup="clamp")
    e = np.full((2_000, 1, 2), 0.5)
    st, y = run_pid(g, e, 0.01, lo=-1.0, hi=1.0)
    assert np.all(y <= 1.0)
    assert 1.0 - 0.005 - 1e-12 <= st.integral[0, 0] <= 1.0 + 1e-12
    st, y = pid_step(g, st, np.full((1, 2), -0.5), 0.01, lo=-1.0, hi=1.0)
    assert y[0, 0] < 1.0                                      # leaves saturation at once
    g0 = PIDGains(kp=(0.0, 0.0), ki=(1.0, 1.0), kd=(0.0, 0.0), anti_windup="none")
    st0, _ = run_pid(g0, e, 0.01, lo=-1.0, hi=1.0)
    assert st0.integral[0, 0] == pytest.approx(10.0)


def test_integral_held_when_not_in_control():
    g = PIDGains(kp=(0.0, 0.0), ki=(1.0, 1.0), kd=(0.0, 0.0))
    st = init_pid(2)
    for _ in range(10):
        st, _ = pid_step(g, st, np.ones((2, 2)), 0.1, integrate=np.array([True, False]))
    np.testing.assert_allclose(st.integral, [[1.0, 1.0], [0.0, 0.0]])


# ----------------------------------------------------------------------------- integrator
def test_eq2_accelerations_follow_table_4():
    acc = action_accelerations(np.array([0, 2, 4, 6, 8, -1]), 1.0, AWB)
    np.testing.assert_allclose(acc, [[-1, -AWB], [1, -AWB], [0, 0], [-1, AWB], [1, AWB], [0, 0]])


def test_integrator_starts_from_command_and_limits():
    vw = np.array([[30.0, 0.0], [59.99, 0.1]])
    acc = np.array([[1.0, AWB], [1.0, AWB]])
    out = integrator_step(vw, acc, 0.02, [25.0, -0.5], [60.0, 0.5], start=np.array([True, False]),
                          start_from=np.array([[42.0, 0.2], [0.0, 0.0]]))
    np.testing.assert_allclose(out, [[42.02, 0.2 + AWB * 0.02], [60.0, 0.1 + AWB * 0.02]])


# ------------------------------------------------------------------------------- executor
def known_tree(root=5):
    """h = 3: root `root`, level 1 action = z, level 2 action = q mod 9 (q = 8 z1 + z2)."""
    return PolicyTree(8, [np.array([root]), np.arange(8), np.arange(64) % 9])


def test_executor_walks_descends_restarts_and_reenters():
    table = compile_policy(JointPolicy([known_tree(5), known_tree(3)]))
    st = init_executor(2)
    dt, period = 0.02, 0.1                                  # a decision every 5 steps
    z_seq = [1] * 5 + [2] * 5 + [0] * 5 + [4] * 5 + [1] * 2
    acts = []
    for z in z_seq:
        st, a = executor_step(table, st, np.array([0, 1]), np.array([z, z]), np.array([True, True]), dt, period)
        acts.append(a.copy())
    acts = np.array(acts)
    # steps 0-4 root; 5-9 level 1 after z = 2; 10-14 level 2 after (2, 0): q = 16 -> 16 mod 9 = 7;
    # 15-19 horizon run out -> root again; 20-21 level 1 after z = 1
    np.testing.assert_array_equal(acts[:, 0], [5] * 5 + [2] * 5 + [7] * 5 + [5] * 5 + [1] * 2)
    np.testing.assert_array_equal(acts[:, 1], [3] * 5 + [2] * 5 + [7] * 5 + [3] * 5 + [1] * 2)
    # leave policy mode: -1; re-enter: root at once, next decision 5 steps later
    st, a = executor_step(table, st, np.array([0, 1]), np.array([6, 6]), np.array([False, True]), dt, period)
    assert a.tolist() == [-1, 1]
    seq = []
    for z in [6] * 6:
        st, a = executor_step(table, st, np.array([0, 1]), np.array([z, z]), np.array([True, True]), dt, period)
        seq.append(int(a[0]))
    assert seq == [5, 5, 5, 5, 5, 6]


def test_executor_uses_each_agents_own_tree_and_the_last_level_action():
    rng = np.random.default_rng(3)
    trees = [PolicyTree.random(8, 3, 9, rng) for _ in range(3)]
    table = compile_policy(JointPolicy(trees))
    st = init_executor(3)
    zs = [[3, 1, 7], [0, 5, 2]]
    for k in range(11):
        z = np.array(zs[0] if k < 10 else zs[1])   # read at the decisions of steps 5 and 10
        st, a = executor_step(table, st, np.arange(3), z, np.ones(3, bool), 0.02, 0.1)
    for i in range(3):
        assert a[i] == trees[i].action([zs[0][i], zs[1][i]])   # level 2 (last) action of its own tree


# --------------------------------------------------------------------------- heuristic
def test_heuristic_pair_side_by_side_turns_opposite_ways():
    pos = np.array([[0.0, 0.0, -100.0], [0.0, 4.0, -100.0]])       # B is East (right) of A
    peers = pos[[1, 0]][:, None, :]
    d = turn_direction(pos, np.zeros(2), peers, np.ones((2, 1), bool))
    assert d.tolist() == [-1, 1]                                    # A left, B right
    d = turn_direction(pos, np.full(2, 0.3), peers, np.ones((2, 1), bool))
    assert d[0] == -d[1]


def test_heuristic_head_on_and_in_trail():
    pos = np.array([[0.0, 0.0, -100.0], [50.0, 0.0, -100.0]])
    peers = pos[[1, 0]][:, None, :]
    # head-on (A North, B South, dead ahead of each other): both turn right, i.e. apart
    d = turn_direction(pos, np.array([0.0, math.pi]), peers, np.ones((2, 1), bool))
    assert d.tolist() == [1, 1]
    p, psi = pos[:, :2].copy(), np.array([0.0, math.pi])
    for _ in range(50):                                             # 0.5 s at 0.9 rad/s, 32 m/s
        psi = psi + d * 0.9 * 0.01
        p += 32 * 0.01 * np.stack([np.cos(psi), np.sin(psi)], 1)
    assert abs(p[0, 1] - p[1, 1]) > 3.0                             # lateral separation opened
    # in trail (both North, B ahead of A): leader left, follower right
    d = turn_direction(pos, np.zeros(2), peers, np.ones((2, 1), bool))
    assert d.tolist() == [1, -1]


def test_heuristic_command():
    cmd = heuristic_command(np.array([42.0, 42.0]), np.array([1, -1]), 0.9, 10.0, [25.0, -1.0], [60.0, 1.0])
    np.testing.assert_allclose(cmd, [[32.0, 0.9], [32.0, -0.9]])
    cmd = heuristic_command(np.array([30.0]), np.array([1]), 0.9, 10.0, [25.0, -0.5], [60.0, 0.5])
    np.testing.assert_allclose(cmd, [[25.0, 0.5]])


# ----------------------------------------------------------------------- guidance_step
SCN = load_scenario("paper-collision")


def inputs(t, pos, psi, peer_pos, ref_n=0.0, v_r=42.0, w_r=0.0):
    B = pos.shape[0]
    return GuidanceInputs(t=t, pos=pos, psi=psi, peer_pos=peer_pos, peer_valid=np.ones(peer_pos.shape[:2], bool),
                          ref_pos=np.tile([ref_n, 0.0, -100.0], (B, 1)), ref_psi=np.zeros(B),
                          v_r=np.full(B, v_r), omega_r=np.full(B, w_r), f=np.tile([15.0, 0.0], (B, 1)))


def random_policy(seed=0, n=3):
    rng = np.random.default_rng(seed)
    return compile_policy(JointPolicy([PolicyTree.random(8, 3, 9, rng) for _ in range(n)]))


def test_bumpless_transfer_over_a_random_switching_sequence():
    """At every PID <-> policy switch: |Δv| <= alpha_vb dt (+ the PID's own change), and on
    PID take-over no jump at all; during PID mode only the PID's own change and the decay."""
    dt, rng = 0.02, np.random.default_rng(7)
    cfg = GuidanceConfig.from_scenario(SCN, "hybrid")
    gains = cfg.gains                                  # K_I = 0: y = P + D, mode-independent
    pol = random_policy(1, 2)
    B, T = 2, 2000
    st = init_guidance(cfg, B, np.array([0, 1]), np.full(B, 42.0), np.zeros(B))
    danger = np.zeros(B, bool)
    ref_pid, prev, prev_ref = init_pid(B), None, None
    alpha = np.array([cfg.alpha_vb, cfg.alpha_wb])
    n_switch = np.zeros(2, int)
    worst_hard = 0.0
    for k in range(T):
        t = k * dt
        danger ^= rng.random(B) < 0.05
        pos = np.stack([30 + 8 * np.sin(0.7 * t + np.arange(B)), 20 * np.cos(0.3 * t) + 5 * np.arange(B),
                        np.full(B, -100.0)], 1)
        peer = pos + np.where(danger[:, None], [3.0, 0.0, 0.0], [60.0, 0.0, 0.0])
        inp = inputs(t, pos, 0.4 * np.sin(0.5 * t + np.arange(B)), peer[:, None, :],
                     v_r=42 + 3 * np.sin(0.2 * t), w_r=0.05 * np.sin(0.23 * t))
        old = st
        st, out = guidance_step(cfg, pol, st, inp, dt)
        np.testing.assert_array_equal(out.mode, np.where(danger, mx.POLICY, mx.PID))
        ref_pid, y = pid_step(gains, ref_pid, np.stack([out.e_d, out.e_psi], 1), dt)
        ff_y = np.stack([inp.v_r, inp.omega_r], 1) + y
        cmd = np.stack([out.v_cmd, out.omega_cmd], 1)
        if prev is not None:
            dcmd, dpid = np.abs(cmd - prev), np.abs(ff_y - prev_ref)
            to_pol = (out.mode == mx.POLICY) & (old["prev_mode"] == mx.PID)
            to_pid = (out.mode == mx.PID) & (old["prev_mode"] == mx.POLICY)
            n_switch += [to_pol.sum(), to_pid.sum()]
            lim = alpha * dt + dpid + 1e-12
            assert np.all(dcmd[to_pol | to_pid] <= lim[to_pol | to_pid])
            assert np.all(dcmd[to_pid] <= 1e-12)                               # stronger: no jump
            pol_now = out.mode == mx.POLICY
            assert np.all(dcmd[pol_now] <= alpha * dt + 1e-12)
            steady = (out.mode == mx.PID) & ~to_pid
            decay = np.abs(old["mux_offset"]) * (1 - math.exp(-dt / cfg.bumpless_tau))
            assert np.all(dcmd[steady] <= (dpid + decay)[steady] + 1e-9)
            if np.any(to_pid):
                worst_hard = max(worst_hard, float(np.max(np.abs(np.clip(ff_y, cfg.lo, cfg.hi) - prev)[to_pid] - (alpha * dt + dpid)[to_pid])))
        prev, prev_ref = cmd, ff_y
    assert n_switch.min() > 40                                                 # many switches both ways
    assert worst_hard > 0.1   # a hard switch (no offset) would have broken the bound: the test can fail


def test_methods_select_their_blocks():
    pos = np.array([[15.0, 0.0, -100.0], [15.0, 3.0, -100.0]])            # 3 m apart: z = 0
    peers = pos[[1, 0]][:, None, :]
    pol = random_policy(2)
    for method, mode in (("pid", mx.PID), ("hybrid", mx.POLICY), ("decpomdp", mx.POLICY), ("heuristic", mx.HEURISTIC)):
        cfg = GuidanceConfig.from_scenario(SCN, method)
        st = init_guidance(cfg, 2, np.array([0, 2]), np.full(2, 42.0), np.zeros(2))
        st, out = guidance_step(cfg, None if method in ("pid", "heuristic") else pol, st, inputs(0.0, pos, np.zeros(2), peers), 0.02)
        assert out.z.tolist() == [0, 0] and out.s_s.tolist() == [-1, -1]
        assert out.mode.tolist() == [mode, mode], method
        assert out.alt_cmd.tolist() == [100.0, 100.0]
        if mode == mx.POLICY:
            assert out.action.tolist() == [int(pol.flat[0, 0]), int(pol.flat[2, 0])]   # roots of trees 1, 3
            bv, bw = out.action % 3 - 1, out.action // 3 - 1
            np.testing.assert_allclose(out.v_cmd, 42.0 + bv * 1.0 * 0.02)
            np.testing.assert_allclose(out.omega_cmd, bw * AWB * 0.02)
        else:
            assert out.action.tolist() == [-1, -1]
        if mode == mx.HEURISTIC:
            np.testing.assert_allclose(out.v_cmd, 32.0)
            assert out.omega_cmd[0] == -out.omega_cmd[1] != 0
    # decpomdp keeps flying the policy when the agents are safe; hybrid hands back to the PID
    safe = np.array([[15.0, 0.0, -100.0], [15.0, 40.0, -100.0]])
    for method, mode in (("decpomdp", mx.POLICY), ("hybrid", mx.PID)):
        cfg = GuidanceConfig.from_scenario(SCN, method)
        st = init_guidance(cfg, 2, np.array([0, 2]), np.full(2, 42.0), np.zeros(2))
        st, out = guidance_step(cfg, pol, st, inputs(0.0, safe, np.zeros(2), safe[[1, 0]][:, None, :]), 0.02)
        assert out.mode.tolist() == [mode, mode]


def test_policy_start_command_or_feedforward():
    """On entering policy mode the Eq. 2 integrator starts from the command in force
    (``command``, bumpless) or from the clipped feed-forward (``feedforward``)."""
    pos = np.array([[15.0, 0.0, -100.0], [15.0, 3.0, -100.0]])            # 3 m apart: z = 0, policy
    peers = pos[[1, 0]][:, None, :]
    pol = random_policy(2)
    a = np.array([int(pol.flat[0, 0]), int(pol.flat[2, 0])])
    bv, bw = a % 3 - 1, a // 3 - 1
    for start, v0, w0 in (("command", 50.0, 0.05), ("feedforward", 42.0, 0.01)):
        cfg = GuidanceConfig.from_scenario(SCN.override({"guidance.policy_start": start}), "hybrid")
        st = init_guidance(cfg, 2, np.array([0, 2]), np.full(2, 50.0), np.full(2, 0.05))
        st, out = guidance_step(cfg, pol, st, inputs(0.0, pos, np.zeros(2), peers, v_r=42.0, w_r=0.01), 0.02)
        assert out.mode.tolist() == [mx.POLICY, mx.POLICY]
        np.testing.assert_allclose(out.v_cmd, v0 + bv * 1.0 * 0.02, err_msg=start)
        np.testing.assert_allclose(out.omega_cmd, w0 + bw * AWB * 0.02, err_msg=start)


def test_pid_feed_forward_and_correction():
    # agent 10 m behind its place, heading with the reference: e_d = 10, e_psi = 0
    cfg = GuidanceConfig.from_scenario(SCN, "pid")
    st = init_guidance(cfg, 1, np.array([1]), np.array([42.0]), np.array([0.0]))
    pos, peers = np.array([[5.0, 0.0, -100.0]]), np.array([[[5.0, 40.0, -100.0]]])
    for k in range(200):                                     # 4 s: offset decays (tau 0.5 s)
        st, out = guidance_step(cfg, None, st, inputs(k * 0.02, pos, np.zeros(1), peers, v_r=42.0, w_r=0.01), 0.02)
    assert out.e_d[0] == pytest.approx(10.0)
    offset_left = math.exp(-199 * 0.02 / 0.5)                # of the initial -0.3 m/s offset
    assert out.v_cmd[0] == pytest.approx(42.0 + 0.03 * 10.0 - 0.3 * offset_left, abs=1e-6)
    assert out.omega_cmd[0] == pytest.approx(0.01 - 0.01 * offset_left, abs=1e-6)


def test_batch_equals_single_agents():
    cfg = GuidanceConfig.from_scenario(SCN, "hybrid")
    pol = random_policy(4)
    rng = np.random.default_rng(5)
    B = 3
    stB = init_guidance(cfg, B, np.arange(B), np.full(B, 42.0), np.zeros(B))
    st1 = [init_guidance(cfg, 1, np.array([i]), np.array([42.0]), np.zeros(1)) for i in range(B)]
    for k in range(150):
        pos = np.column_stack([rng.uniform(-20, 20, B), rng.uniform(-20, 20, B), np.full(B, -100.0)])
        peers = pos[:, None, :] + rng.uniform(-8, 8, (B, 2, 3))
        inp = inputs(k * 0.02, pos, rng.uniform(-3, 3, B), peers)
        stB, outB = guidance_step(cfg, pol, stB, inp, 0.02)
        for i in range(B):
            sl = lambda a: a[i:i + 1]
            one = GuidanceInputs(inp.t, sl(inp.pos), sl(inp.psi), sl(inp.peer_pos), sl(inp.peer_valid), sl(inp.ref_pos),
                                 sl(inp.ref_psi), sl(inp.v_r), sl(inp.omega_r), sl(inp.f))
            st1[i], o = guidance_step(cfg, pol, st1[i], one, 0.02)
            for name in ("v_cmd", "omega_cmd", "z", "action", "mode"):
                assert getattr(o, name)[0] == getattr(outB, name)[i], (k, i, name)
