"""MAVLink 2 message signing for the fleet: one key file, shared by the world and the agents.

The agent's link code; the world (simplant) uses it too (docs/network.md, "Signed links"):

- :func:`new_key_file` / :func:`load_key`: the fleet key, 32 random bytes stored as 64 hex
  characters in a file created with mode 0600 (``fleet-key new PATH``); a key file readable by
  group or others is refused, as ssh refuses such private keys.
- :class:`LinkSigning`: the persistent signing state of one link (pymavlink's
  ``MAVLinkSigning``: key, link id, our outgoing timestamp, the last timestamp of every
  incoming stream ``(link_id, sysid, compid)``), attached to every encoder and to the *fresh*
  parser each datagram is decoded with, so replay protection survives across datagrams. It
  rejects unsigned packets (``allow_unsigned_callback`` returns False) and counts each
  rejection by cause: ``unsigned``, ``bad_signature`` (forged or wrong key), ``replayed``
  (valid signature, timestamp not newer than the stream's last one: a replay, a duplicate or
  a packet overtaken by a later one).
- :class:`SignedMAVLink`: pymavlink's parser with one fix. pymavlink records an incoming
  stream's timestamp *before* it checks the signature (``MAVLink.check_signature``), so one
  forged packet with timestamp 2^48-1 makes every later genuine packet of that stream "old":
  a denial of service by anyone who can send a datagram. Here the HMAC is checked first and
  the timestamp is only recorded for an authentic packet. :func:`harden` applies the same fix
  to an existing parser (the agent's ``mavutil`` connection).

Timestamps follow the MAVLink convention: 10 us units since 2015-01-01 00:00 UTC, started
from the wall clock and incremented by one per signed packet; a stream never seen before is
accepted when its timestamp is at most one minute behind ours (pymavlink's rule).
"""
from __future__ import annotations

import hashlib
import hmac
import os
import stat
import time
import types
from collections import deque
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

KEY_BYTES = 32
EPOCH_2015 = 1420070400
#: link ids (the signature's link_id byte): which link of a system signed a packet
LINK_VEHICLE = 0        # world -> agent (each vehicle's autopilot link)
LINK_AGENT = 1          # agent -> its vehicle
LINK_PEER = 2           # agent -> radio -> peers
LINK_GCS = 3            # world -> ground station (UDP --gcs)
LINK_SERIAL0 = 4        # world -> the TCP "serial 0" ports (5760 + 10 i)
#: rejection causes, counted per link: no signature, forged / wrong key, a stream this link does
#: not take (a frame of another link), not newer than the stream's last, a new stream > 60 s old
REASONS = ("unsigned", "bad_signature", "wrong_link", "replayed", "stale")


class KeyFileError(ValueError):
    """A key file that is missing, malformed or too open; the message names the path."""


def timestamp_now() -> int:
    """MAVLink signing timestamp of the wall clock now (10 us units since 2015)."""
    return int((max(time.time(), EPOCH_2015) - EPOCH_2015) * 100_000)


def new_key_file(path, force: bool = False) -> bytes:
    """Create ``path`` holding a fresh random key (hex), mode 0600; refuses an existing file
    unless ``force``. Returns the key."""
    p = Path(path)
    key = os.urandom(KEY_BYTES)
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if force else os.O_EXCL)
    fd = os.open(p, flags, 0o600)
    try:
        os.fchmod(fd, 0o600)            # O_CREAT's mode is masked by umask; an old file keeps its own
        os.write(fd, key.hex().encode() + b"\n")
    finally:
        os.close(fd)
    return key


def load_key(path) -> bytes:
    """The 32-byte key in ``path``; KeyFileError (naming the path) when missing, malformed or
    readable by group/others."""
    p = Path(path)
    try:
        st = p.stat()
        text = p.read_text().strip()
    except OSError as e:
        raise KeyFileError(f"{str(p)!r}: {e.strerror or e}") from None
    except UnicodeDecodeError:
        raise KeyFileError(f"{str(p)!r}: not a key file (expected {2 * KEY_BYTES} hex digits)") from None
    if not stat.S_ISREG(st.st_mode):
        raise KeyFileError(f"{str(p)!r}: not a regular file")
    if st.st_mode & 0o077:
        raise KeyFileError(f"{str(p)!r}: permissions {stat.S_IMODE(st.st_mode):04o} are too open "
                           f"(chmod 600)")
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != KEY_BYTES:
        raise KeyFileError(f"{str(p)!r}: not a key file (expected {2 * KEY_BYTES} hex digits)")
    return key


def signature_valid(key: bytes, buf: bytes) -> bool:
    """True when ``buf`` is a signed MAVLink 2 frame whose 6-byte signature matches ``key``."""
    if len(buf) < 12 + 13 or buf[0] != mavlink2.PROTOCOL_MARKER_V2 or not buf[2] & 1:
        return False
    sig = hashlib.sha256(key + bytes(buf[:-6])).digest()[:6]
    return hmac.compare_digest(sig, bytes(buf[-6:]))


