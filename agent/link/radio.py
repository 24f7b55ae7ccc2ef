"""The agent's peer-radio socket (docs/sitl.md, "Peer link"): send our estimate to the world's
radio, receive the peers' estimates it relays."""
from __future__ import annotations

import socket
from typing import Callable

from .datagram import BoundedReader

#: what one drain may cost (datagrams, frames, bytes): the world relays one bundle per physics
#: step; a flood beyond it is dropped and counted (reader.counts)
RADIO_BUDGET = (16, 256, 32768)


class PeerRadio:
    """A UDP socket to the world's radio port: send our estimate, receive the peers' ones."""

    def __init__(self, radio: tuple[str, int], bind_host: str | None = None, bind_port: int = 0):
        self.radio = (socket.gethostbyname(radio[0]), int(radio[1]))
        if bind_host is None:   # loopback radio: stay on loopback; any other: the routed interface
            bind_host = "127.0.0.1" if self.radio[0].startswith("127.") else "0.0.0.0"
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind((bind_host, int(bind_port)))
        self.sock.setblocking(False)
        self.reader = BoundedReader(self.sock, *RADIO_BUDGET)
        self.sent = 0
        self.received = 0

    def fileno(self) -> int:
        return self.sock.fileno()

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def send(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.radio)
            self.sent += 1
        except OSError:        # radio not up yet, or ICMP port unreachable from a previous send
            pass

    def drain(self, on_datagram: Callable) -> int:
        """Hand each datagram waiting now that one drain's budget takes to
        ``on_datagram(data, budget)`` (which parses within ``budget.frames``); returns how many."""
        n = 0
        budget = self.reader.budget()
        for data, _ in self.reader.read(budget):
            n += 1
            self.received += 1
            on_datagram(data, budget)
        return n

    def close(self) -> None:
        self.sock.close()
