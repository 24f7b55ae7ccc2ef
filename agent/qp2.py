"""The barrier filter's quadratic program, solved exactly: two variables, a box, K half-planes.

    minimise  |u - u0|^2   subject to   lo <= u <= hi,   a_k . u >= b_k  (k < K)

In two dimensions the optimum of a strictly convex QP has at most two active constraints, and
it is the Euclidean projection of ``u0`` onto their intersection. :func:`solve` therefore
enumerates the candidates — ``u0`` itself, its projection on each constraint line (the K
half-planes and the four box edges), and the pairwise intersections of those lines — and keeps
the feasible one nearest to ``u0``: the exact optimum (tests compare it with quadprog/daqp to
1e-9). When no point satisfies every constraint it returns, among the same candidates and the
box corners, the one that maximises the smallest normalised margin
``min_k (a_k . u - b_k) / |a_k|`` (the least violation), and says so.

A few microseconds per call for the K <= 9 peers of a ten-agent fleet (SAFETY_NOTES measured
~3 us for such a solver against 23 us for daqp and 138 us for quadprog, which cannot be called
inside a compiled kernel anyway).
"""
from __future__ import annotations

import math

import numpy as np

from .jit import njit

EPS = 1e-9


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
def solve(u0x, u0y, lo0, lo1, hi0, hi1, ax, ay, b, n):
    """The QP of the module docstring with half-planes ``ax[k] u_x + ay[k] u_y >= b[k]``,
    ``k < n``: returns ``(u_x, u_y, feasible)``."""
    # every constraint as a line a . u = b (half-planes, then the box edges as a . u >= b)
    m = n + 4
    la, lb, lc = np.empty(m), np.empty(m), np.empty(m)
    for k in range(n):
        la[k], lb[k], lc[k] = ax[k], ay[k], b[k]
    la[n], lb[n], lc[n] = 1.0, 0.0, lo0
    la[n + 1], lb[n + 1], lc[n + 1] = -1.0, 0.0, -hi0
    la[n + 2], lb[n + 2], lc[n + 2] = 0.0, 1.0, lo1
    la[n + 3], lb[n + 3], lc[n + 3] = 0.0, -1.0, -hi1
    best, bx, by = np.inf, u0x, u0y
    worst_m, wx, wy = -np.inf, min(max(u0x, lo0), hi0), min(max(u0y, lo1), hi1)
    if _feasible(ax, ay, b, n, lo0, lo1, hi0, hi1, u0x, u0y):
        return u0x, u0y, True
    for k in range(m):                                   # one active constraint: projection
        nn = la[k] * la[k] + lb[k] * lb[k]
        if nn <= 0.0:
            continue
        s = (lc[k] - la[k] * u0x - lb[k] * u0y) / nn
        x, y = u0x + s * la[k], u0y + s * lb[k]
        if _feasible(ax, ay, b, n, lo0, lo1, hi0, hi1, x, y):
            f = (x - u0x) ** 2 + (y - u0y) ** 2
            if f < best:
                best, bx, by = f, x, y
        elif lo0 - EPS <= x <= hi0 + EPS and lo1 - EPS <= y <= hi1 + EPS:
            mg = _margin(ax, ay, b, n, x, y)
            if mg > worst_m:
                worst_m, wx, wy = mg, x, y
    for k in range(m):                                   # two active constraints: intersection
        for j in range(k + 1, m):
            det = la[k] * lb[j] - lb[k] * la[j]
            if abs(det) < 1e-12:
                continue
            x = (lc[k] * lb[j] - lb[k] * lc[j]) / det
            y = (la[k] * lc[j] - lc[k] * la[j]) / det
            if _feasible(ax, ay, b, n, lo0, lo1, hi0, hi1, x, y):
                f = (x - u0x) ** 2 + (y - u0y) ** 2
                if f < best:
                    best, bx, by = f, x, y
            elif lo0 - EPS <= x <= hi0 + EPS and lo1 - EPS <= y <= hi1 + EPS:
                mg = _margin(ax, ay, b, n, x, y)
                if mg > worst_m:
                    worst_m, wx, wy = mg, x, y
    if best < np.inf:
        return bx, by, True
    return wx, wy, False
