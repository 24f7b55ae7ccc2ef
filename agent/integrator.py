"""Acceleration integrator between the policy and the multiplexer (paper Sec. 4.1.1, Eq. 2).

The policy's action gives ``a_i = [beta_v alpha_vb, beta_w alpha_wb]`` (Eq. 2, Table 4),
held constant over the step; "the acceleration a(t) is integrated before being forwarded to
the multiplexer". Exact for piecewise-constant accelerations:
``(v, omega)_{k+1} = clip((v, omega)_k + a_k dt, lo, hi)``. **Bumpless**: for an agent that
enters policy mode at this step, the integrator first takes the command in force (the last
multiplexer output) as its state (docs/paper.md §3).
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from policy_solver.formation import action_betas

from .jit import njit
from .pid import clip


def action_accelerations(action, alpha_vb: float, alpha_wb: float) -> np.ndarray:
    """Eq. 2 with Table 4 (``policy_solver.formation.action_betas``): ``(B, 2)`` accelerations.

    A negative action (no policy action in force) gives zero acceleration.
    """
    a = np.asarray(action, dtype=np.int64)
    bv, bw = action_betas(np.maximum(a, 0))
    acc = np.stack([bv * float(alpha_vb), bw * float(alpha_wb)], axis=-1).astype(float)
    return np.where((a >= 0)[..., None], acc, 0.0)


@lru_cache(maxsize=64)
def acceleration_table(alpha_vb: float, alpha_wb: float, n_actions: int) -> np.ndarray:
    """:func:`action_accelerations` of actions ``-1 .. n_actions - 1``, ``(n_actions + 1, 2)``
    read-only: row ``action + 1`` is the acceleration of ``action`` (row 0, no action: zero)."""
    table = action_accelerations(np.arange(-1, n_actions), alpha_vb, alpha_wb)
    table.flags.writeable = False
    return table


@njit
def integrator_row(v, w, av, aw, dt, lo_v, lo_w, hi_v, hi_w):
    """One Eq. 2 step for one agent: ``clip((v, omega) + a dt, lo, hi)``."""
    return clip(v + av * dt, lo_v, hi_v), clip(w + aw * dt, lo_w, hi_w)


@njit
def _integrator_all(vw, acc, dt, lo, hi, start, start_from, out):
    for b in range(vw.shape[0]):
        v, w = (start_from[b, 0], start_from[b, 1]) if start[b] else (vw[b, 0], vw[b, 1])
        out[b, 0], out[b, 1] = integrator_row(v, w, acc[b, 0], acc[b, 1], dt, lo[b, 0], lo[b, 1],
                                              hi[b, 0], hi[b, 1])


def integrator_step(vw, accel, dt: float, lo, hi, start=None, start_from=None) -> np.ndarray:
    """One step of the Eq. 2 integrator (:func:`integrator_row` per agent), ``(B, 2)``.

    ``start (B,)`` bool marks agents entering policy mode; their state is first replaced by
    ``start_from (B, 2)``, the command in force at the switch (bumpless transfer).
    """
    vw = np.ascontiguousarray(np.asarray(vw, dtype=float).reshape(-1, 2))
    B = vw.shape[0]
    rows = lambda a: np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=float), (B, 2)))
    st = np.zeros(B, bool) if start is None else np.ascontiguousarray(np.broadcast_to(np.asarray(start, bool), (B,)))
    out = np.empty((B, 2))
    _integrator_all(vw, rows(accel), float(dt), rows(lo), rows(hi), st,
                    vw if start_from is None else rows(start_from), out)
    return out
