"""Optional full 6-DoF cross-check plant: JSBSim aircraft with a simple autopilot (extra `jsbsim`).

Each batch row is its own ``jsbsim.FGFDMExec`` (default aircraft ``c172p``, shipped with the
``jsbsim`` package; JSBSim has no YF-22) stepped at the plant dt with JSBSim's own
integrators (not the paper's ode4: JSBSim is a stepper, so :meth:`derivatives` is not
available and :meth:`step` advances the aircraft). The autopilot turns the guidance command
``U = [v_cmd, omega_cmd, alt_cmd]`` into surface and throttle commands:

- bank: phi_c = sat(atan(v omega_c / g), +-phi_max); aileron = sat(k_phi (phi_c - phi) - k_p p)
- altitude: theta_c = theta_trim + sat(k_h (h_c - h) - k_hd hdot, +-theta_max);
  elevator = sat(-k_theta (theta_c - theta) + k_q q)   (JSBSim: + elevator = nose down)
- speed: throttle = sat(thr_trim + k_v (v_c - v) + k_iv integral(v_c - v), 0, 1)

Position is read back from JSBSim's geodetic position through :mod:`agent.geo` around a home
point. ``X = [n, e, d, psi, v, phi, hdot]`` mirrors the yf22 layout (read-only copies).
"""
from __future__ import annotations

import contextlib
import math
import os
import sys

import numpy as np

from .airframes import G, Airframe, wrap_pi

FT = 0.3048


class JSBSimAirframe(Airframe):
    """Batch of JSBSim aircraft with the module's autopilot (see docs/airframes.md)."""

    name = "jsbsim"
    nx = 7
    DEFAULTS = {
        "v_min": 25.0, "v_max": 60.0, "omega_max": 0.5,
        "phi_max": math.radians(30.0), "k_phi": 2.0, "k_p": 0.3,
        "k_h": 0.01, "k_hd": 0.03, "theta_max": math.radians(10.0), "k_theta": 3.0, "k_q": 0.8,
        "k_v": 0.08, "k_iv": 0.02, "home_lat": 40.0, "home_lon": -80.0,
    }
    AIRCRAFT = "c172p"

    def __init__(self, aircraft: str | None = None, **params: float):
        super().__init__(**params)
        import jsbsim  # noqa: F401  (fail early with ImportError when the extra is absent)

        self.aircraft = aircraft or self.AIRCRAFT
        self._fdms: list = []

    def _check(self) -> None:
        super()._check()

    # contract ---------------------------------------------------------------------------
    def init_state(self, pos, psi, v) -> np.ndarray:
        """Create and trim one JSBSim instance per row in level flight at pos, psi, v."""
        import jsbsim

        from agent.geo import ned_to_geodetic

        X, B = self._base_state(pos, psi, v)
        home = (self._home_lat, self._home_lon, 0.0)
        lat, lon, alt = ned_to_geodetic(X[:, 0:3], home)
        self._home, self._fdms, self._trim = home, [], []
        self._vint = np.zeros(B)
        for b in range(B):
            with _quiet_stdout():          # JSBSim's C++ banner would corrupt `--json` output
                f = jsbsim.FGFDMExec(None)
                f.set_debug_level(0)
                f.load_model(self.aircraft)
            f["ic/h-sl-ft"] = float(alt[b]) / FT
            f["ic/vt-fps"] = float(X[b, 4]) / FT
            f["ic/psi-true-deg"] = math.degrees(float(X[b, 3]))
            f["ic/lat-geod-deg"] = float(lat[b])
            f["ic/long-gc-deg"] = float(lon[b])
            f["propulsion/set-running"] = -1
            f.run_ic()
            f["simulation/do_simple_trim"] = 1
            self._fdms.append(f)
            self._trim.append((f["fcs/throttle-cmd-norm"], f["attitude/theta-rad"]))
        return self._read()

    def derivatives(self, X, U):
        raise NotImplementedError("jsbsim plant is a stepper: use step(X, U, dt)")

    def step(self, X: np.ndarray, U: np.ndarray, dt: float) -> np.ndarray:
        """Autopilot + one JSBSim step per row (dt must equal the plant step)."""
        p = self.params
        for b, f in enumerate(self._fdms):
            if abs(f.get_delta_t() - dt) > 1e-12:
                f.set_dt(dt)
            thr0, th0 = self._trim[b]
            v = f["velocities/vt-fps"] * FT
            phi, theta = f["attitude/phi-rad"], f["attitude/theta-rad"]
            h, hdot = f["position/h-sl-ft"] * FT, f["velocities/h-dot-fps"] * FT
            v_c = min(max(float(U[b, 0]), p["v_min"]), p["v_max"])
            w_c = min(max(float(U[b, 1]), -p["omega_max"]), p["omega_max"])
            phi_c = min(max(math.atan(v * w_c / G), -p["phi_max"]), p["phi_max"])
            f["fcs/aileron-cmd-norm"] = _sat(p["k_phi"] * (phi_c - phi) - p["k_p"] * f["velocities/p-rad_sec"])
            th_c = th0 + _sat(p["k_h"] * (float(U[b, 2]) - h) - p["k_hd"] * hdot, p["theta_max"])
            f["fcs/elevator-cmd-norm"] = _sat(-p["k_theta"] * (th_c - theta) + p["k_q"] * f["velocities/q-rad_sec"])
            self._vint[b] = min(max(self._vint[b] + (v_c - v) * dt, -20.0), 20.0)
            f["fcs/throttle-cmd-norm"] = min(max(thr0 + p["k_v"] * (v_c - v) + p["k_iv"] * self._vint[b], 0.0), 1.0)
            f.run()
        return self._read()

    def _read(self) -> np.ndarray:
        from agent.geo import geodetic_to_ned

        fs = self._fdms
        lat = np.array([f["position/lat-geod-deg"] for f in fs])
        lon = np.array([f["position/long-gc-deg"] for f in fs])
        alt = np.array([f["position/h-sl-ft"] * FT for f in fs])
        X = np.empty((len(fs), self.nx))
        X[:, 0:3] = geodetic_to_ned(lat, lon, alt, self._home)
        X[:, 3] = [f["attitude/psi-rad"] for f in fs]
        X[:, 4] = [f["velocities/vt-fps"] * FT for f in fs]
        X[:, 5] = [f["attitude/phi-rad"] for f in fs]
        X[:, 6] = [f["velocities/h-dot-fps"] * FT for f in fs]
        return X

    def outputs(self, X: np.ndarray) -> dict:
        v = X[:, 4]
        return {"pos": X[:, 0:3], "psi": wrap_pi(X[:, 3]), "v": v,
                "omega": np.array([f["velocities/psidot-rad_sec"] for f in self._fdms])
                if self._fdms else G * np.tan(X[:, 5]) / v, "phi": X[:, 5]}

    def turn_rate_limit(self, v) -> np.ndarray:
        v = np.asarray(v, dtype=float)
        return np.minimum(G * math.tan(self.params["phi_max"]) / v, self.params["omega_max"])


@contextlib.contextmanager
def _quiet_stdout():
    """Send file descriptor 1 to /dev/null (C-level prints included) for the block."""
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:          # no fd 1 (embedded interpreters): nothing to silence
        yield
        return
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
        os.close(null)


def _sat(x: float, lim: float = 1.0) -> float:
    return min(max(x, -lim), lim)
