"""The barrier filter's quadratic program, solved exactly: two variables, a box, K half-planes.

    minimise  |u - u0|^2   subject to   lo <= u <= hi,   a_k . u >= b_k  (k < K)

In two dimensions the optimum of a strictly convex QP has at most two active constraints, and
it is the Euclidean projection of ``u0`` onto their intersection. :func:`solve` therefore looks
at the candidates in order of cost and stops at the first that settles it:

1. ``u0`` itself, when feasible;
2. its projection on the line of one constraint it violates (a half-plane or a box edge):
   that projection is the optimum of the problem relaxed to this one constraint, so when it is
   feasible for all of them it is the optimum (the relaxation's distance is a lower bound);
3. otherwise every projection on a constraint line and every pairwise intersection of those
   lines, the feasible one nearest to ``u0`` (the exact optimum).

Tests compare it with quadprog to 1e-6. When no point satisfies every constraint it returns,
among the same candidates and the box corners, the one that maximises the smallest normalised
margin ``min_k (a_k . u - b_k) / |a_k|`` (the least violation), and says so. No allocation: the
box edges are constraint lines ``K .. K + 3`` read by :func:`_line`.

SAFETY_NOTES measured ~3 us for such a solver against 23 us for daqp and 138 us for quadprog,
which cannot be called inside a compiled kernel anyway.
"""
from __future__ import annotations

import math

import numpy as np

from ..jit import njit

EPS = 1e-9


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
    if x < lo0 - EPS or x > hi0 + EPS or y < lo1 - EPS or y > hi1 + EPS:
        return False
    for k in range(n):
        if ax[k] * x + ay[k] * y < b[k] - EPS * (1.0 + abs(b[k])):
            return False
    return True


@njit
def _score(ax, ay, b, n, lo0, lo1, hi0, hi1, u0x, u0y, x, y):
    """A candidate vertex: ``(1, squared distance to u0)`` when feasible, ``(2, its margin)``
    when only inside the box (the fallback keeps the least-violating one), else ``(0, 0)``."""
    if _feasible(ax, ay, b, n, lo0, lo1, hi0, hi1, x, y):
        return 1, (x - u0x) ** 2 + (y - u0y) ** 2
    if lo0 - EPS <= x <= hi0 + EPS and lo1 - EPS <= y <= hi1 + EPS:
        return 2, _margin(ax, ay, b, n, x, y)
    return 0, 0.0


@njit
def solve(u0x, u0y, lo0, lo1, hi0, hi1, ax, ay, b, n):
    """The QP of the module docstring with half-planes ``ax[k] u_x + ay[k] u_y >= b[k]``,
    ``k < n``: returns ``(u_x, u_y, feasible)``."""
    if _feasible(ax, ay, b, n, lo0, lo1, hi0, hi1, u0x, u0y):
        return u0x, u0y, True
    m = n + 4
    for k in range(m):                                   # 2. one violated constraint settles it?
        a1, a2, c = _line(ax, ay, b, n, k, lo0, lo1, hi0, hi1)
        nn = a1 * a1 + a2 * a2
        if nn <= 0.0 or a1 * u0x + a2 * u0y >= c:
            continue
        s = (c - a1 * u0x - a2 * u0y) / nn
        x, y = u0x + s * a1, u0y + s * a2
        if _feasible(ax, ay, b, n, lo0, lo1, hi0, hi1, x, y):
            return x, y, True
    best, bx, by = np.inf, u0x, u0y                      # 3. the exact enumeration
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
    return wx, wy, False
