"""Scenario: every parameter of one experiment (docs/interfaces.md "Scenario", docs/guidance.md).

``load_scenario(name_or_path)`` reads a TOML file (shipped names: ``paper-tracking`` Sec. 5.2,
``paper-collision`` Sec. 5.3, ``zhang`` Sec. 5.4, in ``agent/scenarios/``) into frozen
dataclasses. Unknown keys, wrong types and out-of-range values raise :class:`ScenarioError`
with one line naming the dotted key and the value. ``Scenario.override({"a.b": v})`` returns a
re-validated copy. Arrays are read-only numpy arrays.
"""
from __future__ import annotations

import copy
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from . import scenario_schema as S
from .scenario_schema import AIRFRAME, FLEET, FORMATION, REFERENCE, SWAP, TOP, ScenarioError
from .safe.rough_air import check_envelope, spaced
from .scenario_specs import (FAULT_KINDS, AirframeSpec, Change, Fault, Intruder, FleetSpec, FormationSpec, GuidanceParams, MetricsSpec,
                             NetworkSpec, OmegaSine, ReferenceSpec, SafetySpec, SensorSpec, Swap,
                             TrackingSpec, WindSpec, piecewise_linear, table_schema)

#: the flat tables' schemas, read from their dataclasses (agent/scenario_specs.py owns the names,
#: defaults, checks and units)
GUIDANCE, SENSORS, NETWORK, METRICS, SAFETY, TRACKING, WIND = (
    table_schema(c) for c in (GuidanceParams, SensorSpec, NetworkSpec, MetricsSpec, SafetySpec, TrackingSpec, WindSpec))

__all__ = ["ScenarioError", "Scenario", "ReferenceSpec", "OmegaSine", "FormationSpec", "Swap", "Change",
           "SafetySpec", "TrackingSpec",
           "GuidanceParams", "AirframeSpec", "FleetSpec", "SensorSpec", "NetworkSpec",
           "MetricsSpec", "load_scenario", "scenario_from_dict", "shipped_scenarios", "piecewise_linear"]


@dataclass(frozen=True)
class Scenario:
    """One experiment of Sec. 5 (docs/interfaces.md); ``raw`` is the validated TOML document."""
    name: str
    duration: float
    dt: float
    guidance_dt: float
    reference: ReferenceSpec
    formation: FormationSpec
    guidance: GuidanceParams
    airframe: AirframeSpec
    fleet: FleetSpec
    sensors: SensorSpec
    network: NetworkSpec
    metrics: MetricsSpec
    safety: SafetySpec = SafetySpec()
    tracking: TrackingSpec = TrackingSpec()
    faults: tuple = ()     # Fault, in the [[faults]] order
    intruders: tuple = ()  # Intruder: aircraft outside the fleet, heard by ADS-B only
    wind: WindSpec = WindSpec()
    raw: dict = field(repr=False, compare=False, default_factory=dict)

    @property
    def n_agents(self) -> int:
        """N, the number of formation places."""
        return int(self.formation.thetas.shape[0])

    @property
    def methods(self) -> tuple:
        """Each aircraft's guidance method: ``fleet.methods`` where it names one, else the
        fleet's ``guidance.method``."""
        m = self.fleet.methods or ("",) * self.n_agents
        return tuple(x or self.guidance.method for x in m)

    def v_r(self, t) -> np.ndarray:
        """Shortcut for ``reference.v_r``."""
        return self.reference.v_r(t)

    def omega_r(self, t) -> np.ndarray:
        """Shortcut for ``reference.omega_r``."""
        return self.reference.omega_r(t)

    def thetas_at(self, t) -> np.ndarray:
        """Shortcut for ``formation.thetas_at`` (Sec. 5.3 swaps)."""
        return self.formation.thetas_at(t)

    def override(self, changes: dict[str, Any]) -> "Scenario":
        """A copy with dotted keys replaced (``{"guidance.method": "pid"}``), validated again.
        The places are given one way: setting ``formation.thetas``, ``offsets`` or ``shape``
        drops the other two (and ``n`` with the shape)."""
        raw = copy.deepcopy(self.raw)
        ways = {"formation.thetas": ("offsets", "shape", "n"), "formation.offsets": ("thetas", "shape", "n"),
                "formation.shape": ("thetas", "offsets")}
        for key in changes:
            for other in ways.get(key, ()):
                if f"formation.{other}" not in changes:
                    raw.get("formation", {}).pop(other, None)
        for key, value in changes.items():
            *head, last = key.split(".")
            node = raw
            for h in head:
                node = node.setdefault(h, {})
                if not isinstance(node, dict):
                    raise ScenarioError(f"{key} = {value!r}: {h} is not a table")
            node[last] = value
        return scenario_from_dict(raw, source=f"{self.name} (overridden)")


