"""The barrier filter's quadratic program, solved exactly: two variables, a box, K half-planes.

    minimise  |u - u0|^2   subject to   lo <= u <= hi,   a_k . u >= b_k  (k < K)

:func:`solve` is the incremental randomised algorithm of Seidel (1991) and Welzl, in the form of
RVO2's ``linearProgram2`` / ``linearProgram1`` (van den Berg et al., "Reciprocal n-body
collision avoidance", 2011) with the airframe's box in place of RVO2's speed circle:

1. the optimum of the box alone is ``u0`` clamped to it;
2. the half-planes are added one at a time in a fixed pseudo-random order (:func:`_perm`); one
   that the current optimum satisfies changes nothing; one that it violates holds the new
   optimum on its line, which is then the 1-D problem "the point of that line nearest ``u0``
   within the box and the half-planes added before" (an interval of the line's parameter,
   :func:`_interval`). A half-plane added at step ``i`` changes the optimum with probability at
   most ``2 / i`` over the orders, so the expected cost is O(K) (the enumeration is O(K^2)
   pairs, each checked against K constraints);
3. when an interval is empty no point satisfies every constraint: :func:`_least_violation`
   (RVO2's ``linearProgram3``) returns the point of the box that maximises the smallest
   normalised margin ``min_k (a_k . u - b_k) / |a_k|``, the least violation, and the flag
   ``feasible`` is False. That is the linear program "maximise t s.t. a^_k . u - t >= b^_k, u in
   the box", solved by the same incremental scheme one dimension up: when a half-plane is
   violated by more than the current worst one, the new optimum has it as the worst, and
   maximising its margin subject to every earlier margin being no smaller is a 2-D linear
   program over the box and the "bisector" half-planes ``(a^_j - a^_k) . u >= b^_j - b^_k``.

The result is written with the closed form of its active constraints (the projection of
``u0`` on one line, or the intersection of two), the same arithmetic as the enumeration
:func:`solve_enumerate`, which is kept as the test oracle. Tolerances: a constraint counts as
met within ``TOL (|a_kx| + |a_ky| + |b_k|)`` (:func:`_slack`: a few thousand times the round-off
of ``a_k . u - b_k``, and unchanged by scaling a row, so that a point accepted within it is
within ~1e-11 of the exact one for a line that passes near the box); two lines whose directions
differ by less than 1e-12 rad count as parallel. No allocation: the box edges are constraint lines
``K .. K + 3`` read by :func:`_line`, and the order is a hash, not an array. Rows with a zero
normal and ``b_k = -inf`` (the filter's unconstrained pairs) are always met.
"""
from __future__ import annotations

import math

import numpy as np

from ..jit import njit

TOL = 1e-12           # relative tolerance of a constraint (_slack)
PARALLEL2 = 1e-24     # (sin of the angle between two lines)^2 below which they are parallel


@njit
def _line(ax, ay, b, n, k, lo0, lo1, hi0, hi1):
    """Constraint line ``k`` as ``(a_x, a_y, c)`` of ``a . u >= c``: the half-planes, then the
    box edges ``u_x >= lo0``, ``-u_x >= -hi0``, ``u_y >= lo1``, ``-u_y >= -hi1``."""
    if k < n:
        return ax[k], ay[k], b[k]
    k -= n
    if k == 0:
        return 1.0, 0.0, lo0
    if k == 1:
        return -1.0, 0.0, -hi0
    if k == 2:
        return 0.0, 1.0, lo1
    return 0.0, -1.0, -hi1


@njit
def _slack(a1, a2, c):
    """How far ``a . u >= c`` may be missed and still count as met (module docstring)."""
    return TOL * (abs(a1) + abs(a2) + abs(c))


# ------------------------------------------------------------------ the incremental solver
@njit
def _bits(n):
    """The smallest m with 2**m >= n."""
    m = 0
    while (1 << m) < n:
        m += 1
    return m


