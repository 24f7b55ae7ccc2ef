"""The records of a scenario (docs/interfaces.md "Scenario"): frozen dataclasses, one a TOML
table, each with the accessors its users need (the reference's v_r/omega_r at times, the
formation's places at times). agent/scenario.py builds them from a validated document.

The flat tables (``[guidance]``, ``[sensors]``, ``[network]``, ``[metrics]``, ``[tracking]``,
``[safety]``) are owned here: each field is a :func:`knob` carrying its default, the reader that
checks a TOML value (agent/scenario_schema.py), its unit and what it means; the schema of the
table (:func:`table_schema`), the guidance's CONFIG record (agent/guidance.py) and the docs are
read from these fields by name.
"""
from __future__ import annotations

import math

from dataclasses import MISSING, dataclass, field, fields

import numpy as np

from policy_solver.formation import ALPHA_VB, ALPHA_WB

from .multiplexer import METHODS
from .scenario_schema import REQUIRED, boolean, choice, nonneg, number, positive, string, pos_int, unit_interval


def knob(default, check, unit: str = "", doc: str = ""):
    """A table field: its ``default`` (:data:`~agent.scenario_schema.REQUIRED`: none), the reader
    ``check(path, value)`` of a TOML value, its unit and its meaning."""
    meta = {"check": check, "unit": unit, "doc": doc}
    if default is REQUIRED:
        return field(metadata=meta)
    return field(default=default, metadata=meta)


def table_schema(cls) -> dict:
    """``{key: (reader, default)}`` of a flat table's dataclass (agent/scenario_schema.section);
    a field without a default is required. Fields without a :func:`knob` reader are checked by
    agent/scenario.py (reader None)."""
    out = {}
    for f in fields(cls):
        default = REQUIRED if f.default is MISSING else f.default
        out[f.name] = (f.metadata.get("check"), default)
    return out

def piecewise_linear(points: np.ndarray, t) -> np.ndarray:
    """Breakpoints ``[[t, v], ...]`` evaluated at ``t`` (vectorised), held outside the range.

    A repeated time is a step; the function is right-continuous there (the later value holds).
    """
    tt = np.asarray(t, dtype=float)
    times, vals = points[:, 0], points[:, 1]
    k = np.clip(np.searchsorted(times, tt, side="right") - 1, 0, len(times) - 1)
    k1 = np.minimum(k + 1, len(times) - 1)
    span = times[k1] - times[k]
    frac = np.where(span > 0, (tt - times[k]) / np.where(span > 0, span, 1.0), 0.0)
    frac = np.clip(frac, 0.0, 1.0)
    return vals[k] + frac * (vals[k1] - vals[k])


@dataclass(frozen=True)
class OmegaSine:
    """``amplitude * sin(frequency * t)`` added for ``t > start`` (Sec. 5.2: 0.05 sin(0.23 t), t > 25).

    ``frequency`` is an angular frequency in rad/s, as in the paper's ``sin(0.23 t)``.
    """
    amplitude: float
    frequency: float
    start: float

    def __call__(self, t) -> np.ndarray:
        """The Sec. 5.2 sine term at ``t`` (vectorised)."""
        tt = np.asarray(t, dtype=float)
        return np.where(tt > self.start, self.amplitude * np.sin(self.frequency * tt), 0.0)


@dataclass(frozen=True)
class ReferenceSpec:
    """Virtual leader inputs (Sec. 2): initial pose and v_r(t), omega_r(t)."""
    psi0: float
    pos0: np.ndarray
    v_r_points: np.ndarray
    omega_r_points: np.ndarray
    omega_sine: OmegaSine | None = None

    def v_r(self, t) -> np.ndarray:
        """Reference speed v_r(t) (Sec. 2), vectorised."""
        return piecewise_linear(self.v_r_points, t)

    def omega_r(self, t) -> np.ndarray:
        """Reference turn rate omega_r(t) (Sec. 2), breakpoints plus the optional sine."""
        w = piecewise_linear(self.omega_r_points, t)
        return w + self.omega_sine(t) if self.omega_sine is not None else w


@dataclass(frozen=True)
class Swap:
    """At time ``t`` the agents ``agents`` (1-based, as in the paper) exchange formation places."""
    t: float
    agents: tuple[int, int]


@dataclass(frozen=True)
class Change:
    """From time ``t`` on agent i (1-based) takes formation place ``places[i - 1]`` (1-based
    index into ``thetas``): any permutation of the places."""
    t: float
    places: tuple[int, ...]


