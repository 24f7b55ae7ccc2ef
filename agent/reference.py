"""Virtual leader (paper Sec. 2): x_r(t), psi_r(t) from v_r(t), omega_r(t), batched.

"The main reference signals x_r(t) and psi_r(t) are constructed following a model with the
same dynamics as the UAVs": the unicycle ``dN/dt = v cos psi``, ``dE/dt = v sin psi``,
``dpsi/dt = omega`` at constant altitude, integrated with RK4 (ode4) at the plant step.
"""
from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np

from .navigation import wrap_angle


@dataclass
class ReferenceState:
    """Virtual leader pose (x_r, psi_r) of Sec. 2 for a batch."""
    pos: np.ndarray   # (B, 3) NED
    psi: np.ndarray   # (B,) wrapped to (-pi, pi]


def _deriv(psi, v, w):
    """Unicycle right-hand side (Sec. 2: "the same dynamics as the UAVs")."""
    return v * np.cos(psi), v * np.sin(psi), w


def reference_step(state: ReferenceState, v, w, dt: float, v_mid=None, w_mid=None,
                   v_end=None, w_end=None) -> ReferenceState:
    """One RK4 step of the unicycle (Sec. 2 reference model).

    ``v, w`` are the inputs at the start of the step; ``*_mid`` / ``*_end`` the inputs at
    ``t + dt/2`` and ``t + dt`` (default: held at the start values).
    """
    v0, w0 = np.asarray(v, float), np.asarray(w, float)
    vm = v0 if v_mid is None else np.asarray(v_mid, float)
    wm = w0 if w_mid is None else np.asarray(w_mid, float)
    v1 = v0 if v_end is None else np.asarray(v_end, float)
    w1 = w0 if w_end is None else np.asarray(w_end, float)
    p0 = state.psi
    k1 = _deriv(p0, v0, w0)
    k2 = _deriv(p0 + 0.5 * dt * k1[2], vm, wm)
    k3 = _deriv(p0 + 0.5 * dt * k2[2], vm, wm)
    k4 = _deriv(p0 + dt * k3[2], v1, w1)
    inc = [dt / 6.0 * (a + 2 * b + 2 * c + d) for a, b, c, d in zip(k1, k2, k3, k4)]
    pos = state.pos.copy()
    pos[:, 0] += inc[0]
    pos[:, 1] += inc[1]
    return ReferenceState(pos=pos, psi=wrap_angle(p0 + inc[2]))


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
    n_, e_, p_ = float(ref.pos0[0]), float(ref.pos0[1]), float(ref.psi0)
    pos = np.empty((t.size, 3))
    psi = np.empty(t.size)
    pos[:, 2] = ref.pos0[2]
    pos[0, :2], psi[0] = (n_, e_), p_
    ends = np.cumsum(nsub)
    k = 1
    for j in range(h.size):                      # scalar RK4 (same formulas as reference_step)
        dt, (v0, vm, v1), (w0, wm, w1) = h[j], vs[j], ws[j]
        p2 = p_ + 0.5 * dt * w0
        p3 = p_ + 0.5 * dt * wm
        p4 = p_ + dt * wm
        n_ += dt / 6.0 * (v0 * math.cos(p_) + 2 * vm * math.cos(p2) + 2 * vm * math.cos(p3) + v1 * math.cos(p4))
        e_ += dt / 6.0 * (v0 * math.sin(p_) + 2 * vm * math.sin(p2) + 2 * vm * math.sin(p3) + v1 * math.sin(p4))
        p_ += dt / 6.0 * (w0 + 4 * wm + w1)
        if j + 1 == ends[k - 1]:
            pos[k, :2], psi[k] = (n_, e_), p_
            k += 1
    return ReferenceTrajectory(t=t, pos=pos, psi=wrap_angle(psi), v=ref.v_r(t), omega=ref.omega_r(t))
