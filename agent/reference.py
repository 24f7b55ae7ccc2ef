"""Virtual leader (paper Sec. 2): x_r(t), psi_r(t) from v_r(t), omega_r(t), batched.

"The main reference signals x_r(t) and psi_r(t) are constructed following a model with the
same dynamics as the UAVs": the unicycle ``dN/dt = v cos psi``, ``dE/dt = v sin psi``,
``dpsi/dt = omega`` at constant altitude, integrated with RK4 (ode4) at the plant step.
"""
from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np

from .jit import njit
from .navigation import wrap_angle


@dataclass
class ReferenceState:
    """Virtual leader pose (x_r, psi_r) of Sec. 2 for a batch."""
    pos: np.ndarray   # (B, 3) NED
    psi: np.ndarray   # (B,) wrapped to (-pi, pi]


@njit
def unicycle_rk4(n, e, p, dt, v0, vm, v1, w0, wm, w1):
    """One RK4 (ode4) step of the unicycle ``n' = v cos psi, e' = v sin psi, psi' = omega``
    (Sec. 2 reference model) with the inputs at ``t``, ``t + dt/2`` and ``t + dt``; returns
    ``(n, e, psi)`` (psi unwrapped)."""
    p2 = p + 0.5 * dt * w0
    p3 = p + 0.5 * dt * wm
    p4 = p + dt * wm
    n = n + dt / 6.0 * (v0 * math.cos(p) + 2 * vm * math.cos(p2) + 2 * vm * math.cos(p3) + v1 * math.cos(p4))
    e = e + dt / 6.0 * (v0 * math.sin(p) + 2 * vm * math.sin(p2) + 2 * vm * math.sin(p3) + v1 * math.sin(p4))
    return n, e, p + dt / 6.0 * (w0 + 4 * wm + w1)


@njit
def _steps(n, e, p, h, vs, ws, ends, pos, psi):
    """:func:`unicycle_rk4` over the sub-steps ``h``; the state after sub-step ``ends[k-1] - 1``
    goes to row k of ``pos``/``psi``."""
    k = 1
    for j in range(h.size):
        n, e, p = unicycle_rk4(n, e, p, h[j], vs[j, 0], vs[j, 1], vs[j, 2], ws[j, 0], ws[j, 1], ws[j, 2])
        if j + 1 == ends[k - 1]:
            pos[k, 0], pos[k, 1], psi[k] = n, e, p
            k += 1


def reference_step(state: ReferenceState, v, w, dt: float, v_mid=None, w_mid=None,
                   v_end=None, w_end=None) -> ReferenceState:
    """One :func:`unicycle_rk4` step of every row (Sec. 2 reference model).

    ``v, w`` are the inputs at the start of the step; ``*_mid`` / ``*_end`` the inputs at
    ``t + dt/2`` and ``t + dt`` (default: held at the start values).
    """
    B = state.pos.shape[0]
    rows = lambda a, d: np.broadcast_to(np.asarray(d if a is None else a, float), (B,))
    v0, w0 = rows(v, v), rows(w, w)
    vm, wm = rows(v_mid, v0), rows(w_mid, w0)
    v1, w1 = rows(v_end, v0), rows(w_end, w0)
    pos = state.pos.astype(float, copy=True)
    p = np.empty(B)
    for b in range(B):
        pos[b, 0], pos[b, 1], p[b] = unicycle_rk4(pos[b, 0], pos[b, 1], float(state.psi[b]), float(dt), v0[b], vm[b],
                                                  v1[b], w0[b], wm[b], w1[b])
    return ReferenceState(pos=pos, psi=wrap_angle(p))


@dataclass
class ReferenceTrajectory:
    """x_r(t), psi_r(t), v_r(t), omega_r(t) on a time grid (precomputed, Sec. 2)."""
    t: np.ndarray       # (T,)
    pos: np.ndarray     # (T, 3)
    psi: np.ndarray     # (T,)
    v: np.ndarray       # (T,) v_r(t)
    omega: np.ndarray   # (T,) omega_r(t)


def reference_trajectory(scn, t_grid) -> ReferenceTrajectory:
    """x_r, psi_r on ``t_grid`` (starting at 0, increasing), RK4 with sub-steps <= ``scn.dt``."""
    t = np.asarray(t_grid, dtype=float)
    if t.ndim != 1 or t.size == 0 or t[0] != 0.0 or np.any(np.diff(t) <= 0):
        raise ValueError("reference_trajectory: t_grid must be increasing and start at 0")
    ref = scn.reference
    spans = np.diff(t)
    nsub = np.maximum(1, np.ceil(spans / scn.dt - 1e-9).astype(int))
    h = np.repeat(spans / nsub, nsub)                                  # every RK4 sub-step
    within = np.arange(h.size) - np.repeat(np.cumsum(nsub) - nsub, nsub)
    ta = np.repeat(t[:-1], nsub) + within * h
    stage_t = np.stack([ta, ta + h / 2, ta + h], axis=1)
    vs, ws = ref.v_r(stage_t), ref.omega_r(stage_t)
    pos = np.empty((t.size, 3))
    psi = np.empty(t.size)
    pos[:, 2] = ref.pos0[2]
    pos[0, :2], psi[0] = (float(ref.pos0[0]), float(ref.pos0[1])), float(ref.psi0)
    _steps(float(ref.pos0[0]), float(ref.pos0[1]), float(ref.psi0), np.ascontiguousarray(h, dtype=float),
           np.ascontiguousarray(vs, dtype=float), np.ascontiguousarray(ws, dtype=float),
           np.ascontiguousarray(np.cumsum(nsub), dtype=np.int64), pos, psi)
    return ReferenceTrajectory(t=t, pos=pos, psi=wrap_angle(psi), v=ref.v_r(t), omega=ref.omega_r(t))