def _check_signature(self, msgbuf, srcSystem, srcComponent) -> bool:
    """pymavlink's check, authenticity first (see the module docstring): the link's own."""
    return self.signing.owner.check(msgbuf, srcSystem, srcComponent)


class SignedMAVLink(mavlink2.MAVLink):
    check_signature = _check_signature


def harden(mav) -> None:
    """Give an existing pymavlink parser the authenticity-first signature check."""
    mav.check_signature = types.MethodType(_check_signature, mav)


class SigningClock:
    """Outgoing signing timestamps of one process (every link it signs on): the wall clock in
    10 us units since 2015-01-01 UTC, never behind the last one handed out (+1 per packet when
    packets come faster than the clock ticks). Started from the wall clock, so a restarted
    sender is ahead of everything it sent before its restart (unless it had run more than its
    restart time ahead of the clock: > 100 000 packets/s sustained)."""

    def __init__(self, initial: int | None = None):
        self.last = -1 if initial is None else int(initial) - 1

    def peek(self) -> int:
        """The timestamp the next signed packet gets."""
        return max(self.last + 1, timestamp_now())

    def take(self) -> int:
        self.last = ts = self.peek()
        return ts


class _LinkState(mavlink2.MAVLinkSigning):
    """pymavlink's signing state of one link, its outgoing timestamp read from the process's
    :class:`SigningClock` (pymavlink packs ``timestamp`` then does ``timestamp += 1``: the
    setter records what was used) and its incoming stream table shared by the process's links."""

    def __init__(self, owner, clock: SigningClock, streams: dict):
        self._clock = clock
        super().__init__()
        self.owner = owner
        self.stream_timestamps = streams

    @property
    def timestamp(self) -> int:
        return self._clock.peek()

    @timestamp.setter
    def timestamp(self, value: int) -> None:   # "the next packet carries at least value"
        self._clock.last = max(self._clock.last, int(value) - 1)


class StreamFilter:
    """Which incoming streams a link takes (issue #14: bind each link to the link ids it
    expects): ``link_ids`` (None: any), ``sysids`` (None: any), and never ``exclude_sysids``."""

    def __init__(self, link_ids=None, sysids=None, exclude_sysids=()):
        self.link_ids = None if link_ids is None else frozenset(int(x) for x in link_ids)
        self.sysids = None if sysids is None else frozenset(int(x) for x in sysids)
        self.exclude = frozenset(int(x) for x in exclude_sysids)

    def __call__(self, link_id: int, sysid: int, compid: int) -> bool:
        return ((self.link_ids is None or link_id in self.link_ids)
                and (self.sysids is None or sysid in self.sysids) and sysid not in self.exclude)

    def describe(self) -> str:
        parts = []
        if self.link_ids is not None:
            parts.append("link " + "/".join(str(x) for x in sorted(self.link_ids)))
        if self.sysids is not None:
            parts.append("sysid " + "/".join(str(x) for x in sorted(self.sysids)))
        if self.exclude:
            parts.append("not sysid " + "/".join(str(x) for x in sorted(self.exclude)))
        return ", ".join(parts) or "any stream"


class AnyOf:
    """A link that takes the streams any of ``filters`` takes (a vehicle's TCP port: its agent
    or a ground station)."""

    def __init__(self, *filters):
        self.filters = filters

    def __call__(self, link_id: int, sysid: int, compid: int) -> bool:
        return any(f(link_id, sysid, compid) for f in self.filters)

    def describe(self) -> str:
        return " or ".join(f.describe() for f in self.filters)


class SigningContext:
    """The signing of one process: the key, one outgoing :class:`SigningClock`, one table of the
    last timestamp of every incoming stream ``(link_id, sysid, compid)`` shared by all its links
    (a frame taken on one socket is old on every other), and ``say`` for the one line a stream
    rejected for its timestamp gets."""

    NEW_STREAM_MAX_AGE = 6000 * 1000          # 60 s in 10 us units: pymavlink's new-stream rule

    def __init__(self, key: bytes, say=None, clock: SigningClock | None = None):
        if not isinstance(key, (bytes, bytearray)) or len(key) != KEY_BYTES:
            raise ValueError(f"signing key must be {KEY_BYTES} bytes")
        self.key = bytes(key)
        self.clock = clock or SigningClock()
        self.streams: dict = {}
        self.say = say
        self._warned: set = set()

    def link(self, link_id: int, sign_outgoing: bool = True, accept=None, name: str = "link") -> "LinkSigning":
        return LinkSigning(self.key, link_id, sign_outgoing, context=self, accept=accept, name=name)

    def warn_timestamp(self, link: "LinkSigning", reason: str, stream, ts: int, ref: int) -> None:
        """One line per stream rejected for its timestamp (the first time)."""
        if self.say is None or (stream, reason) in self._warned:
            return
        self._warned.add((stream, reason))
        lid, sysid, compid = stream
        behind = (ref - ts) / 100_000
        if reason == "replayed":
            age = "the same timestamp as" if ts == ref else f"a timestamp {behind * 1e3:.2f} ms older than"
            why = (f"{age} the stream's last: a replay, a duplicate, or a restarted sender whose "
                   f"clock is behind")
        else:
            why = (f"a new stream {behind:.1f} s older than our clock (more than "
                   f"{self.NEW_STREAM_MAX_AGE / 100_000:g} s): the sender's clock is behind ours, or it replays")
        self.say(f"{link.name}: signed packets of stream (link {lid}, sysid {sysid}, comp {compid}) "
                 f"rejected as {reason}: {why} (counted; said once per stream)")