@njit
def _perm(i, n, m):
    """Position ``i`` of the processing order -> constraint index: a fixed pseudo-random
    permutation of ``range(n)`` (``m = _bits(n)``). Two odd multiplications and a xor-shift
    are bijections of the m-bit integers; walking the cycle until the value is below ``n``
    restricts that bijection to ``range(n)`` (cycle walking; on average under 2 rounds)."""
    mask = (1 << m) - 1
    h = (m + 1) // 2
    x = i
    while True:
        x = (x * 0x9E3779B1 + 0x7F4A7C15) & mask
        x ^= x >> h
        x = (x * 0x85EBCA6B + 0x2545F491) & mask
        if x < n:
            return x


@njit
def _point(u0x, u0y, ax, ay, b, n, lo0, lo1, hi0, hi1, k1, k2):
    """The point whose active constraints are lines ``k1`` and ``k2`` (-1: none): ``u0``,
    its projection on line ``k1``, or the intersection of both, in the enumeration's
    arithmetic. ``ok`` False when the two lines are parallel within round-off."""
    if k1 < 0:
        return True, u0x, u0y
    a1, a2, c = _line(ax, ay, b, n, k1, lo0, lo1, hi0, hi1)
    if k2 < 0:
        s = (c - a1 * u0x - a2 * u0y) / (a1 * a1 + a2 * a2)
        return True, u0x + s * a1, u0y + s * a2
    b1, b2, d = _line(ax, ay, b, n, k2, lo0, lo1, hi0, hi1)
    det = a1 * b2 - a2 * b1
    if abs(det) < 1e-12:
        return False, u0x, u0y
    return True, (c * b2 - a2 * d) / det, (a1 * d - c * b1) / det


@njit
def _interval(px, py, dx, dy, ax, ay, b, n, m, upto, lo0, lo1, hi0, hi1, bis, c1, c2, cd):
    """The parameter interval of the line ``p + t d`` (``|d| = 1``) within the box and the
    constraints at positions ``< upto`` of the order (RVO2's linearProgram1): the half-planes,
    or with ``bis`` their bisectors against the normalised row ``(c1, c2, cd)`` (module
    docstring, 3.). Returns ``(tl, jl, tr, jr, rl, rr)``: the exact bounds with the line index
    that sets each (-1: none), and the bounds of the constraints relaxed by their tolerance
    (the interval is empty when ``rl > rr``)."""
    tl, tr, rl, rr = -np.inf, np.inf, -np.inf, np.inf
    jl, jr = -1, -1
    for q in range(4 + upto):
        if q < 4:
            j = n + q
            g1, g2, h = _line(ax, ay, b, n, j, lo0, lo1, hi0, hi1)
            slack = _slack(g1, g2, h)
        else:
            j = _perm(q - 4, n, m)
            g1, g2, h = ax[j], ay[j], b[j]
            if g1 == 0.0 and g2 == 0.0:
                continue                       # a row without a normal (met, or ignored: solve)
            if bis:
                w = 1.0 / math.sqrt(g1 * g1 + g2 * g2)
                g1, g2, h = g1 * w - c1, g2 * w - c2, h * w - cd
                if g1 * g1 + g2 * g2 <= PARALLEL2:
                    continue                   # the same normal: no bisector (module docstring)
            slack = _slack(g1, g2, h)
        den = g1 * dx + g2 * dy                # g . (p + t d) >= h  <=>  den t >= num
        num = h - g1 * px - g2 * py
        if den * den <= PARALLEL2 * (g1 * g1 + g2 * g2):
            if num > slack:                    # parallel and violated all along the line
                return np.inf, -1, -np.inf, -1, np.inf, -np.inf
            continue
        t, r = num / den, (num - slack) / den
        if den > 0.0:
            if t > tl:
                tl, jl = t, j
            rl = max(rl, r)
        else:
            if t < tr:
                tr, jr = t, j
            rr = min(rr, r)
    return tl, jl, tr, jr, rl, rr


