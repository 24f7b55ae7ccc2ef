"""MAVLink over UDP, the datagram rules both ends follow (docs/sitl.md, "Datagrams"):

- :func:`datagram_parser`: every datagram is parsed by a fresh robust pymavlink parser (with the
  link's signing state when the link is signed), so a corrupt datagram cannot spoil the next;
- :func:`bundle`: several frames go out in one datagram, in order, cut before a frame that would
  take it past :data:`MAX_DATAGRAM` = 1400 bytes (a typical 1500-byte Ethernet MTU less IP/UDP
  headers, within the 2048-byte receive buffers common in C MAVLink clients); frames are never
  split (a MAVLink 2 frame is at most 280 bytes).
"""
from __future__ import annotations

import os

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
