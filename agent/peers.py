"""The peer table: neighbours' position estimates received over the radio (docs/sitl.md).

Peers broadcast their own estimate as MAVLink GLOBAL_POSITION_INT (their system id, component
191, ``time_boot_ms`` = the vehicle time the estimate refers to; with ``--time-source vehicle``
the fleet time, vehicle UTC minus t0, docs/hardware.md "Time"). The table decodes the bytes
with pymavlink's parser, keeps the freshest estimate per peer system id, rejects impossible
content with a counter per reason, and writes the guidance's PEER rows (:meth:`PeerTable.fill`):
slot ``j`` belongs to the ``j``-th fleet system id other than our own (ascending), and a peer
older than ``stale_after`` seconds of vehicle time is not valid (it leaves N_i).

Rejected, with the counter named in brackets: undecodable bytes [bad_data], messages other than
GLOBAL_POSITION_INT [other_msg], our own system id [own_sysid], a system id outside the fleet
[unknown_sysid], NaN / out-of-range lat, lon or alt [bad_value], a position farther than
``max_distance`` from our own estimate or from home [too_far], a time more than ``max_future``
seconds ahead of ours [future], a time older than the estimate held [old] or equal to it
[duplicate].

A second, independent source per peer: ADS-B. The peer's transponder keeps broadcasting when its
agent is dead or frozen; our autopilot forwards what its ADS-B In hears as MAVLink ``ADSB_VEHICLE``
on the vehicle link (:meth:`PeerTable.feed_adsb`; simplant/adsb.py in SITL, AP_ADSB / PX4's
ADS-B driver on hardware, docs/hardware.md). A report is matched to a peer by its ICAO address,
``ADSB_ICAO_BASE + sysid``; it has no time stamp of its own, so it refers to our vehicle time at
receipt minus its ``tslc``. Rejected, counted apart (:meth:`adsb_counters`): an ICAO address not
in the fleet [unknown_icao] or ours [own_icao], no valid coordinates or altitude [incomplete],
NaN / out-of-range lat, lon, alt, heading, speeds or tslc [bad_value], [too_far], [old],
[duplicate]; a queued report replaced by a newer one before :meth:`resolve` [superseded]. Each source keeps its own estimate and age; :meth:`PeerTable.fill` writes the
fresher (the radio's when it is at least as fresh: it carries the advisories).

Geodesy is batched: accepted messages wait as raw (lat, lon, alt) until :meth:`resolve`
converts all of them, and optionally our own fix, in one ``to_ned`` call (one call costs
about as much as twenty); only then is the distance gate applied and the estimate replaced.
"""
from __future__ import annotations

import math
import os
from collections import Counter
from dataclasses import dataclass
from typing import Callable, Iterable, Sequence

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402
from agent.geometry import in_neighbourhood  # noqa: E402
from agent.traffic import turn_rate  # noqa: E402
from agent.link.datagram import datagram_parser, parse_bounded  # noqa: E402
from agent.records import PEER, TRAFFIC_SLOTS, empty  # noqa: E402

#: (lat (K,), lon (K,), alt (K,)) degrees / m AMSL -> NED (K, 3)
ToNed = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]

REJECT_REASONS = ("bad_data", "other_msg", "own_sysid", "unknown_sysid", "bad_value", "too_far",
                  "future", "old", "duplicate", "unsigned", "bad_signature", "wrong_link", "replayed",
                  "stale")
#: the last five only with a signing state (agent/link/signing.py REASONS, docs/network.md)
ADSB_REJECT_REASONS = ("unknown_icao", "own_icao", "incomplete", "bad_value", "too_far", "old", "duplicate",
                       "superseded", "no_clock")
