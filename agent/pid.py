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
  (docs/paper.md §3) and passes ``lo``/``hi`` = airframe limits minus that feed-forward.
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
    def from_params(cls, g, n: float | None = None, anti_windup: str | None = None) -> "PIDGains":
        """From :class:`agent.scenario.GuidanceParams` (or any object with the six gains, e.g.
        :class:`agent.scenario.TrackingSpec`, then ``n`` and ``anti_windup`` given)."""
        return cls((g.kp_v, g.kp_w), (g.ki_v, g.ki_w), (g.kd_v, g.kd_w), g.d_filter_n if n is None else n,
                   g.anti_windup if anti_windup is None else anti_windup)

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
def pid_channel(c, ch, st, e, dt, lo, hi, integrate):
    """Channel ``ch`` (0: v from e_d, 1: omega from e_psi) of Eq. 6 for one agent (module
    docstring): gains from the configuration ``c`` (:data:`agent.records.CONFIG`), memory in
    the agent's state ``st`` (:data:`~agent.records.STATE`: ``pid_i``, ``pid_d`` updated,
    ``pid_e`` / ``pid_started`` read); returns ``y = clip(P + I + D, lo, hi)``.
    ``integrate`` False holds the integral.
    """
    if ch == 0:
        kp, ki, kd = c.kp_v, c.ki_v, c.kd_v
    else:
        kp, ki, kd = c.kp_w, c.ki_w, c.kd_w
    n = c.d_filter_n
    integral = st.pid_i[ch]
    ep = st.pid_e[ch] if st.pid_started else e
    d = (st.pid_d[ch] + kd * n * (e - ep)) / (1.0 + n * dt)
    p = kp * e
    step = ki * e * dt
    cand = integral + step
    take = integrate
    if c.clamp:
        y_cand = p + cand + d
        if (y_cand > hi and step > 0) or (y_cand < lo and step < 0):
            take = False
    i_new = cand if take else integral
    st.pid_i[ch] = i_new
    st.pid_d[ch] = d
    return clip(p + i_new + d, lo, hi)


@njit
def _pid_all(cfg, state, e, dt, lo, hi, integrate, y):
    c = cfg[0]
    for b in range(e.shape[0]):
        st = state[b]
        for ch in range(2):
            y[b, ch] = pid_channel(c, ch, st, e[b, ch], dt, lo[b, ch], hi[b, ch], integrate[b])
        st.pid_e[0], st.pid_e[1] = e[b, 0], e[b, 1]
        st.pid_started = True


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
    from .records import CONFIG, STATE, empty

    cfg = empty(CONFIG, 1)
    cfg["kp_v"], cfg["kp_w"] = kp
    cfg["ki_v"], cfg["ki_w"] = ki
    cfg["kd_v"], cfg["kd_w"] = kd
    cfg["d_filter_n"], cfg["clamp"] = float(gains.n), anti_windup_code(gains.anti_windup)
    st = empty(STATE, B)
    st["pid_i"], st["pid_e"], st["pid_d"], st["pid_started"] = state.integral, state.e_prev, state.d, state.started
    y = np.empty((B, 2))
    _pid_all(cfg, st, e, float(dt), lo, hi, integ, y)
    return PIDState(np.array(st["pid_i"]), np.array(st["pid_e"]), np.array(st["pid_d"]),
                    np.array(st["pid_started"])), y
