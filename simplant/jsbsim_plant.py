"""Optional full 6-DoF cross-check plant: JSBSim aircraft with a simple autopilot (extra `jsbsim`).

Each batch row is its own ``jsbsim.FGFDMExec`` (default aircraft ``c172p``, shipped with the
``jsbsim`` package; JSBSim has no YF-22) stepped at the plant dt with JSBSim's own
integrators (not the paper's ode4: JSBSim is a stepper, so :meth:`derivatives` is not
available and :meth:`step` advances the aircraft). The autopilot turns the guidance command
``U = [v_cmd, omega_cmd, alt_cmd]`` into surface and throttle commands:

- bank: phi_c = sat(atan(v omega_c / g), +-phi_max); aileron = sat(k_phi (phi_c - phi) - k_p p)
- altitude: theta_c = theta_trim + sat(k_h (h_c - h) + k_ih integral(h_c - h) - k_hd hdot, +-theta_max)
  (the integral clamped to +-theta_max / k_ih: without it the c172p settles 4.5 m low at 42 m/s,
  outside the plan's 2 m "at its layer" tolerance);
  elevator = sat(-k_theta (theta_c - theta) + k_q q)   (JSBSim: + elevator = nose down)
- speed: throttle = sat(thr_trim + k_v (v_c - v) + k_iv integral(v_c - v), 0, 1)

**Wind** (:meth:`JSBSimAirframe.set_air`, a scenario's ``[wind]``): JSBSim flies its own air, a
cross-check of simplant/wind.py: the mean wind as ``atmosphere/wind-{north,east,down}-fps`` and
the turbulence as JSBSim's Dryden model (``atmosphere/turb-type`` 3, "Milspec", MIL-F-8785C,
``windspeed_at_20ft_AGL`` = the level's W20), each aircraft seeded from the run's seed.
:meth:`JSBSimAirframe.wind` reads the air at every aircraft back (``total-wind``: mean plus
gusts), which the loop's sensors and air data report.

Position is read back from JSBSim's geodetic position through :mod:`agent.geo` around a home
point. ``X = [n, e, d, psi, v, phi, hdot]`` mirrors the yf22 layout (read-only copies).

Speed: the property nodes a step touches (:data:`READ`, :data:`WRITE`) are bound once per
aircraft (``FGPropertyManager.get_node``; a look-up by name costs ~8x a bound node's
``get_double_value``); the autopilot of every row and the geodetic conversion of every row are
one compiled call each per step (:func:`autopilot_rows`, :func:`state_rows`), so the Python
work per aircraft and step is its three commands, ``run`` and the read-back.
``bench/bench_anchors.py`` measures it against bare JSBSim (docs/airframes.md).
"""
from __future__ import annotations

import collections
import contextlib
import math
import operator
import os
import sys

import numpy as np

from agent.geo import geo_to_ned_row
from agent.jit import njit

from .airframes import G, Airframe, wrap_pi

FT = 0.3048
_call = getattr(operator, "call", lambda f, *a: f(*a))     # operator.call: Python >= 3.11


def _drain(it) -> None:
    """Run an iterator to its end in C (the calls of a ``map``)."""
    collections.deque(it, maxlen=0)


#: properties read after every JSBSim step (columns of the raw state ``R``, JSBSim's units)
READ = ("position/lat-geod-deg", "position/long-gc-deg", "position/h-sl-ft", "attitude/psi-rad",
        "velocities/vt-fps", "attitude/phi-rad", "attitude/theta-rad", "velocities/h-dot-fps",
        "velocities/p-rad_sec", "velocities/q-rad_sec", "velocities/psidot-rad_sec")
LAT, LON, H_FT, PSI, VT_FPS, PHI, THETA, HDOT_FPS, P, Q, PSIDOT = range(len(READ))
#: read after every step too when the aircraft fly in wind (:meth:`JSBSimAirframe.set_air`): the air
AIR_READ = ("atmosphere/total-wind-north-fps", "atmosphere/total-wind-east-fps", "atmosphere/total-wind-down-fps")
#: JSBSim's turbulence severity (the probability-of-exceedance row of MIL-F-8785C fig. 10, used
#: above 2000 ft) matching each level; below 1000 ft its Dryden intensities come from W20 alone
SEVERITY = {"light": 3, "moderate": 4, "severe": 6}
#: the autopilot's outputs, written before every step
WRITE = ("fcs/aileron-cmd-norm", "fcs/elevator-cmd-norm", "fcs/throttle-cmd-norm")
#: the autopilot's parameters, in the order of :func:`autopilot_rows`'s ``k``
GAINS = ("v_min", "v_max", "omega_max", "phi_max", "k_phi", "k_p", "k_h", "k_hd", "theta_max", "k_theta",
         "k_q", "k_v", "k_iv", "k_ih")


@njit
def _sat(x, lim):
    return min(max(x, -lim), lim)