#: superseded: a newer report of the same peer came before the batch was resolved; no_clock: before
#: our first guidance step (agent/process_input.py)
ADSB_ICAO_BASE = 0xF00000   #: ICAO address of system id s = ADSB_ICAO_BASE + s (simplant/adsb.py)
_ADSB_NEED = mavlink2.ADSB_FLAGS_VALID_COORDS | mavlink2.ADSB_FLAGS_VALID_ALTITUDE
_ADSB_VEL = mavlink2.ADSB_FLAGS_VALID_HEADING | mavlink2.ADSB_FLAGS_VALID_VELOCITY
ADSB_MAX_SPEED = 300.0      #: m/s: a faster horizontal speed is refused [bad_value]
ADSB_MAX_CLIMB = 100.0      #: m/s: a faster vertical speed is refused [bad_value]


def default_to_ned(home: Sequence[float]) -> ToNed:
    """Geodetic (deg, deg, m AMSL) -> NED metres about ``home`` via agent.geo."""
    from agent.geo import geodetic_to_ned
    home = tuple(float(h) for h in home)

    def to_ned(lat, lon, alt) -> np.ndarray:
        return np.asarray(geodetic_to_ned(lat, lon, alt, home), dtype=float).reshape(-1, 3)
    return to_ned


@dataclass
class PeerEstimate:
    sysid: int
    t: float               # vehicle time of the estimate (s)
    pos: np.ndarray        # NED (3,)
    received: float        # our vehicle time when it arrived (s)
    vel: tuple = (0.0, 0.0, 0.0)   # NED velocity (m/s), GLOBAL_POSITION_INT vx, vy, vz
    turn: float = 0.0      # rad/s, + right: turn rate from this and the previous ADS-B report (agent/traffic.py)


ADVISORY_NAME = "ADVTO"    #: NAMED_VALUE_INT name of an advisory (agent/safe/sense.py) in a peer's datagram


def advisory_value(sysid: int, code: int) -> int:
    """The NAMED_VALUE_INT value of an advisory ``code`` (0-7) against system ``sysid`` (1-255):
    ``sysid << 3 | code`` (docs/interfaces.md, "Advisories")."""
    if not (1 <= int(sysid) <= 255 and 0 <= int(code) <= 7):
        raise ValueError(f"advisory: system id {sysid!r} (1-255) / code {code!r} (0-7)")
    return (int(sysid) << 3) | int(code)


def _order(held, t: float) -> str | None:
    """Why a report of time ``t`` is refused against the one ``held`` (a queued tuple, whose
    first item is its time, or a :class:`PeerEstimate`): "old", "duplicate", or None."""
    if held is None:
        return None
    ht = held[0] if isinstance(held, tuple) else held.t
    return "old" if t < ht else ("duplicate" if t == ht else None)