def _passthrough(spec: dict) -> dict:
    """Spec with reader None replaced by identity (value checked later by the caller)."""
    return {k: ((lambda p, v: v) if r is None else r, d) for k, (r, d) in spec.items()}


def _places(fm: dict, given: dict) -> tuple[str, np.ndarray | None]:
    """The formation's places from exactly one of ``thetas`` (the paper's ring), ``offsets`` or
    ``shape`` (with ``n`` and ``spacing``; agent/shapes.py): ``fm["thetas"]`` set in place (the
    places' bearings for offsets and shapes); returns the key that gave them and the offsets
    (None for a ring)."""
    from .shapes import shape_offsets

    keys = [k for k in ("thetas", "offsets", "shape") if fm[k] is not None]
    if len(keys) != 1:
        raise S.fail("formation", {k: given.get(k) for k in ("thetas", "offsets", "shape")},
                     "give the places one way: thetas, offsets or shape")
    if fm["n"] is not None and keys[0] != "shape":
        raise S.fail("formation.n", fm["n"], "goes with formation.shape (thetas and offsets give their own N)")
    if keys[0] == "thetas":
        return "thetas", None
    if keys[0] == "shape":
        if fm["n"] is None:
            raise S.fail("formation.n", None, f"formation.shape = {fm['shape']!r} needs the number of places n")
        off = shape_offsets(fm["shape"], fm["n"], fm["spacing"])
    else:
        off = np.asarray(fm["offsets"], dtype=float)
    fm["thetas"] = np.arctan2(off[:, 1], off[:, 0])
    return keys[0], off


def raw_places(formation: dict) -> np.ndarray:
    """The places ``(N, 2)`` (right, fwd) a ``[formation]`` table gives (parsed TOML, checked as
    the loader checks it): its ring, its offsets or its shape."""
    fm = S.section("formation", formation, _passthrough(FORMATION))
    _, off = _places(fm, formation)
    return FormationSpec(fm["r_r"], fm["r_d"], fm["r_p"], fm["r_c"], fm["r_s"], fm["thetas"], offsets=off).places()


def _check_spacing(fm: dict, formation, key: str, d_safe: float) -> None:
    """The safe guidance cannot hold two places closer than 2 D_s (each aircraft keeps D_s from
    the other): one line naming the field that sets them and the distance."""
    from .shapes import PLACE_SPACING, closest_pair

    i, j, d = closest_pair(formation.places())
    if d >= 2.0 * d_safe - 1e-9:
        return
    why = f"the safe guidance holds places at least 2 d_safe = {2 * d_safe:g} m apart ({PLACE_SPACING:g} m recommended)"
    if key == "shape":
        raise S.fail("formation.spacing", fm["spacing"], why)
    if key == "offsets":
        raise S.fail(f"formation.offsets[{j}]", [float(x) for x in formation.offsets[j]],
                     f"{d:.3g} m from offsets[{i}]; {why}")
    raise S.fail("formation.r_r", fm["r_r"], f"places {i + 1} and {j + 1} of thetas are {d:.3g} m apart; {why}")


