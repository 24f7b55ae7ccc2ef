"""MAVLink over UDP, the datagram rules both ends follow (docs/sitl.md, "Datagrams"):

- :func:`datagram_parser`: every datagram is parsed by a fresh robust pymavlink parser (with the
  link's signing state when the link is signed), so a corrupt datagram cannot spoil the next;
- :func:`bundle`: several frames go out in one datagram, in order, cut before a frame that would
  take it past :data:`MAX_DATAGRAM` = 1400 bytes (a typical 1500-byte Ethernet MTU less IP/UDP
  headers, within the 2048-byte receive buffers common in C MAVLink clients); frames are never
  split (a MAVLink 2 frame is at most 280 bytes);
- :class:`BoundedReader`, :func:`parse_bounded`: what one socket may cost per round (datagrams,
  frames, bytes), the excess dropped and counted, so a flood of one port cannot stop the others.
"""
from __future__ import annotations

import os
import socket

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

MAX_DATAGRAM = 1400     # bytes: cap of one bundled datagram (module docstring)


def datagram_parser(signing=None, dialect=mavlink2):
    """A fresh robust parser for one datagram: ``signing``'s (an
    :class:`agent.link.signing.LinkSigning`, signature checked) when the link is signed, else a
    plain one of ``dialect``'s MAVLink class (one per datagram, so a corrupt datagram cannot
    spoil the next)."""
    if signing is not None:
        return signing.parser()
    p = dialect.MAVLink(None)
    p.robust_parsing = True
    return p


def bundle(frames, limit: int = MAX_DATAGRAM) -> list:
    """Concatenate MAVLink frames, in order, into datagrams of at most ``limit`` bytes.

    A frame is never split; a frame longer than ``limit`` (impossible for MAVLink) goes alone.
    ``b"".join(bundle(frames)) == b"".join(frames)`` always.
    """
    out, cur, size = [], [], 0
    for f in frames:
        if cur and size + len(f) > limit:
            out.append(b"".join(cur))
            cur, size = [], 0
        cur.append(f)
        size += len(f)
    if cur:
        out.append(b"".join(cur))
    return out


# ---------------------------------------------------------------- bounded input (issue #14)
#: bytes read of one incoming datagram; a longer one (no MAVLink sender here or elsewhere sends
#: one: frames are <= 280 bytes, bundles <= MAX_DATAGRAM) is cut by the kernel and dropped
#: unparsed ("oversize")
IN_DATAGRAM_MAX = 2048
SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40)      # Linux: datagrams the kernel dropped


class Budget:
    """What one socket may cost in one round (a physics step, or one wake-up of its reader):
    datagrams read, frames parsed (BAD_DATA included: junk costs as much as frames), bytes."""
    __slots__ = ("datagrams", "frames", "nbytes")

    def __init__(self, datagrams: int, frames: int, nbytes: int):
        self.datagrams, self.frames, self.nbytes = int(datagrams), int(frames), int(nbytes)


class BoundedReader:
    """Reads one non-blocking UDP socket within a :class:`Budget` per round (docs/network.md,
    "Floods"): at most ``datagrams`` datagrams, each read into a fixed buffer of
    :data:`IN_DATAGRAM_MAX` bytes (longer ones dropped unparsed, ``oversize``); once the round's
    frames or bytes are spent, what is read is dropped (``over_budget``) and the rest waits in
    the kernel, which drops what its buffer cannot hold (``kernel_dropped``, from SO_RXQ_OVFL
    where the kernel reports it). Counters in :attr:`counts`."""

    def __init__(self, sock, datagrams: int = 16, frames: int = 32, nbytes: int = 8192,
                 max_datagram: int = IN_DATAGRAM_MAX):
        self.sock = sock
        self.limits = (int(datagrams), int(frames), int(nbytes))
        self._buf = bytearray(int(max_datagram))
        self._anc = 0
        try:
            sock.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
            self._anc = socket.CMSG_SPACE(4)
        except (OSError, AttributeError):
            pass
        self.counts = {"datagrams": 0, "oversize": 0, "over_budget": 0, "kernel_dropped": 0}

    def budget(self) -> Budget:
        return Budget(*self.limits)

    def read(self, budget: Budget):
        """Yield ``(data, addr)`` of the datagrams this round's ``budget`` takes; the caller
        parses each within ``budget.frames`` (:func:`parse_bounded`) and lowers it."""
        buf, c = self._buf, self.counts
        while budget.datagrams > 0:
            try:
                n, anc, flags, addr = self.sock.recvmsg_into([buf], self._anc)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:          # ICMP port unreachable of an earlier send
                continue
            budget.datagrams -= 1
            c["datagrams"] += 1
            for level, kind, value in anc:
                if level == socket.SOL_SOCKET and kind == SO_RXQ_OVFL and len(value) >= 4:
                    c["kernel_dropped"] = max(c["kernel_dropped"], int.from_bytes(value[:4], "little"))
            if flags & socket.MSG_TRUNC:
                c["oversize"] += 1
                continue
            if budget.frames <= 0 or budget.nbytes < n:
                c["over_budget"] += 1
                continue
            budget.nbytes -= n
            yield bytes(buf[:n]), addr


def parse_bounded(parser, data, budget: Budget | None = None) -> tuple[list, bool]:
    """The messages of ``data`` (BAD_DATA included), at most ``budget.frames`` of them (the budget
    is lowered); returns ``(msgs, cut)``, ``cut`` when frames were left unparsed. Without a
    budget, all of them (pymavlink's ``parse_buffer``)."""
    if budget is None:
        return parser.parse_buffer(data) or [], False
    out = []
    m = parser.parse_char(data)
    while m is not None:
        out.append(m)
        budget.frames -= 1
        if budget.frames <= 0:
            return out, parser.buf_len() > 0
        m = parser.parse_char(b"")
    return out, False
