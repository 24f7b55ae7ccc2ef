"""Versioned JSON policy files (format ``hybrid-formation-policy``, version 1; docs/model.md).

Layout::

    {"format": "hybrid-formation-policy", "version": 1,
     "model": {"kind": "formation" | "dpomdp", "params": {...}, "fingerprint": "<sha256>"},
     "horizon": h, "solver": "jesp", "seed": 0, "value": v, "upper_bound": u | null,
     "bound_kind": "qpomdp" | ... | null, "optimal": false, "stopped": null | "time" | "memory",
     "seconds": t, "settings": {...solver options...},
     "agents": [{"n_obs": |Z_i|, "n_actions": |A_i|, "levels": [[a], [a, ...], ...]}, ...],
     "created_by": "policy_solver 0.1.0"}

``levels[t]`` is level ``t`` of :class:`~policy_solver.policy.PolicyTree` (``|Z_i|**t``
actions, history index first observation most significant).  ``params`` is
``FormationParams.to_json()`` for the paper's model, and a size summary for a ``.dpomdp`` model.
Files are written by :mod:`policy_solver.output_file`: atomically (temporary file in the same
directory, fsync, ``os.replace``, mode from the umask) for a regular file, through a symbolic
link to its target, and written through to a device or FIFO.
Every defect found on loading raises :class:`PolicyFileError` naming the field and the value.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from .policy import JointPolicy, PolicyTree
from .result import SolveResult

FORMAT = "hybrid-formation-policy"
VERSION = 1
CREATED_BY = "policy_solver 0.1.0"


class PolicyFileError(ValueError):
    """A policy file that cannot be used; the one-line message names the field and value."""


def _short(v, n: int = 40) -> str:
    s = repr(v)
    return s if len(s) <= n else s[: n - 3] + "..."


def model_record(model) -> dict:
    """The ``model`` entry for ``model`` (a FormationModel or a DecPOMDP)."""
    if hasattr(model, "params") and hasattr(model.params, "to_json"):
        return {"kind": "formation", "params": model.params.to_json(), "fingerprint": model.fingerprint()}
    params = {"name": getattr(model, "name", "dec-pomdp"), "n_agents": int(model.n_agents),
              "n_states": int(model.n_states), "n_actions": [int(a) for a in model.n_actions],
              "n_obs": [int(z) for z in model.n_obs], "discount": float(model.discount)}
    return {"kind": "dpomdp", "params": params, "fingerprint": model.fingerprint()}


def policy_to_json(result: SolveResult, model, settings: dict | None = None, bound_kind: str | None = None) -> dict:
    """The JSON document for ``result`` solved on ``model`` (``upper_bound`` of kind ``bound_kind``)."""
    pol = result.policy
    agents = [{"n_obs": int(t.n_obs), "n_actions": int(model.n_actions[k]),
               "levels": [[int(a) for a in lvl] for lvl in t.actions]} for k, t in enumerate(pol.trees)]
    if settings is None:
        st = result.stats or {}
        settings = {k: st[k] for k in ("restarts", "best_response", "seed_derivation", "last_level_rule")
                    if k in st}
    ub = result.upper_bound
    return {"format": FORMAT, "version": VERSION, "model": model_record(model),
            "horizon": int(result.horizon), "solver": result.solver, "seed": result.seed,
            "value": float(result.value), "upper_bound": None if ub is None else float(ub),
            "bound_kind": bound_kind if ub is not None else None, "optimal": bool(result.optimal),
            "stopped": getattr(result, "stopped", None),
            "seconds": float(result.seconds), "settings": settings, "agents": agents,
            "created_by": CREATED_BY}


def _dumps(doc: dict) -> str:
    """Indented JSON: one line per field of the top-level objects, one line per agent's tree."""
    parts = []
    for key, val in doc.items():
        if key == "agents":
            rows = ",\n".join("  " + json.dumps(ag, separators=(",", ":"), allow_nan=False) for ag in val)
            parts.append(f' "agents": [\n{rows}\n ]')
        elif isinstance(val, dict):
            rows = ",\n".join(f"  {json.dumps(k)}: {json.dumps(v, allow_nan=False)}" for k, v in val.items())
            parts.append(f" {json.dumps(key)}: {{\n{rows}\n }}")
        else:
            body = json.dumps(val, allow_nan=False)
            parts.append(f" {json.dumps(key)}: {body}")
    return "{\n" + ",\n".join(parts) + "\n}\n"


def save_policy(path, result: SolveResult, model, settings: dict | None = None,
                bound_kind: str | None = None) -> Path:
    """Write ``result`` as a policy file at ``path`` (module docstring); returns the path.

    Raises :class:`~policy_solver.output_file.OutputError` (one line) for a path that cannot be
    written (a directory, a missing folder, a block device, ...), OSError for a failing write.
    """
    from .output_file import write_text

    write_text(path, _dumps(policy_to_json(result, model, settings, bound_kind)))
    return Path(path)


