"""Multiplexer of Fig. 5: selects the command source by mode, with bumpless transfer.

Modes: ``PID`` (s_s = +1 in the hybrid), ``POLICY`` (s_s = -1: the integrated Dec-POMDP
accelerations), ``HEURISTIC`` (the Sec. 5.3 baseline in place of the policy); ``NONE`` only
before the first step, so that whatever block starts also starts bumplessly from the
initial ``(v0, omega0)``.

Bumpless transfer (docs/paper.md §3, docs/guidance.md):

- to POLICY: the Eq. 2 integrator starts from the command in force (agent/integrator.py);
- to PID: a **decaying output offset**. At the take-over step ``offset = u_prev - (ff + y_pid)``
  with ``y_pid`` left unclipped at that step, so the command equals the one in force (no
  jump, whatever K_I is, even K_I = 0); the offset then decays as ``exp(-t / bumpless_tau)``
  (``bumpless_tau = 0`` disables it: a hard switch). Afterwards the PID's limits are the
  airframe limits less ``ff + offset``, so the command is ``clip(ff + PID + offset)``, moves
  only with the PID's own change and the decay, and the anti-windup sees the true saturation.
- to HEURISTIC: no smoothing; the baseline steps to its fixed command as the paper describes.
"""
from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np

from .jit import njit
from .pid import clip

NONE, PID, POLICY, HEURISTIC = -1, 0, 1, 2


@dataclass
class MuxState:
    """Multiplexer memory for bumpless transfer (module docstring)."""
    prev_cmd: np.ndarray    # (B, 2) (v, omega) output at the previous step
    prev_mode: np.ndarray   # (B,) int mode at the previous step (NONE at start)
    offset: np.ndarray      # (B, 2) PID take-over offset in force (0 outside PID mode)


def init_mux(v0, omega0) -> MuxState:
    """Command in force = the initial (v0, omega0); mode NONE so any block starts bumplessly."""
    cmd = np.stack([np.asarray(v0, float).reshape(-1), np.asarray(omega0, float).reshape(-1)], axis=-1)
    return MuxState(cmd, np.full(cmd.shape[0], NONE, np.int64), np.zeros_like(cmd))


METHODS = ("hybrid", "pid", "heuristic", "decpomdp", "safe")


def method_code(method: str) -> int:
    """Index of ``method`` in :data:`METHODS` (anything else refused)."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    return METHODS.index(method)


@njit
def mode_row(method: int, s_s: int) -> int:
    """Mode of one agent: hybrid follows s_s (Sec. 4.3); pid never leaves PID; decpomdp ([17])
    always runs the policy; heuristic replaces the policy by the Sec. 5.3 heuristic; safe flies
    the PID block on the look-ahead errors (the encounter advisories and the barrier filter act
    after the multiplexer, docs/safety.md)."""
    if method == 1 or method == 4:
        return PID
    if method == 3:
        return POLICY
    if s_s < 0:
        return POLICY if method == 0 else HEURISTIC
    return PID


@njit
def decay(offset: float, dt: float, tau: float) -> float:
    """The PID offset for this step before any take-over: ``offset * exp(-dt / tau)``
    (0 when ``tau <= 0``)."""
    return offset * math.exp(-dt / tau) if tau > 0 else 0.0


@njit
def multiplex_channel(mode, prev_mode, prev_cmd, ff, y_pid, offset, policy_cmd, heuristic_cmd, lo, hi, tau):
    """One channel (v or omega) of the Fig. 5 multiplexer for one agent (module docstring):
    returns ``(command, offset kept for the next step)``.

    ``ff`` is the feed-forward, ``y_pid`` the PID correction (computed with limits
    ``lo - ff - offset``, ``hi - ff - offset``), ``offset`` the decayed offset (:func:`decay`).
    At a take-over to PID ``offset = u_prev - (ff + y_pid)``: no jump.
    """
    if mode == PID:
        if tau > 0 and prev_mode != PID:
            offset = prev_cmd - (ff + y_pid)
        return clip(ff + y_pid + offset, lo, hi), offset       # clip(ff + PID + offset)
    return (policy_cmd if mode == POLICY else heuristic_cmd), 0.0