@dataclass(frozen=True)
class FormationSpec:
    """Sec. 2 radii and the places: the paper's theta_i on a circle of radius r_r (from the East
    axis when the formation points North), or ``offsets`` ``(N, 2)`` (right, fwd) of any shape
    (agent/shapes.py; ``thetas`` then holds each place's bearing)."""
    r_r: float
    r_d: float
    r_p: float
    r_c: float
    r_s: float
    thetas: np.ndarray
    swaps: tuple[Swap, ...] = ()
    changes: tuple[Change, ...] = ()
    offsets: np.ndarray | None = None

    def places(self) -> np.ndarray:
        """The places ``(N, 2)`` in the formation's frame (right, fwd)."""
        if self.offsets is not None:
            return np.array(self.offsets, dtype=float)
        return np.stack([self.r_r * np.cos(self.thetas), self.r_r * np.sin(self.thetas)], axis=1)

    def assignments(self) -> list[tuple[float, np.ndarray]]:
        """The changes of places in time order: ``(t, place index of each agent from t on)``.
        A swap exchanges the places two agents hold at that moment; a change sets them all;
        at equal times swaps come first, each kind in file order."""
        n = self.thetas.shape[0]
        evs = sorted([(float(s.t), 0, k) for k, s in enumerate(self.swaps)]
                     + [(float(c.t), 1, k) for k, c in enumerate(self.changes)])
        cur, out = np.arange(n), []
        for t, kind, k in evs:
            nxt = cur.copy()
            if kind == 0:
                i, j = self.swaps[k].agents[0] - 1, self.swaps[k].agents[1] - 1
                nxt[i], nxt[j] = cur[j], cur[i]
            else:
                nxt = np.asarray(self.changes[k].places, dtype=int) - 1
            out.append((t, nxt))
            cur = nxt
        return out

    def place_index_at(self, t) -> np.ndarray:
        """The place each agent holds at time ``t`` (every change with ``t_change <= t``
        applied in order, :meth:`assignments`): (N,) or (T, N) indices."""
        tt = np.asarray(t, dtype=float)
        idx = np.broadcast_to(np.arange(self.thetas.shape[0]), tt.shape + self.thetas.shape).copy()
        for tc, assign in self.assignments():
            idx = np.where((tt >= tc)[..., None], assign, idx)
        return idx

    def thetas_at(self, t) -> np.ndarray:
        """Places in force at time ``t`` as bearings theta: (N,) or (T, N)."""
        return self.thetas[self.place_index_at(t)]

    def places_at(self, t) -> np.ndarray:
        """Places in force at time ``t`` in the formation's frame (right, fwd): (N, 2) or (T, N, 2)."""
        return self.places()[self.place_index_at(t)]


@dataclass(frozen=True)
class GuidanceParams:
    """Guidance choices (Secs. 4.1-4.3, 5.2-5.4); extras documented in docs/guidance.md."""
    kp_v: float = knob(REQUIRED, nonneg, "", "Eq. 6 proportional gain, speed channel")
    ki_v: float = knob(REQUIRED, nonneg, "", "Eq. 6 integral gain, speed channel")
    kd_v: float = knob(REQUIRED, nonneg, "", "Eq. 6 derivative gain, speed channel")
    kp_w: float = knob(REQUIRED, nonneg, "", "Eq. 6 proportional gain, turn-rate channel")
    ki_w: float = knob(REQUIRED, nonneg, "", "Eq. 6 integral gain, turn-rate channel")
    kd_w: float = knob(REQUIRED, nonneg, "", "Eq. 6 derivative gain, turn-rate channel")
    method: str = knob("safe", choice(*METHODS), "", "safe (ours, collision-free: docs/safety.md); the paper's pipeline by name: hybrid, pid, heuristic, decpomdp")
    d_filter_n: float = knob(100.0, positive, "1/s", "derivative filter coefficient N: the Simulink PID block's default (the paper's tooling); N = 10 changes no "
                              "collision outcome and slows settling (docs/findings.md)")
    alpha_vb: float = knob(ALPHA_VB, positive, "m/s^2", "Eq. 2 base linear acceleration")
    alpha_wb: float = knob(ALPHA_WB, positive, "rad/s^2", "Eq. 2 base angular acceleration")
    decision_period: float = knob(0.1, positive, "s", "one Dec-POMDP step: h = 3 spans 0.3 s (the paper's longest policy stint 0.43 s); 0.02 / 0.5 s fly "
                                  "the same swap (docs/guidance.md, docs/findings.md)")
    horizon: int = knob(3, pos_int, "", "policy horizon h (Sec. 5.1)")
    policy: str = knob("default", string, "", "policy file, or the shipped JESP policy (policy_solver/defaults.py, 20 restarts: value 12.216 = "
                                "the GMAA*-ICE optimum, docs/findings.md)")
    heuristic_omega: float = knob(0.9, positive, "rad/s", "Sec. 5.3 heuristic turn rate")
    heuristic_dv: float = knob(10.0, nonneg, "m/s", "Sec. 5.3 heuristic slow-down")
    anti_windup: str = knob("clamp", choice("clamp", "none"), "", "PID anti-windup: conditional integration (docs/guidance.md; real with Sec. 5.4's K_Iw = 1)")
    bumpless_tau: float = knob(0.5, nonneg, "s", "decay of the PID take-over offset")
    comm_loss_rule: str = knob("none_heard", choice("none_heard", "any_missing"), "", "state 7: N_i empty (Algorithm 1 line 4, docs/guidance.md) / a peer missing (Table 1)")
    policy_start: str = knob("command", choice("command", "feedforward"), "", "Eq. 2 integrator start")