def _int(v, field: str, lo: int | None = None) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise PolicyFileError(f"{field}: expected an integer, got {_short(v)}")
    if lo is not None and v < lo:
        raise PolicyFileError(f"{field}: expected an integer >= {lo}, got {v}")
    return v


def _num_or_null(v, field: str):
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise PolicyFileError(f"{field}: expected a finite number or null, got {_short(v)}")
    return float(v)


def policy_from_json(doc, model=None, source: str = "policy") -> tuple[JointPolicy, dict]:
    """Validate a parsed document; returns ``(JointPolicy, meta)`` (meta: everything but agents)."""
    if not isinstance(doc, dict):
        raise PolicyFileError(f"{source}: top level: expected a JSON object, got {type(doc).__name__}")
    if doc.get("format") != FORMAT:
        raise PolicyFileError(f"{source}: format: expected {FORMAT!r}, got {_short(doc.get('format'))}")
    if doc.get("version") != VERSION:
        raise PolicyFileError(f"{source}: version: unsupported value {_short(doc.get('version'))} "
                              f"(this reader knows {VERSION})")
    for key in ("model", "horizon", "solver", "value", "agents"):
        if key not in doc:
            raise PolicyFileError(f"{source}: {key}: missing field")
    m = doc["model"]
    if not isinstance(m, dict) or m.get("kind") not in ("formation", "dpomdp"):
        kind = m.get("kind") if isinstance(m, dict) else m
        raise PolicyFileError(f"{source}: model.kind: expected 'formation' or 'dpomdp', got {_short(kind)}")
    if not isinstance(m.get("fingerprint"), str):
        raise PolicyFileError(f"{source}: model.fingerprint: expected a string, got {_short(m.get('fingerprint'))}")
    h = _int(doc["horizon"], f"{source}: horizon", 1)
    _num_or_null(doc["value"], f"{source}: value")
    _num_or_null(doc.get("upper_bound"), f"{source}: upper_bound")
    agents = doc["agents"]
    if not isinstance(agents, list) or not agents:
        raise PolicyFileError(f"{source}: agents: expected a non-empty list, got {_short(agents)}")
    if model is not None:
        fp = model.fingerprint()
        if m["fingerprint"] != fp:
            raise PolicyFileError(f"{source}: model.fingerprint: {m['fingerprint'][:16]}... does not match the "
                                  f"model's {fp[:16]}... (policy solved for another model)")
        if len(agents) != model.n_agents:
            raise PolicyFileError(f"{source}: agents: {len(agents)} trees, the model has {model.n_agents} agents")
    trees = []
    for k, ag in enumerate(agents):
        f = f"{source}: agents[{k}]"
        if not isinstance(ag, dict):
            raise PolicyFileError(f"{f}: expected an object, got {_short(ag)}")
        z = _int(ag.get("n_obs"), f"{f}.n_obs", 1)
        n_act = model.n_actions[k] if model is not None else _int(ag.get("n_actions"), f"{f}.n_actions", 1)
        if model is not None and z != model.n_obs[k]:
            raise PolicyFileError(f"{f}.n_obs: {z}, the model's agent {k} has {model.n_obs[k]} observations")
        levels = ag.get("levels")
        if not isinstance(levels, list) or len(levels) != h:
            got = len(levels) if isinstance(levels, list) else _short(levels)
            raise PolicyFileError(f"{f}.levels: expected {h} levels (horizon), got {got}")
        acts = []
        for t, lvl in enumerate(levels):
            if not isinstance(lvl, list) or len(lvl) != z ** t:
                got = len(lvl) if isinstance(lvl, list) else _short(lvl)
                raise PolicyFileError(f"{f}.levels[{t}]: expected {z}**{t} = {z ** t} actions, got {got}")
            for q, a in enumerate(lvl):
                if isinstance(a, bool) or not isinstance(a, int) or not 0 <= a < n_act:
                    raise PolicyFileError(f"{f}.levels[{t}][{q}]: action {_short(a)} out of range 0..{n_act - 1}")
            acts.append(lvl)
        trees.append(PolicyTree(z, acts))
    meta = {key: v for key, v in doc.items() if key != "agents"}
    return JointPolicy(trees), meta


def load_policy(path, model=None) -> tuple[JointPolicy, dict]:
    """Read and validate a policy file; with ``model``, also check its fingerprint and sizes."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise PolicyFileError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise PolicyFileError(f"{path}: cannot read ({type(e).__name__}: {e})") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise PolicyFileError(f"{path}: not valid JSON ({e.msg}: line {e.lineno} column {e.colno}); "
                              f"truncated or not a policy file?") from None
    return policy_from_json(doc, model, source=str(path))
