"""The agent's hardware glue: adapter choice, safety gates, vehicle clock (docs/hardware.md).

:class:`HardwareControl` sits between :class:`agent.process.AgentProcess` and its vehicle link:
it watches the autopilot's telemetry (HEARTBEAT, GPS_RAW_INT, SYSTEM_TIME,
LOCAL_POSITION_NED), picks the adapter from HEARTBEAT.autopilot (unless forced), runs the
:mod:`agent.gates` gates before the first setpoint and while in control, turns each guidance
output into the adapter's messages, and hands control back. Everything it sends goes through
``VehicleLink.send`` (one encoder: sequence numbers, MAVLink 2 signing when ``--key`` is set).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

from agent.gates import Observed, SafetyConfig, SafetyGate, mode_name, px4_set_mode_params

from . import Command, Limits, State, autopilot_kind, make_adapter, mavlink


@dataclass
class HardwareOptions:
    autopilot: str = "auto"              # auto (HEARTBEAT) | ardupilot | px4 | generic
    safety: SafetyConfig | None = None   # None: defaults for the autopilot found
    time_source: str = "boot"            # boot (time_boot_ms) | vehicle (SYSTEM_TIME UTC)
    t0_unix: float | None = None         # mission epoch for time_source = vehicle (s, UTC)
    px4_speed: str = "param"
    limits: Limits | None = None
    speed_quantum: float | None = None   # airspeed re-send rule (ArduPlane / PX4); None: adapter default
    speed_interval: float | None = None


class HardwareControl:
    RETRY = 1.0            # s (monotonic) between arm / mode requests

    def __init__(self, opts: HardwareOptions, sysid: int, link, say, lockstep: bool = False,
                 grid_dt: float = 0.01):
        self.o, self.sysid, self.link, self.say = opts, int(sysid), link, say
        self.lockstep, self.grid_dt = lockstep, float(grid_dt)
        self.obs = Observed()
        self.kind = None if opts.autopilot == "auto" else opts.autopilot
        self.adapter = None
        self.gate = None
        self.state = "waiting"             # waiting -> streaming -> control -> released
        self.last_msgs: list = []
        self.last_refusal = None
        self._t_req = -math.inf
        self._lpn = None                   # (time_boot_ms, x, y, z, vx, vy, vz)
        self._local_off = None
        self.clock_off_us = None           # time_unix_usec - time_boot_ms * 1000
        self.t0_us = None if opts.t0_unix is None else int(round(opts.t0_unix * 1e6))
        self.events: list[str] = []
        self.exit_code = 0                 # 5 after a hand-back, 0 after a release
        if self.kind is not None:
            self._setup()

    # ------------------------------------------------------------------ observation
    def _setup(self) -> None:
        lim = self.o.limits or Limits()
        kw = {"speed_mode": self.o.px4_speed} if self.kind == "px4" else {}
        if self.kind in ("ardupilot", "px4"):
            kw.update({k: v for k, v in (("speed_quantum", self.o.speed_quantum),
                                         ("speed_interval", self.o.speed_interval)) if v is not None})
        self.adapter = make_adapter(self.kind, self.sysid, limits=lim, **kw)
        cfg = self.o.safety or SafetyConfig()
        cfg.autopilot = self.kind
        cfg.need_clock = self.o.time_source == "vehicle"
        if self.lockstep:
            cfg.position_timeout = math.inf    # simulated time: the world is the clock
        self.gate = SafetyGate(cfg)

    def observe(self, m) -> None:
        mt = m.get_type()
        if mt == "HEARTBEAT":
            if m.get_srcComponent() != mavlink.MAV_COMP_ID_AUTOPILOT1 or \
                    m.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
                return
            if self.kind is None:
                self.kind = autopilot_kind(m.autopilot)
                self._setup()
                self.say(f"autopilot {self.kind} (HEARTBEAT autopilot {m.autopilot})")
            self.obs.armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            self.obs.custom_mode = int(m.custom_mode)
        elif mt == "GPS_RAW_INT":
            self.obs.fix_type = int(m.fix_type)
        elif mt == "SYSTEM_TIME":
            if m.time_unix_usec > 0:
                self.clock_off_us = int(m.time_unix_usec) - int(m.time_boot_ms) * 1000
                if self.t0_us is None and self.o.time_source == "vehicle":
                    self.t0_us = self.clock_off_us     # default epoch: the vehicle clock's zero
                self.obs.clock = True
        elif mt == "LOCAL_POSITION_NED":
            self._lpn = (int(m.time_boot_ms), m.x, m.y, m.z, m.vx, m.vy, m.vz)

    # ------------------------------------------------------------------ time
    def leader_time(self, time_boot_ms: int, t_boot: float) -> float:
        """Time of the virtual leader for a vehicle stamp (docs/hardware.md, "Time")."""
        if self.o.time_source != "vehicle" or self.clock_off_us is None or self.t0_us is None:
            return t_boot
        us = int(time_boot_ms) * 1000 + self.clock_off_us - self.t0_us
        return int(round(us * 1e-6 / self.grid_dt)) * self.grid_dt

    def peer_time(self, time_boot_ms: int, t_boot: float) -> float | None:
        """The peer link's time base for a vehicle stamp (s): ``t_boot`` with ``--time-source
        boot``; the fleet time (vehicle UTC minus t0, = :meth:`leader_time`) with ``vehicle``,
        None while the vehicle's UTC clock is unknown (peer packets cannot be judged yet)."""
        if self.o.time_source != "vehicle":
            return t_boot
        if self.clock_off_us is None or self.t0_us is None:
            return None
        return self.leader_time(time_boot_ms, t_boot)

    def peer_stamp_ms(self, time_boot_ms: int) -> int | None:
        """``time_boot_ms`` field of our peer broadcast: the vehicle's time_boot_ms (boot), or
        the fleet time in ms (vehicle; uint32, so valid 0 .. ~49.7 days after t0). None when
        it cannot be stamped (clock unknown, before t0, or past the uint32 range)."""
        if self.o.time_source != "vehicle":
            return int(time_boot_ms)
        if self.clock_off_us is None or self.t0_us is None:
            return None
        ms = (int(time_boot_ms) * 1000 + self.clock_off_us - self.t0_us + 500) // 1000
        return ms if 0 <= ms <= 0xFFFFFFFF else None

    # ------------------------------------------------------------------ gates
    def ready(self, pos) -> bool:
        """Before a step: may we compute and stream? Sends arm / mode requests when allowed."""
        self.obs.pos = tuple(map(float, pos))
        self.obs.t_position = time.monotonic()
        if self.state == "released":
            return False
        if self.gate is None:
            self._refuse(("no HEARTBEAT from the autopilot yet",))
            return False
        if self.state == "control":
            verdict = self.check()
            if verdict is not None:
                action, reasons = verdict
                (self.release if action == "release" else self.handback)(reasons)
                return False
            return True
        v = self.gate.preflight(self.obs)
        if v.action in ("arm", "set_mode"):
            self._request(v.action)
        if not v.ok:
            self._refuse(v.reasons)
            return False
        if self.gate.in_control(self.obs):
            self.state = "control"
            self.say(f"in control: {self.kind}, mode {self.gate.expected_name}")
            self.events.append("control")
        elif self.state == "waiting":
            self.state = "streaming"
            self.say(f"streaming setpoints; waiting for {self.gate.expected_name} "
                     f"({'; '.join(v.reasons)})")
        return True

    def _refuse(self, reasons) -> None:
        text = "; ".join(reasons)
        if text != self.last_refusal:
            self.say(f"not taking control: {text}")
            self.last_refusal = text
            self.events.append("refused: " + text)

    def _request(self, what: str) -> None:
        now = time.monotonic()
        if now - self._t_req < self.RETRY:
            return
        self._t_req = now
        if what == "arm":
            self.say("arming (--allow-arm)")
            self.link.send(mavlink.MAVLink_command_long_message(
                self.sysid, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        else:
            self.say(f"requesting mode {self.gate.expected_name} (--set-mode)")
            self._send_mode(self.gate.expected)

    def _send_mode(self, custom: int) -> None:
        p2, p3 = (px4_set_mode_params(custom) if self.kind == "px4" else (float(custom), 0.0))
        self.link.send(mavlink.MAVLink_command_long_message(
            self.sysid, 1, mavlink.MAV_CMD_DO_SET_MODE, 0,
            float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), p2, p3, 0, 0, 0, 0))

    def check(self, now: float | None = None):
        """While in control: None, or (action, reasons) when control must end."""
        if self.state == "streaming" and self.gate is not None and self.gate.in_control(self.obs):
            self.state = "control"
            self.say(f"in control: {self.kind}, mode {self.gate.expected_name}")
            self.events.append("control")
        if self.state != "control":
            return None
        v = self.gate.monitor(self.obs, time.monotonic() if now is None else now)
        return None if v.ok else (v.action, v.reasons)

    def handback(self, reasons) -> None:
        """Stop streaming now; ask for the configured hand-back mode (if any)."""
        if self.state == "released":
            return
        was = self.state
        self.state = "released"
        self.exit_code = 5
        text = "; ".join(reasons)
        self.events.append("handback: " + text)
        if self.gate is not None and self.gate.handback is not None and was in ("control", "streaming"):
            self.say(f"handing back ({text}): mode {mode_name(self.kind, self.gate.handback)}")
            try:
                self._send_mode(self.gate.handback)
            except OSError:
                pass
        else:
            self.say(f"handing back ({text}): setpoints stopped, the autopilot's failsafe takes over")

    def reattach(self, gap: float) -> None:
        """This process was stopped for ``gap`` s (agent/process.py ``_alive``): its vehicle may be
        in the setpoint failsafe our silence caused. In control (or streaming), go back to
        waiting: the gates run again, asking for the expected mode with ``--set-mode``, else
        taking control once the vehicle is back in it. A released agent stays released."""
        if self.state not in ("control", "streaming"):
            return
        self.state = "waiting"
        self.obs.armed = self.obs.custom_mode = None      # what we heard before the stall is old: a fresh HEARTBEAT decides
        self.last_refusal = None
        self._t_req = -math.inf
        self.events.append(f"stalled {gap:.1f} s: re-attaching")
        name = self.gate.expected_name if self.gate is not None else "the expected mode"
        self.say(f"stalled for {gap:.1f} s (this process did not run): re-attaching, control again in {name}"
                 + (" (asking for it, --set-mode)" if self.gate is not None and self.gate.cfg.set_mode else
                    " once the vehicle is back in it"))

    def release(self, reasons) -> None:
        """Someone else took the vehicle: stop at once, send nothing more."""
        if self.state != "released":
            self.state = "released"
            self.events.append("released: " + "; ".join(reasons))
            self.say(f"released ({'; '.join(reasons)}): setpoints stopped")

    # ------------------------------------------------------------------ setpoints
    def vehicle_state(self, gpi, pos, psi) -> State:
        local = None
        if self._lpn is not None:
            ms, x, y, z, vx, vy, vz = self._lpn
            dt = (int(gpi.time_boot_ms) - ms) * 1e-3
            if abs(dt) < 0.5:
                off = (x + vx * dt - pos[0], y + vy * dt - pos[1], z + vz * dt - pos[2])
                self._local_off = off if self._local_off is None else tuple(
                    a + 0.1 * (b - a) for a, b in zip(self._local_off, off))
        if self._local_off is not None:
            local = tuple(float(p) + o for p, o in zip(pos, self._local_off))
        return State(pos=tuple(map(float, pos)), psi=float(psi),
                     speed=math.hypot(gpi.vx, gpi.vy) / 100.0, alt_amsl=gpi.alt / 1000.0,
                     local_ned=local)

    def send(self, t_ms: int, v: float, omega: float, alt: float, st: State) -> None:
        if self.state == "released":
            return
        self.last_msgs = self.adapter.messages(Command(int(t_ms), float(v), float(omega), float(alt)), st)
        for m in self.last_msgs:
            self.link.send(m)

    def resend_last(self) -> None:
        """Lockstep repeat of an answered t_k: the time-stamped setpoint again, commands not."""
        if self.state != "released" and self.last_msgs:
            self.link.send(self.last_msgs[-1])
