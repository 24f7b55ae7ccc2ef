"""The world's wire (docs/sitl.md): UDP links, one bundled datagram per vehicle and moment, tlogs,
and the handling of every datagram that comes in (vehicle, ground-station and radio sockets).

:class:`WorldIO` is a part of :class:`simplant.world.World` (which owns the state it uses:
``vehicles``, ``radio``, ``signing``, ``t_us``, ``o``); the lockstep barrier it reports setpoints
to is :mod:`simplant.lockstep`.

Datagrams: the messages one vehicle emits at one moment (a tick's telemetry, in lockstep
followed by that period's ATTITUDE and GLOBAL_POSITION_INT; the replies to one request) go
out as **one** datagram to its link and one to the ground station, several MAVLink frames in
it, as ArduPilot's UDP output sends its buffered bytes (cut beyond
:data:`agent.link.datagram.MAX_DATAGRAM` bytes). The ``.tlog`` keeps one record per message.

Every datagram is parsed by a fresh pymavlink parser with robust parsing; bad, truncated or
hostile packets are counted as rejected and dropped. Traffic is optionally recorded per vehicle
as a MAVProxy-style ``.tlog`` (8-byte big-endian microseconds since the epoch + raw packet).
"""
from __future__ import annotations

import socket
import sys
from pathlib import Path

from agent.link.datagram import BoundedReader, bundle, datagram_parser, parse_bounded
from agent.link.tlog import TlogWriter

from .mavlink_vehicle import mavlink


#: what one socket may cost per round (datagrams, frames, bytes; docs/network.md "Floods"): an
#: agent sends ~1 frame per 10 ms step to its vehicle, so 32 frames a step is 30x headroom
VEHICLE_BUDGET = (16, 32, 8192)
GCS_BUDGET = (32, 64, 16384)


def radio_budget(n: int) -> tuple:
    """The radio's: every agent's estimate each guidance period, its lockstep marker, headroom."""
    return 16 + 4 * n, 32 + 8 * n, 2048 * (8 + 2 * n)


class _Link:
    """A non-blocking UDP socket with a fixed default peer (None: reply to the sender), read
    within a budget per round (:class:`agent.link.datagram.BoundedReader`)."""

    def __init__(self, bind: tuple, peer: tuple | None, budget: tuple = VEHICLE_BUDGET):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.sock.bind(bind)
        self.peer = peer
        self.dropped = 0
        self.sent = 0                            # datagrams handed to the kernel
        self.reader = BoundedReader(self.sock, *budget)

    def send(self, data: bytes, addr=None) -> None:
        try:
            self.sock.sendto(data, addr or self.peer)
            self.sent += 1
        except OSError:  # buffer full / unreachable: UDP semantics, count and go on
            self.dropped += 1

    def serve(self, handle) -> None:
        """One round: ``handle(data, addr, budget)`` for each datagram the round's budget takes."""
        budget = self.reader.budget()
        for data, addr in self.reader.read(budget):
            handle(data, addr, budget)


