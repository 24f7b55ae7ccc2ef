"""Algorithm 1 (repaired, docs/paper.md §2): every branch, hand-computed errors, properties."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.navigation import NavInput, formation_offsets, navigate, wrap_angle

PI = math.pi
R_R, R_D, R_P = 15.0, 7.0, 5.0
F_FRONT = (15.0, 0.0)   # theta = pi/2, psi_r = 0: 15 m North of the leader; South place (-15, 0)


def nav1(pos, psi, peers=(), valid=None, ref=(0.0, 0.0), psi_r=0.0, f=F_FRONT, **kw):
    """Algorithm 1 for one agent at altitude 100 m (positions given North, East)."""
    peers = np.array([[p[0], p[1], -100.0] for p in peers], dtype=float).reshape(1, -1, 3)
    valid = np.ones((1, peers.shape[1]), bool) if valid is None else np.array([valid], bool)
    out = navigate(NavInput(np.array([[pos[0], pos[1], -100.0]]), np.array([psi]), peers, valid,
                            np.array([[ref[0], ref[1], -100.0]]), np.array([psi_r]), np.array([f]),
                            R_R, R_D, R_P, **kw))
    return int(out.z[0]), int(out.s_s[0]), float(out.e_d[0]), float(out.e_psi[0]), float(out.psi_e[0])


FAR = [(0.0, 80.0)]   # a neighbour that is heard and far from every test position


def test_line4_no_neighbour_heard_is_state_7():
    z, s_s, *_ = nav1((15.0, 0.0), 0.0, peers=[(15.0, 1.0)], valid=[False])
    assert (z, s_s) == (7, 1)
    assert nav1((15.0, 0.0), 0.0, peers=[])[0] == 7          # M = 0: N_i empty


def test_line6_collision_danger_precedes_target():
    # at its exact place (line 8 would give 3) but a neighbour 4 m away: line 6 wins
    z, s_s, e_d, e_psi, _ = nav1((15.0, 0.0), 0.0, peers=[(15.0, 4.0)])
    assert (z, s_s) == (0, -1)
    assert e_d == 0.0 and e_psi == 0.0
    assert nav1((15.0, 0.0), 0.0, peers=[(15.0, 5.0)])[0] == 0          # <= r_p is danger
    assert nav1((15.0, 0.0), 0.0, peers=[(15.0, 5.001)])[0] == 3
    # 3-D distance: 4 m East and 4 m below is 5.66 m, not danger
    out = navigate(NavInput(np.array([[15.0, 0.0, -100.0]]), np.zeros(1), np.array([[[15.0, 4.0, -96.0]]]),
                            np.ones((1, 1), bool), np.array([[0.0, 0.0, -100.0]]), np.zeros(1),
                            np.array([F_FRONT]), R_R, R_D, R_P))
    assert out.z[0] == 3


def test_line8_target_north_state_3():
    # f_d = (15 - 12, 0 - 3) = (3, -3): |f_d| = 4.243 <= 7; psi_e = atan2(-3, 3) = -pi/4
    z, s_s, e_d, e_psi, psi_e = nav1((12.0, 3.0), 0.1, peers=FAR)
    assert (z, s_s) == (3, 1)
    assert psi_e == pytest.approx(-PI / 4)
    assert e_d == pytest.approx(math.sqrt(18) * math.cos(-PI / 4 - 0.1))          # 2.7008 > 0
    assert e_psi == pytest.approx(0.25 * (-PI / 4 - 0.1) + (0.0 - 0.1))            # -0.3213


def test_line10_target_south_state_4():
    # f'_d = (-15 + 13, -2) = (-2, -2): 2.83 <= 7; f_d = (28, -2): 28.07 > 7
    z, s_s, e_d, e_psi, psi_e = nav1((-13.0, 2.0), 0.0, peers=FAR)
    assert (z, s_s) == (4, 1)
    assert e_d == pytest.approx(28.0)                    # |f_d| cos(psi_e): projection on North
    assert psi_e == pytest.approx(math.atan2(-2.0, 28.0))
    assert e_psi == pytest.approx(0.25 * math.atan2(-2.0, 28.0))


def test_line12_outside_north_state_5_and_line26_reference_only():
    # d_r = 26.9 > 15, f_d = (-10, -10) (14.1) closer than f'_d = (-40, -10); behind: e_d = -10 <= 0
    z, s_s, e_d, e_psi, psi_e = nav1((25.0, 10.0), 0.2, peers=FAR, psi_r=0.5)
    assert (z, s_s) == (5, 1)
    assert psi_e == pytest.approx(-3 * PI / 4)
    assert e_d == pytest.approx(math.sqrt(200) * math.cos(-3 * PI / 4 - 0.2))   # -11.93
    assert e_psi == pytest.approx(0.5 - 0.2)                                    # line 26


def test_line14_outside_south_state_6():
    # f_d = (40, -10) (41.2), f'_d = (10, -10) (14.1 > 7): South closer, d_r = 26.9
    z, s_s, e_d, e_psi, _ = nav1((-25.0, 10.0), 0.0, peers=FAR)
    assert (z, s_s) == (6, 1)
    assert e_d == pytest.approx(40.0)
    assert e_psi == pytest.approx(0.25 * math.atan2(-10.0, 40.0))


def test_line16_inside_north_state_1():
    # d_r = 5 < 15, f_d = (10, 0) (10 > 7), f'_d = (-20, 0)
    z, s_s, e_d, e_psi, _ = nav1((5.0, 0.0), 0.3, peers=FAR)
    assert (z, s_s) == (1, -1)
    assert e_d == pytest.approx(10 * math.cos(0.3))                 # 9.553
    assert e_psi == pytest.approx(0.25 * (0 - 0.3) + (0 - 0.3))      # -0.375


def test_line18_inside_south_state_2():
    z, s_s, e_d, e_psi, _ = nav1((-5.0, 0.0), 0.0, peers=FAR)
    assert (z, s_s) == (2, -1)
    assert e_d == pytest.approx(20.0) and e_psi == pytest.approx(0.0)


def test_line20_else_only_on_the_circle():
    # d_r == r_r exactly (neither > nor <), |f_d| = |f'_d| = 21.2 > r_d: the final else, z = 0
    z, s_s, *_ = nav1((0.0, 15.0), 0.0, peers=FAR)
    assert (z, s_s) == (0, -1)


def test_wrapped_heading_error_has_no_bias_near_pi():
    # psi_r = 3.0, psi = -3.0: the printed line 28 would give 6.0 + ...; wrapped: 6 - 2 pi = -0.283
    z, _, e_d, e_psi, psi_e = nav1((5.0, 0.0), -3.0, peers=FAR, psi_r=3.0)
    assert z == 1
    assert e_d == pytest.approx(10 * math.cos(3.0))       # -9.90: behind -> line 26
    assert e_psi == pytest.approx(6.0 - 2 * PI)
    z, _, e_d, e_psi, _ = nav1((5.0, 0.0), 3.0, peers=FAR, psi_r=-3.0, f=(15.0, 0.0))
    assert e_psi == pytest.approx(-6.0 + 2 * PI)


def test_psi_e_is_a_heading_from_north():
    # target due East of the agent: psi_e = pi/2; due South: pi (wrapped, not -pi)
    assert nav1((15.0, -10.0), 0.0, peers=FAR)[4] == pytest.approx(PI / 2)
    assert nav1((25.0, 0.0), 0.0, peers=FAR)[4] == pytest.approx(PI)


def test_comm_loss_rules_and_range():
    peers, valid = [(15.0, 40.0), (15.0, -40.0)], [True, False]
    assert nav1((15.0, 0.0), 0.0, peers=peers, valid=valid)[0] == 3                      # one heard
    assert nav1((15.0, 0.0), 0.0, peers=peers, valid=valid, comm_loss_rule="any_missing")[0] == 7
    assert nav1((15.0, 0.0), 0.0, peers=peers, valid=[True, True], comm_loss_rule="any_missing")[0] == 3
    # r_c drops a valid peer estimated out of range from N_i
    assert nav1((15.0, 0.0), 0.0, peers=[(15.0, 40.0)], r_c=30.0)[0] == 7
    # the one heard neighbour still triggers danger (why "none_heard" is the default)
    assert nav1((15.0, 0.0), 0.0, peers=[(15.0, 3.0), (15.0, -40.0)], valid=[True, False])[0] == 0


def test_formation_offsets_turn_with_the_reference():
    # heading East (psi_r = pi/2): front = East, right = South
    f = formation_offsets(np.array([0.0, PI / 2, PI]), np.full(3, PI / 2), np.full(3, 15.0))
    np.testing.assert_allclose(f, [[-15.0, 0.0], [0.0, 15.0], [15.0, 0.0]], atol=1e-12)
    # the paper's places pointing North: 1 left-behind, 2 ahead, 3 right-behind
    f = formation_offsets(np.array([5 * PI / 4, PI / 2, -PI / 4]), np.zeros(3), np.full(3, 15.0))
    h = 15 / math.sqrt(2)
    np.testing.assert_allclose(f, [[-h, -h], [15.0, 0.0], [-h, h]], atol=1e-12)


def test_wrap_angle_fixed_points():
    np.testing.assert_allclose(wrap_angle([PI, -PI, 3 * PI, 2 * PI, -0.5, 7.0]),
                               [PI, PI, PI, 0.0, -0.5, 7.0 - 2 * PI], atol=1e-12)


angles = st.floats(-1e6, 1e6, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(angles)
def test_wrap_angle_range_and_congruence(a):
    w = float(wrap_angle(a))
    assert -PI < w <= PI
    k = (a - w) / (2 * PI)
    assert abs(k - round(k)) <= 1e-9 * max(1.0, abs(a))


coord = st.floats(-1e9, 1e9, allow_nan=False)
head = st.floats(-1e3, 1e3, allow_nan=False)


@st.composite
def nav_batches(draw, max_b=5):
    B = draw(st.integers(1, max_b))
    M = draw(st.integers(0, 3))
    arr = lambda *shape, el=coord: np.array(draw(st.lists(el, min_size=int(np.prod(shape)), max_size=int(np.prod(shape)))),
                                            dtype=float).reshape(shape)
    small = st.floats(-200, 200, allow_nan=False)
    if draw(st.booleans()):   # near the formation, where the branches are dense
        pos, peers, ref = arr(B, 3, el=small), arr(B, M, 3, el=small), arr(B, 3, el=small)
    else:
        pos, peers, ref = arr(B, 3), arr(B, M, 3), arr(B, 3)
    valid = np.array(draw(st.lists(st.booleans(), min_size=B * M, max_size=B * M)), bool).reshape(B, M)
    return NavInput(pos, arr(B, el=head), peers, valid, ref, arr(B, el=head), arr(B, 2, el=small), R_R, R_D, R_P)


@settings(max_examples=150, deadline=None)
@given(nav_batches())
def test_navigation_is_finite_and_bounded(inp):
    out = navigate(inp)
    for v in (out.e_d, out.e_psi, out.psi_e, out.f_d):
        assert np.all(np.isfinite(v))
    assert np.all(np.abs(out.e_psi) <= 1.25 * PI + 1e-12)
    assert np.all((out.z >= 0) & (out.z <= 7))
    np.testing.assert_array_equal(out.s_s, np.where(out.z <= 2, -1, 1))


@settings(max_examples=80, deadline=None)
@given(nav_batches())
def test_batch_equals_single_calls(inp):
    out = navigate(inp)
    for b in range(inp.pos.shape[0]):
        one = navigate(NavInput(inp.pos[b:b + 1], inp.psi[b:b + 1], inp.peer_pos[b:b + 1], inp.peer_valid[b:b + 1],
                                inp.ref_pos[b:b + 1], inp.ref_psi[b:b + 1], inp.f[b:b + 1], R_R, R_D, R_P))
        for name in ("z", "s_s", "e_d", "e_psi", "psi_e", "f_d"):
            np.testing.assert_array_equal(getattr(one, name)[0], getattr(out, name)[b])
