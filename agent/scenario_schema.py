"""Readers and checks for scenario TOML values (used by :mod:`agent.scenario`).

Every reader takes ``(path, value)`` and returns the parsed value or raises
:class:`ScenarioError` with one line naming the dotted key and the offending value.
"""
from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

from policy_solver.formation import ALPHA_VB, ALPHA_WB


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
from .multiplexer import METHODS  # noqa: E402  (the code table of the compiled core: hybrid, pid, heuristic, decpomdp, safe)
MAX_SAFE_AGENTS = 10   #: agent.sense.MAX_AGENTS: 3 bits per agent in the int32 advisory word
#: {key: (reader, default)}; reader None = checked by agent.scenario (nested tables, shapes)
TOP = {"name": (string, REQUIRED), "duration": (positive, REQUIRED), "dt": (positive, 0.01),
        "guidance_dt": (positive, 0.02), "reference": (None, REQUIRED), "formation": (None, REQUIRED),
        "guidance": (None, REQUIRED), "airframe": (None, REQUIRED), "fleet": (None, REQUIRED),
        "sensors": (None, {}), "network": (None, {}), "metrics": (None, {}), "safety": (None, {}),
        "tracking": (None, {})}
REFERENCE = {"psi0": (number, REQUIRED), "pos0": (array((3,)), REQUIRED),
              "v_r": (breakpoints, REQUIRED), "omega_r": (breakpoints, REQUIRED),
              "omega_sine": (lambda p, v: section(p, v, SINE), None)}
SINE = {"amplitude": (number, REQUIRED), "frequency": (number, REQUIRED), "start": (nonneg, 0.0)}
FORMATION = {"r_r": (positive, REQUIRED), "r_d": (positive, REQUIRED), "r_p": (positive, REQUIRED),
              "r_c": (positive, REQUIRED), "r_s": (positive, REQUIRED), "thetas": (array((None,)), REQUIRED),
              "swaps": (None, []), "changes": (None, [])}
SWAP = {"t": (nonneg, REQUIRED), "agents": (None, REQUIRED)}
CHANGE = {"t": (nonneg, REQUIRED), "places": (None, REQUIRED)}
GUIDANCE = {"method": (choice(*METHODS), "safe"), "d_filter_n": (positive, 100.0),
             "alpha_vb": (positive, ALPHA_VB), "alpha_wb": (positive, ALPHA_WB),
             "decision_period": (positive, 0.1), "horizon": (pos_int, 3), "policy": (string, "default"),
             "heuristic_omega": (positive, 0.9), "heuristic_dv": (nonneg, 10.0),
             "anti_windup": (choice("clamp", "none"), "clamp"), "bumpless_tau": (nonneg, 0.5),
             "comm_loss_rule": (choice("none_heard", "any_missing"), "none_heard"),
             "policy_start": (choice("command", "feedforward"), "command"),
             **{k: (nonneg, REQUIRED) for k in ("kp_v", "ki_v", "kd_v", "kp_w", "ki_w", "kd_w")}}
AIRFRAME = {"model": (choice("yf22", "zhang", "jsbsim"), REQUIRED), "v_min": (positive, REQUIRED),
             "v_max": (positive, REQUIRED), "omega_max": (positive, REQUIRED), "params": (free_table, {})}
FLEET = {"positions": (None, REQUIRED), "headings": (None, REQUIRED), "speeds": (None, REQUIRED),
          "altitude": (number, REQUIRED)}
SENSORS = {"sigma_pos": (nonneg, 0.0), "sigma_psi": (nonneg, 0.0), "rate": (positive, 100.0),
           "nav_filter": (choice("none", "complementary"), "none"), "filter_tau": (positive, 1.0),
           "sigma_vel": (nonneg, 0.1)}
NETWORK = {"loss": (unit_interval, 0.0), "delay": (nonneg, 0.0), "stale_after": (positive, 0.2),
           "burst_enter": (unit_interval, 0.0), "burst_exit": (unit_interval, 1.0), "burst_loss": (unit_interval, 1.0),
           "partition": (None, None)}
METRICS = {"sse_window": (positive, 50.0), "settle_band": (positive, 2.0)}
#: the safe guidance (docs/safety.md); defaults are the YF-22's (simplant/yf22.py), checked
#: against the plant by tests/test_safety_filter.py
SAFETY = {"filter_all_methods": (boolean, False), "sense": (choice("none", "rules", "decpomdp"), "decpomdp"),
          "layers": (boolean, True), "d_safe": (positive, 7.5), "v_sep": (positive, 6.0),
          "a_acc": (positive, 3.0), "a_dec": (positive, 1.5), "a_lat": (positive, 3.0),
          "bank_max": (positive, 0.7853981633974483), "tau_v": (positive, 2.0), "gamma": (positive, 2.0),
          "t_pred": (nonneg, 0.5), "fresh_age": (positive, 0.25), "max_age": (positive, 3.0),
          "a_peer": (nonneg, 4.0), "alert_miss": (positive, 15.0), "alert_time": (positive, 10.0),
          "clear_range": (positive, 12.0), "kappa": (nonneg, 1.5), "sense_tie": (nonneg, 5.0),
          "layer_h": (positive, 8.0), "alt_tol": (positive, 2.0), "d_conflict": (positive, 12.0),
          "climb_rate": (positive, 3.0), "climb_margin": (nonneg, 3.0)}
#: the safe method's tracking law and PID gains (agent/tracking.py)
TRACKING = {"law": (choice("lookahead", "paper"), "lookahead"), "lookahead": (positive, 25.0),
            **{k: (nonneg, v) for k, v in (("kp_v", 0.2), ("ki_v", 0.0), ("kd_v", 1.0), ("kp_w", 5.0),
                                           ("ki_w", 0.0), ("kd_w", 3.0))}}
