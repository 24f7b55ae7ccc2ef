"""ArduPilot SITL's TCP "serial 0" of each vehicle (docs/sitl.md, "Processes and ports"):
vehicle ``i`` listens on TCP ``tcp_base_port + 10 i`` (5760, 5770, ... as ``sim_vehicle.py -I i``),
beside its UDP output, for any number of clients (MAVProxy ``--master tcp:127.0.0.1:5760``,
MAVSDK ``tcp://127.0.0.1:5760``, ``uav-agent --connect tcp:127.0.0.1:5760``).

A client gets everything its vehicle sends (the same messages as the UDP link; signed as link
4 when the fleet is signed) and what it sends is that vehicle's input, as on its UDP link.
TCP is a byte stream: each connection keeps its own parser; each round reads at most
:data:`READ_BYTES` and parses at most :data:`FRAMES` frames per connection (a fast sender is
held back by TCP's own flow control, nothing is dropped on the way in); a client that does not
read has what does not fit in :data:`OUT_MAX` bytes of its send buffer dropped whole frames at
a time (``dropped``), as ArduPilot drops on a full UART.
"""
from __future__ import annotations

import socket

from agent.link.datagram import Budget, datagram_parser, parse_bounded

from .mavlink_vehicle import mavlink

READ_BYTES = 4096       # per connection and round
FRAMES = 64             # per connection and round
OUT_MAX = 65536         # bytes waiting to go to one client
PARSER_MAX = 2048       # bytes left unparsed in a connection's parser before we stop reading


class _Client:
    def __init__(self, sock, addr, signing):
        self.sock, self.addr = sock, addr
        self.parser = datagram_parser(signing, mavlink)    # one per connection: a stream
        self.out = bytearray()


class TcpPort:
    """One vehicle's TCP listening port and its clients (socket-level; the world handles the
    frames: ``on_frames(i, msgs, signing)``)."""

    def __init__(self, host: str, port: int, i: int, signing=None):
        self.i, self.port, self.signing = int(i), int(port), signing
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, int(port)))
            s.listen(8)
        except OSError:
            s.close()
            raise
        s.setblocking(False)
        self.lsock = s
        self.clients: list[_Client] = []
        self.counts = {"connections": 0, "rx_bytes": 0, "tx_bytes": 0, "dropped": 0}
        self.on_drop = None                 # fd -> None: a client's socket is about to close

    def accept(self) -> list:
        """New clients (the caller watches their sockets)."""
        new = []
        while True:
            try:
                sock, addr = self.lsock.accept()
            except (BlockingIOError, InterruptedError):
                return new
            except OSError:
                return new
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            c = _Client(sock, addr, self.signing)
            self.clients.append(c)
            self.counts["connections"] += 1
            new.append(c)

    def read(self, client: _Client, on_frames) -> bool:
        """One round of ``client``: its bytes parsed within the round's budget, the messages to
        ``on_frames(i, msgs)``. False when the client went away (closed here)."""
        p = client.parser
        budget = Budget(1, FRAMES, READ_BYTES)
        data = b""
        if p.buf_len() < PARSER_MAX:
            try:
                data = client.sock.recv(READ_BYTES)
                if not data:
                    self._drop(client)
                    return False
            except (BlockingIOError, InterruptedError):
                data = b""
            except OSError:
                self._drop(client)
                return False
        self.counts["rx_bytes"] += len(data)
        try:
            msgs, _ = parse_bounded(p, data, budget)   # what is left stays in the stream's parser
        except Exception:  # noqa: BLE001 - hostile bytes may trip pymavlink: start the stream over
            msgs = []
            p.buf, p.buf_index = bytearray(), 0
            p.expected_length = mavlink.HEADER_LEN_V1 + 2
        if msgs:
            on_frames(self.i, msgs)
        return True

    def send(self, frames) -> None:
        """The vehicle's frames to every client (whole frames only ever queued)."""
        for c in list(self.clients):
            for f in frames:
                if len(c.out) + len(f) > OUT_MAX:
                    self.counts["dropped"] += 1
                else:
                    c.out += f
            self._flush(c)

    def _flush(self, c: _Client) -> None:
        if not c.out:
            return
        try:
            n = c.sock.send(c.out)
            self.counts["tx_bytes"] += n
            del c.out[:n]
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:
            self._drop(c)

    def _drop(self, c: _Client) -> None:
        if c in self.clients:
            self.clients.remove(c)
        if self.on_drop is not None and c.sock.fileno() >= 0:
            self.on_drop(c.sock.fileno())
        try:
            c.sock.close()
        except OSError:
            pass

    def close(self) -> None:
        for c in list(self.clients):
            self._drop(c)
        self.lsock.close()
