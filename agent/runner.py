"""The agent process's handle on the pure guidance core, B = 1 (docs/interfaces.md).

:class:`GuidanceRunner` holds one agent's guidance state and, per guidance step, writes its
inputs with the simulator's own writer (:func:`agent.inputs.fill_input` from the scenario's
:class:`agent.inputs.Leader` on the plant grid ``k * dt``), then calls the compiled
``agent.guidance.guidance_kernel`` with a batch of one, on state records it keeps
(``agent.records``: one STATE, INPUT, OUTPUT row, M PAIR latches and M PEER reports): the very
function the simulator's loop calls per row. The PEER rows (:attr:`GuidanceRunner.peers`) are
written by the peer table (:meth:`agent.peers.PeerTable.fill`). The agent needs no aircraft
model: its initial (v, omega) is the scenario's start, or the vehicle's telemetry through
:meth:`reset`. No guidance logic lives here.
"""
from __future__ import annotations

import math

import numpy as np

from agent import guidance as g
from agent.inputs import fill_input, leader
from agent.records import INPUT, OUTPUT, PAIR, PEER, STATE, TRAFFIC_SLOTS, empty, records


class PolicyLoadError(ValueError):
    """The Dec-POMDP policy named on the command line cannot be loaded."""


class TimeRangeError(ValueError):
    """A guidance time outside what the reference may be built for (hostile or corrupt stamp)."""


