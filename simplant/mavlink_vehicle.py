"""One emulated fixed-wing autopilot speaking MAVLink 2 (docs/sitl.md, "Vehicle behaviour").

A socket-free state machine: :meth:`MavlinkVehicle.handle` takes one decoded pymavlink message
and the time and returns the messages to send; :meth:`MavlinkVehicle.tick` takes the time and
the aircraft's true state and returns the telemetry due (and failsafe reports), leaving the
guidance command ``U = [v_cmd, omega_cmd, alt_cmd]`` for the airframe in :attr:`u`. Messages are
``mavutil.mavlink`` objects; :meth:`encode` turns one into bytes with this vehicle's MAVLink 2
encoder (system id, component MAV_COMP_ID_AUTOPILOT1, sequence numbers), nothing hand-packed.
The telemetry it builds is :mod:`simplant.vehicle_telemetry`, its reading of setpoints
:mod:`simplant.vehicle_setpoint`.

Definitions followed (MAVLink common.xml): HEARTBEAT (#0), SYS_STATUS (#1), SYSTEM_TIME (#2),
GPS_RAW_INT (#24), ATTITUDE (#30), GLOBAL_POSITION_INT (#33), VFR_HUD (#74), COMMAND_INT (#75),
COMMAND_LONG (#76), COMMAND_ACK (#77), SET_POSITION_TARGET_LOCAL_NED (#84),
SET_POSITION_TARGET_GLOBAL_INT (#86), AUTOPILOT_VERSION (#148), MESSAGE_INTERVAL (#244),
STATUSTEXT (#253); commands MAV_CMD_DO_SET_MODE (176), MAV_CMD_COMPONENT_ARM_DISARM (400),
MAV_CMD_GET_MESSAGE_INTERVAL (510), MAV_CMD_SET_MESSAGE_INTERVAL (511),
MAV_CMD_REQUEST_MESSAGE (512), MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES (520); enums MAV_RESULT,
POSITION_TARGET_TYPEMASK, MAV_FRAME. Custom modes use ArduPlane's numbers: GUIDED = 15 (takes
setpoints), CRUISE = 7 (holds course and altitude; also reported while the setpoint failsafe
is engaged).

Setpoints: speed = |(vx, vy)| of the velocity components the type_mask keeps, turn rate =
yaw_rate, altitude from z / alt; yaw (heading hold) is used only when yaw_rate is masked; with
both masked the course of (vx, vy) is held (a velocity-only setpoint flies its velocity).
SET_MODE is answered by COMMAND_ACK (command 11), as ArduPilot answers it. A setpoint that asks for x, y, vz, accelerations (or yaw
together with yaw_rate) has those fields ignored and named once in a STATUSTEXT.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from agent.link.dialect import mavlink
from agent.navigation import wrap as wrap_pi  # (one angle wrap, the guidance core's)

from .vehicle_setpoint import SetpointHandling
from .vehicle_telemetry import DEFAULT_RATES, MODE_CRUISE, MODE_GUIDED, Telemetry, VehicleState

MODES = {MODE_CRUISE: "CRUISE", MODE_GUIDED: "GUIDED"}
FORCE_DISARM_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: force
HEADING_HOLD_GAIN = 0.5     # 1/s, omega_cmd = k wrap(psi_hold - psi) (yaw setpoints, failsafe)


class _Sink:
    """File-like object that keeps what pymavlink's MAVLink.send writes."""
    def __init__(self):
        self.chunks: list[bytes] = []

    def write(self, b):
        self.chunks.append(bytes(b))


@dataclass
class VehicleConfig:
    sysid: int
    home: tuple = (0.0, 0.0, 0.0)
    compid: int = mavlink.MAV_COMP_ID_AUTOPILOT1
    setpoint_timeout: float = 1.0     # s without an accepted setpoint -> failsafe
    rates: dict = field(default_factory=lambda: dict(DEFAULT_RATES))
    max_rate: float = 100.0           # Hz, fastest stream (the physics rate)
    epoch_us: int = 0                 # SYSTEM_TIME.time_unix_usec at t = 0


