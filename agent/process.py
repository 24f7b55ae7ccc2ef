"""One UAV agent process: MAVLink in, pure guidance core (B = 1), MAVLink out (docs/sitl.md).

Per guidance step, on the vehicle's GLOBAL_POSITION_INT stamped ``t`` (paired with the ATTITUDE
of the same time when the vehicle sends one; which stamps are stepped on, and when the vehicle's
clock is followed through a reset or jump: :class:`~agent.vehicle_clock.VehicleClock`):

1. drain the peer-radio socket into the :class:`~agent.peers.PeerTable` (lockstep: the world
   relayed the peers' packets of the previous step before sending ``t``);
2. run :class:`~agent.runner.GuidanceRunner` (it calls ``agent.guidance.guidance_kernel`` with a
   batch of one, as the simulator's loop does; no guidance logic here);
3. broadcast our estimate (:class:`~agent.broadcast.PeerBroadcaster`: the vehicle's
   GLOBAL_POSITION_INT fields, re-sent with our system id and component 191, through the
   sender-side :class:`~agent.impairment.Impairer`, with the lockstep end-of-step marker in the
   same datagram);
4. send SET_POSITION_TARGET_LOCAL_NED with ``time_boot_ms = t`` (the lockstep echo); in real
   time the setpoint goes out before the broadcast (it is the latency path);
5. log one CSV row (:mod:`agent.step_log`; truth-free: our estimate, the commands, z, s_s, e_d,
   e_psi, ...).

The inputs (vehicle messages, the clock's verdicts, the radio between steps) are
:mod:`agent.process_input`; the heartbeat and watchdog run on :class:`agent.timer.PeriodicTimer`.
"""
from __future__ import annotations

import asyncio
import gc
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agent.broadcast import PeerBroadcaster
from agent.impairment import ImpairmentConfig, Impairer
from agent.link.radio import PeerRadio
from agent.link.vehicle import VehicleLink
from agent.peers import PeerTable, make_encoder
from agent.runner import GuidanceRunner  # noqa: F401  (re-exported for the CLI)
from agent.process_input import VehicleInput, _ignore
from agent.signals import stop_on_signals
from agent.step_log import StepLog
from agent.timer import PeriodicTimer
from agent.vehicle_clock import VehicleClock


STALL_S = 1.0   #: s without running any handler: this process was stopped (the vehicles' setpoint timeout)


@dataclass
class AgentConfig:
    connect: str
    sysid: int
    scenario: object
    method: str | None = None
    policy: str | None = None
    impairment: ImpairmentConfig = field(default_factory=ImpairmentConfig)
    lockstep: bool = False
    log_dir: str | None = None
    tlog: bool = True
    peer_radio: tuple[str, int] = ("127.0.0.1", 15550)
    peer_port: int = 0
    seed: int = 0
    duration: float | None = None
    silence_timeout: float = 5.0
    startup_timeout: float = 60.0
    quiet: bool = False
    home: tuple[float, float, float] | None = None
    key: bytes | None = None             # fleet signing key (agent/link/signing.py); None: unsigned
    vehicle_link_id: int | None = None   # signed: the link id our vehicle signs with (None: the world's,
    #                                      0 on UDP, 4 on its TCP serial-0 port; ArduPilot: its channel)
    ref_time_offset: float = 0.0         # s added to our clock for the virtual leader (docs/network.md)
    partition: tuple[float, float] | None = None   # (t0, t1) vehicle s: peer link cut both ways
    hardware: object = None              # agent.adapters.control.HardwareOptions; None: defaults