@dataclass(frozen=True)
class AirframeSpec:
    """Aircraft model name, guidance output limits and model parameters (simplant/airframes.py)."""
    model: str
    v_min: float
    v_max: float
    omega_max: float
    params: dict = field(default_factory=dict)


@dataclass(frozen=True)
class FleetSpec:
    """Initial conditions: NED positions (N, 3), headings (N,), speeds (N,), formation altitude;
    ``methods``: each aircraft's guidance method ("": the fleet's ``guidance.method``; empty:
    every aircraft flies the fleet's)."""
    positions: np.ndarray
    headings: np.ndarray
    speeds: np.ndarray
    altitude: float
    methods: tuple = ()


@dataclass(frozen=True)
class SensorSpec:
    """Sec. 2 measurement noise (x̂ = x + n_x, ψ̂ = ψ + n_ψ) and the GPS update rate."""
    sigma_pos: float = knob(0.0, nonneg, "m", "position noise sigma (Sec. 2)")
    sigma_psi: float = knob(0.0, nonneg, "rad", "heading noise sigma (Sec. 2; size not given: a separate parameter for sweeps)")
    rate: float = knob(100.0, positive, "Hz", "fix rate: a fresh noisy sample every plant step (Simulink-style white "
                                                 "noise); a held 25 Hz fix breaks the K_D terms even at sigma = 0 (docs/findings.md)")
    nav_filter: str = knob("none", choice("none", "complementary"), "", "beyond the paper: a navigation filter (simplant/sensors.py)")
    filter_tau: float = knob(1.0, positive, "s", "complementary filter time constant")
    sigma_vel: float = knob(0.1, nonneg, "m/s", "receiver velocity noise per axis (filter only)")


