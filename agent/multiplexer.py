"""Multiplexer of Fig. 5: selects the command source by mode, with bumpless transfer.

Modes: ``PID`` (s_s = +1 in the hybrid), ``POLICY`` (s_s = -1: the integrated Dec-POMDP
accelerations), ``HEURISTIC`` (the Sec. 5.3 baseline in place of the policy); ``NONE`` only
before the first step, so that whatever block starts also starts bumplessly from the
initial ``(v0, omega0)``.

Bumpless transfer (PAPER_NOTES §3, docs/guidance.md):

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

import numpy as np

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


def select_mode(method: str, s_s) -> np.ndarray:
    """Mode per agent: hybrid follows s_s (Sec. 4.3); pid never leaves PID; decpomdp ([17])
    always runs the policy; heuristic replaces the policy by the Sec. 5.3 heuristic."""
    s_s = np.asarray(s_s)
    if method == "hybrid":
        return np.where(s_s < 0, POLICY, PID).astype(np.int64, copy=False)
    if method == "pid":
        return np.full(s_s.shape, PID, np.int64)
    if method == "decpomdp":
        return np.full(s_s.shape, POLICY, np.int64)
    if method == "heuristic":
        return np.where(s_s < 0, HEURISTIC, PID).astype(np.int64, copy=False)
    raise ValueError(f"method must be hybrid, pid, heuristic or decpomdp, got {method!r}")


def decayed_offset(mux: MuxState, dt: float, tau: float) -> np.ndarray:
    """The PID offset for this step before any take-over: ``offset * exp(-dt / tau)``."""
    if tau <= 0:
        return np.zeros_like(mux.offset)
    return mux.offset * np.exp(-dt / tau)


def multiplex(mux: MuxState, mode, ff, y_pid, offset, policy_cmd, heuristic_cmd, lo, hi,
              tau: float) -> tuple[MuxState, np.ndarray]:
    """Select ``(v, omega)`` by mode (Fig. 5 multiplexer) and update the transfer state.

    ``ff`` is the feed-forward ``(v_r, omega_r)``, ``y_pid`` the PID correction (computed with
    limits ``lo - ff - offset``, ``hi - ff - offset``), ``offset`` from :func:`decayed_offset`.
    """
    mode = np.asarray(mode, dtype=np.int64)
    pid_mode = mode == PID
    takeover = pid_mode & (mux.prev_mode != PID)
    if tau > 0:
        offset = np.where(takeover[:, None], mux.prev_cmd - (ff + y_pid), offset)
    pid_cmd = np.minimum(np.maximum(ff + y_pid + offset, lo), hi)    # clip(ff + PID + offset)
    cmd = np.where(pid_mode[:, None], pid_cmd,
                   np.where((mode == POLICY)[:, None], policy_cmd, heuristic_cmd))
    new = MuxState(cmd, mode.copy(), np.where(pid_mode[:, None], offset, 0.0))
    return new, cmd