@njit
def _qp_step(u0x, u0y, ax, ay, b, n, m, i, k, lo0, lo1, hi0, hi1):
    """Seidel's 1-D step: the point of line ``k`` nearest ``u0`` within the box and the
    half-planes at positions ``< i``: ``(ok, x, y)``; ``ok`` False when there is none."""
    a1, a2, c = ax[k], ay[k], b[k]
    nn = a1 * a1 + a2 * a2
    r = math.sqrt(nn)
    dx, dy = -a2 / r, a1 / r
    px, py = a1 * c / nn, a2 * c / nn
    tl, jl, tr, jr, rl, rr = _interval(px, py, dx, dy, ax, ay, b, n, m, i, lo0, lo1, hi0, hi1,
                                       False, 0.0, 0.0, 0.0)
    if rl > rr:
        return False, u0x, u0y
    if tl > tr:                                # empty only within the tolerances
        t = min(max(0.5 * (tl + tr), rl), rr)
        return True, px + t * dx, py + t * dy
    t0 = (u0x - px) * dx + (u0y - py) * dy
    j = -1
    if t0 < tl:
        t0, j = tl, jl
    elif t0 > tr:
        t0, j = tr, jr
    ok, x, y = _point(u0x, u0y, ax, ay, b, n, lo0, lo1, hi0, hi1, k, j)
    if ok:
        return True, x, y
    return True, px + t0 * dx, py + t0 * dy


@njit
def _lp_step(ax, ay, b, n, m, i, c1, c2, cd, lo0, lo1, hi0, hi1):
    """The 2-D linear program of the fallback (module docstring, 3.; RVO2's linearProgram2 with
    ``directionOpt``): maximise ``(c1, c2) . u`` over the box and the bisectors of the rows at
    positions ``< i`` against the normalised row ``(c1, c2, cd)``. ``ok`` False only through
    round-off (the program is feasible in exact arithmetic)."""
    x = hi0 if c1 >= 0.0 else lo0             # the box alone: its best corner
    y = hi1 if c2 >= 0.0 else lo1
    for l in range(i):
        j = _perm(l, n, m)
        g1, g2, h = ax[j], ay[j], b[j]
        if g1 == 0.0 and g2 == 0.0:
            continue
        w = 1.0 / math.sqrt(g1 * g1 + g2 * g2)
        g1, g2, h = g1 * w - c1, g2 * w - c2, h * w - cd
        gg = g1 * g1 + g2 * g2
        if gg <= PARALLEL2 or g1 * x + g2 * y >= h - _slack(g1, g2, h):
            continue
        r = math.sqrt(gg)
        dx, dy = -g2 / r, g1 / r
        px, py = g1 * h / gg, g2 * h / gg
        tl, _, tr, _, rl, rr = _interval(px, py, dx, dy, ax, ay, b, n, m, l, lo0, lo1, hi0, hi1,
                                         True, c1, c2, cd)
        if rl > rr:
            return False, x, y
        if tl > tr:
            t = min(max(0.5 * (tl + tr), rl), rr)
        else:
            t = tr if c1 * dx + c2 * dy >= 0.0 else tl
        x, y = px + t * dx, py + t * dy
    return True, x, y


@njit
def _least_violation(ax, ay, b, n, m, start, x, y, worst, lo0, lo1, hi0, hi1):
    """RVO2's linearProgram3 over the box: from ``(x, y)``, whose smallest margin over the rows
    at positions ``< start`` is at least ``worst``, the point of the box maximising the
    smallest normalised margin over all rows (module docstring, 3.)."""
    for i in range(start, n):
        k = _perm(i, n, m)
        nn = ax[k] * ax[k] + ay[k] * ay[k]
        if nn == 0.0:
            continue                           # rows without a normal have no margin (as _margin)
        w = 1.0 / math.sqrt(nn)
        c1, c2, cd = ax[k] * w, ay[k] * w, b[k] * w
        if c1 * x + c2 * y - cd >= worst:
            continue
        ok, x2, y2 = _lp_step(ax, ay, b, n, m, i, c1, c2, cd, lo0, lo1, hi0, hi1)
        if ok:                                 # else round-off: keep the point (as RVO2 does)
            x, y = x2, y2
        worst = c1 * x + c2 * y - cd
    return x, y, False


