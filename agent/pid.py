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

from .jit import njit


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


@njit
def clip(x: float, lo: float, hi: float) -> float:
    """``min(max(x, lo), hi)`` as numpy's minimum/maximum: NaN in, NaN out."""
    if x != x:
        return x
    return hi if x > hi else (lo if x < lo else x)


@njit
def pid_channel(kp, ki, kd, n, clamp, integral, e_prev, d_prev, started, e, dt, lo, hi, integrate):
    """One channel of Eq. 6 for one agent (module docstring): returns ``(I, D, y)``.

    ``e_prev`` is used only when ``started``; ``clamp`` selects clamping anti-windup;
    ``integrate`` False holds the integral.
    """
    ep = e_prev if started else e
    d = (d_prev + kd * n * (e - ep)) / (1.0 + n * dt)
    p = kp * e
    step = ki * e * dt
    cand = integral + step
    take = integrate
    if clamp:
        y_cand = p + cand + d
        if (y_cand > hi and step > 0) or (y_cand < lo and step < 0):
            take = False
    i_new = cand if take else integral
    return i_new, d, clip(p + i_new + d, lo, hi)


@njit
def _pid_all(kp, ki, kd, n, clamp, integral, e_prev, d, started, e, dt, lo, hi, integrate, y):
    for b in range(e.shape[0]):
        for c in range(2):
            integral[b, c], d[b, c], y[b, c] = pid_channel(
                kp[c], ki[c], kd[c], n, clamp, integral[b, c], e_prev[b, c], d[b, c], started[b],
                e[b, c], dt, lo[b, c], hi[b, c], integrate[b])
            e_prev[b, c] = e[b, c]
        started[b] = True


def anti_windup_code(name: str) -> bool:
    """``True`` for ``"clamp"``, ``False`` for ``"none"`` (anything else refused)."""
    if name not in ("clamp", "none"):
        raise ValueError(f"anti_windup must be 'clamp' or 'none', got {name!r}")
    return name == "clamp"


def pid_step(gains: PIDGains, state: PIDState, e, dt: float, lo=None, hi=None,
             integrate=None) -> tuple[PIDState, np.ndarray]:
    """One step of Eq. 6 (module docstring, :func:`pid_channel` per agent and channel):
    returns the new state and ``y (B, 2)``; ``state`` is not modified.

    ``lo``, ``hi``: output limits ``(B, 2)`` (or broadcastable; default unlimited).
    ``integrate``: ``(B,)`` bool, False holds the integral (default: integrate everywhere).
    """
    e = np.ascontiguousarray(np.asarray(e, dtype=float).reshape(-1, 2))
    B = e.shape[0]
    kp, ki, kd = gains.arrays
    lo = np.ascontiguousarray(np.broadcast_to(np.asarray(-np.inf if lo is None else lo, float), (B, 2)))
    hi = np.ascontiguousarray(np.broadcast_to(np.asarray(np.inf if hi is None else hi, float), (B, 2)))
    integ = np.ones(B, bool) if integrate is None else np.ascontiguousarray(
        np.broadcast_to(np.asarray(integrate, dtype=bool), (B,)))
    new = PIDState(state.integral.astype(float, copy=True), state.e_prev.astype(float, copy=True),
                   state.d.astype(float, copy=True), state.started.astype(bool, copy=True))
    y = np.empty((B, 2))
    _pid_all(kp, ki, kd, float(gains.n), anti_windup_code(gains.anti_windup), new.integral, new.e_prev,
             new.d, new.started, e, float(dt), lo, hi, integ, y)
    return new, y
