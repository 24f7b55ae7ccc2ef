"""Speed-lagged, saturated unicycle: the UAV model class of Zhang et al. (paper Sec. 5.4, [61]).

Formation papers of this family (Zhang et al.; also Proud, Pachter & D'Azzo 1999, "Close
formation flight control", for the autopilot-hold form) model the fixed-wing UAV with its
autopilot as a unicycle whose speed and turn rate follow their commands through first-order
lags, both saturated:

    n' = v cos(psi),  e' = v sin(psi)                      (level flight, in the air mass)
    v' = sat((sat(v_c, v_min, v_max) - v) / tau_v, +-a_max)
    omega' = (sat(omega_c, +-omega_max) - omega) / tau_w,  psi' = omega
    altitude: second-order hold (:func:`simplant.airframes.altitude_hold`)

State X = [n, e, d, psi, v, omega, hdot] (nx = 7). The Sec. 5.4 reference spans 2..12 m/s.
Which parameter values [61] used is not in the paper; ours are estimates (docs/airframes.md).

The laws are compiled once (:mod:`agent.jit`): :func:`deriv_row` (one row, scalars) and the
batched kernels :func:`fly`, :func:`deriv`, :func:`outputs` (simplant/airframes.py docstring);
p is :attr:`Zhang.params_record` (one record, a field per ``Zhang.DEFAULTS`` key); the laws
receive its row and read ``p.tau_v``.
"""
from __future__ import annotations

import math

import numpy as np

from agent.jit import njit

from .airframes import G, Airframe, altitude_hold, deriv_rows, fly_rows, kinematics, outputs_rows, sat


class Zhang(Airframe):
    """Unicycle with lagged, saturated speed and turn rate (Sec. 5.4 model class)."""

    name = "zhang"
    nx = 7
    DEFAULTS = {
        "v_min": 1.0,      # m/s (estimate: below the 2 m/s start of the Sec. 5.4 reference)
        "v_max": 15.0,     # m/s (estimate: above its 12 m/s end)
        "omega_max": 0.5,  # rad/s, turn-rate saturation (estimate)
        "tau_v": 1.0,      # s, speed lag (estimate)
        "a_max": 2.0,      # m/s^2, acceleration saturation (estimate)
        "tau_w": 0.5,      # s, turn-rate lag (estimate)
        "k_h": 0.5,        # 1/s (estimate)
        "hdot_max": 2.0,   # m/s (estimate)
        "tau_h": 1.0,      # s (estimate)
    }

    def _check(self) -> None:
        super()._check()
        p = self.params
        for k in ("omega_max", "tau_v", "a_max", "tau_w", "k_h", "hdot_max", "tau_h"):
            if p[k] <= 0:
                raise ValueError(f"airframe {self.name!r}: {k} = {p[k]} must be > 0")

    def init_state(self, pos, psi, v) -> np.ndarray:
        """Straight, level flight (omega = 0) at ``pos``, heading ``psi``, speed ``v``."""
        X, _ = self._base_state(pos, psi, v)
        return X

    def turn_rate_limit(self, v) -> np.ndarray:
        """omega_max, independent of speed."""
        return np.full_like(np.asarray(v, dtype=float), self.params["omega_max"])


# --- compiled laws -------------------------------------------------------------------------
@njit
def command(v_cmd, omega_cmd, alt_cmd, p):
    """Saturated commands of one row, once per held command: (v_c, omega_c, h_c)."""
    return (sat(v_cmd, p.v_min, p.v_max), sat(omega_cmd, -p.omega_max, p.omega_max),
            alt_cmd)


@njit
def deriv_row(x, c, p):
    """dX/dt of one row of the lagged unicycle (module docstring equations; altitude hold and
    kinematics as the Beard & McLain 2012 ch. 9 design models).

    x = (n, e, d, psi, v, omega, hdot), c = :func:`command`'s (v_c, omega_c, h_c):
    v' = sat((v_c - v) / tau_v, +-a_max), omega' = (omega_c - omega) / tau_w, psi' = omega,
    hdot' from :func:`simplant.airframes.altitude_hold`, n', e', d' from
    :func:`simplant.airframes.kinematics`.
    """
    d, psi, v, w, hdot = x[2], x[3], x[4], x[5], x[6]
    v_c, w_c, h_c = c
    am = p.a_max
    dn, de, dd = kinematics(psi, v, hdot)
    dv = sat((v_c - v) * (1.0 / p.tau_v), -am, am)
    dw = (w_c - w) * (1.0 / p.tau_w)
    dhdot = altitude_hold(d, hdot, h_c, p.k_h, p.hdot_max, p.tau_h)
    return dn, de, dd, w, dv, dw, dhdot


@njit
def fly(X, U, p, dt, nsteps, pos_out):
    """In place: ``nsteps`` RK4 steps of ``dt`` of every row of X (B, 7) with U (B, 3) held;
    ``pos_out[s, b, :]`` = X[b, 0:3] after step s (pos_out (>= nsteps, B, 3))."""
    fly_rows(deriv_row, command, X, U, p, dt, nsteps, pos_out)


@njit
def deriv(X, U, p, out):
    """out (B, 7) = dX/dt of every row."""
    deriv_rows(deriv_row, command, X, U, p, out)


@njit
def turn(v, w):
    """(omega, phi): the turn rate state and its coordinated-turn bank angle atan(v omega / g)."""
    return w, math.atan(v * w / G)


@njit
def outputs(X, out):
    """out (B, 7) = [n, e, d, psi wrapped to (-pi, pi], v, omega, phi = atan(v omega / g)]."""
    outputs_rows(turn, X, out)


Zhang.kernels = (fly, outputs)
Zhang._deriv_kernel = staticmethod(deriv)
