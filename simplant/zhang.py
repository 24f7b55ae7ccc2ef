"""Speed-lagged, saturated unicycle: the UAV model class of Zhang et al. (paper Sec. 5.4, [61]).

Formation papers of this family (Zhang et al.; also Proud, Pachter & D'Azzo 1999, "Close
formation flight control", for the autopilot-hold form) model the fixed-wing UAV with its
autopilot as a unicycle whose speed and turn rate follow their commands through first-order
lags, both saturated:

    n' = v cos(psi),  e' = v sin(psi)                      (level flight, no wind)
    v' = sat((sat(v_c, v_min, v_max) - v) / tau_v, +-a_max)
    omega' = (sat(omega_c, +-omega_max) - omega) / tau_w,  psi' = omega
    altitude: second-order hold (:meth:`Airframe._altitude_hold`)

State X = [n, e, d, psi, v, omega, hdot] (nx = 7). The Sec. 5.4 reference spans 2..12 m/s.
Which parameter values [61] used is not in the paper; ours are estimates (docs/airframes.md).
"""
from __future__ import annotations

import numpy as np

from .airframes import G, Airframe, wrap_pi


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
                raise ValueError(f"airframe 'zhang': {k} = {p[k]} must be > 0")

    def init_state(self, pos, psi, v) -> np.ndarray:
        """Straight, level flight (omega = 0) at ``pos``, heading ``psi``, speed ``v``."""
        X, _ = self._base_state(pos, psi, v)
        return X

    def _prepare(self, U: np.ndarray):
        """Saturated commands v_c, omega_c and the altitude command."""
        v_c = np.minimum(np.maximum(U[:, 0], self._v_min), self._v_max)
        w_c = np.minimum(np.maximum(U[:, 1], -self._omega_max), self._omega_max)
        return v_c, w_c, U[:, 2]

    def _f(self, X: np.ndarray, P) -> np.ndarray:
        """dX/dt of the lagged unicycle (module docstring equations)."""
        v_c, w_c, h_c = P
        v, w, hdot = X[:, 4], X[:, 5], X[:, 6]
        am = self._a_max
        dX = np.empty_like(X)
        self._kinematics(dX, X[:, 3], v, hdot)
        dX[:, 3] = w
        a = v_c - v
        np.multiply(a, 1.0 / self._tau_v, out=a)
        np.maximum(a, -am, out=a)
        np.minimum(a, am, out=dX[:, 4])
        a = w_c - w
        np.multiply(a, 1.0 / self._tau_w, out=dX[:, 5])
        dX[:, 6] = self._altitude_hold(-X[:, 2], hdot, h_c)
        return dX

    def outputs(self, X: np.ndarray) -> dict:
        """pos, psi (wrapped), v, omega and the equivalent coordinated-turn bank angle."""
        v, w = X[:, 4], X[:, 5]
        return {"pos": X[:, 0:3], "psi": wrap_pi(X[:, 3]), "v": v, "omega": w,
                "phi": np.arctan(v * w / G)}

    def turn_rate_limit(self, v) -> np.ndarray:
        """omega_max, independent of speed."""
        return np.full_like(np.asarray(v, dtype=float), self.params["omega_max"])
