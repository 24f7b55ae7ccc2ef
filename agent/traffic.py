"""Aircraft outside the fleet as the simulators fly them (a scenario's ``[[intruders]]``,
agent/scenario_specs.py ``Intruder``): straight and level lines, written once for the
in-process simulator (tools/sim/engine.py) and the world (simplant/adsb.py IntruderTraffic)."""
from __future__ import annotations

import math

import numpy as np


def intruder_rows(scn, step: float) -> np.ndarray:
    """``(K, 8)``: each intruder's position at ``t_cpa`` (3, NED), velocity (3), ``t_cpa`` and
    ADS-B period in steps of ``step`` s (the simulator's guidance steps, the world's physics
    steps); the reference taken at the first plant step at or after
    ``t_cpa`` (the plant grid ``k dt``)."""
    from .reference import reference_trajectory

    rows = []
    for x in scn.intruders:
        grid = np.arange(int(math.ceil(x.t_cpa / scn.dt - 1e-9)) + 1) * scn.dt
        k = min(int(np.searchsorted(grid, x.t_cpa)), grid.size - 1)
        ref = reference_trajectory(scn, grid[:k + 1])
        c, v = x.state(ref.pos[k], ref.psi[k])
        rows.append([*c, *v, x.t_cpa, max(1, int(round(1.0 / (x.adsb_rate * step))))])
    return np.array(rows, float).reshape(-1, 8)


def intruder_positions(rows: np.ndarray, t) -> np.ndarray:
    """``(n, K, 3)``: the intruders' true positions at times ``t (n,)``."""
    t = np.atleast_1d(np.asarray(t, float))
    dt = t[:, None] - rows[None, :, 6]
    return rows[None, :, 0:3] + rows[None, :, 3:6] * dt[..., None]