def scenario_from_dict(raw: dict, source: str = "<dict>") -> Scenario:
    """Validate a parsed TOML document and build the :class:`Scenario` (module docstring)."""
    top = S.section("", raw, _passthrough(TOP))
    ref = S.section("reference", top["reference"], REFERENCE)
    sine = OmegaSine(**ref["omega_sine"]) if ref["omega_sine"] is not None else None
    reference = ReferenceSpec(ref["psi0"], ref["pos0"], ref["v_r"], ref["omega_r"], sine)

    fm = S.section("formation", top["formation"], _passthrough(FORMATION))
    places_key, offsets = _places(fm, raw["formation"])
    n = fm["thetas"].shape[0]
    if fm["r_c"] <= fm["r_r"]:
        raise S.fail("formation.r_c", fm["r_c"], f"must exceed r_r = {fm['r_r']} (the formation must fit in range)")
    if fm["r_s"] > fm["r_p"]:
        raise S.fail("formation.r_s", fm["r_s"], f"must not exceed r_p = {fm['r_p']} (collision inside danger zone)")
    if not isinstance(fm["swaps"], list):
        raise S.fail("formation.swaps", fm["swaps"], "expected a list of tables {t, agents}")
    swaps = []
    for k, sw in enumerate(fm["swaps"]):
        d = S.section(f"formation.swaps[{k}]", sw, _passthrough(SWAP))
        ag = d["agents"]
        if (not isinstance(ag, list) or len(ag) != 2 or any(isinstance(a, bool) or not isinstance(a, int) for a in ag)
                or not all(1 <= a <= n for a in ag) or ag[0] == ag[1]):
            raise S.fail(f"formation.swaps[{k}].agents", ag, f"expected two different agents in 1..{n}")
        swaps.append(Swap(d["t"], (ag[0], ag[1])))
    if not isinstance(fm["changes"], list):
        raise S.fail("formation.changes", fm["changes"], "expected a list of tables {t, places}")
    changes = []
    for k, ch in enumerate(fm["changes"]):
        d = S.section(f"formation.changes[{k}]", ch, _passthrough(S.CHANGE))
        pl = d["places"]
        if (not isinstance(pl, list) or any(isinstance(a, bool) or not isinstance(a, int) for a in pl)
                or sorted(pl) != list(range(1, n + 1))):
            raise S.fail(f"formation.changes[{k}].places", pl, f"expected a permutation of 1..{n}")
        changes.append(Change(d["t"], tuple(pl)))
    formation = FormationSpec(fm["r_r"], fm["r_d"], fm["r_p"], fm["r_c"], fm["r_s"], fm["thetas"], tuple(swaps),
                              tuple(changes), offsets)

    g = S.section("guidance", top["guidance"], GUIDANCE)
    guidance = GuidanceParams(**g)
    if guidance.method == "safe" and n > S.MAX_SAFE_AGENTS:
        size_key = "n" if places_key == "shape" else places_key
        raise S.fail(f"formation.{size_key}", raw["formation"][size_key],
                     f"{n} agents: the safe guidance coordinates at most {S.MAX_SAFE_AGENTS} (its plan's bit masks)")
    dt, gdt = top["dt"], top["guidance_dt"]
    ratio = gdt / dt
    if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
        raise S.fail("guidance_dt", gdt, f"must be a whole multiple of dt = {dt}")
    if guidance.decision_period < gdt - 1e-12:
        raise S.fail("guidance.decision_period", guidance.decision_period, f"must be >= guidance_dt = {gdt}")
    if top["duration"] < dt:
        raise S.fail("duration", top["duration"], f"must be >= dt = {dt}")

    af = S.section("airframe", top["airframe"], AIRFRAME)
    if af["v_max"] <= af["v_min"]:
        raise S.fail("airframe.v_max", af["v_max"], f"must exceed v_min = {af['v_min']}")
    airframe = AirframeSpec(**af)

    fl = S.section("fleet", top["fleet"], _passthrough(FLEET))
    fleet = FleetSpec(S.array((n, 3))("fleet.positions", fl["positions"]),
                      S.array((n,))("fleet.headings", fl["headings"]),
                      S.array((n,), S.positive)("fleet.speeds", fl["speeds"]), fl["altitude"],
                      _methods(fl["methods"], n))
    if "safe" in fleet.methods and n > S.MAX_SAFE_AGENTS:
        raise S.fail("fleet.methods", list(fleet.methods),
                     f"{n} agents: the safe guidance coordinates at most {S.MAX_SAFE_AGENTS} (its plan's bit masks)")
    if abs(fleet.altitude + reference.pos0[2]) > 1e-9:
        raise S.fail("fleet.altitude", fleet.altitude,
                     f"must equal the reference altitude -reference.pos0[2] = {-reference.pos0[2]}")

    wind = WindSpec(**S.section("wind", top["wind"], WIND))
    scn = Scenario(top["name"], top["duration"], dt, gdt, reference, formation, guidance, airframe, fleet,
                    SensorSpec(**S.section("sensors", top["sensors"], SENSORS)),
                    _network(S.section("network", top["network"], _passthrough(NETWORK)), n),
                    MetricsSpec(**S.section("metrics", top["metrics"], METRICS)),
                    spaced(SafetySpec(**S.section("safety", top["safety"], SAFETY)), wind.turbulence, fleet.altitude),
                    TrackingSpec(**S.section("tracking", top["tracking"], TRACKING)),
                    faults=_faults(top["faults"], n, top["duration"]), intruders=_intruders(top["intruders"]),
                    wind=wind, raw=copy.deepcopy(raw))
    methods = {guidance.method, *(m for m in fleet.methods if m)}
    if "safe" in methods:
        _check_spacing(fm, formation, places_key, scn.safety.d_safe)
    if offsets is not None and methods & {"hybrid", "decpomdp"}:
        raise S.fail(f"formation.{places_key}", raw["formation"][places_key],
                     "the paper's policy methods (hybrid, decpomdp) model places on a ring: give formation.thetas")
    check_envelope(scn)
    return scn