class AgentProcess(VehicleInput):
    _rx_step = None            # perf_counter when the fix of the last guidance step arrived (ADS-B clock)

    def __init__(self, cfg: AgentConfig):
        from agent.geo import DEFAULT_HOME, geodetic_to_ned
        self.cfg = cfg
        scn = cfg.scenario
        self.scn = scn
        self.index = cfg.sysid - 1
        self.gdt = float(scn.guidance_dt)
        self.home = tuple(cfg.home or getattr(scn, "home", None) or DEFAULT_HOME)
        self._g2n = geodetic_to_ned
        t0 = time.perf_counter()
        self.runner = GuidanceRunner(scn, self.index, method=cfg.method, policy=cfg.policy)
        took = time.perf_counter() - t0
        if took > 3.0:   # a cold numba cache (agent/jit.py): first start after an install or edit
            import numba
            self._say(f"compiled the guidance core in {took:.0f} s (once; cached in {numba.config.CACHE_DIR})",
                      always=True)
        self.peers = PeerTable(cfg.sysid, range(1, scn.n_agents + 1), self._to_ned,
                               stale_after=scn.network.stale_after,
                               max_distance=max(5000.0, 10.0 * float(scn.formation.r_c)
                                                if math.isfinite(scn.formation.r_c) else 5000.0))
        h = np.array(self.home, dtype=float)
        self._to_ned(h[0:1], h[1:2], h[2:3])     # the geodesy kernel loaded now, not at the first fix
        rng = np.random.default_rng([int(cfg.seed), int(cfg.sysid)])
        self.imp = None if cfg.impairment.is_null else Impairer(cfg.impairment, rng)
        self.log_dir = Path(cfg.log_dir) if cfg.log_dir else None
        tlog = None
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            if cfg.tlog:
                tlog = self.log_dir / f"vehicle{cfg.sysid}.tlog"
        self.vehicle = VehicleLink(cfg.connect, cfg.sysid, tlog_path=tlog)
        self.vehicle.say = lambda text: self._say(text, always=True)   # a second source, a move
        try:
            self.radio = PeerRadio(cfg.peer_radio, bind_port=cfg.peer_port)
        except OSError:
            self.vehicle.close()
            raise
        self.enc = make_encoder(cfg.sysid)
        from agent.adapters import limits_from_scenario
        from agent.adapters.control import HardwareControl, HardwareOptions
        hw = cfg.hardware or HardwareOptions()
        if hw.limits is None:
            hw.limits = limits_from_scenario(scn, home_alt=self.home[2])
        self.hw = HardwareControl(hw, cfg.sysid, self.vehicle, self._say, lockstep=cfg.lockstep,
                                  grid_dt=float(scn.dt))   # docs/hardware.md: adapters, gates, clock
        if cfg.key is not None:          # signed links (docs/network.md): one clock, one stream table
            from agent.link.signing import LINK_AGENT, LINK_PEER, SigningContext, StreamFilter
            ctx = SigningContext(cfg.key, say=lambda text: self._say(text, always=True))
            self.vehicle.use_signing(ctx.link(LINK_AGENT, accept=StreamFilter(
                [self.vehicle_link_id], [cfg.sysid]), name="vehicle link"))
            self.peers.signing = ctx.link(LINK_PEER, accept=StreamFilter(
                [LINK_PEER], range(1, scn.n_agents + 1)), name="peer link")
            self.peers.signing.attach(self.enc)     # our peer packets signed, theirs checked
        self.bcast = PeerBroadcaster(self.radio, self.enc, self.imp, self.hw, cfg.lockstep, self.gdt,
                                     self._fail)
        self.log = StepLog(self.log_dir / f"agent{cfg.sysid}.csv") if self.log_dir is not None else None
        self.att = None            # latest ATTITUDE of our vehicle
        self.t_last = None         # vehicle time of the last guidance step (s)
        self._t_peer = None        # peer-link time of the last step (s): t_last (boot) / fleet time (vehicle)
        self._last_sp = None       # arguments of the last setpoint sent
        self.steps = 0
        self.time_rejected = {"out_of_range": 0, "jump": 0}   # vehicle stamps refused
        self.resyncs: list[dict] = []       # vehicle clock resets / jumps followed, joins
        self.clock = VehicleClock(self.gdt, cfg.lockstep)   # which stamps we step on
        self._lat = np.zeros(4096)            # latencies (s), grown by doubling: no list append per step
        self.n_lat = 0
        self._own_vel = np.zeros(3)
        self._wind = np.zeros(3)             # the autopilot's wind estimate (WIND / WIND_COV), NED m/s
        self._peer_now = 0.0                  # peer-link time the bound drain callback judges with
        self.timers: list = []
        self.error: BaseException | None = None
        self.exit_code = 0
        self.ended = False         # our vehicle powered off (the world ended): nothing more to check
        self.t_start = time.monotonic()
        self.last_rx = None
        self._t_alive = time.monotonic()
        self._backlog = False          # a stall was seen: the vehicle's queued messages are old
        self._stop: asyncio.Event | None = None

    @property
    def vehicle_link_id(self) -> int:
        """The signature link id our vehicle's frames must carry (``--vehicle-link-id``)."""
        from agent.link.signing import LINK_SERIAL0, LINK_VEHICLE
        if self.cfg.vehicle_link_id is not None:
            return int(self.cfg.vehicle_link_id)
        return LINK_SERIAL0 if self.cfg.connect.startswith("tcp:") else LINK_VEHICLE

    @property
    def peer_unstamped(self) -> int:
        """Broadcasts not sent: fleet time not representable (before t0)."""
        return self.bcast.unstamped

    # ------------------------------------------------------------------ helpers
    def _to_ned(self, lat, lon, alt) -> np.ndarray:
        return np.asarray(self._g2n(lat, lon, alt, self.home), dtype=float).reshape(-1, 3)

    def _say(self, text: str, always: bool = False) -> None:
        if always or not self.cfg.quiet:
            print(f"uav-agent[{self.cfg.sysid}]: {text}", file=sys.stderr, flush=True)

    def _fail(self, exc: BaseException) -> None:
        hw = getattr(self, "hw", None)
        if hw is not None:
            try:
                hw.handback(("internal error",))
            except Exception:  # noqa: BLE001 - the error being reported matters more
                pass
        if self.error is None:
            self.error = exc
            self.exit_code = 1
            self._say(f"error: {type(exc).__name__}: {exc}")
        if self._stop is not None:
            self._stop.set()

    def _request_stop(self, code: int = 0) -> None:
        if code and not self.exit_code:
            self.exit_code = code
        if self._stop is not None:
            self._stop.set()

    # ------------------------------------------------------------------ one guidance step
    def step(self, gpi, t_rx: float) -> None:
        t_ms = int(gpi.time_boot_ms)
        t = self.runner.step_time(t_ms, self.cfg.lockstep)
        t_ref = self.hw.leader_time(t_ms, t) + self.cfg.ref_time_offset   # --time-source (docs/hardware.md)
        # the peer link's time base: t (boot) or the fleet time (vehicle; None: clock unknown)
        t_peer = self._t_peer = self.hw.peer_time(t_ms, t)
        if not self.runner.accepts(t_ref):           # corrupt / hostile stamp: never build for it
            self._reject_time("out_of_range", f"time {t_ref!r} s beyond the reference's "
                                              f"{self.runner.t_max:g} s")
            return
        psi = self._heading(gpi)
        cut = self.cfg.partition is not None and self.cfg.partition[0] <= t < self.cfg.partition[1]
        self.bcast.cut = cut
        self._peer_now = t_peer
        self.radio.drain(_ignore if cut or t_peer is None else self._feed_peer)
        # one geodesy call for our fix and every peer estimate received since the last step
        pos = self.peers.resolve(own_geo=(gpi.lat * 1e-7, gpi.lon * 1e-7, gpi.alt * 1e-3))
        if not self.hw.ready(pos):       # safety gates (agent/gates.py): no setpoint yet
            if self.hw.state == "released":
                self._request_stop(self.hw.exit_code)
            return
        t_now = t if t_peer is None else t_peer
        self.peers.fill(self.runner.peers, t_now, t_ref)     # the PEER rows the guidance reads
        v = self._own_vel                        # the vehicle's velocity (GLOBAL_POSITION_INT, cm/s)
        v[0], v[1], v[2] = gpi.vx * 0.01, gpi.vy * 0.01, gpi.vz * 0.01
        dt = self.gdt if (self.cfg.lockstep or self.t_last is None) else \
            min(max(t - self.t_last, 0.5 * self.gdt), 5.0 * self.gdt)
        out = self.runner.step(t_ref, pos, v, psi, dt, self._wind)
        self.t_last = t
        self._last_sp = (t_ms, out["v_cmd"], psi, out["omega_cmd"], out["alt_cmd"])
        vst = self.hw.vehicle_state(gpi, pos, psi)
        if self.cfg.lockstep:        # peers + marker before the setpoint (docs/sitl.md)
            self.bcast.send(gpi, t, self._addressed(out["advisories"]))
            self.hw.send(t_ms, out["v_cmd"], out["omega_cmd"], out["alt_cmd"], vst)
            lat_s = time.perf_counter() - t_rx
        else:                        # real time: the setpoint first, it is the latency path
            self.hw.send(t_ms, out["v_cmd"], out["omega_cmd"], out["alt_cmd"], vst)
            lat_s = time.perf_counter() - t_rx
            self.bcast.send(gpi, t, self._addressed(out["advisories"]))
        if self.n_lat == self._lat.size:
            self._lat = np.concatenate([self._lat, np.zeros(self._lat.size)])
        self._lat[self.n_lat] = lat_s
        self.n_lat += 1
        self.steps += 1
        if self.log is not None:
            self.log.row(t, t_ms, pos, psi, out, int(self.runner.peers["valid"].sum()), lat_s)
        if self.cfg.duration is not None and t >= self.cfg.duration - 1e-9:
            self._request_stop()

    # ------------------------------------------------------------------ main loop
    def _addressed(self, advisories) -> list:
        """The guidance's advisories ``(peer slot, code)`` as ``(peer system id, code)``, what the
        broadcast carries (agent/broadcast.py)."""
        ids = self.peers.peer_ids
        return [(ids[m], code) for m, code in advisories if 0 <= m < len(ids)]

    @property
    def latencies(self) -> np.ndarray:
        """GLOBAL_POSITION_INT received -> setpoint sent, per step (s)."""
        return self._lat[:self.n_lat]

    def _heartbeat(self) -> None:
        """1 Hz (PeriodicTimer): HEARTBEAT, the log flushed, and the young garbage collected
        here, between steps (automatic collection is off in flight: no pause inside a step)."""
        try:
            self.vehicle.send_heartbeat()
            if self.log is not None:
                self.log.flush()             # a live reader (fleet-launch status) sees recent rows
            gc.collect(1)
        except Exception as e:  # noqa: BLE001
            self._fail(e)

    def _watchdog(self) -> None:
        """10 Hz (PeriodicTimer): start-up and silence timeouts, the safety monitor."""
        try:
            self._watch()
        except Exception as e:  # noqa: BLE001
            self._fail(e)

    def _alive(self) -> None:
        """Called first by every handler: a gap of more than :data:`STALL_S` since the last call
        means this process did not run (suspended, SIGSTOP, a hung host), not that the vehicle
        went silent: the silence clock restarts and the gates re-attach (agent/adapters/control.py
        ``reattach``: the setpoint failsafe our silence caused is not a pilot taking over)."""
        now = time.monotonic()
        gap = now - self._t_alive
        self._t_alive = now
        if gap > STALL_S and not self.ended:
            if self.last_rx is not None:
                self.last_rx = now
            self._backlog = True
            self.hw.reattach(gap)

    def _watch(self) -> None:
        if self.ended:
            return
        self._alive()
        now = time.monotonic()
        if self.last_rx is None:
            if now - self.t_start > self.cfg.startup_timeout:
                self._say(f"no message from vehicle {self.cfg.sysid} within "
                          f"{self.cfg.startup_timeout:g} s; exiting")
                self._request_stop(3)
        verdict = self.hw.check(now)
        if verdict is not None:          # safety monitor (agent/gates.py)
            action, reasons = verdict
            (self.hw.release if action == "release" else self.hw.handback)(reasons)
            self._request_stop(5 if action == "handback" else 0)
        if self.last_rx is not None and now - self.last_rx > self.cfg.silence_timeout:
            self._say(f"vehicle silent for {self.cfg.silence_timeout:g} s; exiting")
            self._request_stop()

    async def _main(self) -> None:
        loop = asyncio.get_running_loop()
        self.bcast.loop = loop
        self._stop = asyncio.Event()
        stop_on_signals(loop, self._request_stop)     # also safe while close() writes the summary
        loop.add_reader(self.vehicle.fileno(), self._on_vehicle)
        if not self.cfg.lockstep:
            loop.add_reader(self.radio.fileno(), self._on_radio)
        # start-up garbage (imports, scenario, reference) is long-lived: collect it once and
        # keep it out of later collections; then no automatic collection at all (it would land
        # inside a step): the 1 Hz heartbeat collects the young generations between steps
        gc.collect()
        gc.freeze()
        gc.disable()
        self._heartbeat()
        self.timers = [PeriodicTimer(loop, 1.0, self._heartbeat).start(),     # on a grid: no drift
                       PeriodicTimer(loop, 0.1, self._watchdog).start()]
        self._say(f"up: vehicle {self.cfg.connect}, radio {self.cfg.peer_radio[0]}:{self.cfg.peer_radio[1]} "
                  f"from {self.radio.address[0]}:{self.radio.address[1]}, "
                  f"{'lockstep' if self.cfg.lockstep else 'real time'}, method {self.runner.method}",
                  always=True)            # launchers wait for this line
        try:
            await self._stop.wait()
        finally:
            for tm in self.timers:
                tm.cancel()
            gc.enable()
            loop.remove_reader(self.vehicle.fileno())
            if not self.cfg.lockstep:
                loop.remove_reader(self.radio.fileno())

    def summary(self) -> dict:
        lat = self.latencies * 1e6
        return {"sysid": self.cfg.sysid, "steps": self.steps, "method": self.runner.method,
                "t_last": self.t_last, "peers": self.peers.counters(),
                "impairment": self.imp.counters.as_dict() if self.imp else None,
                "radio_sent": self.radio.sent, "radio_received": self.radio.received,
                "inbound": {"vehicle": dict(self.vehicle.reader.counts) if self.vehicle.reader else None,
                            "radio": dict(self.radio.reader.counts)},
                "adsb": self.peers.adsb_counters(),
                "radio_packets": self.peers.frames, "radio_advisories": self.peers.advisories,
                "vehicle_rejected": dict(self.vehicle.rejected),
                "vehicle_second_sources": dict(self.vehicle.second_sources),
                "time_rejected": dict(self.time_rejected), "resyncs": list(self.resyncs),
                "peer_unstamped": self.peer_unstamped,
                "signing": None if self.cfg.key is None else {
                    "vehicle": self.vehicle.signing.counters(), "peer": self.peers.signing.counters()},
                "latency_us_p50": float(np.percentile(lat, 50)) if lat.size else None,
                "latency_us_p99": float(np.percentile(lat, 99)) if lat.size else None,
                "exit_code": self.exit_code,
                "error": None if self.error is None else f"{type(self.error).__name__}: {self.error}"}

    def close(self) -> None:
        try:
            if self.log is not None:
                self.log.close()
            if self.log_dir is not None:
                (self.log_dir / f"agent{self.cfg.sysid}.json").write_text(json.dumps(self.summary(), indent=1))
        finally:
            self.vehicle.close()
            self.radio.close()

    def run(self) -> int:
        try:
            asyncio.run(self._main())
        except KeyboardInterrupt:
            pass
        except Exception as e:  # noqa: BLE001
            self._fail(e)
        finally:
            self.close()
        t = "-" if self.t_last is None else f"{self.t_last:.2f} s"
        self._say(f"stopped after {self.steps} steps (t = {t}), exit {self.exit_code}")
        return self.exit_code