class PeerTable:
    """Freshest estimate per peer; see the module docstring for what is rejected."""

    def __init__(self, own_sysid: int, fleet_sysids: Iterable[int], to_ned: ToNed,
                 stale_after: float, max_distance: float = 5000.0, max_future: float = 1.0,
                 traffic_slots: int = TRAFFIC_SLOTS):
        self.own_sysid = int(own_sysid)
        fleet = sorted({int(s) for s in fleet_sysids})
        if self.own_sysid not in fleet:
            raise ValueError(f"own system id {own_sysid} is not in the fleet {fleet}")
        self.peer_ids = [s for s in fleet if s != self.own_sysid]
        self.slot = {s: j for j, s in enumerate(self.peer_ids)}
        self.to_ned = to_ned
        self.stale_after = float(stale_after)
        self.max_distance = float(max_distance)
        self.max_future = float(max_future)
        self.latest: dict[int, PeerEstimate] = {}
        self.advisory: dict[int, tuple[float, int]] = {}     # sysid -> (stamp, the advisory it holds against us)
        self._pending: dict[int, tuple] = {}
        self.rejected: Counter[str] = Counter()
        self.accepted = 0
        self.frames = 0           # position frames parsed from the peer datagrams (a datagram may bundle several;
        #                           the advisories riding with an estimate are not packets of their own)
        self.advisories = 0       # advisories (NAMED_VALUE_INT "ADVTO") parsed, to us or to others
        self.signing = None    # agent.link.signing.LinkSigning: require signed packets
        self.adsb: dict[int, PeerEstimate] = {}        # sysid -> freshest ADS-B estimate
        self._pending_adsb: dict[int, tuple] = {}
        self.adsb_rejected: Counter[str] = Counter()
        self.adsb_accepted = 0
        self.source: list[str] = [""] * self.m         # per slot, what fill wrote: "radio", "adsb" or ""
        self.traffic: list[int | None] = [None] * int(traffic_slots)   # traffic slot -> ICAO address it holds
        self.filled: Counter[str] = Counter()           # slot-steps written from each source

    @property
    def m(self) -> int:
        return len(self.peer_ids)

    # ---------------------------------------------------------------- input
    def feed_bytes(self, data: bytes, now: float, own_pos: np.ndarray | None = None,
                   defer: bool = False, budget=None) -> int:
        """Parse one datagram (may hold several messages).

        Each datagram is parsed on its own (a UDP datagram carries whole frames), so a corrupt
        or truncated datagram cannot spoil the next one. Returns how many messages were
        accepted (``defer=False``: converted and gated now) or queued (``defer=True``: wait
        for :meth:`resolve`). ``budget`` (:class:`agent.link.datagram.Budget`): parse at most its
        frames (the rest is dropped as ``bad_data``).
        """
        parser = datagram_parser(self.signing, mavlink2)
        try:
            msgs, cut = parse_bounded(parser, data, budget)
        except Exception:  # pymavlink raises on some corrupt input even when robust
            self.rejected["bad_data"] += 1
            return 0
        if cut or parser.buf_len() > 0:        # a truncated frame at the end / beyond the budget
            self.rejected["bad_data"] += 1
        adv = sum(1 for m in msgs if m.get_type() == "NAMED_VALUE_INT" and m.name == ADVISORY_NAME)
        self.frames += len(msgs) - adv
        self.advisories += adv
        queued = sum(self.update(m, now) for m in msgs)
        if defer or not queued:
            return queued
        before = self.accepted
        self.resolve(own_pos=own_pos)
        return self.accepted - before

    def update(self, msg, now: float) -> bool:
        """Check one decoded message at our vehicle time ``now`` (s); True when queued."""
        mtype = msg.get_type()
        if mtype == "BAD_DATA" or mtype.startswith("UNKNOWN"):
            why = self.signing.classify(msg) if self.signing is not None and mtype == "BAD_DATA" else None
            return self._reject(why or "bad_data")
        if mtype == "NAMED_VALUE_INT" and msg.name == ADVISORY_NAME:
            return self._advisory(msg)
        if mtype != "GLOBAL_POSITION_INT":
            return self._reject("other_msg")
        sysid = msg.get_srcSystem()
        if sysid == self.own_sysid:
            return self._reject("own_sysid")
        if sysid not in self.slot:
            return self._reject("unknown_sysid")
        lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
        if not (abs(lat) <= 90.0 and abs(lon) <= 180.0 and -1000.0 < alt < 50000.0):
            return self._reject("bad_value")
        t = msg.time_boot_ms * 1e-3
        if t > now + self.max_future:
            return self._reject("future")
        why = _order(self._pending.get(sysid) or self.latest.get(sysid), t)
        if why:
            return self._reject(why)
        self._pending[sysid] = (t, lat, lon, alt, float(now), (msg.vx * 0.01, msg.vy * 0.01, msg.vz * 0.01))
        return True

    def feed_adsb(self, msg, now: float) -> bool:
        """One ``ADSB_VEHICLE`` our autopilot forwarded, received at our (peer-link) time ``now``
        (s): checked (module docstring) and queued for :meth:`resolve`. True when queued."""
        try:
            icao, flags, tslc = int(msg.ICAO_address), int(msg.flags), int(msg.tslc)
            lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, msg.altitude * 1e-3
            hdg, hv, vv = float(msg.heading), msg.hor_velocity * 0.01, msg.ver_velocity * 0.01
            now = float(now)
        except (AttributeError, TypeError, ValueError, OverflowError):
            return self._adsb_reject("bad_value")
        sysid = icao - ADSB_ICAO_BASE
        if sysid == self.own_sysid:
            return self._adsb_reject("own_icao")
        if sysid not in self.slot:
            if not self.traffic or not 0 < icao <= 0xFFFFFF:
                return self._adsb_reject("unknown_icao")
            sysid = -icao                               # an aircraft outside the fleet: a traffic slot
        if flags & _ADSB_NEED != _ADSB_NEED:
            return self._adsb_reject("incomplete")
        if not (abs(lat) <= 90.0 and abs(lon) <= 180.0 and -1000.0 < alt < 50000.0 and math.isfinite(now)
                and 0 <= tslc <= 255):
            return self._adsb_reject("bad_value")
        vel = (0.0, 0.0, 0.0)
        if flags & _ADSB_VEL == _ADSB_VEL:
            if not (0.0 <= hdg < 36000.0 and 0.0 <= hv <= ADSB_MAX_SPEED):
                return self._adsb_reject("bad_value")
            c = math.radians(hdg * 0.01)
            vd = 0.0
            if flags & mavlink2.ADSB_FLAGS_VERTICAL_VELOCITY_VALID:
                if not abs(vv) <= ADSB_MAX_CLIMB:
                    return self._adsb_reject("bad_value")
                vd = -vv
            vel = (hv * math.cos(c), hv * math.sin(c), vd)
        t = now - tslc
        held = self._pending_adsb.get(sysid) or self.adsb.get(sysid)
        why = _order(held, t)
        if why:
            return self._adsb_reject(why)
        if isinstance(held, tuple):
            self._adsb_reject("superseded")
        self._pending_adsb[sysid] = (t, lat, lon, alt, now, vel)
        return True

    def _adsb_reject(self, reason: str) -> bool:
        self.adsb_rejected[reason] += 1
        return False

    def clear(self) -> None:
        """Forget every estimate and queued report of both sources (a vehicle clock reset)."""
        self.latest.clear()
        self._pending.clear()
        self.adsb.clear()
        self._pending_adsb.clear()

    def _advisory(self, msg) -> bool:
        """A peer's advisory (NAMED_VALUE_INT "ADVTO", stamped as its estimate, value
        :func:`advisory_value`): the one addressed to us is kept with the stamp; it counts only
        with the estimate of the same stamp (same datagram: lost together), so a report that
        came without one reads "none". Those to other aircraft are skipped; a value outside
        ``1..255 << 3 | 0..7`` is rejected ("bad_advisory"). Not counted as an estimate (returns
        False)."""
        sysid = msg.get_srcSystem()
        v = int(msg.value)
        if not (1 << 3) <= v < (256 << 3):
            return self._reject("bad_advisory")
        if sysid in self.slot and sysid != self.own_sysid and v >> 3 == self.own_sysid:
            self.advisory[sysid] = (msg.time_boot_ms * 1e-3, v & 7)
        return False

    def resolve(self, own_geo: tuple | None = None, own_pos: np.ndarray | None = None):
        """Convert the queued estimates (and ``own_geo`` = our (lat, lon, alt), if given) in
        one call, gate them by distance and take them. Returns our NED position or None."""
        items = sorted(self._pending.items())
        self._pending.clear()
        adsb = sorted(self._pending_adsb.items())
        self._pending_adsb.clear()
        if not items and not adsb and own_geo is None:
            return None
        both = [(self.latest, False, it) for it in items] + [(self.adsb, True, it) for it in adsb]
        lat = [it[1][1] for _, _, it in both]
        lon = [it[1][2] for _, _, it in both]
        alt = [it[1][3] for _, _, it in both]
        if own_geo is not None:
            lat.append(own_geo[0])
            lon.append(own_geo[1])
            alt.append(own_geo[2])
        ned = np.asarray(self.to_ned(np.array(lat), np.array(lon), np.array(alt)),
                         dtype=float).reshape(-1, 3)
        own = ned[-1] if own_geo is not None else (None if own_pos is None else np.asarray(own_pos, float))
        if not both:
            return ned[-1].copy()
        finite = np.isfinite(ned).all(axis=1).tolist()        # one call for every row
        own_ok = own is not None and bool(np.isfinite(own).all())
        norm = np.linalg.norm
        for (store, is_adsb, (sysid, (t, _, _, _, now, vel))), pos, fin in zip(both, ned, finite):
            reject = self._adsb_reject if is_adsb else self._reject
            if not fin:
                reject("bad_value")
            elif norm(pos) > self.max_distance * 10.0 or (
                    own_ok and norm(pos - own) > self.max_distance):
                reject("too_far")
            else:
                w = 0.0
                prev = store.get(sysid) if is_adsb else None
                if prev is not None:
                    w = turn_rate(prev.vel[0], prev.vel[1], prev.t, vel[0], vel[1], t)
                store[sysid] = PeerEstimate(sysid, t, pos.copy(), now, vel, w)
                if is_adsb:
                    self.adsb_accepted += 1
                else:
                    self.accepted += 1
        return ned[-1].copy() if own_geo is not None else None

    def put(self, sysid: int, t: float, pos: np.ndarray, now: float) -> bool:
        """Insert an already-decoded NED estimate (same checks as :meth:`update` minus geodesy)."""
        pos = np.asarray(pos, dtype=float)
        if sysid == self.own_sysid:
            return self._reject("own_sysid")
        if sysid not in self.slot:
            return self._reject("unknown_sysid")
        if pos.shape != (3,) or not np.all(np.isfinite(pos)) or not math.isfinite(t):
            return self._reject("bad_value")
        if t > now + self.max_future:
            return self._reject("future")
        held = self.latest.get(sysid)
        if held is not None and t <= held.t:
            return self._reject("old" if t < held.t else "duplicate")
        self.latest[sysid] = PeerEstimate(int(sysid), float(t), pos, float(now))
        self.accepted += 1
        return True

    def _reject(self, reason: str) -> bool:
        self.rejected[reason] += 1
        return False

    # ---------------------------------------------------------------- output
    def fill(self, peers, now: float, t: float | None = None) -> None:
        """Write the PEER rows the guidance reads (``peers (M,)`` or ``(1, M)``
        :data:`agent.records.PEER`, slot j = the j-th fleet system id other than ours), in place,
        at peer-link time ``now``: each peer's freshest estimate of either source (the radio's
        when it is at least as fresh as the ADS-B one; position, velocity, the advisory against us that
        came with a radio estimate, else 0; :attr:`source` says which), ``stamp`` = the time it refers to, and ``valid`` = in N_i
        (:func:`agent.geometry.in_neighbourhood`, ``stale_after``). ``t``: the guidance time
        when its clock differs from the peer link's (``--time-source``, docs/hardware.md): the
        stamps are moved to it by ``t - now``. A peer never heard: zeros, stamp -inf, not valid."""
        if self._pending or self._pending_adsb:
            self.resolve()
        rows = peers.reshape(-1)
        shift = 0.0 if t is None else float(t) - float(now)
        rows["pos"], rows["vel"], rows["advisory"] = 0.0, 0.0, 0
        rows["stamp"], rows["valid"], rows["adsb"], rows["turn"] = -np.inf, False, False, 0.0
        rows["traffic"][:self.m], rows["traffic"][self.m:] = False, True
        self._fill_traffic(rows[self.m:], now, shift)
        src = self.source
        for j, sysid in enumerate(self.peer_ids):
            est, a = self.latest.get(sysid), self.adsb.get(sysid)
            radio = est is not None and (a is None or est.t >= a.t)
            if not radio:
                est = a
            if est is None:
                src[j] = ""
                continue
            src[j] = "radio" if radio else "adsb"
            self.filled[src[j]] += 1
            r = rows[j]
            r["pos"], r["vel"], r["stamp"] = est.pos, est.vel, est.t + shift
            r["valid"] = in_neighbourhood(now, est.t, self.stale_after)
            r["adsb"] = not radio
            w = self.advisory.get(sysid) if radio else None
            if w is not None and w[0] == est.t:
                r["advisory"] = w[1]

    def _fill_traffic(self, rows, now: float, shift: float) -> None:
        """The traffic slots (after the fleet's): each ICAO address outside the fleet keeps its
        slot while heard; a new one takes a free slot, else the one whose report is oldest."""
        if not len(rows):
            return
        heard = {k: e for k, e in self.adsb.items() if k < 0}
        for s, k in enumerate(self.traffic):
            if k is not None and k not in heard:
                self.traffic[s] = None
        for k in sorted(heard, key=lambda k: -heard[k].t):
            if k in self.traffic:
                continue
            free = [s for s, x in enumerate(self.traffic) if x is None]
            if free:
                self.traffic[free[0]] = k
            else:
                old = min(range(len(self.traffic)), key=lambda s: heard[self.traffic[s]].t)
                if heard[self.traffic[old]].t < heard[k].t:
                    self.traffic[old] = k
        for s, k in enumerate(self.traffic[:len(rows)]):
            if k is None:
                continue
            est, r = heard[k], rows[s]
            r["pos"], r["vel"], r["stamp"], r["adsb"], r["turn"] = est.pos, est.vel, est.t + shift, True, est.turn
            r["valid"] = in_neighbourhood(now, est.t, self.stale_after)
            self.filled["traffic"] += 1

    def arrays(self, now: float) -> tuple[np.ndarray, np.ndarray]:
        """``peer_pos (1, M, 3)`` and ``peer_valid (1, M)`` at time ``now`` (:meth:`fill`'s
        position and N_i membership, as arrays)."""
        rows = empty(PEER, (1, self.m))
        self.fill(rows, now)
        return np.array(rows["pos"]), np.array(rows["valid"])

    def n_valid(self, now: float) -> int:
        return int(self.arrays(now)[1].sum())

    def adsb_counters(self) -> dict:
        """ADS-B reports accepted, rejected per reason, and slot-steps filled from each source."""
        out = {"accepted": self.adsb_accepted}
        out.update({r: int(self.adsb_rejected.get(r, 0)) for r in ADSB_REJECT_REASONS})
        out["filled_radio"], out["filled_adsb"] = int(self.filled["radio"]), int(self.filled["adsb"])
        out["filled_traffic"] = int(self.filled["traffic"])     # slot-steps of aircraft outside the fleet
        return out

    def counters(self) -> dict[str, int]:
        out = {"accepted": self.accepted}
        out.update({r: int(self.rejected.get(r, 0)) for r in REJECT_REASONS})
        return out


