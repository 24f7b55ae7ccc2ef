"""WVU YF-22 research aircraft, guidance-level closed loop (paper Secs. 5.2, 5.3).

The paper flies the WVU YF-22 model of Campa et al. (2007) with its inner loops. We model the
closed loop at guidance level (Beard & McLain 2012, ch. 9 design models):

- airspeed hold, first order with a thrust/drag acceleration limit:
  v' = sat((sat(v_c, v_min, v_max) - v) / tau_v, a_min, a_max)
- coordinated turn with a roll lag and a bank limit: the autopilot maps the turn-rate
  command to a bank command phi_c = sat(atan(v omega_c / g), +-phi_max),
  phi' = sat((phi_c - phi) / tau_phi, +-p_max), and psi' = g tan(phi) / v.
  Steady turn-rate limit: omega_max(v) = g tan(phi_max) / v.
- altitude hold, second order with a climb-rate limit (:meth:`Airframe._altitude_hold`).

State X = [n, e, d, psi, v, phi, hdot] (nx = 7). Every default and its source (measured,
published, or estimated and why) is in docs/airframes.md.
"""
from __future__ import annotations

import numpy as np

from .airframes import G, Airframe, wrap_pi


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
                raise ValueError(f"airframe 'yf22': {k} = {p[k]} must be > 0")
        if p["a_min"] >= 0:
            raise ValueError(f"airframe 'yf22': a_min = {p['a_min']} must be < 0")
        if not 0 < p["phi_max"] < np.pi / 2:
            raise ValueError(f"airframe 'yf22': phi_max = {p['phi_max']} must be in (0, pi/2)")

    def init_state(self, pos, psi, v) -> np.ndarray:
        """Trimmed straight and level flight at ``pos``, heading ``psi``, airspeed ``v``."""
        X, _ = self._base_state(pos, psi, v)
        return X

    def _prepare(self, U: np.ndarray):
        """Per-command work: saturated v_c, omega_c / g, h_c, lag bounds, a scratch block.

        The scratch ``C`` holds the three lag targets [v_c, phi_c, hdot_c]; its v_c column
        is filled here once per command (it does not change between RK4 stages or plant
        steps under a held command), the other two by every :meth:`_f` call.
        """
        if getattr(self, "_lag_consts", None) is None:
            self._lag_consts = (
                np.array([1.0 / self._tau_v, 1.0 / self._tau_phi, 1.0 / self._tau_h]),
                np.array([self._a_min, -self._p_max, -np.inf]),
                np.array([self._a_max, self._p_max, np.inf]))
        v_c = np.minimum(np.maximum(U[:, 0], self._v_min), self._v_max)
        w_c = np.minimum(np.maximum(U[:, 1], -self._omega_max), self._omega_max)
        C = np.empty((U.shape[0], 3))
        C[:, 0] = v_c
        return w_c * (1.0 / G), U[:, 2], C, C[:, 1], C[:, 2]

    def _f(self, X: np.ndarray, P) -> np.ndarray:
        """dX/dt of the closed loop (module docstring equations).

        The three first-order holds (airspeed, roll, climb rate) are evaluated as one block:
        [v', phi', hddot] = sat(([v_c, phi_c, hdot_c] - [v, phi, hdot]) / tau, lo, hi).
        """
        w_g, h_c, C, phi_c, hdot_c = P
        inv_tau, lo, hi = self._lag_consts
        v, phi = X[:, 4], X[:, 5]
        pm, hm = self._phi_max, self._hdot_max
        a = np.arctan(v * w_g)                       # phi_c = sat(atan(v omega_c / g), +-phi_max)
        np.maximum(a, -pm, out=a)
        np.minimum(a, pm, out=phi_c)
        b = h_c + X[:, 2]                            # hdot_c = sat(k_h (h_c - h), +-hdot_max)
        np.multiply(self._k_h, b, out=b)
        np.maximum(b, -hm, out=b)
        np.minimum(b, hm, out=hdot_c)
        dX = np.empty_like(X)
        self._kinematics(dX, X[:, 3], v, X[:, 6])
        r = np.tan(phi)                              # psi' = g tan(phi) / v
        np.multiply(G, r, out=r)
        np.divide(r, v, out=dX[:, 3])
        lag = C - X[:, 4:7]
        np.multiply(lag, inv_tau, out=lag)
        np.maximum(lag, lo, out=lag)
        np.minimum(lag, hi, out=dX[:, 4:7])
        return dX

    def outputs(self, X: np.ndarray) -> dict:
        """pos (B,3), psi (B,) wrapped, v, omega = g tan(phi)/v, phi (all (B,))."""
        v = X[:, 4]
        return {"pos": X[:, 0:3], "psi": wrap_pi(X[:, 3]), "v": v,
                "omega": G * np.tan(X[:, 5]) / v, "phi": X[:, 5]}

    def turn_rate_limit(self, v) -> np.ndarray:
        """omega_max(v) = min(g tan(phi_max) / v, omega_max) (coordinated turn)."""
        v = np.asarray(v, dtype=float)
        return np.minimum(G * np.tan(self.params["phi_max"]) / v, self.params["omega_max"])
