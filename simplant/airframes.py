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
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from .integrators import rk4_step

G = 9.80665  # standard gravity, m/s^2 (ISO 80000-3)


def wrap_pi(a: np.ndarray) -> np.ndarray:
    """Wrap angles to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2.0 * np.pi)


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


class Airframe:
    """Base class: a batched closed-loop aircraft ``dX/dt = f(X, U)``.

    Subclasses set ``name``, ``nx``, ``DEFAULTS`` (parameter -> value) and implement
    :meth:`init_state`, :meth:`derivatives` and :meth:`outputs`. Column layout common to all:
    ``X[:, 0:3]`` = NED position, ``X[:, 3]`` = psi (unwrapped), ``X[:, 4]`` = airspeed v.
    """

    name = "base"
    nx = 5
    DEFAULTS: dict[str, float] = {}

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
        for k, v in self.params.items():   # plain float attributes: no dict look-ups in _f
            setattr(self, "_" + k, v)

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

    def outputs(self, X: np.ndarray) -> dict:  # pragma: no cover - abstract
        raise NotImplementedError

    # --- helpers ------------------------------------------------------------------------
    def derivatives(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """dX/dt = f(X, U) (contract form); subclasses implement :meth:`_prepare`, :meth:`_f`."""
        return self._f(X, self._prepare(U))

    def _prepare(self, U: np.ndarray):
        """Per-command work done once per step (U is held over an RK4 step)."""
        return U

    def _f(self, X: np.ndarray, P) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def step(self, X: np.ndarray, U: np.ndarray, dt: float) -> np.ndarray:
        """One RK4 (``ode4``) step of the closed loop with U held over the step.

        Identical to ``rk4_step(self.derivatives, X, U, dt)``; the command-only work
        (saturations of U) is done once instead of four times.
        """
        return rk4_step(self._f, X, self._prepare(U), dt)

    def held_step(self, U: np.ndarray, dt: float):
        """``X -> step(X, U, dt)`` for a command held over several plant steps.

        The simulator flies one guidance command for guidance_dt / dt plant steps: the
        command-only work (:meth:`_prepare`) is then done once per command instead of once
        per step. Same arithmetic as :meth:`step`, so the same result bit for bit. A subclass
        that overrides :meth:`step` (e.g. the JSBSim plant) is called through it.
        """
        if type(self).step is not Airframe.step:
            return lambda X: self.step(X, U, dt)
        f, P = self._f, self._prepare(U)
        return lambda X: rk4_step(f, X, P, dt)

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

    @staticmethod
    def _kinematics(dX: np.ndarray, psi, v, hdot) -> None:
        """Flight-path kinematics without wind (Beard & McLain ch. 9, guidance models).

        n' = v cos(gamma) cos(psi), e' = v cos(gamma) sin(psi), d' = -hdot with
        sin(gamma) = hdot / v (heading = course: no wind, no sideslip).

        Written into ``dX[:, 0:3]`` with ``out=`` (no temporaries for the products); the
        transcendental functions keep contiguous outputs, as their SIMD loops may depend
        on the layout.
        """
        vh = v * v
        np.subtract(vh, hdot * hdot, out=vh)
        np.maximum(vh, 0.0, out=vh)
        np.sqrt(vh, out=vh)
        np.multiply(vh, np.cos(psi), out=dX[:, 0])
        np.multiply(vh, np.sin(psi), out=dX[:, 1])
        np.negative(hdot, out=dX[:, 2])

    def _altitude_hold(self, h, hdot, h_cmd):
        """Second-order altitude hold (Beard & McLain ch. 9 altitude design model).

        hdot_c = sat(k_h (h_c - h), +-hdot_max);  hddot = (hdot_c - hdot) / tau_h.
        """
        lim = self._hdot_max
        hdot_c = np.minimum(np.maximum(self._k_h * (h_cmd - h), -lim), lim)
        return (hdot_c - hdot) * (1.0 / self._tau_h)


_REGISTRY: dict[str, str] = {
    "yf22": "simplant.yf22:YF22",
    "zhang": "simplant.zhang:Zhang",
    "jsbsim": "simplant.jsbsim_plant:JSBSimAirframe",
}


def make_airframe(spec: Any) -> Airframe:
    """Build the airframe named by ``spec['model']`` with the spec's limits and parameters.

    ``spec`` is the scenario's ``airframe`` table (mapping, dataclass or object; see
    :func:`spec_to_dict`) or just a model name. Keys the model does not know raise
    ``ValueError`` naming them.
    """
    d = spec_to_dict(spec)
    model = str(d.pop("model", "yf22")).lower()
    if model not in _REGISTRY:
        raise ValueError(f"airframe model {model!r} unknown; choose one of {sorted(_REGISTRY)}")
    import importlib

    mod_name, cls_name = _REGISTRY[model].split(":")
    cls = getattr(importlib.import_module(mod_name), cls_name)
    d = {k: v for k, v in d.items() if v is not None}
    return cls(**d)
