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
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

KEY_BYTES = 32
EPOCH_2015 = 1420070400
#: link ids (the signature's link_id byte): which link of a system signed a packet
LINK_VEHICLE = 0        # world -> agent (each vehicle's autopilot link)
LINK_AGENT = 1          # agent -> its vehicle
LINK_PEER = 2           # agent -> radio -> peers
REASONS = ("unsigned", "bad_signature", "replayed")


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
    """pymavlink's check, authenticity first (see the module docstring)."""
    sg = self.signing
    if not signature_valid(sg.secret_key, msgbuf):
        return False
    tlow, thigh = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
    timestamp = tlow + (thigh << 32)
    key = (msgbuf[-13], srcSystem, srcComponent)
    last = sg.stream_timestamps.get(key)
    if last is not None:
        if timestamp <= last:
            return False
    elif timestamp + 6000 * 1000 < sg.timestamp:   # new stream more than a minute old
        return False
    sg.stream_timestamps[key] = timestamp
    sg.timestamp = max(sg.timestamp, timestamp)
    return True


class SignedMAVLink(mavlink2.MAVLink):
    check_signature = _check_signature


def harden(mav) -> None:
    """Give an existing pymavlink parser the authenticity-first signature check."""
    mav.check_signature = types.MethodType(_check_signature, mav)


class LinkSigning:
    """Signing state of one link; see the module docstring."""

    def __init__(self, key: bytes, link_id: int, sign_outgoing: bool = True,
                 initial_timestamp: int | None = None):
        if not isinstance(key, (bytes, bytearray)) or len(key) != KEY_BYTES:
            raise ValueError(f"signing key must be {KEY_BYTES} bytes")
        if not 0 <= int(link_id) <= 255:
            raise ValueError(f"link id {link_id} outside 0..255")
        self.key = bytes(key)
        st = mavlink2.MAVLinkSigning()
        st.secret_key = self.key
        st.link_id = int(link_id)
        st.sign_outgoing = bool(sign_outgoing)
        st.timestamp = timestamp_now() if initial_timestamp is None else int(initial_timestamp)
        st.allow_unsigned_callback = lambda mav, msg_id: False
        self.state = st
        self.counts = {r: 0 for r in REASONS}

    def attach(self, mav) -> None:
        """Sign ``mav``'s outgoing packets and check its incoming ones with this state."""
        mav.signing = self.state
        harden(mav)

    def parser(self, src_system: int = 0, src_component: int = 0) -> mavlink2.MAVLink:
        """A fresh robust parser sharing this state (one per datagram)."""
        p = SignedMAVLink(None, srcSystem=src_system, srcComponent=src_component)
        p.robust_parsing = True
        p.signing = self.state
        return p

    def classify(self, msg) -> str | None:
        """For a BAD_DATA message: the signing reason it was rejected for (and count it), or
        None when it was rejected for something else (bad CRC, junk)."""
        if getattr(msg, "reason", "") != "Invalid signature":
            return None
        buf = bytes(msg.data)
        if len(buf) < 10 or buf[0] != mavlink2.PROTOCOL_MARKER_V2 or not buf[2] & 1:
            reason = "unsigned"
        elif signature_valid(self.key, buf):
            reason = "replayed"
        else:
            reason = "bad_signature"
        self.counts[reason] += 1
        return reason

    def counters(self) -> dict:
        st = self.state
        return {**self.counts, "good": int(st.goodsig_count)}


def make_signing(key: bytes | None, link_id: int) -> LinkSigning | None:
    return None if key is None else LinkSigning(key, link_id)
