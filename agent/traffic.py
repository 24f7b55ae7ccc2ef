"""Aircraft outside the fleet as the simulators fly them (a scenario's ``[[intruders]]``,
agent/scenario_specs.py ``Intruder``): level, on a straight line or a constant turn (an orbit),
written once for the in-process simulator (tools/sim/engine.py, tools/sim/network.py) and the
world (simplant/adsb.py IntruderTraffic).

A row (:func:`intruder_rows`): position ``c`` (3, NED) and velocity ``v`` (3) at ``t_cpa``,
``t_cpa``, the ADS-B period in steps and the turn rate ``w`` (rad/s, + to the right). At
``tau = t - t_cpa`` the velocity is ``v`` turned by ``w tau`` and the position
``c + (sin(w tau) v_N - (1 - cos(w tau)) v_E, (1 - cos(w tau)) v_N + sin(w tau) v_E) / w``
(``c + v tau`` when ``w = 0``)."""
from __future__ import annotations

import math

import numpy as np

from .jit import njit

ROW = 9       #: columns of an intruder row
TURN_GAP = 3.0    #: s: two ADS-B reports further apart than this give no turn rate


@njit
def turn_arc(pn, pe, vn, ve, w, tau):
    """A level constant turn (module docstring) from ``(p, v)`` (NE) over ``tau`` at ``w`` rad/s:
    ``(pn, pe, vn, ve)``; a straight line when ``|w| < 1e-9``."""
    if abs(w) < 1e-9:
        return pn + vn * tau, pe + ve * tau, vn, ve
    s, c = math.sin(w * tau), math.cos(w * tau)
    return pn + (s * vn - (1.0 - c) * ve) / w, pe + ((1.0 - c) * vn + s * ve) / w, c * vn - s * ve, s * vn + c * ve


@njit
def intruder_state(row, t, out):
    """One intruder's true state at ``t``: ``out[0:3]`` position, ``out[3:6]`` velocity (NED)."""
    tau = t - row[6]
    out[0], out[1], out[3], out[4] = turn_arc(row[0], row[1], row[3], row[4], row[8], tau)
    out[2] = row[2] + row[5] * tau
    out[5] = row[5]


def intruder_rows(scn, step: float) -> np.ndarray:
    """``(K, ROW)``: each intruder's position at ``t_cpa`` (3, NED), velocity (3), ``t_cpa``,
    ADS-B period in steps of ``step`` s (the simulator's guidance steps, the world's physics
    steps) and turn rate (rad/s); the reference taken at the first plant step at or after
    ``t_cpa`` (the plant grid ``k dt``)."""
    from .reference import reference_trajectory

    rows = []
    for x in scn.intruders:
        grid = np.arange(int(math.ceil(x.t_cpa / scn.dt - 1e-9)) + 1) * scn.dt
        k = min(int(np.searchsorted(grid, x.t_cpa)), grid.size - 1)
        ref = reference_trajectory(scn, grid[:k + 1])
        c, v = x.state(ref.pos[k], ref.psi[k])
        rows.append([*c, *v, x.t_cpa, max(1, int(round(1.0 / (x.adsb_rate * step)))), math.radians(x.turn)])
    return np.array(rows, float).reshape(-1, ROW)


def intruder_states(rows: np.ndarray, t) -> np.ndarray:
    """``(n, K, 6)``: the intruders' true positions and velocities (NED) at times ``t (n,)``."""
    t = np.atleast_1d(np.asarray(t, float))
    out = np.empty((t.size, rows.shape[0], 6))
    for q in range(rows.shape[0]):
        for k in range(t.size):
            intruder_state(rows[q], float(t[k]), out[k, q])
    return out


def intruder_positions(rows: np.ndarray, t) -> np.ndarray:
    """``(n, K, 3)``: the intruders' true positions at times ``t (n,)``."""
    t = np.atleast_1d(np.asarray(t, float))
    if rows.shape[0] and np.all(rows[:, 8] == 0.0):          # straight lines: in one expression
        dt = t[:, None] - rows[None, :, 6]
        return rows[None, :, 0:3] + rows[None, :, 3:6] * dt[..., None]
    return intruder_states(rows, t)[..., 0:3]


@njit
def turn_rate(vn0, ve0, t0, vn, ve, t):
    """The turn rate (rad/s, + to the right) between two velocity reports of one aircraft at
    ``t0 < t``; 0 when they are more than :data:`TURN_GAP` apart or either is near hover."""
    dt = t - t0
    if not (0.0 < dt <= TURN_GAP) or vn0 * vn0 + ve0 * ve0 < 1.0 or vn * vn + ve * ve < 1.0:
        return 0.0
    d = math.atan2(ve, vn) - math.atan2(ve0, vn0)
    d = (d + math.pi) % (2.0 * math.pi) - math.pi
    return d / dt

