"""WVU YF-22 research aircraft, guidance-level closed loop (paper Secs. 5.2, 5.3).

The paper flies the WVU YF-22 model of Campa et al. (2007) with its inner loops. We model the
closed loop at guidance level (Beard & McLain 2012, ch. 9 design models):

- airspeed hold, first order with a thrust/drag acceleration limit:
  v' = sat((sat(v_c, v_min, v_max) - v) / tau_v, a_min, a_max)
- coordinated turn with a roll lag and a bank limit: the autopilot maps the turn-rate
  command to a bank command phi_c = sat(atan(v omega_c / g), +-phi_max),
  phi' = sat((phi_c - phi) / tau_phi, +-p_max), and psi' = g tan(phi) / v.
  Steady turn-rate limit: omega_max(v) = g tan(phi_max) / v.
- altitude hold, second order with a climb-rate limit (:func:`simplant.airframes.altitude_hold`).

State X = [n, e, d, psi, v, phi, hdot] (nx = 7). Every default and its source (measured,
published, or estimated and why) is in docs/airframes.md.

The laws are compiled once (:mod:`agent.jit`): :func:`deriv_row` (one row, scalars) and the
batched kernels :func:`fly`, :func:`deriv`, :func:`outputs` (simplant/airframes.py docstring);
p is :attr:`YF22.params_record` (one record, a field per ``YF22.DEFAULTS`` key); the laws
receive its row and read ``p.tau_v``.
"""
from __future__ import annotations

import math

import numpy as np

from agent.jit import njit

from .airframes import G, Airframe, altitude_hold, deriv_rows, fly_rows, kinematics, outputs_rows, sat


class YF22(Airframe):
    """WVU YF-22 (Campa et al. 2007; Gu et al. 2006), cruise ~42 m/s, length ~3 m (r_s = 3 m)."""

    name = "yf22"
    nx = 7
    DEFAULTS = {
        "v_min": 25.0,        # m/s, lowest commanded airspeed (estimate: stall margin)
        "v_max": 60.0,        # m/s, highest commanded airspeed (estimate)
        "omega_max": 0.5,     # rad/s, guidance output limit (the bank limit binds first)
        "tau_v": 2.0,         # s, airspeed-hold time constant (estimate: turbine spool lag)
        "a_max": 4.0,         # m/s^2, thrust-limited acceleration (estimate from T/W)
        "a_min": -2.0,        # m/s^2, drag-limited deceleration at idle (estimate)
        "tau_phi": 0.5,       # s, roll-hold time constant (estimate)
        "phi_max": np.deg2rad(45.0),  # rad, bank limit (estimate)
        "p_max": np.deg2rad(90.0),    # rad/s, roll-rate limit (estimate)
        "k_h": 0.5,           # 1/s, altitude-error to climb-rate gain (estimate)
        "hdot_max": 5.0,      # m/s, climb/descent-rate limit (estimate)
        "tau_h": 1.0,         # s, climb-rate hold time constant (estimate)
    }

    def _check(self) -> None:
        super()._check()
        p = self.params
        for k in ("tau_v", "tau_phi", "tau_h", "a_max", "p_max", "k_h", "hdot_max"):
            if p[k] <= 0:
                raise ValueError(f"airframe {self.name!r}: {k} = {p[k]} must be > 0")
        if p["a_min"] >= 0:
            raise ValueError(f"airframe {self.name!r}: a_min = {p['a_min']} must be < 0")
        if not 0 < p["phi_max"] < np.pi / 2:
            raise ValueError(f"airframe {self.name!r}: phi_max = {p['phi_max']} must be in (0, pi/2)")

    def init_state(self, pos, psi, v) -> np.ndarray:
        """Trimmed straight and level flight at ``pos``, heading ``psi``, airspeed ``v``."""
        X, _ = self._base_state(pos, psi, v)
        return X

    def turn_rate_limit(self, v) -> np.ndarray:
        """omega_max(v) = min(g tan(phi_max) / v, omega_max) (coordinated turn)."""
        v = np.asarray(v, dtype=float)
        return np.minimum(G * np.tan(self.params["phi_max"]) / v, self.params["omega_max"])


# --- compiled laws -------------------------------------------------------------------------
@njit
def command(v_cmd, omega_cmd, alt_cmd, p):
    """Per-command work of one row, done once per held command (not per RK4 stage):
    (sat(v_c, v_min, v_max), sat(omega_c, +-omega_max) / g, h_c)."""
    w_c = sat(omega_cmd, -p.omega_max, p.omega_max)
    return sat(v_cmd, p.v_min, p.v_max), w_c * (1.0 / G), alt_cmd


@njit
def deriv_row(x, c, p):
    """dX/dt of one row of the closed loop (module docstring equations; Beard & McLain
    2012, ch. 9 design models for guidance).

    x = (n, e, d, psi, v, phi, hdot), c = :func:`command`'s (v_c, omega_c / g, h_c):

    - phi_c = sat(atan(v omega_c / g), +-phi_max)                     turn-rate -> bank
    - v' = sat((v_c - v) / tau_v, a_min, a_max)                       airspeed hold
    - phi' = sat((phi_c - phi) / tau_phi, +-p_max)                    roll hold
    - psi' = g tan(phi) / v                                           coordinated turn
    - hdot' = (sat(k_h (h_c - h), +-hdot_max) - hdot) / tau_h         altitude hold
    - n', e', d' from :func:`simplant.airframes.kinematics`.
    """
    d, psi, v, phi, hdot = x[2], x[3], x[4], x[5], x[6]
    v_c, w_g, h_c = c
    pm = p.phi_max
    phi_c = sat(math.atan(v * w_g), -pm, pm)
    dn, de, dd = kinematics(psi, v, hdot)
    dpsi = (G * math.tan(phi)) / v
    dv = sat((v_c - v) * (1.0 / p.tau_v), p.a_min, p.a_max)
    dphi = sat((phi_c - phi) * (1.0 / p.tau_phi), -p.p_max, p.p_max)
    dhdot = altitude_hold(d, hdot, h_c, p.k_h, p.hdot_max, p.tau_h)
    return dn, de, dd, dpsi, dv, dphi, dhdot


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
def turn(v, phi):
    """(omega, phi) of the coordinated turn: omega = g tan(phi) / v."""
    return (G * math.tan(phi)) / v, phi


@njit
def outputs(X, out):
    """out (B, 7) = [n, e, d, psi wrapped to (-pi, pi], v, omega = g tan(phi) / v, phi]."""
    outputs_rows(turn, X, out)


YF22.kernels = (fly, outputs)
YF22._deriv_kernel = staticmethod(deriv)