@njit
def solve(u0x, u0y, lo0, lo1, hi0, hi1, ax, ay, b, n):
    """The QP of the module docstring with half-planes ``ax[k] u_x + ay[k] u_y >= b[k]``,
    ``k < n``: returns ``(u_x, u_y, feasible)`` (Seidel's algorithm; when infeasible, the
    point of the box with the largest smallest normalised margin)."""
    m = _bits(n)
    ex = n if u0x < lo0 else (n + 1 if u0x > hi0 else -1)        # 1. the box alone
    ey = n + 2 if u0y < lo1 else (n + 3 if u0y > hi1 else -1)
    if ex < 0:
        ex, ey = ey, -1
    _, x, y = _point(u0x, u0y, ax, ay, b, n, lo0, lo1, hi0, hi1, ex, ey)
    impossible = False
    for i in range(n):                                           # 2. the half-planes
        k = _perm(i, n, m)
        if ax[k] * x + ay[k] * y >= b[k] - _slack(ax[k], ay[k], b[k]):
            continue
        if ax[k] == 0.0 and ay[k] == 0.0:
            impossible = True                  # 0 >= b > 0: no point meets it; the rest decide u
            continue
        ok, x2, y2 = _qp_step(u0x, u0y, ax, ay, b, n, m, i, k, lo0, lo1, hi0, hi1)
        if not ok:                                               # 3. least violation
            return _least_violation(ax, ay, b, n, m, i, x, y, 0.0, lo0, lo1, hi0, hi1)
        x, y = x2, y2
    if impossible:
        return _least_violation(ax, ay, b, n, m, 0, x, y, np.inf, lo0, lo1, hi0, hi1)
    return x, y, True


# ------------------------------------------------------------- the enumeration (test oracle)
@njit
def _margin(ax, ay, b, n, x, y):
    """Smallest normalised margin of ``(x, y)`` over the half-planes (inf when none)."""
    m = np.inf
    for k in range(n):
        nrm = math.hypot(ax[k], ay[k])
        if nrm > 0.0:
            s = (ax[k] * x + ay[k] * y - b[k]) / nrm
            if s < m:
                m = s
    return m


@njit
def _feasible(ax, ay, b, n, lo0, lo1, hi0, hi1, x, y):
    if not _in_box(lo0, lo1, hi0, hi1, x, y):
        return False
    for k in range(n):
        if ax[k] * x + ay[k] * y < b[k] - _slack(ax[k], ay[k], b[k]):
            return False
    return True


@njit
def _in_box(lo0, lo1, hi0, hi1, x, y):
    return (x >= lo0 - _slack(1.0, 0.0, lo0) and x <= hi0 + _slack(1.0, 0.0, hi0)
            and y >= lo1 - _slack(1.0, 0.0, lo1) and y <= hi1 + _slack(1.0, 0.0, hi1))


@njit
def _score(ax, ay, b, n, lo0, lo1, hi0, hi1, u0x, u0y, x, y):
    """A candidate vertex: ``(1, squared distance to u0)`` when feasible, ``(2, its margin)``
    when only inside the box (the fallback keeps the least-violating one), else ``(0, 0)``."""
    if _feasible(ax, ay, b, n, lo0, lo1, hi0, hi1, x, y):
        return 1, (x - u0x) ** 2 + (y - u0y) ** 2
    if _in_box(lo0, lo1, hi0, hi1, x, y):
        return 2, _margin(ax, ay, b, n, x, y)
    return 0, 0.0


@njit
def _unit(ax, ay, b, k):
    nrm = math.hypot(ax[k], ay[k])
    return ax[k] / nrm, ay[k] / nrm, b[k] / nrm


@njit
def _least_violation_enumerate(ax, ay, b, n, lo0, lo1, hi0, hi1, wm, wx, wy):
    """The vertices of the least-violation LP (module docstring, 3.) that are not vertices of
    the constraint lines: a box edge on which two margins are equal, and the points where three
    are. The best of them and ``(wm, wx, wy)`` (the best so far) by smallest margin."""
    for i in range(n):
        if ax[i] == 0.0 and ay[i] == 0.0:
            continue
        p1, p2, pd = _unit(ax, ay, b, i)
        for j in range(i + 1, n):
            if ax[j] == 0.0 and ay[j] == 0.0:
                continue
            q1, q2, qd = _unit(ax, ay, b, j)
            g1, g2, h = p1 - q1, p2 - q2, pd - qd          # margin_i = margin_j
            for e in range(4):                              # ... on a box edge
                if e < 2:
                    x = lo0 if e == 0 else hi0
                    if abs(g2) < 1e-12:
                        continue
                    y = (h - g1 * x) / g2
                else:
                    y = lo1 if e == 2 else hi1
                    if abs(g1) < 1e-12:
                        continue
                    x = (h - g2 * y) / g1
                if _in_box(lo0, lo1, hi0, hi1, x, y):
                    v = _margin(ax, ay, b, n, x, y)
                    if v > wm:
                        wm, wx, wy = v, x, y
            for l in range(j + 1, n):                       # ... and = margin_l
                if ax[l] == 0.0 and ay[l] == 0.0:
                    continue
                r1, r2, rd = _unit(ax, ay, b, l)
                f1, f2, f = p1 - r1, p2 - r2, pd - rd
                det = g1 * f2 - g2 * f1
                if abs(det) < 1e-12:
                    continue
                x, y = (h * f2 - g2 * f) / det, (g1 * f - h * f1) / det
                if _in_box(lo0, lo1, hi0, hi1, x, y):
                    v = _margin(ax, ay, b, n, x, y)
                    if v > wm:
                        wm, wx, wy = v, x, y
    return wm, wx, wy