@dataclass(frozen=True)
class NetworkSpec:
    """Peer link (Sec. 5.6 guideline: loss <= 10 %, delay <= 5 ms); stale peers leave N_i.
    Beyond the paper: Gilbert-Elliott bursts (``burst_enter``, ``burst_exit``, ``burst_loss``, as
    agent/impairment.py) and a timed ``partition = [agent, t0, t1]`` (1-based agent cut off from
    every peer for t0 <= t < t1)."""
    loss: float = knob(0.0, unit_interval, "", "packet loss probability (the paper's runs: an ideal link; Sec. 5.6 guideline <= 10 %)")
    delay: float = knob(0.0, nonneg, "s", "one-way delay (Sec. 5.6 guideline <= 5 ms)")
    stale_after: float = knob(0.2, positive, "s", "a peer unheard this long leaves N_i (10 missed 50 Hz reports)")
    burst_enter: float = knob(0.0, unit_interval, "", "Gilbert-Elliott good -> bad per packet")
    burst_exit: float = knob(1.0, unit_interval, "", "Gilbert-Elliott bad -> good per packet")
    burst_loss: float = knob(1.0, unit_interval, "", "loss probability in the bad state")
    partition: tuple | None = knob(None, None, "", "[agent, t0, t1]: agent cut off for t0 <= t < t1")
    adsb_rate: float = knob(0.0, nonneg, "Hz", "in-process ADS-B Out of every aircraft (its true GPS state, heard by all, "
                                                 "independent of the agents and of the partition; simplant-world: --adsb-rate); 0 off")
    adsb_loss: float = knob(0.0, unit_interval, "", "ADS-B report loss probability per receiver")
    # --- the shared radio channel (tools/sim/radio.py; docs/network.md "Radio at scale")
    channel: str = knob("none", choice("none", "csma", "aloha"), "", "the peer radio's channel: none (no airtime), csma (one "
                                                                      "shared carrier-sense channel, 802.11 DCF broadcast) or aloha (no carrier sense)")
    bitrate: float = knob(1.0e6, positive, "bit/s", "the channel's bit rate (802.11b broadcasts at its 1 Mbit/s basic rate)")
    preamble: float = knob(192e-6, nonneg, "s", "per-frame PHY preamble and header (802.11b long preamble)")
    frame_overhead: float = knob(64.0, nonneg, "bytes", "per-frame bytes beyond the MAVLink datagram (802.11 MAC 24 + FCS 4 + LLC/SNAP 8 + IPv4 20 + UDP 8)")
    slot: float = knob(20e-6, positive, "s", "carrier-sense slot time (802.11b)")
    cw: int = knob(32, pos_int, "slots", "broadcast contention window (802.11b CWmin + 1; broadcasts are never retried)")
    rate: str = knob("fixed", choice("fixed", "adaptive"), "", "the position broadcast rate: fixed (every guidance step) or adaptive "
                                                                "(to the nearest peer's range and the channel's busy ratio)")
    rate_min: float = knob(2.0, positive, "Hz", "the adaptive rate's floor (ADS-B's 2 Hz position squitter)")
    rate_far: float = knob(10.0, positive, "Hz", "the adaptive rate when the nearest peer is beyond r_far")
    r_near: float = knob(60.0, positive, "m", "nearest peer within this: the full guidance rate (range permitting)")
    r_far: float = knob(200.0, positive, "m", "nearest peer beyond this: rate_far")
    busy_target: float = knob(0.8, unit_interval, "", "the adaptive rate keeps the channel busy ratio it measures near this (docs/network.md)")


FAULT_KINDS = ("kill", "freeze", "restart")


@dataclass(frozen=True)
class Fault:
    """A fault of one agent's process (``[[faults]]``, ``--fault KIND:AGENT@T[:DURATION]``):
    ``kill`` (it dies at ``t``), ``freeze`` (it is suspended for ``duration`` s), ``restart`` (a
    killed agent is started again). Its aircraft flies on: the last setpoint, then the
    autopilot's failsafe (CRUISE: course and altitude held) after the setpoint timeout."""
    kind: str
    agent: int          # 1-based
    t: float
    duration: float = 0.0

    def label(self) -> str:
        return f"{self.kind}:{self.agent}@{self.t:g}" + (f":{self.duration:g}" if self.kind == "freeze" else "")


@dataclass(frozen=True)
class Intruder:
    """An aircraft outside the fleet (``[[intruders]]``): it flies level, on a straight line or
    a constant turn (``turn`` deg/s, + to the right: an orbit of radius ``speed / turn``), and is
    heard only through its ADS-B. Its course at ``t_cpa`` is the reference's turned by ``angle``
    (deg; 0 overtaking along the formation's course, 90 crossing from its left, 180 head-on);
    at ``t_cpa`` it passes ``miss`` m to the right of the virtual leader (seen along its own
    course), ``alt`` m above the formation's altitude."""
    t_cpa: float
    angle: float = 90.0
    speed: float = 40.0
    alt: float = 0.0
    miss: float = 0.0
    adsb_rate: float = 1.0
    turn: float = 0.0

    def state(self, ref_pos, ref_psi) -> tuple:
        """``(c (3,) NED, v (3,))``: where it is at ``t_cpa`` and its velocity, from the
        reference's position and heading at ``t_cpa``."""
        chi = float(ref_psi) + math.radians(self.angle)
        v = (self.speed * math.cos(chi), self.speed * math.sin(chi), 0.0)
        c = (float(ref_pos[0]) - math.sin(chi) * self.miss, float(ref_pos[1]) + math.cos(chi) * self.miss,
             float(ref_pos[2]) - self.alt)
        return c, v


