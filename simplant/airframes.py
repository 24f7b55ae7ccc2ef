"""Guidance-level fixed-wing aircraft with their autopilots, batched (docs/interfaces.md).

Every airframe is the *closed loop* of an aircraft and the flight controller of the paper's
Fig. 5: it takes the guidance command ``U = [v_cmd, omega_cmd, alt_cmd]`` (speed, turn rate,
altitude) and flies it with the lags and limits of a real autopilot. These are the
"design models for guidance" of Beard & McLain, *Small Unmanned Aircraft* (Princeton, 2012),
ch. 9: first-order airspeed hold, coordinated-turn course dynamics, second-order altitude
hold. Models:

- ``yf22`` (:mod:`simplant.yf22`): WVU YF-22 research aircraft, Secs. 5.2/5.3.
- ``zhang`` (:mod:`simplant.zhang`): the speed-lagged, saturated unicycle of Sec. 5.4.
- ``jsbsim`` (:mod:`simplant.jsbsim_plant`): optional, needs the ``jsbsim`` extra.

Parameters and their sources: docs/airframes.md. States keep psi unwrapped (continuous for
the integrator); :meth:`Airframe.outputs` wraps it to (-pi, pi].

Compiled laws (written once, :mod:`agent.jit`): each model module holds a per-row scalar
derivative ``deriv_row(x, c, p)`` (x the 7-tuple state, c the prepared command, p the model's
parameters :attr:`Airframe.params_record`) and three batched ``@njit`` kernels that loop
over the rows:

- ``fly(X, U, p, dt, nsteps, pos_out)``: in place, ``nsteps`` RK4 (``ode4``) steps of ``dt``
  with U = [v_cmd, omega_cmd, alt_cmd] held (saturated once per call); after step s,
  ``pos_out[s, b, :] = X[b, 0:3]``;
- ``deriv(X, U, p, out)``: out = dX/dt;
- ``outputs(X, out)``: out (B, 7) = [n, e, d, psi wrapped, v, omega, phi].

The in-process simulator, the SITL world (through :meth:`Airframe.step`) and the tests call
the same compiled code; :attr:`Airframe.kernels` = ``(fly, outputs)`` exposes the kernels to
compiled callers.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from agent.jit import njit
from agent.navigation import wrap, wrap_angle as wrap_angle_array
from agent.pid import clip
from agent.records import records

from .integrators import rk4_row

G = 9.80665  # standard gravity, m/s^2 (ISO 80000-3)


def wrap_pi(a) -> np.ndarray:
    """Wrap angles to (-pi, pi] (``agent.navigation.wrap`` element-wise)."""
    return wrap_angle_array(a)


# --- compiled laws shared by the models (scalar, one batch row) -------------------------
# the scalar saturation and angle wrap are the guidance core's (one law each)
sat = clip
wrap_angle = wrap


@njit
def kinematics(psi, v, hdot):
    """Flight-path kinematics in the air (Beard & McLain ch. 9, guidance models).

    n' = v cos(gamma) cos(psi), e' = v cos(gamma) sin(psi), d' = -hdot with
    sin(gamma) = hdot / v (relative to the air mass, no sideslip; the wind carries the aircraft
    on top: simplant/wind.py ``drift_rows``); v cos(gamma) is
    sqrt(max(v^2 - hdot^2, 0)). Returns (n', e', d').
    """
    vh = v * v - hdot * hdot
    if vh < 0.0:
        vh = 0.0
    vh = math.sqrt(vh)
    return vh * math.cos(psi), vh * math.sin(psi), -hdot


@njit
def altitude_hold(d, hdot, h_cmd, k_h, hdot_max, tau_h):
    """Second-order altitude hold (Beard & McLain ch. 9 altitude design model), h = -d.

    hdot_c = sat(k_h (h_c - h), +-hdot_max);  hddot = (hdot_c - hdot) / tau_h.
    """
    hdot_c = sat(k_h * (h_cmd - (-d)), -hdot_max, hdot_max)
    return (hdot_c - hdot) * (1.0 / tau_h)


@njit(inline="always")
def fly_rows(f, cmd, X, U, p, dt, nsteps, pos_out):
    """The body of every model's ``fly`` kernel: rows flown one by one, each with its
    command prepared once (``c = cmd(v_cmd, omega_cmd, alt_cmd, p)``) and ``nsteps``
    :func:`~simplant.integrators.rk4_row` steps of the row derivative ``f``; X in place,
    ``pos_out[s, b, :]`` = position after step s.

    Inlined at numba-IR level into each kernel (``inline="always"``, as are :func:`deriv_rows`
    and ``rk4_row``): a row function passed as an argument across a compiled call boundary
    would embed its address (numba "dynamic globals") and make the kernel uncachable
    (``test_kernels_are_cached_on_disk``)."""
    B = X.shape[0]
    if X.shape[1] != 7 or U.shape[0] != B or U.shape[1] != 3:
        raise ValueError("fly: need X (B, 7) and U (B, 3)")
    if nsteps > 0 and (pos_out.shape[0] < nsteps or pos_out.shape[1] != B
                       or pos_out.shape[2] != 3):
        raise ValueError("fly: need pos_out of shape (>= nsteps, B, 3)")
    pr = p[0]
    for b in range(B):
        c = cmd(U[b, 0], U[b, 1], U[b, 2], pr)
        x = (X[b, 0], X[b, 1], X[b, 2], X[b, 3], X[b, 4], X[b, 5], X[b, 6])
        for s in range(nsteps):
            x = rk4_row(f, x, c, pr, dt)
            pos_out[s, b, 0] = x[0]
            pos_out[s, b, 1] = x[1]
            pos_out[s, b, 2] = x[2]
        X[b, 0], X[b, 1], X[b, 2], X[b, 3], X[b, 4], X[b, 5], X[b, 6] = x


@njit(inline="always")
def deriv_rows(f, cmd, X, U, p, out):
    """The body of every model's ``deriv`` kernel: out[b] = f(X[b], cmd(U[b]), p)."""
    B = X.shape[0]
    if X.shape[1] != 7 or U.shape[0] != B or U.shape[1] != 3 or out.shape[0] != B \
            or out.shape[1] != 7:
        raise ValueError("deriv: need X (B, 7), U (B, 3) and out (B, 7)")
    pr = p[0]
    for b in range(B):
        c = cmd(U[b, 0], U[b, 1], U[b, 2], pr)
        k = f((X[b, 0], X[b, 1], X[b, 2], X[b, 3], X[b, 4], X[b, 5], X[b, 6]), c, pr)
        out[b, 0], out[b, 1], out[b, 2], out[b, 3], out[b, 4], out[b, 5], out[b, 6] = k


@njit(inline="always")
def outputs_rows(turn, X, out):
    """The body of every model's ``outputs`` kernel: out[b] = [n, e, d, wrap(psi), v, omega,
    phi] with ``(omega, phi) = turn(v, X[b, 5])`` (the model's turn variable)."""
    B = X.shape[0]
    if X.shape[1] != 7 or out.shape[0] != B or out.shape[1] != 7:
        raise ValueError("outputs: need X (B, 7) and out (B, 7)")
    for b in range(B):
        v = X[b, 4]
        out[b, 0] = X[b, 0]
        out[b, 1] = X[b, 1]
        out[b, 2] = X[b, 2]
        out[b, 3] = wrap_angle(X[b, 3])
        out[b, 4] = v
        out[b, 5], out[b, 6] = turn(v, X[b, 5])


def _f64(a) -> np.ndarray:
    """A C-contiguous float64 view (or copy when needed) of ``a``, as the kernels take."""
    return np.ascontiguousarray(a, dtype=np.float64)


def _cmd_rows(U, X: np.ndarray) -> np.ndarray:
    """The command as the kernels take it: (B, 3) float64, C-contiguous; a single row is
    broadcast over the B rows of X (as the former numpy laws did)."""
    U = np.ascontiguousarray(U, dtype=np.float64)
    if U.ndim != 2 or U.shape[0] != X.shape[0]:
        U = np.ascontiguousarray(np.broadcast_to(U, (X.shape[0], 3)))
    return U


def spec_to_dict(spec: Any) -> dict:
    """Read an airframe spec given as a mapping, a dataclass or a plain object.

    A nested ``params`` mapping (model parameters kept apart from the limits) is merged in.
    """
    if spec is None:
        return {}
    if isinstance(spec, str):
        return {"model": spec}
    if isinstance(spec, Mapping):
        d = dict(spec)
    elif dataclasses.is_dataclass(spec):
        d = {f.name: getattr(spec, f.name) for f in dataclasses.fields(spec)}
    else:
        d = {k: v for k, v in vars(spec).items() if not k.startswith("_")}
    params = d.pop("params", None) or {}
    d.update(dict(params))
    return d


#: the parameters of every compiled model (yf22, zhang), one record type for all of them
PLANT_PARAMS = np.dtype([(k, np.float64) for k in (
    "v_min", "v_max", "omega_max", "tau_v", "a_max", "a_min", "tau_phi", "phi_max", "p_max", "k_h", "hdot_max",
    "tau_h", "tau_w")], align=True)


class Airframe:
    """Base class: a batched closed-loop aircraft ``dX/dt = f(X, U)``.

    Subclasses set ``name``, ``nx``, ``DEFAULTS`` (parameter -> value; its order is the
    order of the fields of :attr:`params_record`) and :meth:`init_state`; a model with compiled laws sets
    :attr:`kernels` = ``(fly, outputs)`` and ``_deriv_kernel`` (module docstring), from which
    :meth:`derivatives`, :meth:`step`, :meth:`held_step`, :meth:`fly` and :meth:`outputs`
    follow. A model without them (the JSBSim plant) overrides :meth:`step` and
    :meth:`outputs`. Column layout common to all: ``X[:, 0:3]`` = NED position,
    ``X[:, 3]`` = psi (unwrapped), ``X[:, 4]`` = airspeed v.
    """

    name = "base"
    nx = 5
    DEFAULTS: dict[str, float] = {}
    #: ``(fly, outputs)``: the model's compiled kernels (module docstring), or None
    kernels: tuple | None = None
    _deriv_kernel = None      # the compiled ``deriv(X, U, p, out)`` (a staticmethod), or None

    def __init__(self, **params: float):
        unknown = sorted(set(params) - set(self.DEFAULTS))
        if unknown:
            raise ValueError(f"airframe {self.name!r}: unknown parameter(s) {unknown}; "
                             f"known: {sorted(self.DEFAULTS)}")
        self.params = {**self.DEFAULTS, **{k: float(v) for k, v in params.items()}}
        for k, v in self.params.items():
            if not np.isfinite(v):
                raise ValueError(f"airframe {self.name!r}: parameter {k} = {v} is not finite")
        self._check()
        for k, v in self.params.items():   # plain float attributes
            setattr(self, "_" + k, v)
        dt = self.param_dtype()
        if set(self.DEFAULTS) - set(dt.names):    # a compiled model's parameter not in PLANT_PARAMS
            raise TypeError(f"airframe {self.name!r}: parameters {sorted(set(self.DEFAULTS) - set(dt.names))} "
                            "missing from simplant.airframes.PLANT_PARAMS")
        pr = records(np.array([tuple(self.params.get(k, np.nan) for k in dt.names)], dtype=dt))
        pr.setflags(write=False)
        #: the parameters as the compiled kernels take them: a read-only one-element record
        #: array of :meth:`param_dtype` (``p[0].tau_v``)
        self.params_record = pr

    @classmethod
    def param_dtype(cls) -> np.dtype:
        """The record type of the model's parameters: :data:`PLANT_PARAMS` for a compiled model
        (the simulator's loop flies every compiled model through one call, so they share one
        type; a model reads its own fields, the others are NaN), else one float field per
        ``DEFAULTS`` key."""
        if cls.kernels is not None:
            return PLANT_PARAMS
        return np.dtype([(k, np.float64) for k in cls.DEFAULTS], align=True)

    def _check(self) -> None:
        p = self.params
        if not 0.0 < p["v_min"] < p["v_max"]:
            raise ValueError(f"airframe {self.name!r}: need 0 < v_min < v_max, got "
                             f"v_min = {p['v_min']}, v_max = {p['v_max']}")

    def __getattr__(self, key: str) -> float:
        params = self.__dict__.get("params", {})
        if key in params:
            return params[key]
        raise AttributeError(key)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({', '.join(f'{k}={v:g}' for k, v in self.params.items())})"

    # --- contract -----------------------------------------------------------------------
    def init_state(self, pos, psi, v) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def outputs(self, X: np.ndarray) -> dict:
        """pos (B, 3), psi (B,) wrapped to (-pi, pi], v, omega, phi (B,) from the compiled
        ``outputs`` kernel; the values are columns of one fresh array (not views of X)."""
        if self.kernels is None:  # pragma: no cover - abstract
            raise NotImplementedError
        X = _f64(X)
        out = np.empty((7, X.shape[0])).T      # (B, 7), each column contiguous
        self.kernels[1](X, out)
        return {"pos": out[:, 0:3], "psi": out[:, 3], "v": out[:, 4], "omega": out[:, 5],
                "phi": out[:, 6]}

    # --- helpers ------------------------------------------------------------------------
    def derivatives(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """dX/dt = f(X, U) (contract form), from the compiled ``deriv`` kernel."""
        if self._deriv_kernel is None:  # pragma: no cover - abstract
            raise NotImplementedError
        X = _f64(X)
        out = np.empty_like(X)
        self._deriv_kernel(X, _cmd_rows(U, X), self.params_record, out)
        return out

    def step(self, X: np.ndarray, U: np.ndarray, dt: float) -> np.ndarray:
        """One RK4 (``ode4``) step of the closed loop with U held over the step; a new array.

        The compiled ``fly`` kernel with nsteps = 1 on a copy of X: the same formula as
        ``rk4_step(self.derivatives, X, U, dt)`` (simplant/integrators.py).
        """
        X = np.array(X, dtype=np.float64, order="C")
        self.kernels[0](X, _cmd_rows(U, X), self.params_record, float(dt), 1,
                        np.empty((1, X.shape[0], 3)))
        return X

    def held_step(self, U: np.ndarray, dt: float):
        """``X -> step(X, U, dt)`` for a command held over several plant steps.

        The simulator flies one guidance command for guidance_dt / dt plant steps; U is
        converted once. Same result as :meth:`step` bit for bit. A subclass that overrides
        :meth:`step` (e.g. the JSBSim plant) is called through it.
        """
        if self.kernels is None or type(self).step is not Airframe.step:
            return lambda X: self.step(X, U, dt)
        fly, p, U, dt = self.kernels[0], self.params_record, _f64(U), float(dt)

        def held(X):
            X = np.array(X, dtype=np.float64, order="C")
            fly(X, _cmd_rows(U, X), p, dt, 1, np.empty((1, X.shape[0], 3)))
            return X
        return held

    def fly(self, X: np.ndarray, U: np.ndarray, dt: float, nsteps: int,
            pos_out: np.ndarray) -> None:
        """``nsteps`` plant steps of ``dt`` with U held, in place: X (B, nx) float64,
        C-contiguous; after step s, ``pos_out[s] = X[:, 0:3]`` (pos_out (>= nsteps, B, 3)).

        The compiled ``fly`` kernel; a model without kernels loops :meth:`step`.
        """
        if self.kernels is not None and type(self).step is Airframe.step:
            self.kernels[0](X, _f64(U), self.params_record, float(dt), int(nsteps), pos_out)
            return
        for s in range(int(nsteps)):
            X[...] = self.step(X, U, dt)
            pos_out[s] = X[:, 0:3]

    def turn_rate_limit(self, v) -> np.ndarray:
        """Largest steady turn rate the autopilot can fly at speed ``v`` (rad/s)."""
        raise NotImplementedError

    def _base_state(self, pos, psi, v) -> tuple[np.ndarray, int]:
        pos = np.atleast_2d(np.asarray(pos, dtype=float))
        B = pos.shape[0]
        X = np.zeros((B, self.nx))
        X[:, 0:3] = pos
        X[:, 3] = np.broadcast_to(np.asarray(psi, dtype=float), (B,))
        X[:, 4] = np.clip(np.broadcast_to(np.asarray(v, dtype=float), (B,)),
                          self.params["v_min"], self.params["v_max"])
        return X, B


#: The airframes by the name a scenario's ``airframe.model`` gives: ``"module:Class"`` (imported
#: when first built) or the class itself (:func:`register_airframe`). The one door of a new airframe
#: (docs/interfaces.md, "To add X"): the simulator's loop, the SITL world, ``fleet-sim`` and the
#: scenario's choice read it.
AIRFRAMES: dict[str, Any] = {
    "yf22": "simplant.yf22:YF22",
    "zhang": "simplant.zhang:Zhang",
    "jsbsim": "simplant.jsbsim_plant:JSBSimAirframe",
}
#: The airframes whose compiled laws (``kernels``) the simulator's loop flies, in the order of its
#: dispatch (simplant/laws.py): an airframe flies law ``k`` when it shares ``LAWS[k]``'s kernels (a
#: variant with other parameters needs no entry here); any other is flown one step at a time.
LAWS = ("yf22", "zhang")


def register_airframe(name: str, target) -> None:
    """Register an airframe class (or ``"module:Class"``) under ``name`` for ``airframe.model``."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"airframe.model = {name!r}: expected a non-empty name")
    AIRFRAMES[name.lower()] = target


def airframe_class(model: str) -> type:
    """The class registered as ``model``; unknown: ValueError naming ``airframe.model``."""
    key = str(model).lower()
    if key not in AIRFRAMES:
        raise ValueError(f"airframe.model = {model!r}: unknown airframe (known: {', '.join(sorted(AIRFRAMES))})")
    target = AIRFRAMES[key]
    if isinstance(target, str):
        import importlib

        mod_name, cls_name = target.split(":")
        target = getattr(importlib.import_module(mod_name), cls_name)
    return target


def law_index(af: Airframe) -> int:
    """The index in :data:`LAWS` of the compiled laws ``af`` flies, or -1 (flown from Python)."""
    if af.kernels is None or type(af).step is not Airframe.step:
        return -1
    for k, name in enumerate(LAWS):
        if airframe_class(name).kernels is af.kernels:
            return k
    return -1


def make_airframe(spec: Any) -> Airframe:
    """Build the airframe named by ``spec['model']`` with the spec's limits and parameters.

    ``spec`` is the scenario's ``airframe`` table (mapping, dataclass or object; see
    :func:`spec_to_dict`) or just a model name (:data:`AIRFRAMES`). An unknown model, or keys the
    model does not know, raise ``ValueError`` naming them.
    """
    d = spec_to_dict(spec)
    cls = airframe_class(d.pop("model", "yf22"))
    d = {k: v for k, v in d.items() if v is not None}
    return cls(**d)