class LinkSigning:
    """Signing state of one link; see the module docstring. Without ``context`` it has a
    context of its own (its own clock and stream table)."""

    def __init__(self, key: bytes, link_id: int, sign_outgoing: bool = True,
                 initial_timestamp: int | None = None, *, context: SigningContext | None = None,
                 accept=None, name: str = "link"):
        if not 0 <= int(link_id) <= 255:
            raise ValueError(f"link id {link_id} outside 0..255")
        if context is None:
            context = SigningContext(key, clock=SigningClock(initial_timestamp))
        self.ctx = context
        self.key = context.key
        self.name = name
        self.accept = accept                      # (link_id, sysid, compid) -> bool; None: any
        st = _LinkState(self, context.clock, context.streams)
        st.secret_key = self.key
        st.link_id = int(link_id)
        st.sign_outgoing = bool(sign_outgoing)
        st.allow_unsigned_callback = self._unsigned
        self.state = st
        self.counts = {r: 0 for r in REASONS}
        self._reasons: deque = deque(maxlen=1024)  # causes of the rejections not yet classified
        self._checked = False

    # ---------------------------------------------------------------- incoming
    def _reject(self, reason: str) -> bool:
        self.counts[reason] += 1
        self._reasons.append(reason)
        return False

    def _unsigned(self, mav, msg_id) -> bool:
        """pymavlink's allow_unsigned_callback: called for an unsigned frame and, after a
        failed check, for a signed one (already counted then)."""
        if self._checked:
            self._checked = False
        else:
            self._reject("unsigned")
        return False

    def check(self, msgbuf, src_system: int, src_component: int) -> bool:
        """Authentic (HMAC), then a stream this link takes, then newer than its last packet
        (or, a stream never seen, at most a minute behind our clock)."""
        self._checked = True
        if not signature_valid(self.key, msgbuf):
            return self._reject("bad_signature")
        stream = (msgbuf[-13], src_system, src_component)
        if self.accept is not None and not self.accept(*stream):
            return self._reject("wrong_link")
        ts = int.from_bytes(msgbuf[-12:-6], "little")
        streams = self.ctx.streams
        last = streams.get(stream)
        if last is not None:
            if ts <= last:
                self.ctx.warn_timestamp(self, "replayed", stream, ts, last)
                return self._reject("replayed")
        else:
            ours = self.ctx.clock.peek()
            if ts + SigningContext.NEW_STREAM_MAX_AGE < ours:
                self.ctx.warn_timestamp(self, "stale", stream, ts, ours)
                return self._reject("stale")
        streams[stream] = ts
        self._checked = False
        return True

    def attach(self, mav) -> None:
        """Sign ``mav``'s outgoing packets and check its incoming ones with this state."""
        mav.signing = self.state
        harden(mav)

    def parser(self, src_system: int = 0, src_component: int = 0) -> mavlink2.MAVLink:
        """A fresh robust parser sharing this state (one per datagram)."""
        self._reasons.clear()
        self._checked = False
        p = SignedMAVLink(None, srcSystem=src_system, srcComponent=src_component)
        p.robust_parsing = True
        p.signing = self.state
        return p

    def classify(self, msg) -> str | None:
        """For a BAD_DATA message: the signing reason it was rejected for (counted when it was
        rejected), or None when it was rejected for something else (bad CRC, junk)."""
        if getattr(msg, "reason", "") != "Invalid signature":
            return None
        return self._reasons.popleft() if self._reasons else "bad_signature"

    def counters(self) -> dict:
        st = self.state
        return {**self.counts, "good": int(st.goodsig_count)}

    # ---------------------------------------------------------------- outgoing
    def resign(self, frame: bytes) -> bytes:
        """``frame`` (signed by another link of this process) signed again as this link's: the
        same header and payload, this link's id, a fresh timestamp (each copy of a frame a
        process sends on several links is that link's own frame, as ArduPilot signs each
        channel with its own link id). Unsigned frames are returned unchanged."""
        if len(frame) < 25 or frame[0] != mavlink2.PROTOCOL_MARKER_V2 or not frame[2] & 1:
            return frame
        body = bytes(frame[:-13]) + bytes((self.state.link_id,)) + \
            self.ctx.clock.take().to_bytes(6, "little")
        return body + hashlib.sha256(self.key + body).digest()[:6]