def parse_fault(text: str) -> dict:
    """``KIND:AGENT@T[:DURATION]`` (``kill:1@140``, ``freeze:3@145:10``, ``restart:1@200``) as a
    ``[[faults]]`` table; ValueError naming the text when it is not one."""
    head, at, tail = str(text).partition("@")
    kind, colon, agent = head.partition(":")
    t, _, dur = tail.partition(":")
    try:
        if not (at and colon) or kind not in FAULT_KINDS:
            raise ValueError
        out = {"kind": kind, "agent": int(agent), "t": float(t)}
        if dur:
            out["duration"] = float(dur)
        if (kind == "freeze") != bool(dur) or not all(math.isfinite(v) for v in (out["t"], out.get("duration", 0.0))):
            raise ValueError
    except ValueError:
        raise ValueError(f"--fault {text!r}: expected KIND:AGENT@T (kill, restart) or freeze:AGENT@T:DURATION, "
                         f"e.g. kill:1@140, freeze:3@145:10, restart:1@200") from None
    return out


def parse_wind(text: str) -> dict:
    """``SPEED@FROM_DEG`` (``10@270``: 10 m/s from the west) as ``[wind]`` overrides; ValueError
    naming the text when it is not one."""
    sp, at, fr = str(text).partition("@")
    try:
        speed, frm = float(sp), float(fr)
        if not (at and speed >= 0.0 and math.isfinite(speed + frm)):
            raise ValueError
    except ValueError:
        raise ValueError(f"--wind {text!r}: expected SPEED@FROM_DEG, e.g. 10@270 (m/s, degrees true)") from None
    return {"wind.speed": speed, "wind.from_deg": frm}


def methods_with(scn, items) -> list:
    """``fleet.methods`` with ``--method-of AGENT=METHOD`` items applied (``2=pid``: aircraft 2
    flies the PID guidance, the others what the scenario says); ValueError naming the item."""
    from .multiplexer import METHODS
    out = list(scn.fleet.methods) or [""] * scn.n_agents
    for text in items:
        a, eq, m = str(text).partition("=")
        try:
            k = int(a)
        except ValueError:
            k = 0
        if not eq or not 1 <= k <= scn.n_agents or m not in METHODS:
            raise ValueError(f"--method-of {text!r}: expected AGENT=METHOD with AGENT in 1..{scn.n_agents} and METHOD one "
                             f"of {', '.join(METHODS)}, e.g. 2=pid")
        out[k - 1] = m
    return out


def down_windows(faults, n: int) -> list[tuple[int, float, float, str]]:
    """The intervals ``(agent 0-based, t0, t1, how it ends)`` in which an agent's process is
    down (a kill without restart: ``t1 = inf``); ``how``: ``restart``, ``resume`` or ``end``."""
    out = []
    for a in range(1, n + 1):
        mine = sorted((f for f in faults if f.agent == a), key=lambda f: f.t)
        killed = None
        for f in mine:
            if f.kind == "kill" and killed is None:
                killed = f.t
            elif f.kind == "restart" and killed is not None:
                out.append((a - 1, killed, f.t, "restart"))
                killed = None
            elif f.kind == "freeze" and killed is None:
                out.append((a - 1, f.t, f.t + f.duration, "resume"))
        if killed is not None:
            out.append((a - 1, killed, float("inf"), "end"))
    return out


@dataclass(frozen=True)
class WindSpec:
    """The air the fleet flies in (simplant/wind.py): a mean wind and Dryden turbulence."""
    speed: float = knob(0.0, nonneg, "m/s", "mean wind speed (the same everywhere)")
    from_deg: float = knob(0.0, number, "deg", "the direction the wind blows from, degrees true (meteorological)")
    turbulence: str = knob("none", choice("none", "light", "moderate", "severe"), "",
                           "Dryden turbulence (MIL-HDBK-1797, low altitude: W20 = 15, 30, 45 kt)")
    gust_spacing: float = knob(20.0, nonneg, "m", "neighbours this far apart share gusts as Dryden's correlation at that "
                                                  "distance says (simplant/wind.py); 1e6: every aircraft independent gusts")

    @property
    def calm(self) -> bool:
        """No wind and no turbulence: every law flies exactly as without a ``[wind]`` table."""
        return self.speed == 0.0 and self.turbulence == "none"