@njit
def solve_enumerate(u0x, u0y, lo0, lo1, hi0, hi1, ax, ay, b, n):
    """The same QP by enumeration, O(K^2) candidates each checked in O(K) (the test oracle of
    :func:`solve`): in two dimensions the optimum of a strictly convex QP has at most two
    active constraints and is the projection of ``u0`` onto their intersection, so it is
    the feasible candidate nearest ``u0`` among ``u0``, its projections on every constraint
    line and the pairwise intersections of those lines. When none is feasible: the point of
    the box with the largest smallest normalised margin, among those candidates and the other
    vertices of that linear program (O(K^4), :func:`_least_violation_enumerate`)."""
    if _feasible(ax, ay, b, n, lo0, lo1, hi0, hi1, u0x, u0y):
        return u0x, u0y, True
    m = n + 4
    for k in range(m):                                   # one violated constraint settles it?
        a1, a2, c = _line(ax, ay, b, n, k, lo0, lo1, hi0, hi1)
        nn = a1 * a1 + a2 * a2
        if nn <= 0.0 or a1 * u0x + a2 * u0y >= c:
            continue
        s = (c - a1 * u0x - a2 * u0y) / nn
        x, y = u0x + s * a1, u0y + s * a2
        if _feasible(ax, ay, b, n, lo0, lo1, hi0, hi1, x, y):
            return x, y, True
    best, bx, by = np.inf, u0x, u0y                      # the exact enumeration
    worst_m, wx, wy = -np.inf, min(max(u0x, lo0), hi0), min(max(u0y, lo1), hi1)
    for k in range(m):                                   # one active constraint: projection
        a1, a2, c = _line(ax, ay, b, n, k, lo0, lo1, hi0, hi1)
        nn = a1 * a1 + a2 * a2
        if nn <= 0.0:
            continue
        s = (c - a1 * u0x - a2 * u0y) / nn
        x, y = u0x + s * a1, u0y + s * a2
        kind, val = _score(ax, ay, b, n, lo0, lo1, hi0, hi1, u0x, u0y, x, y)
        if kind == 1 and val < best:
            best, bx, by = val, x, y
        elif kind == 2 and val > worst_m:
            worst_m, wx, wy = val, x, y
    for k in range(m):                                   # two active constraints: intersection
        a1, a2, c = _line(ax, ay, b, n, k, lo0, lo1, hi0, hi1)
        for j in range(k + 1, m):
            b1, b2, d = _line(ax, ay, b, n, j, lo0, lo1, hi0, hi1)
            det = a1 * b2 - a2 * b1
            if abs(det) < 1e-12:
                continue
            x = (c * b2 - a2 * d) / det
            y = (a1 * d - c * b1) / det
            kind, val = _score(ax, ay, b, n, lo0, lo1, hi0, hi1, u0x, u0y, x, y)
            if kind == 1 and val < best:
                best, bx, by = val, x, y
            elif kind == 2 and val > worst_m:
                worst_m, wx, wy = val, x, y
    if best < np.inf:
        return bx, by, True
    worst_m, wx, wy = _least_violation_enumerate(ax, ay, b, n, lo0, lo1, hi0, hi1, worst_m, wx, wy)
    return wx, wy, False
