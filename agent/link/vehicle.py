"""The agent's MAVLink connection to its own vehicle (pymavlink ``mavutil``).

Connection strings are MAVProxy's (``--master``): ``udpin:HOST:PORT`` (listen; replies go to the
last sender), ``udpout:HOST:PORT`` / ``udp:HOST:PORT`` (send to), ``udpbcast:ADDR:PORT``,
``tcp:HOST:PORT`` (connect), ``tcpin:HOST:PORT`` (listen), or a serial device
``/dev/ttyUSB0[,BAUD]`` / ``COM3[,BAUD]``. MAVLink 2 is used throughout; the agent's system id
is its vehicle's, its component id 191 (MAV_COMP_ID_ONBOARD_COMPUTER).

A ``.tlog`` (MAVProxy format: big-endian uint64 microseconds since the epoch, then the raw
frame) records every message received from and sent to the vehicle.
"""
from __future__ import annotations

import math
import re
import time
from collections import deque

from .datagram import BoundedReader, parse_bounded
from .dialect import mavlink, mavutil
from .tlog import TlogWriter

COMP_ID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # 191
AUTOPILOT_COMP = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1

#: use z, vx, vy and yaw_rate; ignore x, y, vz, accelerations and yaw (docs/sitl.md)
SETPOINT_TYPE_MASK = (mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
                      | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
                      | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                      | mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE)

_HOSTPORT = r"[A-Za-z0-9_.\-]+:\d{1,5}"
_CONN = re.compile(rf"^(?:(?:udpin|udpout|udp|udpbcast|tcp|tcpin):{_HOSTPORT}"
                   r"|(?:/dev/\S+|COM\d+)(?:,\d+)?)$")


def check_connection_string(s: str, what: str = "--connect") -> str:
    """Raise ValueError (naming ``what`` and the value) unless ``s`` is a MAVProxy-style address."""
    if not isinstance(s, str) or not _CONN.match(s):
        raise ValueError(f"{what} {s!r}: expected udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
                         f"tcpin:HOST:PORT or a serial device /dev/...[,BAUD]")
    if ":" in s and not s.startswith(("/dev/", "COM")):
        port = int(s.rsplit(":", 1)[1])
        if not 0 < port < 65536:
            raise ValueError(f"{what} {s!r}: port {port} outside 1..65535")
    return s


def parse_hostport(s: str, what: str) -> tuple[str, int]:
    """``HOST:PORT`` -> (host, port); ValueError naming ``what`` otherwise."""
    m = re.match(r"^([A-Za-z0-9_.\-]+):(\d{1,5})$", str(s))
    if not m or not 0 <= int(m.group(2)) < 65536:
        raise ValueError(f"{what} {s!r}: expected HOST:PORT")
    return m.group(1), int(m.group(2))


#: what one poll of the udpin socket may cost (datagrams, frames, bytes): the vehicle sends ~4
#: datagrams per 20 ms guidance period; a flood beyond it is dropped and counted (reader.counts)
VEHICLE_LINK_BUDGET = (32, 64, 16384)
#: udpin: seconds without a packet from the locked source before another source may take the
#: link (a world restarted on a new socket); a lockstep world answers every step well within it
SOURCE_SILENCE = 1.0


