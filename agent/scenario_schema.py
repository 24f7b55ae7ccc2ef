"""Readers and checks for scenario TOML values (used by :mod:`agent.scenario`).

Every reader takes ``(path, value)`` and returns the parsed value or raises
:class:`ScenarioError` with one line naming the dotted key and the offending value.
"""
from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np


class ScenarioError(ValueError):
    """A scenario file or override is malformed: the message names the key and the value."""


REQUIRED = object()   # marker: the key has no default


def fail(path: str, value: Any, why: str) -> ScenarioError:
    """The one-line error ``key = value: why`` (value shortened to 60 characters)."""
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return ScenarioError(f"{path} = {text}: {why}")


def number(path: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise fail(path, v, "expected a number")
    if not math.isfinite(v):
        raise fail(path, v, "expected a finite number")
    return float(v)


def positive(path: str, v: Any) -> float:
    x = number(path, v)
    if x <= 0:
        raise fail(path, v, "must be > 0")
    return x


def nonneg(path: str, v: Any) -> float:
    x = number(path, v)
    if x < 0:
        raise fail(path, v, "must be >= 0")
    return x


def unit_interval(path: str, v: Any) -> float:
    x = number(path, v)
    if not 0 <= x <= 1:
        raise fail(path, v, "must be in [0, 1]")
    return x


def pos_int(path: str, v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise fail(path, v, "expected an integer")
    if v < 1:
        raise fail(path, v, "must be >= 1")
    return int(v)


def boolean(path: str, v: Any) -> bool:
    if not isinstance(v, bool):
        raise fail(path, v, "expected true or false")
    return v


def string(path: str, v: Any) -> str:
    if not isinstance(v, str) or not v:
        raise fail(path, v, "expected a non-empty string")
    return v


def choice(*options: str) -> Callable[[str, Any], str]:
    def read(path: str, v: Any) -> str:
        if v not in options:
            raise fail(path, v, f"must be one of {', '.join(options)}")
        return v
    return read


def array(shape: tuple, check: Callable[[str, Any], float] = number) -> Callable[[str, Any], np.ndarray]:
    """A nested list of numbers of the given shape (``None`` in the shape = any length >= 1)."""
    def read(path: str, v: Any) -> np.ndarray:
        def walk(x, depth, p):
            if depth == len(shape):
                return check(p, x)
            if not isinstance(x, list):
                raise fail(p, x, f"expected a list (shape {_shape_text(shape)})")
            n = shape[depth]
            if (n is None and len(x) < 1) or (n is not None and len(x) != n):
                raise fail(p, x, f"expected {'at least 1' if n is None else n} entries, got {len(x)}")
            return [walk(e, depth + 1, f"{p}[{k}]") for k, e in enumerate(x)]
        out = np.array(walk(v, 0, path), dtype=float)
        out.setflags(write=False)
        return out
    return read


def _shape_text(shape: tuple) -> str:
    return "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"


def breakpoints(path: str, v: Any) -> np.ndarray:
    """``[[t, value], ...]`` with non-decreasing times >= 0 (a repeated time is a step)."""
    pts = array((None, 2))(path, v)
    t = pts[:, 0]
    if t[0] < 0:
        raise fail(path + "[0][0]", float(t[0]), "times must be >= 0")
    bad = np.nonzero(np.diff(t) < 0)[0]
    if bad.size:
        k = int(bad[0]) + 1
        raise fail(f"{path}[{k}][0]", float(t[k]), "times must be non-decreasing")
    return pts


def free_table(path: str, v: Any) -> dict:
    """A table of model parameters (numbers, booleans or strings), checked by its consumer."""
    if not isinstance(v, dict):
        raise fail(path, v, "expected a table")
    for k, x in v.items():
        if isinstance(x, bool) or isinstance(x, str):
            continue
        if isinstance(x, (int, float)):
            number(f"{path}.{k}", x)
            continue
        raise fail(f"{path}.{k}", x, "expected a number, boolean or string")
    return dict(v)


def section(path: str, raw: Any, spec: dict) -> dict:
    """Check a table against ``spec = {key: (reader, default)}``: unknown, missing, bad values."""
    if not isinstance(raw, dict):
        raise fail(path or "<top>", raw, "expected a table")
    for k in raw:
        if k not in spec:
            raise fail(_join(path, k), raw[k], f"unknown key (known: {', '.join(sorted(spec))})")
    out = {}
    for k, (reader, default) in spec.items():
        p = _join(path, k)
        if k not in raw:
            if default is REQUIRED:
                raise ScenarioError(f"{p}: missing (required)")
            out[k] = default
        else:
            out[k] = reader(p, raw[k])
    return out


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


# ------------------------------------------------------------------ the scenario's tables
MAX_SAFE_AGENTS = 63   #: the plan's and the filter's per-fleet-member bit masks (INPUT blockers, CONFIG uncoop) are int64
#: {key: (reader, default)}; reader None = checked by agent.scenario (nested tables, shapes). The
#: flat tables ([guidance], [sensors], [network], [metrics], [safety], [tracking]) are owned by
#: their dataclasses in agent/scenario_specs.py (``table_schema``)
TOP = {"name": (string, REQUIRED), "duration": (positive, REQUIRED), "dt": (positive, 0.01),
        "guidance_dt": (positive, 0.02), "reference": (None, REQUIRED), "formation": (None, REQUIRED),
        "guidance": (None, REQUIRED), "airframe": (None, REQUIRED), "fleet": (None, REQUIRED),
        "sensors": (None, {}), "network": (None, {}), "metrics": (None, {}), "safety": (None, {}),
        "tracking": (None, {}), "faults": (None, ()), "intruders": (None, ()), "wind": (None, {})}
REFERENCE = {"psi0": (number, REQUIRED), "pos0": (array((3,)), REQUIRED),
              "v_r": (breakpoints, REQUIRED), "omega_r": (breakpoints, REQUIRED),
              "omega_sine": (lambda p, v: section(p, v, SINE), None)}
SINE = {"amplitude": (number, REQUIRED), "frequency": (number, REQUIRED), "start": (nonneg, 0.0)}
FORMATION = {"r_r": (positive, REQUIRED), "r_d": (positive, REQUIRED), "r_p": (positive, REQUIRED),
              "r_c": (positive, REQUIRED), "r_s": (positive, REQUIRED), "thetas": (array((None,)), None),
              "offsets": (array((None, 2)), None), "shape": (choice("ring", "two-rings", "v", "grid", "line"), None),
              "n": (pos_int, None), "spacing": (positive, 20.0),
              "swaps": (None, []), "changes": (None, [])}
SWAP = {"t": (nonneg, REQUIRED), "agents": (None, REQUIRED)}
CHANGE = {"t": (nonneg, REQUIRED), "places": (None, REQUIRED)}
INTRUDER = {"t_cpa": (nonneg, REQUIRED), "angle": (number, 90.0), "speed": (positive, 40.0), "alt": (number, 0.0),
            "miss": (number, 0.0), "adsb_rate": (positive, 1.0), "turn": (number, 0.0)}
FAULT = {"kind": (string, REQUIRED), "agent": (None, REQUIRED), "t": (nonneg, REQUIRED), "duration": (nonneg, 0.0)}
AIRFRAME = {"model": (string, REQUIRED),   # a name of simplant.airframes.AIRFRAMES, checked there
             "v_min": (positive, REQUIRED),
             "v_max": (positive, REQUIRED), "omega_max": (positive, REQUIRED), "params": (free_table, {})}
FLEET = {"positions": (None, REQUIRED), "headings": (None, REQUIRED), "speeds": (None, REQUIRED),
          "altitude": (number, REQUIRED), "methods": (None, [])}