@njit
def autopilot_rows(R, U, ap, k, dt, cmd):
    """The module docstring's autopilot for every row: ``cmd[b] = (aileron, elevator,
    throttle)`` from the raw JSBSim state ``R[b]`` (columns :data:`READ`), the guidance command
    ``U[b] = (v_cmd, omega_cmd, alt_cmd)`` and ``ap[b] = (trim throttle, trim theta, speed
    integral, altitude integral)``; updates the speed integral (clamped to +-20 m s) and the
    altitude integral (to +-theta_max / k_ih)."""
    v_min, v_max, w_max, phi_max, k_phi, k_p, k_h, k_hd, th_max, k_th, k_q, k_v, k_iv, k_ih = (
        k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7], k[8], k[9], k[10], k[11], k[12], k[13])
    i_max = th_max / k_ih if k_ih > 0.0 else 0.0
    for b in range(R.shape[0]):
        v, phi, theta = R[b, VT_FPS] * FT, R[b, PHI], R[b, THETA]
        h, hdot = R[b, H_FT] * FT, R[b, HDOT_FPS] * FT
        v_c = min(max(U[b, 0], v_min), v_max)
        w_c = min(max(U[b, 1], -w_max), w_max)
        phi_c = min(max(math.atan(v * w_c / G), -phi_max), phi_max)
        cmd[b, 0] = _sat(k_phi * (phi_c - phi) - k_p * R[b, P], 1.0)
        ap[b, 3] = _sat(ap[b, 3] + (U[b, 2] - h) * dt, i_max)
        th_c = ap[b, 1] + _sat(k_h * (U[b, 2] - h) + k_ih * ap[b, 3] - k_hd * hdot, th_max)
        cmd[b, 1] = _sat(-k_th * (th_c - theta) + k_q * R[b, Q], 1.0)
        ap[b, 2] = min(max(ap[b, 2] + (v_c - v) * dt, -20.0), 20.0)
        cmd[b, 2] = min(max(ap[b, 0] + k_v * (v_c - v) + k_iv * ap[b, 2], 0.0), 1.0)


@njit
def state_rows(R, frame, alt0, X):
    """``X[b] = [n, e, d, psi, v, phi, hdot]`` from the raw JSBSim state ``R[b]``: the
    geodetic position around home by :func:`agent.geo.geo_to_ned_row` (``frame`` the rows
    ``p0, north, east, up`` of home's frame), feet to metres."""
    for b in range(R.shape[0]):
        X[b, 0], X[b, 1], X[b, 2] = geo_to_ned_row(R[b, LAT], R[b, LON], R[b, H_FT] * FT, frame[0], frame[1],
                                                   frame[2], frame[3], alt0)
        X[b, 3], X[b, 4], X[b, 5], X[b, 6] = R[b, PSI], R[b, VT_FPS] * FT, R[b, PHI], R[b, HDOT_FPS] * FT


