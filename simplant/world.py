"""The SITL world: N emulated fixed-wing autopilots in one asyncio process (docs/sitl.md).

One airframe batch of N integrated with RK4 at the scenario's ``dt``; vehicle ``i`` (system id
``i + 1``) has its own UDP socket that sends to ``host:base_port + port_step * i`` and takes
the replies (ArduPilot multi-vehicle SITL style); an optional ground-station socket sees every
vehicle; the radio (:mod:`simplant.radio`) relays peer packets within r_c; every aircraft's ADS-B Out is
heard by the others' autopilots and forwarded to their agents (:mod:`simplant.adsb`, ``adsb_rate``).

This module owns the options, the fleet's state and physics, the real-time loop and the
summary; the sockets, datagrams and tlogs are :mod:`simplant.world_io`, the lockstep barrier
:mod:`simplant.lockstep`.

Sensors: the scenario's ``[sensors]`` model (:class:`simplant.sensors.Sensors`, the in-process
simulator's) is applied to the position and heading each vehicle reports and flies on, once
per guidance period, seeded with ``seed`` as the simulator's run 0 (:func:`make_sensors`,
:meth:`World.reported`; docs/sitl.md "Sensors"). Off, the true state as before.

Clock: real time by default (``speed`` = 1; 0 runs as fast as the CPU allows), or lockstep
(:mod:`simplant.lockstep`). ``time_boot_ms`` is simulated time in both modes.

Real-time I/O (``realtime_io``): ``"step"`` (default) reads every socket once per physics step,
before that step's telemetry: the datagrams waiting are handled at the simulated time they
would have been handled on receipt (``t_us`` only moves in :meth:`World.advance`), so a setpoint
acts from the same physics step as before; replies and relayed peer packets leave up to one
step (``dt``, 10 ms) later, the relay as one bundle per receiver of everything that came in the
step. The world is then woken by its clock only, not by each of the ~2 N datagrams per guidance
period. ``"receipt"`` handles each datagram when it arrives (loop readers, as lockstep does).
"""
from __future__ import annotations

import asyncio
import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from agent.geo import DEFAULT_HOME, ned_to_mavlink
from agent.link.dialect import mavlink
from .adsb import AdsbTraffic, IntruderTraffic
from .lockstep import ATT, GPI, Lockstep
from .mavlink_vehicle import VehicleConfig
from .vehicle_telemetry import DEFAULT_RATES, VehicleState
from .radio import Radio
from .world_io import _Link, WorldIO  # noqa: F401  (_Link: importable from here as before)


@dataclass
class WorldOptions:
    n: int = 3
    lockstep: bool = False
    host: str = "127.0.0.1"
    base_port: int = 14550
    port_step: int = 10
    radio_port: int | None = 15550       # None: no radio
    radio_range: float | None = None     # None: scenario's r_c; inf: unlimited
    gcs: tuple | None = None             # (host, port) for a ground station
    setpoint_timeout: float = 1.0
    speed: float = 1.0                   # real-time factor; 0 = as fast as possible
    duration: float | None = None        # simulated seconds, None = until stopped
    tlog_dir: str | None = None
    peer_wait: str = "marker"            # lockstep: "marker" (docs/sitl.md) or "setpoint" only
    home: tuple | None = None
    resend: float = 0.25                 # lockstep: wall s between repeats of t_k
    barrier_timeout: float | None = None  # lockstep: wall s before an agent that has not answered
    #                                       t_k is dropped from the barrier (None: wait forever)
    key: bytes | None = None             # fleet signing key (agent/link/signing.py); None: unsigned
    epoch_us: int = field(default_factory=lambda: int(time.time() * 1e6))
    autopilot: str | tuple = "generic"   # personality of every vehicle, or one per vehicle (docs/hardware.md)
    agent_hosts: tuple | None = None     # per-vehicle agent address (None: ``host`` for all); netns mode
    tcp_base_port: int | None = None     # ArduPilot SITL's serial 0: vehicle i on TCP base + 10 i (None: off)
    realtime_io: str = "step"            # real time: read every socket once per physics step ("step")
    #                                      or on receipt ("receipt", as lockstep does); module docstring
    seed: int = 0                        # sensor noise: the engine's sensor stream of run 0 (docs/sitl.md)
    adsb_rate: float = 2.0               # Hz of every aircraft's emulated ADS-B Out (0: off; simplant/adsb.py)
    adsb_loss: float = 0.0               # probability an ADS-B report is not heard by one receiver