@dataclass(frozen=True)
class MetricsSpec:
    """Windows of the metrics (paper silent): SSE over the last ``sse_window`` s; settling band (m)."""
    sse_window: float = knob(50.0, positive, "s", "SSE = mean distance to the place over the last this long (well after settling)")
    settle_band: float = knob(2.0, positive, "m", "settled once within this of the place for good (separates the paper's 0.5-0.9 m SSE from the "
                                                      "transient)")


@dataclass(frozen=True)
class SafetySpec:
    """The safe guidance (docs/safety.md): barrier filter, coordinated sense, planned layers.
    The defaults are the YF-22's performance model (simplant/yf22.py), never more optimistic
    than the plant (tests/test_safety_layer.py); the reason for each is tabled in docs/safety.md."""
    filter_all_methods: bool = knob(False, boolean, "", "the barrier filter after every method, not only safe")
    sense: str = knob("decpomdp", choice("none", "rules", "decpomdp"), "", "who yields: the encounter Dec-POMDP (policy_solver/data/encounter.json), the rules of the air "
                                                      "(ICAO Annex 2), none; campaign: re-formed 100 % vs 95.5 % (docs/safety.md)")
    layers: bool = knob(True, boolean, "", "planned reconfigurations: crossing transits on altitude layers")
    d_safe: float = knob(7.5, positive, "m", "D_s: horizontal separation the barrier keeps (r_p = 5 m + 2.5 m for lag and estimation)")
    v_sep: float = knob(6.0, positive, "m", "vertical separation that exempts a pair (the layers are 8 m apart)")
    a_acc: float = knob(3.0, positive, "m/s^2", "guaranteed along-track acceleration (yf22 a_max = 4)")
    a_dec: float = knob(1.5, positive, "m/s^2", "guaranteed deceleration (yf22 a_min = -2)")
    a_lat: float = knob(3.0, positive, "m/s^2", "guaranteed lateral acceleration (the 45 deg bank gives 9.8; derated for the 0.5 s roll lag)")
    bank_max: float = knob(0.7853981633974483, positive, "rad", "the autopilot's bank limit (yf22 phi_max = 45 deg)")
    tau_v: float = knob(2.0, positive, "s", "airspeed-hold time constant (yf22 tau_v)")
    gamma: float = knob(2.0, positive, "1/s", "barrier class-K gain: the filter acts in 0.3 % of paper-tracking's steps (docs/safety.md)")
    t_pred: float = knob(0.5, nonneg, "s", "prediction over the roll lag (yf22 tau_phi = 0.5 s)")
    fresh_age: float = knob(0.25, positive, "s", "a report younger than this shares responsibility")
    max_age: float = knob(3.0, positive, "s", "a report older than this is not used by the filter")
    a_peer: float = knob(4.0, nonneg, "m/s^2", "a stale peer's reachable set grows as a_peer age^2 / 2")
    alert_miss: float = knob(15.0, positive, "m", "alert when the predicted miss is below this ...")
    alert_time: float = knob(10.0, positive, "s", "... within this time")
    clear_range: float = knob(12.0, positive, "m", "an opening pair beyond this clears its advisory")
    kappa: float = knob(1.5, nonneg, "m/s^2", "advisory acceleration")
    sense_tie: float = knob(5.0, nonneg, "m^2/s", "|L| below this is a tie (rules of the air)")
    layer_h: float = knob(8.0, positive, "m", "altitude step of the layers")
    alt_tol: float = knob(2.0, positive, "m", "'at its layer' tolerance of the plan")
    climb_rate: float = knob(3.0, positive, "m/s", "climb rate the plan counts on")
    climb_margin: float = knob(3.0, nonneg, "s", "time added to the plan's climbs")
    k_h: float = knob(0.5, positive, "1/s", "the altitude hold's climb-rate gain (yf22 k_h)")
    tau_h: float = knob(1.0, positive, "s", "the altitude hold's climb-rate time constant (yf22 tau_h)")
    a_vert: float = knob(1.5, positive, "m/s^2", "guaranteed vertical acceleration of the vertical barrier")
    handover: float = knob(1.0, positive, "m/s", "both barriers of a pair enforced while |h_H - h_V| is below this")
    arrive_tol: float = knob(3.0, positive, "m", "a mover this close to its new place may descend")
    predict_silent: bool = knob(True, boolean, "", "a peer unheard for max_age is predicted on the place the plan holds it on, not dropped")
    silent_radius: float = knob(5.0, nonneg, "m", "how far from its place a silent peer may be (the barrier keeps d_safe + this; "
                                                   "place errors measured at 5 m noise: <= 4.9 m)")
    traffic_last: bool = knob(True, boolean, "", "when no command keeps every pair, keep the fleet's pairs and violate the constraints "
                                                  "of aircraft outside the fleet least (docs/safety.md)")
    traffic_cone: bool = knob(True, boolean, "", "an aircraft outside the fleet is also kept out of the collision cone (its relative "
                                                  "velocity may not point within d_safe of it), not only braked for (docs/safety.md)")
    cone_bias: float = knob(2.0, nonneg, "m", "the collision cone's disk is moved this far away from the agent and widened by as much, "
                                              "so a head-on intruder is passed on the side the agent is on (latched)")
    predict_turn: bool = knob(True, boolean, "", "an aircraft outside the fleet that turns (its ADS-B heading changing) is "
                                                  "predicted on its turn, to the tangent it will pass on (docs/safety.md)")
    traffic_vertical: bool = knob(True, boolean, "", "an encounter with an aircraft outside the fleet (closing on a miss below "
                                                      "alert_miss within alert_time) also enforces the pair's vertical barrier, its "
                                                      "sense latched: the aircraft steps v_sep above or below it (docs/safety.md)")
    rough_air: bool = knob(True, boolean, "", "in turbulence ([wind] turbulence, the briefed level) the spacing grows: v_sep and "
                                              "layer_h by 1 + rough_v sigma_w / v_sep, d_safe by rough_h sigma_u (agent/safe/rough_air.py)")
    rough_v: float = knob(1.3, nonneg, "s", "vertical spacing added per m/s of vertical gust intensity sigma_w (severe: +3 m)")
    rough_h: float = knob(0.0, nonneg, "s", "horizontal separation added per m/s of along-track gust intensity sigma_u")
    envelope: bool = knob(True, boolean, "", "refuse a flight whose mean wind needs an airspeed within airspeed_margin of v_min or "
                                            "v_max to hold the places (agent/safe/rough_air.py)")
    airspeed_margin: float = knob(5.0, nonneg, "m/s", "the wind envelope's airspeed margin: braking and gusts need room above v_min "
                                                       "(a 15 m/s tailwind on 42 m/s leaves 2 m/s: pairs below r_p)")
    layer_keep: bool = knob(True, boolean, "", "an unheard mover is predicted by the plan's phases: its old column kept clear "
                                                "before t_go, its layer kept v_sep clear everywhere after (docs/safety.md)")
    stale_plan: bool = knob(True, boolean, "", "a stale report (older than fresh_age) whose reachable set has grown past the plan's "
                                                "prediction (d_safe + silent_radius around its place, or its old column before t_go) "
                                                "is replaced by that prediction when last heard on it (docs/safety.md)")
    defer: bool = knob(True, boolean, "", "a change of places ordered before the plan has the previous change's movers settled "
                                          "(t_go + settle_after) comes into force then: its plan starts every agent from its place "
                                          "(agent/safe/reconfig.py)")
    settle_after: float = knob(60.0, positive, "s", "a mover is taken to be back on its place this long after its transits may start "
                                                     "(the campaigns re-form >= 99 % within 60 s)")


@dataclass(frozen=True)
class TrackingSpec:
    """The safe method's tracking law (agent/safe/tracking.py) and its PID gains."""
    law: str = knob("lookahead", choice("lookahead", "paper"), "", "look-ahead law psi_d = psi_r + atan2(cross-track error, lookahead), which cannot stall abeam; or "
                                                                  "Algorithm 1 lines 23-29")
    lookahead: float = knob(25.0, positive, "m", "look-ahead distance (~1.7 r_r: converges in one approach without overshoot)")
    kp_v: float = knob(0.2, nonneg, "", "along-track P gain: time constant (1 + kd_v) / kp_v = 10 s (the paper's gains give ~67 s)")
    ki_v: float = knob(0.0, nonneg, "", "along-track I gain")
    kd_v: float = knob(1.0, nonneg, "", "along-track D gain (the paper's)")
    kp_w: float = knob(5.0, nonneg, "", "heading P gain (the paper's)")
    ki_w: float = knob(0.0, nonneg, "", "heading I gain")
    kd_w: float = knob(3.0, nonneg, "", "heading D gain (the paper's)")
