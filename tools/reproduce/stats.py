"""Confidence intervals over replicates (docs/reproduce.md).

* a mean: Student t-interval, ``mean +- t_{0.975, n-1} s / sqrt(n)`` (s the sample standard
  deviation); with n = 1 or zero spread the interval is the point itself;
* a proportion (collision rate): Wilson score interval, which stays inside [0, 1] and is
  sensible at 0 of n and n of n, where the normal interval collapses.
"""
from __future__ import annotations

import math

import numpy as np
from scipy import stats


def t_interval(x, level: float = 0.95) -> tuple[float, float, float]:
    """(mean, low, high) of the finite values of ``x``; NaNs if there are none."""
    a = np.asarray(x, dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return (math.nan, math.nan, math.nan)
    m = float(a.mean())
    if a.size == 1:
        return (m, m, m)
    half = float(stats.t.ppf(0.5 + level / 2, a.size - 1) * a.std(ddof=1) / math.sqrt(a.size))
    return (m, m - half, m + half)


def wilson(k: int, n: int, level: float = 0.95) -> tuple[float, float, float]:
    """(k/n, low, high): Wilson score interval for k successes in n trials."""
    if n <= 0:
        return (math.nan, math.nan, math.nan)
    z = float(stats.norm.ppf(0.5 + level / 2))
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    # the interval contains p exactly (rounding can put centre + half a hair below p = 1)
    return (p, min(p, max(0.0, centre - half)), max(p, min(1.0, centre + half)))


def fmt_ci(ci, digits: int = 2) -> str:
    m, lo, hi = ci
    if not math.isfinite(m):
        return "n/a"
    if lo == hi:
        return f"{m:.{digits}f}"
    return f"{m:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"
