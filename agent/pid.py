"""PID controller (paper Eq. 6), two channels ``u = [e_d, e_psi] -> y = [v, omega]``, batched.

Discrete form at the guidance period ``dt`` (docs/guidance.md):

- P: ``K_P e_k``.
- I: backward Euler ``I_k = I_{k-1} + K_I e_k dt`` with **clamping anti-windup**
  (conditional integration): the step is not taken when the output is saturated and the step
  would push it further into saturation, nor when ``integrate`` is False (another block is
  in control). So ``|I|`` never exceeds the room the limits leave by more than one step.
- D: Simulink's PID-block filtered derivative ``K_D N s / (s + N)``, discretised with
  backward Euler (unconditionally stable, also for ``N dt >= 2``):
  ``D_k = (D_{k-1} + K_D N (e_k - e_{k-1})) / (1 + N dt)``. The first call after
  :func:`init_pid` takes ``e_{k-1} = e_k`` (no derivative kick).
- Output ``y = clip(P + I + D, lo, hi)``. The guidance adds the feed-forward ``(v_r, omega_r)``
  (PAPER_NOTES §3) and passes ``lo``/``hi`` = airframe limits minus that feed-forward.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np


@dataclass(frozen=True)
class PIDGains:
    """Diagonals of K_P, K_I, K_D (v channel, omega channel) and the D-filter coefficient N."""
    kp: tuple[float, float]
    ki: tuple[float, float]
    kd: tuple[float, float]
    n: float = 100.0
    anti_windup: str = "clamp"

    @classmethod
    def from_params(cls, g) -> "PIDGains":
        """From :class:`agent.scenario.GuidanceParams`."""
        return cls((g.kp_v, g.kp_w), (g.ki_v, g.ki_w), (g.kd_v, g.kd_w), g.d_filter_n, g.anti_windup)

    @cached_property
    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(K_P, K_I, K_D)`` diagonals as read-only float arrays ``(2,)``, built once."""
        out = tuple(np.asarray(k, dtype=float) for k in (self.kp, self.ki, self.kd))
        for k in out:
            k.flags.writeable = False
        return out


@dataclass
class PIDState:
    """Eq. 6 memory: integral, previous error, filtered derivative."""
    integral: np.ndarray   # (B, 2) I term (already multiplied by K_I)
    e_prev: np.ndarray     # (B, 2)
    d: np.ndarray          # (B, 2) filtered D term
    started: np.ndarray    # (B,) bool: e_prev is meaningful


def init_pid(batch: int) -> PIDState:
    """Zero integral and derivative; the first :func:`pid_step` takes e_{k-1} = e_k."""
    z = np.zeros((batch, 2))
    return PIDState(z.copy(), z.copy(), z.copy(), np.zeros(batch, dtype=bool))


def pid_step(gains: PIDGains, state: PIDState, e, dt: float, lo=None, hi=None,
             integrate=None) -> tuple[PIDState, np.ndarray]:
    """One step of Eq. 6 (module docstring): returns the new state and ``y (B, 2)``.

    ``lo``, ``hi``: output limits ``(B, 2)`` (or broadcastable; default unlimited).
    ``integrate``: ``(B,)`` bool, False holds the integral (default: integrate everywhere).
    """
    e = np.asarray(e, dtype=float)
    kp, ki, kd = gains.arrays
    e_prev = np.where(state.started[:, None], state.e_prev, e)
    d = (state.d + kd * gains.n * (e - e_prev)) / (1.0 + gains.n * dt)
    p = kp * e
    lo = -np.inf if lo is None else lo          # broadcast against e by the operations below
    hi = np.inf if hi is None else hi
    step = ki * e * dt
    cand = state.integral + step
    if gains.anti_windup == "clamp":
        y_cand = p + cand + d
        take = ~(((y_cand > hi) & (step > 0)) | ((y_cand < lo) & (step < 0)))
    elif gains.anti_windup == "none":
        take = np.ones(e.shape, dtype=bool)
    else:
        raise ValueError(f"anti_windup must be 'clamp' or 'none', got {gains.anti_windup!r}")
    if integrate is not None:
        take &= np.asarray(integrate, dtype=bool)[:, None]
    integral = np.where(take, cand, state.integral)
    y = np.minimum(np.maximum(p + integral + d, lo), hi)      # clip(P + I + D, lo, hi)
    return PIDState(integral, e.copy(), d, np.ones(e.shape[0], dtype=bool)), y