class JSBSimAirframe(Airframe):
    """Batch of JSBSim aircraft with the module's autopilot (see docs/airframes.md)."""

    name = "jsbsim"
    nx = 7
    DEFAULTS = {
        "v_min": 25.0, "v_max": 60.0, "omega_max": 0.5,
        "phi_max": math.radians(30.0), "k_phi": 2.0, "k_p": 0.3,
        "k_h": 0.01, "k_hd": 0.03, "theta_max": math.radians(10.0), "k_theta": 3.0, "k_q": 0.8,
        "k_v": 0.08, "k_iv": 0.02, "k_ih": 0.001, "home_lat": 40.0, "home_lon": -80.0,
    }
    AIRCRAFT = "c172p"

    def __init__(self, aircraft: str | None = None, **params: float):
        super().__init__(**params)
        import jsbsim  # noqa: F401  (fail early with ImportError when the extra is absent)

        self.aircraft = aircraft or self.AIRCRAFT
        self._fdms: list = []
        self._air, self._air_gets = None, ()

    #: the plant flies the air itself (simplant/wind.py's gusts and drift are not applied to it)
    own_air = True

    def set_air(self, mean_ned, turbulence: str, seeds) -> None:
        """Fly the aircraft :meth:`init_state` creates in a mean wind ``mean_ned`` (m/s, NED: the
        air's velocity) with JSBSim's Dryden turbulence of ``turbulence`` ("none" | "light" |
        "moderate" | "severe"), row b seeded with ``seeds[b]`` (module docstring)."""
        from agent.safe.rough_air import KT, W20_KT
        if turbulence not in W20_KT:
            raise ValueError(f"wind.turbulence: {turbulence!r} is not one of {', '.join(W20_KT)}")
        self._air = (np.asarray(mean_ned, float).reshape(3) / FT, turbulence, W20_KT[turbulence] * KT / FT,
                     [int(x) for x in seeds])

    def wind(self) -> np.ndarray:
        """``(B, 3)`` the air's velocity at every aircraft (NED, m/s: JSBSim's mean wind plus gusts;
        zeros in calm air)."""
        if not self._air_gets:
            return np.zeros((len(self._fdms), 3))
        return np.fromiter(map(_call, self._air_gets), float, len(self._air_gets)).reshape(-1, 3) * FT

    def _check(self) -> None:
        super()._check()

    # contract ---------------------------------------------------------------------------
    def init_state(self, pos, psi, v) -> np.ndarray:
        """Create and trim one JSBSim instance per row in level flight at pos, psi, v, and bind
        the property nodes the steps use (:data:`READ`, :data:`WRITE`) once."""
        import jsbsim

        from agent.geo import home_frame, ned_to_geodetic

        X, B = self._base_state(pos, psi, v)
        home = (self._home_lat, self._home_lon, 0.0)
        lat, lon, alt = ned_to_geodetic(X[:, 0:3], home)
        p0, north, east, up, self._alt0 = home_frame(home)
        self._home, self._frame = home, np.vstack([p0, north, east, up])
        self._fdms, self._dt = [], None
        gets, puts, air = [], [], []       # the bound nodes' methods, row after row (READ, WRITE, AIR_READ)
        self._ap = np.zeros((B, 4))      # trim throttle, trim theta, the speed and altitude integrals
        self._cmd = np.empty((B, len(WRITE)))
        self._k = np.array([float(self.params[g]) for g in GAINS])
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
            if self._air is not None:
                w, level, w20_fps, seeds = self._air
                if level != "none":
                    f["simulation/randomseed"] = seeds[b % len(seeds)]
                    f["atmosphere/turb-type"] = 3
                    f["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = w20_fps
                    f["atmosphere/turbulence/milspec/severity"] = SEVERITY[level]
            f["propulsion/set-running"] = -1
            f.run_ic()
            f["simulation/do_simple_trim"] = 1
            if self._air is not None:       # after the trim, which resets the air: the wind arrives at t = 0
                f["atmosphere/wind-north-fps"], f["atmosphere/wind-east-fps"], f["atmosphere/wind-down-fps"] = self._air[0]
            self._fdms.append(f)
            self._ap[b, 0:2] = f["fcs/throttle-cmd-norm"], f["attitude/theta-rad"]
            pm = f.get_property_manager()
            node = [pm.get_node(name, False) for name in READ + WRITE]
            if any(nd is None for nd in node):
                missing = [name for name, nd in zip(READ + WRITE, node) if nd is None]
                raise ValueError(f"jsbsim aircraft {self.aircraft!r} has no property {missing[0]!r}")
            gets += [nd.get_double_value for nd in node[:len(READ)]]
            puts += [nd.set_double_value for nd in node[len(READ):]]
            if self._air is not None:
                air += [pm.get_node(name, False).get_double_value for name in AIR_READ]
        self._gets, self._puts, self._runs = tuple(gets), tuple(puts), tuple(f.run for f in self._fdms)
        self._air_gets = tuple(air)
        self._R = np.fromiter(map(_call, self._gets), float, len(self._gets)).reshape(-1, len(READ))
        return self._read()

    def derivatives(self, X, U):
        raise NotImplementedError("jsbsim plant is a stepper: use step(X, U, dt)")

    def step(self, X: np.ndarray, U: np.ndarray, dt: float) -> np.ndarray:
        """Autopilot + one JSBSim step per row (dt must equal the plant step): the autopilot of
        every row in one compiled call, then the commands written, ``run`` and the state read
        back through the bound nodes (each a loop in C over the fleet's bound methods), then the
        state of every row in one compiled call (the geodetic conversion included). The rows
        are independent aircraft, so writing all, running all, then reading all is the same as
        doing it aircraft by aircraft."""
        if dt != self._dt:
            for f in self._fdms:
                if abs(f.get_delta_t() - dt) > 1e-12:
                    f.set_dt(dt)
            self._dt = dt
        autopilot_rows(self._R, np.asarray(U, dtype=float), self._ap, self._k, float(dt), self._cmd)
        _drain(map(_call, self._puts, self._cmd.ravel().tolist()))
        _drain(map(_call, self._runs))
        self._R = np.fromiter(map(_call, self._gets), float, len(self._gets)).reshape(-1, len(READ))
        return self._read()

    def _read(self) -> np.ndarray:
        X = np.empty((len(self._fdms), self.nx))
        state_rows(self._R, self._frame, self._alt0, X)
        return X

    def outputs(self, X: np.ndarray) -> dict:
        v = X[:, 4]
        return {"pos": X[:, 0:3], "psi": wrap_pi(X[:, 3]), "v": v,
                "omega": self._R[:, PSIDOT].copy() if self._fdms else G * np.tan(X[:, 5]) / v, "phi": X[:, 5]}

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
