"""The records of a scenario (docs/interfaces.md "Scenario"): frozen dataclasses, one a TOML
table, each with the accessors its users need (the reference's v_r/omega_r at times, the
formation's places at times). agent/scenario.py builds them from a validated document."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from policy_solver.formation import ALPHA_VB, ALPHA_WB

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
    """Sec. 2 radii and the places theta_i (from the East axis when the formation points North)."""
    r_r: float
    r_d: float
    r_p: float
    r_c: float
    r_s: float
    thetas: np.ndarray
    swaps: tuple[Swap, ...] = ()
    changes: tuple[Change, ...] = ()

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

    def thetas_at(self, t) -> np.ndarray:
        """Places in force at time ``t`` (every change with ``t_change <= t`` applied in
        order, :meth:`assignments`): (N,) or (T, N)."""
        tt = np.asarray(t, dtype=float)
        idx = np.broadcast_to(np.arange(self.thetas.shape[0]), tt.shape + self.thetas.shape).copy()
        for tc, assign in self.assignments():
            idx = np.where((tt >= tc)[..., None], assign, idx)
        return self.thetas[idx]


@dataclass(frozen=True)
class GuidanceParams:
    """Guidance choices (Secs. 4.1-4.3, 5.2-5.4); extras documented in docs/guidance.md."""
    method: str
    kp_v: float
    ki_v: float
    kd_v: float
    kp_w: float
    ki_w: float
    kd_w: float
    d_filter_n: float = 100.0
    alpha_vb: float = ALPHA_VB
    alpha_wb: float = ALPHA_WB
    decision_period: float = 0.1
    horizon: int = 3
    policy: str = "default"
    heuristic_omega: float = 0.9
    heuristic_dv: float = 10.0
    anti_windup: str = "clamp"
    bumpless_tau: float = 0.5
    comm_loss_rule: str = "none_heard"
    policy_start: str = "command"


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
    """Initial conditions: NED positions (N, 3), headings (N,), speeds (N,), formation altitude."""
    positions: np.ndarray
    headings: np.ndarray
    speeds: np.ndarray
    altitude: float


@dataclass(frozen=True)
class SensorSpec:
    """Sec. 2 measurement noise (x̂ = x + n_x, ψ̂ = ψ + n_ψ) and the GPS update rate."""
    sigma_pos: float = 0.0
    sigma_psi: float = 0.0
    rate: float = 100.0
    nav_filter: str = "none"      # beyond the paper: "complementary" (simplant/sensors.py)
    filter_tau: float = 1.0       # s
    sigma_vel: float = 0.1        # m/s per axis, receiver velocity noise (filter only)


@dataclass(frozen=True)
class NetworkSpec:
    """Peer link (Sec. 5.6 guideline: loss <= 10 %, delay <= 5 ms); stale peers leave N_i.
    Beyond the paper: Gilbert-Elliott bursts (``burst_enter``, ``burst_exit``, ``burst_loss``, as
    agent/impairment.py) and a timed ``partition = [agent, t0, t1]`` (1-based agent cut off from
    every peer for t0 <= t < t1)."""
    loss: float = 0.0
    delay: float = 0.0
    stale_after: float = 0.2
    burst_enter: float = 0.0
    burst_exit: float = 1.0
    burst_loss: float = 1.0
    partition: tuple | None = None


@dataclass(frozen=True)
class MetricsSpec:
    """Windows of the metrics (paper silent): SSE over the last ``sse_window`` s; settling band (m)."""
    sse_window: float = 50.0
    settle_band: float = 2.0


@dataclass(frozen=True)
class SafetySpec:
    """The safe guidance (docs/safety.md): barrier filter, coordinated sense, planned layers."""
    filter_all_methods: bool = False
    sense: str = "decpomdp"
    layers: bool = True
    d_safe: float = 7.5
    v_sep: float = 6.0
    a_acc: float = 3.0
    a_dec: float = 1.5
    a_lat: float = 3.0
    bank_max: float = 0.7853981633974483
    tau_v: float = 2.0
    gamma: float = 2.0
    t_pred: float = 0.5
    fresh_age: float = 0.25
    max_age: float = 3.0
    a_peer: float = 4.0
    alert_miss: float = 15.0
    alert_time: float = 10.0
    clear_range: float = 12.0
    kappa: float = 1.5
    sense_tie: float = 5.0
    layer_h: float = 8.0
    alt_tol: float = 2.0
    d_conflict: float = 12.0
    climb_rate: float = 3.0
    climb_margin: float = 3.0


@dataclass(frozen=True)
class TrackingSpec:
    """The safe method's tracking law (agent/tracking.py) and its PID gains."""
    law: str = "lookahead"
    lookahead: float = 25.0
    kp_v: float = 0.2
    ki_v: float = 0.0
    kd_v: float = 1.0
    kp_w: float = 5.0
    ki_w: float = 0.0
    kd_w: float = 3.0