class MavlinkVehicle(Telemetry, SetpointHandling):
    """State machine of one emulated autopilot; see the module docstring. HEARTBEAT and the
    streams: :class:`~simplant.vehicle_telemetry.Telemetry`; setpoints:
    :class:`~simplant.vehicle_setpoint.SetpointHandling`."""

    def __init__(self, cfg: VehicleConfig, v0: float, alt0: float, psi0: float):
        self.cfg = cfg
        self.sysid, self.compid = int(cfg.sysid), int(cfg.compid)
        self._sink = _Sink()
        self.mav = mavlink.MAVLink(self._sink, self.sysid, self.compid)
        self.armed, self.mode, self.failsafe = True, MODE_GUIDED, False
        self.u = np.array([float(v0), 0.0, float(alt0)])
        self._turn = ("hold", float(psi0))       # ("rate", omega) | ("hold", psi_target)
        self.last_setpoint_us = 0
        self.interval_us = {k: (round(1e6 / r) if r > 0 else 0) for k, r in cfg.rates.items()}
        self.default_interval_us = dict(self.interval_us)
        self.next_due_us = {k: 0 for k in self.interval_us}
        self.state: VehicleState | None = None
        self.t_us = 0
        self.counts = {"rx": 0, "rejected": 0, "tx": 0, "setpoints": 0, "commands": 0,
                       "failsafe_events": 0}
        self._reported: set[str] = set()

    # ------------------------------------------------------------------ encoding
    def encode(self, msg) -> bytes:
        """Pack ``msg`` with this vehicle's MAVLink 2 encoder (advances its sequence number)."""
        self.mav.send(msg)
        self.counts["tx"] += 1
        return self._sink.chunks.pop()

    def reject(self, n: int = 1) -> None:
        self.counts["rejected"] += n

    def _text(self, severity: int, text: str):
        return self.mav.statustext_encode(severity, text[:50].encode())

    def _once(self, key: str, severity: int, text: str) -> list:
        if key in self._reported:
            return []
        self._reported.add(key)
        return [self._text(severity, text)]

    @property
    def custom_mode(self) -> int:
        return MODE_CRUISE if self.failsafe else self.mode

    # ------------------------------------------------------------------ telemetry
    def tick(self, t_us: int, state: VehicleState, stream_gpi: bool = True) -> list:
        """Advance to ``t_us`` with the aircraft's true ``state``: update the failsafe and
        return the messages due (telemetry, failsafe reports). ``stream_gpi=False`` (lockstep)
        leaves GLOBAL_POSITION_INT and ATTITUDE to the caller."""
        self.t_us, self.state = int(t_us), state
        out = []
        if (self.mode == MODE_GUIDED and not self.failsafe
                and t_us - self.last_setpoint_us > self.cfg.setpoint_timeout * 1e6):
            self.failsafe = True
            self.counts["failsafe_events"] += 1
            self._turn = ("hold", state.psi)
            self.u[2] = state.rel_alt_mm / 1000.0
            out += [self._text(mavlink.MAV_SEVERITY_WARNING,
                               f"Failsafe: no setpoint {self.cfg.setpoint_timeout:g}s, CRUISE"),
                    self.heartbeat()]
        for msg_id, iv in self.interval_us.items():
            if iv <= 0 or t_us < self.next_due_us[msg_id]:
                continue
            if not stream_gpi and msg_id in (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                                             mavlink.MAVLINK_MSG_ID_ATTITUDE):
                continue
            nxt = self.next_due_us[msg_id] + iv
            self.next_due_us[msg_id] = nxt if nxt > t_us else t_us + iv
            out.append(self.message(msg_id))
        return out

    def command(self) -> np.ndarray:
        """The guidance command ``U = [v_cmd, omega_cmd, alt_cmd]`` for the airframe now (the
        airframe applies its own limits); heading-hold turns use the last ticked state."""
        kind, val = self._turn
        psi = self.state.psi if self.state is not None else val
        self.u[1] = val if kind == "rate" else HEADING_HOLD_GAIN * wrap_pi(val - psi)
        return self.u.copy()

    # ------------------------------------------------------------------ incoming
    def handle(self, msg, t_us: int | None = None) -> list:
        """Process one decoded message; returns the replies. Counts it received or rejected."""
        if t_us is not None:
            self.t_us = int(t_us)
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            self.reject()
            return []
        self.counts["rx"] += 1
        try:
            if mtype in ("COMMAND_LONG", "COMMAND_INT"):
                return self._command(msg)
            if mtype in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT"):
                return self._setpoint(msg)
            if mtype == "SET_MODE":
                return self._set_mode_message(msg, MODES)
        except (ValueError, OverflowError, TypeError):  # NaN/inf where an integer is needed
            self.reject()
        return []

    def _set_mode_message(self, msg, modes, set_mode=None, ack_command=mavlink.MAVLINK_MSG_ID_SET_MODE) -> list:
        """SET_MODE (#11) as ArduPilot takes it (GCS_Common.cpp handle_set_mode, _set_mode_common):
        for another system nothing; with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and a mode of
        ``modes`` ACCEPTED, else DENIED; answered by COMMAND_ACK with command = 11 (the message
        id, ``ack_command``) to the sender."""
        if msg.target_system != self.sysid:
            self.reject()
            return []
        R = mavlink
        extra = []
        if int(msg.base_mode) & R.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and int(msg.custom_mode) in modes:
            result, extra = R.MAV_RESULT_ACCEPTED, (set_mode or self._set_mode)(int(msg.custom_mode))
        else:
            result = R.MAV_RESULT_DENIED
            self.reject()
        ack = self.mav.command_ack_encode(ack_command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        return [ack] + extra

    def _for_me(self, msg) -> bool:
        return msg.target_system in (0, self.sysid) and msg.target_component in (0, self.compid)

    def _set_mode(self, mode: int) -> list:
        self.mode = mode
        if mode == MODE_GUIDED and self.failsafe:     # re-commanded GUIDED (a restarted agent's
            self.failsafe = False                     # --set-mode): the setpoint timer restarts
            self.last_setpoint_us = self.t_us
        if mode == MODE_CRUISE:
            s = self.state
            self._turn = ("hold", s.psi if s else self._turn[1])
            if s:
                self.u[2] = s.rel_alt_mm / 1000.0
        return [self.heartbeat()]

    def _command(self, msg) -> list:
        if not self._for_me(msg):
            self.reject()
            return []
        self.counts["commands"] += 1
        cmd = msg.command
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        extra, R = [], mavlink
        if cmd == R.MAV_CMD_DO_SET_MODE:
            if int(p[0]) & R.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and int(p[1]) in MODES:
                result, extra = R.MAV_RESULT_ACCEPTED, self._set_mode(int(p[1]))
            else:
                result = R.MAV_RESULT_DENIED
        elif cmd == R.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1.0:
                result, self.armed = R.MAV_RESULT_ACCEPTED, True
            elif p[0] == 0.0 and p[1] == FORCE_DISARM_MAGIC:
                result, self.armed = R.MAV_RESULT_ACCEPTED, False
            else:  # disarming in flight needs force; other param1 values are invalid
                result = R.MAV_RESULT_DENIED
            extra = [self.heartbeat()] if result == R.MAV_RESULT_ACCEPTED else []
        elif cmd == R.MAV_CMD_SET_MESSAGE_INTERVAL:
            mid, iv = int(p[0]), p[1]
            if mid in self.interval_us and (iv >= 0 or iv == -1):
                self.interval_us[mid] = (self.default_interval_us[mid] if iv == 0 else
                                         -1 if iv == -1 else max(int(iv), int(1e6 / self.cfg.max_rate)))
                # next slot on the interval's own grid from t = 0, so streams of one interval go
                # out together (ArduPilot schedules equal-interval messages in one bucket)
                new = self.interval_us[mid]
                self.next_due_us[mid] = -(-self.t_us // new) * new if new > 0 else self.t_us
                result = R.MAV_RESULT_ACCEPTED
            else:
                result = R.MAV_RESULT_DENIED
        elif cmd == R.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = int(p[0])
            if 0 <= mid <= 0xFFFF:  # MESSAGE_INTERVAL.message_id is a uint16
                result = R.MAV_RESULT_ACCEPTED
                iv = self.interval_us.get(mid, 0)
                extra = [self.mav.message_interval_encode(mid, -1 if iv < 0 else iv)]
            else:
                result = R.MAV_RESULT_DENIED
        elif cmd in (R.MAV_CMD_REQUEST_MESSAGE, R.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            mid = int(p[0]) if cmd == R.MAV_CMD_REQUEST_MESSAGE else R.MAVLINK_MSG_ID_AUTOPILOT_VERSION
            reply = self.message(mid) if (mid in self.interval_us or
                                          mid == R.MAVLINK_MSG_ID_AUTOPILOT_VERSION) else None
            result = R.MAV_RESULT_ACCEPTED if reply is not None else R.MAV_RESULT_DENIED
            extra = [reply] if reply is not None else []
        else:
            result = R.MAV_RESULT_UNSUPPORTED
        return self._ack(msg, result, extra)

    def _ack(self, msg, result: int, extra: list) -> list:
        """COMMAND_ACK (MAVLink common.xml) to the sender of COMMAND_LONG/INT ``msg``, then ``extra``."""
        ack = self.mav.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        return [ack] + extra