class VehicleLink:
    """The agent's MAVLink connection to its own vehicle (non-blocking)."""

    def __init__(self, connect: str, sysid: int, tlog_path=None, compid: int = COMP_ID):
        check_connection_string(connect)
        baud = 57600
        dev = connect
        if dev.startswith(("/dev/", "COM")) and "," in dev:
            dev, b = dev.split(",", 1)
            baud = int(b)
        self.sysid = int(sysid)
        self.conn = mavutil.mavlink_connection(dev, baud=baud, source_system=self.sysid,
                                               source_component=compid, autoreconnect=True)
        self.mav = self.conn.mav
        # udpin: pymavlink answers every address a datagram ever came from (mavudp.clients), so
        # one junk datagram to our port gets our setpoints sent to its sender too. We read the
        # socket ourselves and learn the peer only from packets that decoded (and, signed,
        # authenticated) as our vehicle's (docs/network.md, "Vehicle link peer")
        self.udpin = isinstance(self.conn, mavutil.mavudp) and self.conn.udp_server
        self.peer = None          # udpin: the address our vehicle's packets come from (locked)
        self.peer_changes = 0
        self.say = None           # str -> None: told once per second source (AgentProcess._say)
        self.second_sources: dict[str, int] = {}   # "HOST:PORT" -> packets of our sysid ignored
        self._peer_heard = 0.0    # time.monotonic() of the locked source's last packet
        self.unsent = 0           # udpin: packets dropped because no vehicle was heard yet
        self.link_errors = 0      # tcp / serial: reads that failed (connection lost, not back yet)
        self._queue: deque = deque()
        self.reader = None        # udpin: the socket read within a budget per poll (flood-proof)
        if self.udpin:
            self.mav.robust_parsing = True
            self.conn.write = self._write_udpin      # pymavlink's encoder calls file.write(buf)
            self.reader = BoundedReader(self.conn.port, *VEHICLE_LINK_BUDGET)
        else:                     # tcp / serial: a lost connection is counted, never raised at a send
            raw = self.conn.write

            def write(buf):
                try:
                    raw(buf)
                except OSError:
                    self.link_errors += 1
            self.conn.write = write
        self.signing = None       # agent.link.signing.LinkSigning (use_signing)
        self.rejected = {"bad_data": 0, "unsigned": 0, "bad_signature": 0, "wrong_link": 0, "replayed": 0,
                         "stale": 0, "second_source": 0}
        self.tlog = TlogWriter(tlog_path) if tlog_path else None
        if self.tlog is not None:
            self.mav.set_send_callback(lambda m: self.tlog.write(m.get_msgbuf()))
        self.sent = 0

    def fileno(self) -> int | None:
        return self.conn.fd

    def use_signing(self, signing) -> None:
        """Sign what we send and require signed packets from the vehicle (docs/network.md)."""
        self.signing = signing
        signing.attach(self.mav)

    def _write_udpin(self, buf) -> None:
        if self.peer is None:
            self.unsent += 1
            return
        try:
            self.conn.port.sendto(buf, self.peer)
        except OSError:          # buffer full / unreachable: UDP semantics
            pass

    def _read_udpin(self) -> None:
        """What one poll's budget takes of the udpin socket into the queue; each datagram parsed
        on its own, its source address kept with each of its messages."""
        mav = self.mav
        budget = self.reader.budget()
        for data, addr in self.reader.read(budget):
            try:
                msgs, cut = parse_bounded(mav, data, budget)
            except Exception:  # noqa: BLE001 - pymavlink raises on some hostile input
                msgs, cut = None, False
            if msgs is None or cut or mav.buf_len() > 0:        # undecodable or truncated tail
                self.rejected["bad_data"] += 1
                mav.buf, mav.buf_index = bytearray(), 0
                mav.expected_length = mavlink.HEADER_LEN_V1 + 2
            for m in msgs or []:
                self._queue.append((m, addr))

    def _recv_udpin(self):
        """Next queued message of the udpin socket but those of a second source; the peer is
        locked onto the first source of authentic packets of our vehicle (decoded, signature
        checked with use_signing, our system id)."""
        while self._queue:
            m, addr = self._queue.popleft()
            if m.get_type() != "BAD_DATA" and m.get_srcSystem() == self.sysid and not self._from_our_vehicle(addr):
                continue
            self.conn.post_message(m)
            return m
        return None

    def _from_our_vehicle(self, addr) -> bool:
        """The first source locks the link. Another source of our system id is counted, said once,
        and ignored while the locked one lives: a second world (or a forger) on our port cannot
        take the vehicle over. After :data:`SOURCE_SILENCE` s without a packet of the locked
        source, the next source takes it (our world restarted on a new socket), said too."""
        now = time.monotonic()
        if addr == self.peer:
            self._peer_heard = now
            return True
        if self.peer is not None and now - self._peer_heard < SOURCE_SILENCE:
            who = f"{addr[0]}:{addr[1]}"
            self.rejected["second_source"] += 1
            if who not in self.second_sources and self.say is not None:
                self.say(f"a second source sends as vehicle {self.sysid} from {who}: ignored (the link is "
                         f"locked to {self.peer[0]}:{self.peer[1]}); another world or a forger on our port?")
            self.second_sources[who] = self.second_sources.get(who, 0) + 1
            return False
        if self.peer is not None and self.say is not None:
            self.say(f"vehicle {self.sysid} now sends from {addr[0]}:{addr[1]} ({self.peer[0]}:{self.peer[1]} "
                     f"silent for {now - self._peer_heard:.1f} s): following it")
        self.peer, self._peer_heard = addr, now
        self.peer_changes += 1
        return True

    def poll(self) -> list:
        """Every message waiting now (never blocks; udpin: within one poll's budget)."""
        out = []
        if self.udpin:
            self._read_udpin()
        while True:
            if not self.udpin and getattr(self.conn, "port", True) is None:
                self.link_errors += 1
                return out       # pymavlink's tcp after a failed reconnect: no socket (yet)
            try:
                m = self._recv_udpin() if self.udpin else self.conn.recv_msg()
            except OSError:      # tcp: the vehicle went away and does not take us back (yet)
                self.link_errors += 1
                return out       # what came before is kept (a last HEARTBEAT says why)
            if m is None:
                return out
            if m.get_type() == "BAD_DATA":
                why = self.signing.classify(m) if self.signing is not None else None
                self.rejected[why or "bad_data"] += 1
                continue
            if self.tlog is not None:
                self.tlog.write(m.get_msgbuf())
            out.append(m)

    def send_setpoint(self, time_boot_ms: int, v_cmd: float, course: float, omega_cmd: float,
                      alt_cmd: float) -> None:
        """SET_POSITION_TARGET_LOCAL_NED: speed |(vx, vy)| = v_cmd along ``course``, z = -alt."""
        vx, vy = v_cmd * math.cos(course), v_cmd * math.sin(course)
        self.mav.set_position_target_local_ned_send(
            int(time_boot_ms) & 0xFFFFFFFF, self.sysid, AUTOPILOT_COMP, mavlink.MAV_FRAME_LOCAL_NED,
            SETPOINT_TYPE_MASK, 0.0, 0.0, -float(alt_cmd), vx, vy, 0.0, 0.0, 0.0, 0.0, 0.0,
            float(omega_cmd))
        self.sent += 1

    def send(self, msg) -> None:
        """Send one pymavlink message (an adapter's output, agent/adapters/) through this link's
        encoder: header, sequence number and signing (use_signing) as for every packet we send."""
        self.mav.send(msg)
        self.sent += 1

    def send_heartbeat(self, state: int = mavlink.MAV_STATE_ACTIVE) -> None:
        self.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID,
                                0, 0, state)

    def request_interval(self, msg_id: int, rate_hz: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL for one stream of our vehicle."""
        interval_us = -1 if rate_hz <= 0 else int(round(1e6 / rate_hz))
        self.mav.command_long_send(self.sysid, AUTOPILOT_COMP, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                                   0, float(msg_id), float(interval_us), 0, 0, 0, 0, 0)

    def statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        self.mav.statustext_send(severity, text.encode()[:50])

    def close(self) -> None:
        try:
            self.conn.close()
        except (AttributeError, OSError):    # pymavlink's tcp after a failed reconnect has no port
            pass
        finally:
            if self.tlog is not None:
                self.tlog.close()
