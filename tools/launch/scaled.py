"""A scenario for N agents other than the file's own: TOML written into the run folder.

The places are ``policy_solver.formation.default_thetas(N)`` (the roles' documented
generalisation), the extra aircraft start where the world puts them
(``simplant.world.fleet_initial``), swaps naming agents beyond N are dropped. For the safe
method the circle widens so that neighbouring places stay more than 2 D_s apart, and the
radio's range ``r_c`` to at least 4 r_r (across the ring twice over, as the campaign's); nothing
else changes. The paper's methods solve their policy for N != 3 on first use (agent/guidance.py).
"""
from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        x = float(v)
        return "inf" if x == math.inf else "-inf" if x == -math.inf else "nan" if x != x else repr(x)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def dumps_toml(doc: dict) -> str:
    """Enough TOML for scenario files: top-level scalars, then one table per dict value."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]"]
            lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items() if not isinstance(vv, dict)]
            for kk, vv in v.items():
                if isinstance(vv, dict):
                    lines.append(f"{kk} = {_toml_value(vv)}")
    return "\n".join(lines) + "\n"


def scaled_scenario(scn, n: int, out_path: Path, spacing: float | None = None,
                    method: str | None = None) -> Path:
    """Write ``scn`` re-made for ``n`` agents to ``out_path`` and return the path; with
    ``spacing`` the formation radius grows so that neighbouring places are at least that far
    apart (``agent.safe.reconfig.formation_radius``); with ``method`` the file flies it (a
    method's own limits on N are checked against the method that flies)."""
    from policy_solver.formation import default_thetas
    from simplant.world import fleet_initial

    raw = copy.deepcopy(scn.raw)
    pos, psi, v = fleet_initial(scn, n)
    fm = raw.setdefault("formation", {})
    if fm.get("shape") is not None:                  # a shape of N places (agent/shapes.py): N changes
        fm["n"] = int(n)
        if spacing is not None:
            fm["spacing"] = max(float(fm.get("spacing", spacing)), float(spacing))
    elif fm.get("offsets") is not None:
        raise ValueError(f"formation.offsets: {len(fm['offsets'])} places given, {n} asked: give a shape to resize")
    else:
        fm["thetas"] = [float(x) for x in default_thetas(n)]
    if spacing is not None and fm.get("thetas") is not None:
        from agent.shapes import formation_radius
        fm["r_r"] = max(float(fm["r_r"]), formation_radius(n, spacing, float(fm["r_r"])))
        if float(fm.get("r_c", math.inf)) < 4.0 * fm["r_r"]:   # the radio reaches across the wider ring (as the campaign's)
            fm["r_c"] = 4.0 * fm["r_r"]
    fm["swaps"] = [s for s in fm.get("swaps", []) if max(s["agents"]) <= n]
    fl = raw.setdefault("fleet", {})
    fl["positions"] = [[float(x) for x in p] for p in pos]
    fl["headings"] = [float(x) for x in psi]
    fl["speeds"] = [float(x) for x in v]
    if method is not None:
        raw.setdefault("guidance", {})["method"] = method
    raw["name"] = f"{scn.name}-n{n}"
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(dumps_toml(raw))
    return out_path


def places_start(raw: dict) -> dict:
    """Fleet overrides that start every agent on its place at t = 0 (heading psi_r(0), v_r(0))."""
    from agent.navigation import formation_offsets

    ref, fm = raw["reference"], raw["formation"]
    if fm.get("thetas") is not None:
        th = np.asarray(fm["thetas"], float)
        f = formation_offsets(th[None], np.array([[float(ref["psi0"])]]),
                              np.full((1, th.size), float(fm["r_r"])))[0]
    else:                                            # offsets or a shape (agent/shapes.py)
        from agent.navigation import frame_offsets
        from agent.scenario import raw_places
        f = frame_offsets(raw_places(fm), np.array([float(ref["psi0"])]))
    p0 = np.asarray(ref["pos0"], float)
    pos = [[float(p0[0] + n), float(p0[1] + e), float(p0[2])] for n, e in f]
    return {"fleet.positions": pos, "fleet.headings": [float(ref["psi0"])] * len(f),
            "fleet.speeds": [float(ref["v_r"][0][1])] * th.size}


def on_place_scenario(name: str, out_path: Path) -> Path:
    """Write scenario ``name`` with the fleet starting on its formation places at t = 0.

    The short-flight start of the tests and quick profiles: formation is "achieved" from the
    first second, so a flight of a few seconds exercises everything after convergence.
    """
    from agent.scenario import load_scenario

    raw = copy.deepcopy(load_scenario(name).raw)
    for key, value in places_start(raw).items():
        section, field = key.split(".")
        raw[section][field] = value
    raw["name"] = f"{raw.get('name', name)}-on-place"
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(dumps_toml(raw))
    return out_path