class WorldIO:
    """Sockets, outgoing datagrams, tlogs and incoming datagrams of :class:`simplant.world.World`."""

    def emit(self, i: int, msgs) -> None:
        """Encode ``msgs`` for vehicle ``i``; send them as one datagram (several frames; cut
        beyond MAX_DATAGRAM) to its link and one to the ground station; one tlog record each."""
        veh = self.vehicles[i]
        frames = []
        for m in msgs:
            if m is None:
                continue
            try:
                data = veh.encode(m)
            except Exception:  # a reply that cannot be packed (hostile request): drop it
                veh.reject()
                continue
            frames.append(data)
            self._tlog(i, data)
        if not frames:
            return
        if self.links:
            for data in bundle(frames):
                self.links[i].send(data)
        tcp = self.tcp[i] if self.tcp else None
        if tcp is not None and tcp.clients:    # serial 0: each link its own frames
            tcp.send([self.tcp_signing[i].resign(f) for f in frames] if self.tcp_signing else frames)
        if self.gcs_link is not None:
            if self.gcs_signing is not None:   # the GCS copy is the GCS link's own frame
                frames = [self.gcs_signing.resign(f) for f in frames]
            for data in bundle(frames):
                self.gcs_link.send(data)

    def _tlog(self, i: int, data: bytes) -> None:
        if self.tlogs:
            self.tlogs[i].write_us(self.o.epoch_us + self.t_us, data)

    def on_datagram(self, i: int, data: bytes, budget=None) -> None:
        """Bytes that arrived for vehicle ``i``: parse (at most ``budget.frames`` frames), handle,
        answer; never raises."""
        veh = self.vehicles[i]
        parser = datagram_parser(self.signing[i] if self.signing else None, mavlink)
        try:
            msgs, cut = parse_bounded(parser, data, budget)
        except Exception:  # hostile bytes may trip pymavlink's decoder
            veh.reject()
            return
        if cut or parser.buf_len() > 0:
            veh.reject()  # truncated trailing packet, or frames beyond the round's budget
        self.on_vehicle_msgs(i, msgs, self.signing[i] if self.signing else None)

    def on_vehicle_msgs(self, i: int, msgs, signing=None) -> None:
        """Decoded messages for vehicle ``i`` (its UDP link, or its TCP port): handled, answered,
        the lockstep answer marked; ``signing``: the link whose check rejected the BAD_DATA."""
        veh = self.vehicles[i]
        for m in msgs:
            before = veh.counts["setpoints"]
            if signing is not None and m.get_type() == "BAD_DATA":
                signing.classify(m)              # counted by cause, then rejected as bad data
            try:
                replies = veh.handle(m, self.t_us)
            except Exception:
                veh.reject()
                continue
            if m.get_type() != "BAD_DATA":
                self._tlog(i, bytes(m.get_msgbuf()))
            self.emit(i, replies)
            if veh.counts["setpoints"] > before and self.o.lockstep and \
                    getattr(m, "time_boot_ms", -1) == self.t_us // 1000:
                self.answered[i] = True
                self._check_answered()

    def on_gcs_datagram(self, data: bytes, budget=None) -> None:
        parser = datagram_parser(self.gcs_signing, mavlink)
        try:
            msgs, cut = parse_bounded(parser, data, budget)
        except Exception:
            self.stats["gcs_rejected"] += 1
            return
        self.stats["gcs_rejected"] += cut
        for m in msgs:
            target = getattr(m, "target_system", None)
            if m.get_type() == "BAD_DATA":
                if self.gcs_signing is not None:
                    self.gcs_signing.classify(m)         # counted by cause (summary signing.gcs)
                self.stats["gcs_rejected"] += 1
                continue
            if target is None:
                continue
            for i in range(self.n) if target == 0 else [target - 1] if 1 <= target <= self.n else []:
                try:
                    self.emit(i, self.vehicles[i].handle(m, self.t_us))
                except Exception:
                    self.vehicles[i].reject()

    def on_radio(self) -> None:
        self.radio_link.serve(self.radio.receive)
        if not self.o.lockstep:
            self.relay()
        else:
            self._check_answered()

    def relay(self) -> None:
        for data, addr in self.radio.relay(self.true_positions()):
            self.radio_link.send(data, addr)

    def open(self, loop) -> None:
        o = self.o
        for i in range(self.n):
            dst = o.agent_hosts[i] if o.agent_hosts else o.host
            link = _Link((o.host, 0), (dst, o.base_port + o.port_step * i), VEHICLE_BUDGET)
            loop.add_reader(link.sock.fileno(), self._reader(i, link))
            self.links.append(link)
        from .world_ports import claim       # another world can tell that we fly these vehicles
        self.claims = claim(self.vehicle_addrs())
        if self.radio is not None:
            self.radio_link = _Link((o.host, o.radio_port), None, radio_budget(self.n))
            loop.add_reader(self.radio_link.sock.fileno(), self.on_radio)
        if o.gcs is not None:
            self.gcs_link = _Link((o.host, 0), tuple(o.gcs), GCS_BUDGET)
            loop.add_reader(self.gcs_link.sock.fileno(), self._gcs_reader)
        if o.tcp_base_port:
            self._open_tcp(loop)
        if o.tlog_dir:
            d = Path(o.tlog_dir)
            d.mkdir(parents=True, exist_ok=True)
            self.tlogs = [TlogWriter(d / f"vehicle{i + 1}.tlog") for i in range(self.n)]
        self.ports = {"vehicles": [link.sock.getsockname()[1] for link in self.links],
                      "radio": self.radio_link.sock.getsockname()[1] if self.radio_link else None}

    def vehicle_addrs(self) -> list[tuple[str, int]]:
        """Where vehicle i's agent listens: (host, port) for i = 0 .. n-1."""
        o = self.o
        return [(o.agent_hosts[i] if o.agent_hosts else o.host, o.base_port + o.port_step * i)
                for i in range(self.n)]

    def _open_tcp(self, loop) -> None:
        """Vehicle i's serial 0 on TCP ``tcp_base_port + 10 i``; a port taken is said and skipped."""
        from .world_tcp import TcpPort
        for i in range(self.n):
            port = self.o.tcp_base_port + 10 * i
            try:
                t = TcpPort(self.o.host, port, i, self.tcp_signing[i] if self.tcp_signing else None)
            except OSError as e:
                from .world_ports import owners
                print(f"simplant-world: TCP port {port} (vehicle {i + 1} serial 0) not opened: "
                      f"{e.strerror or e} (held by {owners([port], 'tcp')[port]}); its UDP link works as "
                      f"before", file=sys.stderr, flush=True)
                self.tcp.append(None)
                continue
            self.tcp.append(t)
            loop.add_reader(t.lsock.fileno(), self._tcp_accept(loop, t))

    def _tcp_accept(self, loop, t):
        def on_frames(i, msgs):
            self.on_vehicle_msgs(i, msgs, t.signing)

        def forget(fd):                      # a client gone: stop watching its socket
            try:
                loop.remove_reader(fd)
            except Exception:  # noqa: BLE001
                pass
        t.on_drop = forget

        def cb():
            for client in t.accept():
                loop.add_reader(client.sock.fileno(), t.read, client, on_frames)
        return cb

    @property
    def tcp_summary(self):
        """Per vehicle: its TCP port and counters (None: not opened); None without TCP."""
        ports = self.tcp or getattr(self, "_tcp_kept", None)
        if not ports:
            return None
        return [None if t is None else {"port": t.port, "clients": len(t.clients), **t.counts} for t in ports]

    def _reader(self, i, link):
        def cb():
            link.serve(lambda data, addr, budget: self.on_datagram(i, data, budget))
        return cb

    def _gcs_reader(self):
        self.gcs_link.serve(lambda data, addr, budget: self.on_gcs_datagram(data, budget))

    def close(self, loop) -> None:
        for link in self.links + [x for x in (self.radio_link, self.gcs_link) if x]:
            try:
                loop.remove_reader(link.sock.fileno())
            except Exception:
                pass
            link.sock.close()
        for c in getattr(self, "claims", []):
            c.close()
        self.claims = []
        self.datagrams = self._link_counts()
        self.inbound = self._inbound_counts()
        for t in self.tcp:
            if t is None:
                continue
            for fd in [t.lsock.fileno()] + [c.sock.fileno() for c in t.clients]:
                try:
                    loop.remove_reader(fd)
                except Exception:
                    pass
            t.close()
        self._tcp_kept, self.tcp = self.tcp, []
        for f in self.tlogs:
            f.close()
        self.links, self.radio_link, self.gcs_link, self.tlogs = [], None, None, []

    def poll(self) -> None:
        """Real time, ``realtime_io = "step"``: what the round's budget of each vehicle,
        ground-station and radio socket takes, handled now, then one relay round."""
        for i, link in enumerate(self.links):
            link.serve(lambda data, addr, budget, i=i: self.on_datagram(i, data, budget))
        if self.gcs_link is not None:
            self._gcs_reader()
        if self.radio_link is not None:
            self.radio_link.serve(self.radio.receive)
            self.relay()

    def _datagram_counts(self) -> dict:
        if not self.links:                       # closed (or never opened): the kept counts
            return dict(self.datagrams)
        return self._link_counts()

    def _link_counts(self) -> dict:
        """Datagrams sent so far by the open sockets, per kind."""
        return {"vehicles": sum(link.sent for link in self.links),
                "gcs": self.gcs_link.sent if self.gcs_link else 0,
                "radio": self.radio_link.sent if self.radio_link else 0}

    def _inbound_counts(self) -> dict:
        """Per socket: datagrams read, dropped unparsed for their size, dropped over the round's
        budget, dropped by the kernel (docs/network.md, "Floods"); kept past close()."""
        if not self.links:
            return dict(getattr(self, "inbound", {}))
        return {"vehicles": [dict(link.reader.counts) for link in self.links],
                "gcs": dict(self.gcs_link.reader.counts) if self.gcs_link else None,
                "radio": dict(self.radio_link.reader.counts) if self.radio_link else None}