class GuidanceRunner:
    #: the reference is precomputed this far past the scenario's duration, then extended
    MARGIN = 60.0
    #: never built past ``duration + MAX_OVERRUN`` (s): a stamp beyond it is refused
    #: (TimeRangeError), so a corrupt time_boot_ms (near 2**32 ms = 49.7 days) cannot make the
    #: reference allocate ~4e8 samples; one hour past the scenario is ~360k samples (~30 MB)
    MAX_OVERRUN = 3600.0

    def __init__(self, scn, agent_index: int, method: str | None = None, policy: str | None = None):
        changes = {}
        if method is not None and method != scn.guidance.method:
            changes["guidance.method"] = method
        if policy is not None and policy != scn.guidance.policy:
            changes["guidance.policy"] = policy
        if changes:
            try:
                scn = scn.override(changes)
            except ValueError as e:
                raise PolicyLoadError(str(e)) from None
        self.scn = scn
        self.i = int(agent_index)
        self.method = scn.methods[self.i]          # its own (``fleet.methods``), else the fleet's
        self.dt = float(scn.dt)
        self.gdt = float(scn.guidance_dt)
        self.params = g.GuidanceConfig.from_scenario(scn, self.method)
        try:
            pol = g.load_policy(scn, methods=(self.method,))     # the scenario's policy, checked against its model
            self.policy = None if pol is None else g.compile_policy(pol)
            self._pol = g.policy_arrays(self.params, self.policy, self.i + 1)
            self._enc = g.encounter_arrays(self.params)
        except (OSError, ValueError) as e:
            raise PolicyLoadError(str(e)) from None
        fl, af = scn.fleet, scn.airframe
        # the scenario's start, trimmed straight and level (the vehicle's telemetry replaces it
        # through reset() when the agent joins a flight in progress)
        v0 = float(np.clip(fl.speeds[self.i], af.v_min, af.v_max))
        self.state = g.init_guidance(self.params, 1, np.array([self.i]), np.array([v0]), np.zeros(1))
        M = scn.n_agents - 1
        self._inp, self._out = empty(INPUT, 1), empty(OUTPUT, 1)
        #: (1, M) PEER: what the agent holds of its peers, written by the peer table before each step
        #: then TRAFFIC_SLOTS rows for aircraft outside the fleet (ADS-B only, agent/peers.py)
        self.peers = empty(PEER, (1, M + TRAFFIC_SLOTS))
        self.peers["stamp"] = -np.inf
        self.peers["traffic"][:, M:] = True
        self._pairs = empty(PAIR, (1, M + TRAFFIC_SLOTS))
        self.t_max = float(scn.duration) + self.MAX_OVERRUN
        self._extend(float(scn.duration))
        self._compile(float(fl.headings[self.i]))

    def _compile(self, psi0: float) -> None:
        """One dry step from the initial state (peers never heard), then the state restored:
        the compiled kernel is built (or loaded from the cache) now, not at the first setpoint."""
        st = self.state
        fl = self.scn.fleet
        self.step(0.0, np.asarray(fl.positions, dtype=float)[self.i], np.zeros(3), psi0, self.gdt)
        self.state = st

    def _extend(self, t_end: float) -> None:
        """(Re)compute the reference and the plan of places on the plant grid."""
        n = int(round(t_end / self.dt)) + 1
        self.lead = leader(self.scn, np.arange(n) * self.dt)
        self.t_grid = self.lead.t

    def step_time(self, time_boot_ms: int, lockstep: bool) -> float:
        """Guidance time of a vehicle stamp: the plant grid time ``k * dt`` nearest to it."""
        return int(round(time_boot_ms * 1e-3 / self.dt)) * self.dt

    def accepts(self, t: float) -> bool:
        """True when ``t`` is a guidance time the reference may be built for (finite, at most
        ``t_max``); negative times are clamped to the start of the reference by :meth:`index`."""
        return math.isfinite(t) and t <= self.t_max

    @property
    def state(self) -> np.ndarray:
        """The guidance state (one :data:`agent.records.STATE` row, a copy)."""
        return self._st.copy()

    @state.setter
    def state(self, st) -> None:
        self._st = records(np.array(st, dtype=STATE).reshape(1))
        self._pairs = empty(PAIR, (1, self.scn.n_agents - 1 + TRAFFIC_SLOTS))

    def reset(self, v: float, omega: float) -> None:
        """Bumpless restart of the guidance state from the vehicle's current speed and turn
        rate (a vehicle clock reset, or joining a flight in progress)."""
        self.state = g.init_guidance(self.params, 1, np.array([self.i]), np.array([float(v)]),
                                     np.array([float(omega)]))

    def index(self, t: float) -> int:
        if not self.accepts(t):
            raise TimeRangeError(f"guidance time {t!r} s outside [0, {self.t_max:g}] s")
        k = int(round(t / self.dt))
        if k >= self.t_grid.size:
            self._extend(min(max(t, self.t_grid[-1]) + self.MARGIN, self.t_max))
        return max(0, k)

    def step(self, t: float, pos, vel, psi: float, dt: float, wind=None) -> dict:
        """One guidance period at guidance time ``t`` with the peers as :attr:`peers` holds them;
        returns the scalar outputs of ``GuidanceOutput`` as a dict, and ``advisories``: the
        advisories in force to broadcast, ``(peer slot, code)`` each (agent/safe/sense.py).

        ``pos (3,)``, ``vel (3,)``: own position and velocity estimate (NED m, m/s; the
        vehicle's GLOBAL_POSITION_INT), ``psi`` its heading, ``wind (3,)`` the autopilot's wind
        estimate (NED m/s; None: calm)."""
        k = self.index(t)
        inp, out = self._inp, self._out
        fill_input(inp[0], self.peers[0], self.lead, k, self.i, float(t), np.asarray(pos, dtype=float).reshape(3),
                   np.asarray(vel, dtype=float).reshape(3), float(psi))
        inp[0]["wind"] = (0.0, 0.0, 0.0) if wind is None else wind
        bad = g.guidance_kernel(self.params.record, self._pol, self._enc, self._st, self._pairs, inp, self.peers, out,
                                float(dt))
        if bad >= 0:
            raise ValueError(f"method {self.method!r} needs a policy, got None")
        o = out[0]
        return {"v_cmd": float(o["v_cmd"]), "omega_cmd": float(o["omega_cmd"]), "alt_cmd": float(o["alt_cmd"]),
                "e_d": float(o["e_d"]), "e_psi": float(o["e_psi"]), "z": int(o["z"]), "s_s": int(o["s_s"]),
                "action": int(o["action"]), "filtered": bool(o["filtered"]),
                "advisories": [(int(o["adv_slot"][e]), int(o["adv_code"][e])) for e in range(int(o["n_adv"]))]}
