"""Formation shapes: the places of N aircraft as offsets from the virtual leader, in the
formation's own frame (right, fwd: metres to the right of and ahead of the leader's track),
centred on the leader (docs/interfaces.md, "Scenario").

A scenario gives its places one of three ways (``[formation]``, agent/scenario.py):

- ``thetas`` (the paper's): N angles on a circle of radius ``r_r`` (theta from the right-hand
  axis, counter-clockwise: ``pi / 2`` is dead ahead);
- ``offsets = [[right, fwd], ...]``: any N places;
- ``shape = "ring" | "two-rings" | "v" | "grid" | "line"`` with ``n`` and ``spacing`` (20 m by
  default, what the safe guidance wants between neighbours: more than 2 D_s, so formation
  flight raises no alert): generated here, every two places at least ``spacing`` apart.
"""
from __future__ import annotations

import math

import numpy as np

SHAPES = ("ring", "two-rings", "v", "grid", "line")
V_HALF_ANGLE = math.radians(35.0)   #: each arm of the V from the track, behind the apex
PLACE_SPACING = 20.0   #: m: neighbouring places the safe guidance wants (> 2 D_s: formation flight raises no alert)


def formation_radius(n: int, spacing: float = PLACE_SPACING, r_min: float = 15.0) -> float:
    """The radius of N places evenly on a circle at least ``spacing`` apart (and ``r_min``)."""
    return max(r_min, spacing / (2.0 * math.sin(math.pi / n))) if n > 1 else r_min


def _ring(n: int, r: float, phase: float) -> np.ndarray:
    a = phase + 2.0 * math.pi * np.arange(n) / n
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)


def shape_offsets(shape: str, n: int, spacing: float) -> np.ndarray:
    """The ``(n, 2)`` places (right, fwd) of ``shape`` (module docstring), centred on the leader."""
    if shape not in SHAPES:
        raise ValueError(f"shape {shape!r}: expected one of {', '.join(SHAPES)}")
    if n < 1 or spacing <= 0.0:
        raise ValueError(f"shape {shape!r}: needs n >= 1 and spacing > 0, got n = {n}, spacing = {spacing}")
    if shape == "ring":
        p = _ring(n, formation_radius(n, spacing), math.pi / 2)
    elif shape == "two-rings":
        # the inner ring takes the share of places its circumference allows, the outer the rest,
        # one spacing further out
        n_in = max(1, min(n - 1, int(round(n * 0.4)))) if n > 2 else n
        r_in = formation_radius(n_in, spacing)
        n_out = n - n_in
        r_out = max(r_in + spacing, formation_radius(n_out, spacing)) if n_out else 0.0
        p = _ring(n_in, r_in, math.pi / 2)
        if n_out:
            p = np.vstack([p, _ring(n_out, r_out, math.pi / 2 + math.pi / n_out)])
    elif shape == "v":
        k = (np.arange(n) + 1) // 2                      # 0 (the apex), 1, 1, 2, 2, ...
        side = np.where(np.arange(n) % 2 == 1, 1.0, -1.0)
        # places one spacing apart along each arm; across the arms the k-th pair is 2 k spacing
        # sin(35 deg) = 1.15 k spacing apart
        p = np.stack([side * k * spacing * math.sin(V_HALF_ANGLE), -k * spacing * math.cos(V_HALF_ANGLE)], axis=1)
    elif shape == "grid":
        cols = int(math.ceil(math.sqrt(n)))
        i = np.arange(n)
        p = np.stack([(i % cols) * spacing, -(i // cols) * spacing], axis=1).astype(float)
    else:                                                # line abreast
        p = np.stack([np.arange(n) * spacing, np.zeros(n)], axis=1).astype(float)
    return p - p.mean(axis=0)


def closest_pair(offsets: np.ndarray) -> tuple[int, int, float]:
    """The two places closest to each other: ``(i, j, distance)`` (``(-1, -1, inf)`` for one place)."""
    p = np.asarray(offsets, float).reshape(-1, 2)
    if p.shape[0] < 2:
        return -1, -1, math.inf
    d = np.hypot(p[:, None, 0] - p[None, :, 0], p[:, None, 1] - p[None, :, 1])
    np.fill_diagonal(d, np.inf)
    i, j = np.unravel_index(int(np.argmin(d)), d.shape)
    return int(min(i, j)), int(max(i, j)), float(d[i, j])