def _rates(rates: dict, kind: str, windy: bool) -> dict:
    """A vehicle's stream rates: the defaults, and in wind its autopilot's wind estimate at 4 Hz
    (ArduPilot's WIND, PX4's WIND_COV; the generic autopilot sends WIND as ArduPilot does)."""
    out = dict(rates)
    if windy:
        out[mavlink.MAVLINK_MSG_ID_WIND_COV if kind == "px4" else mavlink.MAVLINK_MSG_ID_WIND] = 4.0
    return out


def fleet_initial(scn, n: int):
    """(pos (n,3), psi (n,), v (n,)) from the scenario's fleet; vehicles beyond it are put on
    a grid 100 m behind the first (40 m spacing, 5 abreast) with its heading and speed."""
    f = scn.fleet
    pos = np.array(f.positions, dtype=float).reshape(-1, 3)
    psi, v = np.array(f.headings, dtype=float), np.array(f.speeds, dtype=float)
    m = len(pos)
    if n > m:
        k = np.arange(n - m)
        fwd = np.array([math.cos(psi[0]), math.sin(psi[0]), 0.0])
        right = np.array([-math.sin(psi[0]), math.cos(psi[0]), 0.0])
        extra = pos[0] - (100.0 + 40.0 * (k // 5))[:, None] * fwd + (40.0 * (k % 5 - 2))[:, None] * right
        pos = np.concatenate([pos, extra])
        psi = np.concatenate([psi, np.full(n - m, psi[0])])
        v = np.concatenate([v, np.full(n - m, v[0])])
    return pos[:n], psi[:n], v[:n]


def sensor_seed(seed: int) -> np.random.SeedSequence:
    """The in-process simulator's sensor SeedSequence of run 0 for ``seed``
    (``tools.sim.engine.run_seeds(seed, 1)[0].spawn(2)[0]``; tests/test_world_sensors.py)."""
    return np.random.SeedSequence(int(seed), spawn_key=(0,)).spawn(2)[0]


def make_sensors(scn, n: int, seed: int = 0):
    """The scenario's :class:`simplant.sensors.Sensors`, or None when it would report the truth
    (every sigma 0, nav_filter "none", a fix at least every guidance period): then the world
    reports true state exactly as before (docs/sitl.md, "Sensors")."""
    sn = scn.sensors
    rate = sn.rate if sn.rate and sn.rate > 0 else None
    held = rate is not None and rate * scn.guidance_dt < 1.0 - 1e-9
    if not (sn.sigma_pos or sn.sigma_psi or sn.nav_filter != "none" or held):
        return None
    from .sensors import Sensors
    return Sensors.from_spec(sn)


class World(Lockstep, WorldIO):
    def __init__(self, scn, opts: WorldOptions, airframe=None):
        from simplant.airframes import make_airframe  # late: tests may pass a stand-in
        self.scn, self.o = scn, opts
        self.n = int(opts.n)
        self.af = airframe if airframe is not None else make_airframe(scn.airframe)
        self.dt_us = int(round(scn.dt * 1e6))
        self.period_steps = int(round(scn.guidance_dt / scn.dt))
        if self.dt_us <= 0 or abs(self.period_steps * scn.dt - scn.guidance_dt) > 1e-9:
            raise ValueError(f"guidance_dt = {scn.guidance_dt} must be a multiple of dt = {scn.dt}")
        self.home = tuple(opts.home or getattr(scn, "home", None) or DEFAULT_HOME)
        pos, psi, v = fleet_initial(scn, self.n)
        if getattr(self.af, "own_air", False) and not scn.wind.calm:     # JSBSim's own wind and gusts
            from .wind import mean_wind
            self.af.set_air(mean_wind(scn.wind.speed, scn.wind.from_deg), scn.wind.turbulence,
                            [(int(opts.seed) * 1009 + i) % (1 << 31) for i in range(self.n)])
        self.X = self.af.init_state(pos, psi, v)
        self._step_fn = getattr(self.af, "step", None)
        self.t_us, self.steps, self.periods = 0, 0, 0
        rates = dict(DEFAULT_RATES)
        rates[GPI] = 1.0 / scn.guidance_dt
        alt0 = -pos[:, 2]
        from .personalities import make_vehicle
        kinds = ([opts.autopilot] * self.n if isinstance(opts.autopilot, str) else list(opts.autopilot))
        if len(kinds) != self.n:
            raise ValueError(f"autopilot: {len(kinds)} personalities for {self.n} vehicles")
        lim = {"v_min": getattr(self.af, "params", {}).get("v_min", 25.0),
               "v_max": getattr(self.af, "params", {}).get("v_max", 60.0),
               "roll_max": getattr(self.af, "params", {}).get("phi_max", math.radians(45.0))}
        self.windy = not scn.wind.calm
        self.own_air = self.windy and getattr(self.af, "own_air", False)      # JSBSim flies its own air
        if self.windy and getattr(self.af, "kernels", None) is None and not self.own_air:
            raise ValueError(f"wind: the {scn.airframe.model!r} plant flies no [wind] (yf22, zhang and jsbsim do)")
        self.vehicles = [make_vehicle(kinds[i], VehicleConfig(
            sysid=i + 1, home=self.home, setpoint_timeout=opts.setpoint_timeout, rates=_rates(rates, kinds[i], self.windy),
            max_rate=1e6 / self.dt_us, epoch_us=opts.epoch_us), v[i], alt0[i], psi[i],
            pos0=(pos[i, 0], pos[i, 1]), limits=lim)
            for i in range(self.n)]
        self.signing = self.gcs_signing = self.tcp_signing = radio_signing = None
        if opts.key:        # one signing context: one clock, one stream table (docs/network.md)
            from agent.link.signing import (LINK_AGENT, LINK_GCS, LINK_PEER, LINK_SERIAL0, LINK_VEHICLE, AnyOf,
                                            SigningContext, StreamFilter)
            ctx = SigningContext(opts.key, say=lambda text: print(f"simplant-world: {text}", file=sys.stderr,
                                                                  flush=True))
            fleet = range(1, self.n + 1)
            self.signing = [ctx.link(LINK_VEHICLE, accept=StreamFilter([LINK_AGENT], [i + 1]),
                                     name=f"vehicle {i + 1} link") for i in range(self.n)]
            for veh, sg in zip(self.vehicles, self.signing):
                sg.attach(veh.mav)   # signs what the vehicle sends, checks what its agent sends
            # a ground station is no system of the fleet; what goes to it is signed as its link's
            self.gcs_signing = ctx.link(LINK_GCS, accept=StreamFilter(exclude_sysids=fleet), name="GCS port")
            radio_signing = ctx.link(LINK_PEER, sign_outgoing=False, accept=StreamFilter([LINK_PEER], fleet),
                                     name="radio")
            # vehicle i's TCP serial 0: its agent (uav-agent --connect tcp:...) or a ground station
            self.tcp_signing = [ctx.link(LINK_SERIAL0, accept=AnyOf(StreamFilter([LINK_AGENT], [i + 1]),
                                                                    StreamFilter(exclude_sysids=fleet)),
                                         name=f"vehicle {i + 1} TCP port") for i in range(self.n)]
        r_c = opts.radio_range if opts.radio_range is not None else scn.formation.r_c
        self.radio = Radio(self.n, r_c, signing=radio_signing) if opts.radio_port is not None else None
        self.adsb = AdsbTraffic(self.n, opts.adsb_rate, scn.dt, opts.adsb_loss, opts.seed) \
            if opts.adsb_rate > 0 else None
        self.intruders = IntruderTraffic(scn, self.home, scn.dt) if scn.intruders else None
        # the air (simplant/wind.py): the mean wind and each aircraft's gusts, sampled per guidance period
        from .wind import turbulence
        self._air_rng = np.random.default_rng(np.random.SeedSequence([int(opts.seed), 0xA1A]))
        gusty = scn.wind.turbulence != "none" and not self.own_air
        self.air = turbulence(scn.wind, self.n, float(np.mean(v)), float(-pos[:, 2].mean()), scn.guidance_dt,
                              self._air_rng.standard_normal((1, (self.n + 1) * 5)) if gusty else None)
        self.gusty = gusty
        self.W = np.tile(self.air.mean, (self.n, 1))
        self.prev_pos = pos.copy()
        self.answered = [False] * self.n
        self.links: list[_Link] = []
        self.radio_link = self.gcs_link = None
        self.tcp: list = []                # simplant.world_tcp.TcpPort per vehicle (None: not open)
        self.tlogs: list = []
        self._stop = None
        self._wake = None
        self.stats = {"overruns": 0, "wall_time": 0.0, "gpi_resends": 0, "gcs_rejected": 0,
                      "barrier_drops": 0, "barrier_rejoins": 0}
        self.datagrams = {"vehicles": 0, "gcs": 0, "radio": 0}   # sent, kept past close()
        self._gpi_msgs: list = []
        self.dropped: set[int] = set()     # lockstep: vehicles whose agent the barrier no longer waits for
        self.ports: dict = {}
        self._compile()
        self.sensors, self._sens_rng, self._held = make_sensors(scn, self.n, opts.seed), None, None
        if self.sensors is not None:
            from .sensors import RunStreams
            self._sens_rng = RunStreams([np.random.default_rng(sensor_seed(opts.seed))], self.n)
            self._t_meas = None          # time (us) of the last measurement

    def _compile(self) -> None:
        """The compiled kernels the loop calls (plant, geodesy, sensors) loaded before the first
        step, not during it, on copies: nothing of the world's state changes (a plant without
        kernels, JSBSim, keeps state of its own and is not stepped here)."""
        if getattr(self.af, "kernels", None) is not None:   # a stateful plant (JSBSim) is not stepped
            U = np.array([veh.command() for veh in self.vehicles])
            self.af.outputs(self._step_fn(self.X.copy(), U, self.dt_us * 1e-6))
        ned_to_mavlink(np.asarray(self.af.outputs(self.X)["pos"], dtype=float), self.home)
        if self.gusty:                       # the gust filters, on a copy of their state
            from .wind import gust_rows
            gust_rows(self.air._replace(x=self.air.x.copy(), xc=self.air.xc.copy(), gc=self.air.gc.copy()),
                      np.zeros(self.n), np.zeros((1, (self.n + 1) * 5)), self.W.copy())
        sn = make_sensors(self.scn, self.n, self.o.seed)
        if sn is not None:
            from .sensors import RunStreams
            sn.measure(RunStreams([np.random.default_rng(0)], self.n), 0.0, self.prev_pos, np.zeros(self.n))

    # ------------------------------------------------------------------ state and physics
    def states(self) -> list[VehicleState]:
        out = self.af.outputs(self.X)
        pos = np.asarray(out["pos"], dtype=float)
        climb = (self.prev_pos[:, 2] - pos[:, 2]) / (self.dt_us * 1e-6) if self.steps else \
            np.zeros(self.n)
        la, lo, am, ra = ned_to_mavlink(pos, self.home)
        psi, v = np.asarray(out["psi"]), np.asarray(out["v"])
        om, phi = np.asarray(out.get("omega", np.zeros(self.n))), np.asarray(out.get("phi", np.zeros(self.n)))
        W = self.W
        return [VehicleState(pos[i], float(psi[i]), float(v[i]), float(om[i]), float(phi[i]),
                             float(climb[i]), int(la[i]), int(lo[i]), int(am[i]), int(ra[i]),
                             wind=(float(W[i, 0]), float(W[i, 1]), float(W[i, 2])) if self.windy else (0.0, 0.0, 0.0))
                for i in range(self.n)]

    def reported(self, sts: list[VehicleState]) -> list[VehicleState]:
        """What the vehicles report and fly on: ``sts`` (true) with position and heading
        replaced by the sensors' estimate. Measured once per guidance period, at the first tick
        of t_k (both clocks); held between. Speed, turn rate, bank and climb stay true."""
        if self.steps % self.period_steps == 0 and self._t_meas != self.t_us:
            pos = np.array([s.pos for s in sts], dtype=float)
            psi = np.array([s.psi for s in sts], dtype=float)
            self._hat = self.sensors.measure(self._sens_rng, self.steps * self.scn.dt, pos, psi,
                                             self._held)   # t_k as the engine computes it
            self._held, self._t_meas = self._hat[2], self.t_us
            ph = self._hat[0]
            self._hat_mav = ned_to_mavlink(ph, self.home)
        ph, sh, _ = self._hat
        la, lo, am, ra = self._hat_mav
        return [s._replace(pos=ph[i].copy(), psi=float(sh[i]), lat_e7=int(la[i]), lon_e7=int(lo[i]),
                           alt_mm=int(am[i]), rel_alt_mm=int(ra[i]), course=s.psi)   # velocity stays true
                for i, s in enumerate(sts)]

    def true_positions(self) -> np.ndarray:
        return np.asarray(self.af.outputs(self.X)["pos"], dtype=float)

    def tick(self, stream_gpi: bool = True, fix: bool = False) -> list[VehicleState]:
        """Each vehicle's messages due now, one datagram per vehicle. ``fix`` (lockstep, at
        t_k): ATTITUDE then GLOBAL_POSITION_INT stamped t_k follow the due messages in the same
        datagram and are kept for :meth:`_send_gpi`'s repeats."""
        sts = self.states()
        if fix:
            self._gpi_msgs = []
        rep = sts if self.sensors is None else self.reported(sts)
        adsb = self.adsb.messages(self.vehicles, sts) if self.adsb is not None and self.adsb.due(self.steps) \
            else None                    # ADS-B In: the other aircraft's true state, on the step schedule
        intr = self.intruders.messages(self.vehicles, self.steps) if self.intruders is not None else None
        for i, (veh, st) in enumerate(zip(self.vehicles, rep)):
            msgs = veh.tick(self.t_us, st, stream_gpi=stream_gpi)
            if adsb is not None:
                msgs = [*msgs, *adsb[i]]
            if intr is not None and intr[i]:
                msgs = [*msgs, *intr[i]]
            if fix:
                fx = [veh.message(ATT), veh.message(GPI)]
                self._gpi_msgs.append(fx)
                msgs = [*msgs, *fx]
            self.emit(i, msgs)
        return sts

    def advance(self) -> None:
        """One RK4 step of the whole fleet with each vehicle's current command."""
        U = np.array([veh.command() for veh in self.vehicles])
        out = self.af.outputs(self.X)
        self.prev_pos = np.asarray(out["pos"], dtype=float).copy()
        if self.gusty and self.steps % (self.period_steps * self.air.every) == 0:     # a gust sample (wind.GUST_DT)
            from .wind import gust_rows
            gust_rows(self.air, np.asarray(out["psi"], dtype=float), self._air_rng.standard_normal((1, (self.n + 1) * 5)),
                      self.W)
        if self._step_fn is not None:
            self.X = self._step_fn(self.X, U, self.dt_us * 1e-6)
        else:
            from simplant.integrators import rk4_step
            self.X = rk4_step(self.af.derivatives, self.X, U, self.dt_us * 1e-6)
        if self.windy and getattr(self.af, "kernels", None) is not None:   # the air mass carries them
            self.X[:, 0:3] += self.W * (self.dt_us * 1e-6)
        elif self.own_air:
            self.W = self.af.wind()
        self.t_us += self.dt_us
        self.steps += 1

    # ------------------------------------------------------------------ run
    def stop(self) -> None:
        """Ask :meth:`run` to finish (call from the loop's thread or via call_soon_threadsafe)."""
        if self._stop is not None:
            self._stop.set()
        if self._wake is not None:
            self._wake.set()

    def goodbye(self) -> None:
        """The world reached its end (``duration``): every vehicle's last HEARTBEATs say
        MAV_STATE_POWEROFF (twice: a datagram may be lost), so its agent ends too, exit 0."""
        for veh in self.vehicles:
            veh.powering_off = True
        for _ in range(2):
            for i, veh in enumerate(self.vehicles):
                self.emit(i, [veh.heartbeat()])

    def _done(self) -> bool:
        return self._stop.is_set() or (self.o.duration is not None and
                                       self.t_us >= round(self.o.duration * 1e6))

    async def run(self) -> dict:
        loop = asyncio.get_running_loop()
        self._stop, self._wake = asyncio.Event(), asyncio.Event()
        self.open(loop)
        t0 = time.perf_counter()
        try:
            await (self._run_lockstep() if self.o.lockstep else self._run_realtime())
        finally:
            self.stats["wall_time"] = time.perf_counter() - t0
            if self.o.duration is not None and self.t_us >= round(self.o.duration * 1e6):
                self.goodbye()           # its planned end (not a stop: a stopped world may restart)
            self.close(loop)
        return self.summary()

    async def _run_realtime(self) -> None:
        loop = asyncio.get_running_loop()
        if self.o.realtime_io not in ("step", "receipt"):
            raise ValueError(f"realtime_io = {self.o.realtime_io!r}: 'step' or 'receipt'")
        per_step = self.o.realtime_io == "step"
        if per_step:                   # no wake-up per datagram: the step reads the sockets
            for link in self.links + [x for x in (self.radio_link, self.gcs_link) if x]:
                loop.remove_reader(link.sock.fileno())
        start, k0, speed = loop.time(), self.steps, self.o.speed
        while not self._done():
            if per_step:
                self.poll()
            self.tick()
            self.advance()
            if speed <= 0:
                if self.steps % 10 == 0:
                    await asyncio.sleep(0)
                continue
            delay = start + (self.steps - k0) * self.dt_us * 1e-6 / speed - loop.time()
            if delay > 0:
                await asyncio.sleep(delay)
            else:
                self.stats["overruns"] += 1
                if delay < -0.5:  # far behind (debugger, overload): re-anchor, don't burst
                    start, k0 = loop.time(), self.steps
                await asyncio.sleep(0)

    def summary(self) -> dict:
        wall = self.stats["wall_time"]
        return {
            "steps": self.steps, "periods": self.periods, "sim_time": self.t_us * 1e-6,
            "wall_time": round(wall, 6), "steps_per_s": round(self.steps / wall, 1) if wall > 0 else None,
            "lockstep": self.o.lockstep, "n": self.n, "home": list(self.home),
            "overruns": self.stats["overruns"], "gpi_resends": self.stats["gpi_resends"],
            "gcs_rejected": self.stats["gcs_rejected"], "datagrams_sent": self._datagram_counts(),
            "barrier_drops": self.stats["barrier_drops"], "barrier_rejoins": self.stats["barrier_rejoins"],
            "barrier_dropped": sorted(i + 1 for i in self.dropped),
            "vehicles": [{"sysid": v.sysid, "received": v.counts["rx"], "rejected": v.counts["rejected"],
                          "sent": v.counts["tx"], "setpoints": v.counts["setpoints"],
                          "commands": v.counts["commands"], "failsafe_events": v.counts["failsafe_events"],
                          "failsafe": v.failsafe} for v in self.vehicles],
            "radio": dict(self.radio.counts) if self.radio else None,
            "adsb": self.adsb.summary() if self.adsb is not None else None,
            "intruders": self.intruders.counts if self.intruders is not None else None,
            "inbound": self._inbound_counts(),
            "tcp": self.tcp_summary,
            "signing": None if not self.signing else {
                "vehicles": [sg.counters() for sg in self.signing],
                "gcs": self.gcs_signing.counters(),
                "tcp": [sg.counters() for sg in self.tcp_signing],
                "radio": self.radio.signing.counters() if self.radio else None},
        }