def encode_estimate(mav: "mavlink2.MAVLink", t: float, lat: float, lon: float, alt: float,
                    rel_alt: float, vel_ned: Sequence[float] = (0.0, 0.0, 0.0),
                    hdg_rad: float | None = None) -> bytes:
    """Pack one GLOBAL_POSITION_INT (our estimate) with ``mav``'s system and component ids."""
    hdg = 65535 if hdg_rad is None or not math.isfinite(hdg_rad) else \
        int(round(math.degrees(hdg_rad) % 360.0 * 100)) % 36000
    vn, ve, vd = (int(round(max(-32767.0, min(32767.0, v * 100.0)))) for v in vel_ned)
    msg = mav.global_position_int_encode(
        int(round(t * 1000.0)) & 0xFFFFFFFF, int(round(lat * 1e7)), int(round(lon * 1e7)),
        int(round(alt * 1000.0)), int(round(rel_alt * 1000.0)), vn, ve, vd, hdg)
    return msg.pack(mav)


def make_encoder(sysid: int, compid: int = 191) -> "mavlink2.MAVLink":
    """A pymavlink MAVLink 2 encoder with our ids (no file; use ``msg.pack``)."""
    return mavlink2.MAVLink(None, srcSystem=int(sysid), srcComponent=int(compid))