def _methods(raw, n: int) -> tuple:
    """``fleet.methods``: empty, or one method name per aircraft ("" for the fleet's)."""
    from .multiplexer import METHODS
    if not isinstance(raw, (list, tuple)) or (raw and len(raw) != n):
        raise S.fail("fleet.methods", raw, f"expected a list of {n} method names (\"\" for the fleet's guidance.method)")
    for k, m in enumerate(raw):
        if m != "" and m not in METHODS:
            raise S.fail(f"fleet.methods[{k}]", m, f"expected one of {', '.join(METHODS)} or \"\" (the fleet's)")
    return tuple(raw)


def _intruders(raw) -> tuple:
    """``[[intruders]]`` (agent/scenario_specs.py ``Intruder``), checked."""
    if not isinstance(raw, (list, tuple)):
        raise S.fail("intruders", raw, "expected a list of tables {t_cpa, angle, speed, alt, miss, adsb_rate}")
    return tuple(Intruder(**S.section(f"intruders[{k}]", x, S.INTRUDER)) for k, x in enumerate(raw))


def _faults(raw, n: int, duration: float) -> tuple:
    """``[[faults]]`` (agent/scenario_specs.py ``Fault``), checked: kinds, agents, a freeze's
    duration, a restart only of a killed agent."""
    if not isinstance(raw, (list, tuple)):
        raise S.fail("faults", raw, "expected a list of tables {kind, agent, t, duration}")
    out = []
    for k, f in enumerate(raw):
        d = S.section(f"faults[{k}]", f, _passthrough(S.FAULT))
        if d["kind"] not in FAULT_KINDS:
            raise S.fail(f"faults[{k}].kind", d["kind"], f"expected one of {', '.join(FAULT_KINDS)}")
        a = d["agent"]
        if isinstance(a, bool) or not isinstance(a, int) or not 1 <= a <= n:
            raise S.fail(f"faults[{k}].agent", a, f"expected an agent in 1..{n}")
        if d["kind"] == "freeze" and not d["duration"] > 0:
            raise S.fail(f"faults[{k}].duration", d["duration"], "a freeze needs a duration > 0 s")
        out.append(Fault(d["kind"], a, float(d["t"]), float(d["duration"])))
    for a in range(1, n + 1):
        dead = False
        for k, f in sorted(((k, f) for k, f in enumerate(out) if f.agent == a), key=lambda x: x[1].t):
            if f.kind == "restart" and not dead:
                raise S.fail(f"faults[{k}]", f.label(), f"agent {a} is not dead at t = {f.t:g} s (kill it first)")
            dead = (dead or f.kind == "kill") and f.kind != "restart"
    return tuple(out)


def _network(d: dict, n: int) -> NetworkSpec:
    if d["burst_enter"] > 0 and d["burst_exit"] <= 0:
        raise S.fail("network.burst_exit", d["burst_exit"], "must be > 0 when burst_enter > 0 (the channel never recovers)")
    p = d["partition"]
    if p is not None:
        if (not isinstance(p, list) or len(p) != 3 or isinstance(p[0], bool) or not isinstance(p[0], int)
                or not 1 <= p[0] <= n or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in p[1:])
                or not 0 <= p[1] < p[2]):
            raise S.fail("network.partition", p, f"expected [agent in 1..{n}, t0, t1] with 0 <= t0 < t1")
        d = {**d, "partition": (int(p[0]), float(p[1]), float(p[2]))}
    return NetworkSpec(**d)


def shipped_scenarios() -> list[str]:
    """Names of the scenario files shipped in ``agent/scenarios/``."""
    d = resources.files("agent") / "scenarios"
    return sorted(p.name[:-5] for p in d.iterdir() if p.name.endswith(".toml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a shipped scenario by name or a TOML file by path; errors are :class:`ScenarioError`."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise ScenarioError(f"scenario file {str(p)!r}: not found")
        text, source = p.read_text(encoding="utf-8"), str(p)
    else:
        res = resources.files("agent") / "scenarios" / f"{name_or_path}.toml"
        if not res.is_file():
            raise ScenarioError(f"scenario {str(name_or_path)!r}: no such shipped scenario "
                                f"(known: {', '.join(shipped_scenarios())})")
        text, source = res.read_text(encoding="utf-8"), str(name_or_path)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{source}: not valid TOML ({e})") from None
    try:
        return scenario_from_dict(raw, source)
    except ScenarioError as e:
        raise ScenarioError(f"{source}: {e}") from None
