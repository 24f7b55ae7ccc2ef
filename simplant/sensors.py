"""GPS position and heading sensors with zero-order hold between fixes (paper Sec. 2).

Sec. 2: each UAV measures its position x̂_i = x_i + n_x,i with n_x,i zero-mean white
Gaussian noise of variance sigma^2, and its heading ψ̂_i = ψ_i + n_ψ,i with "the same type
of noise" (its size is not given: ``sigma_psi`` is a separate parameter). Here the noise is
drawn independently per axis (north, east, down) with standard deviation ``sigma_pos``, and
on the heading with ``sigma_psi`` (rad); the heading estimate is wrapped to (-pi, pi].

Fixes arrive at ``rate`` Hz (``rate = None`` or 0: a fresh fix at every call). Between fixes
the last fix is held (zero-order hold), as a GPS receiver's output is. The first call always
produces a fix; fix k is due at ``t_first + k / rate``.

Navigation filter (beyond the paper, ``nav_filter = "complementary"``; default ``"none"`` is
the paper's literal x̂ = x + n). A real autopilot does not hand its guidance raw GPS fixes:
its navigation solution fuses them with velocity (GPS Doppler, IMU). The complementary filter
models that: at each fix, with the receiver's velocity u (the aircraft's mean true velocity
over the last fix interval plus white noise ``sigma_vel`` m/s per axis) and k = dt / tau,

    x̄_k = x̄_{k-1} + u_k dt,   x̄_k <- x̄_k + k (z_k - x̄_k)

where z_k is the noisy fix. It has no lag (with no noise it returns the true position exactly,
turning or not) and, for white fix noise, reduces its standard deviation by
sqrt(k / (2 - k)) (0.10 at dt = 0.02 s, tau = 1 s), while velocity noise adds a random walk
of sigma_vel dt sqrt(tau / (2 dt)). The heading estimate is left as measured.

Noise comes from ``rng``: a ``numpy.random.Generator`` (all B rows from it) or a
:class:`RunStreams` (rows grouped by run, each group from its own Generator, so that a batch
of runs draws exactly what the same runs draw one by one).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from agent.jit import njit
from agent.navigation import wrap as wrap_pi
from agent.records import records


class RunStreams:
    """Per-call draws for ``R`` runs of ``n`` rows each, run r's rows from ``gens[r]`` only.

    Every call of :meth:`normal` / :meth:`uniform` takes the next ``n * per_row`` values of
    each run's own stream, from a buffer that each Generator refills ``block`` calls at a
    time (one vectorised draw per run per block). What a run receives therefore depends only
    on its own Generator and its own call sequence, not on the other runs of the batch.
    """

    def __init__(self, gens, rows_per_run: int, block: int = 1024):
        self.gens = list(gens)
        self.n = int(rows_per_run)
        self.block = int(block)
        self._bufs: dict[tuple[str, int], list] = {}

    @property
    def batch(self) -> int:
        return len(self.gens) * self.n

    def _take(self, kind: str, per_row: int, n: int) -> list:
        """The buffer slot ``[draws (R, calls, width), cursor]`` holding at least ``n`` calls
        from the cursor on; a refill keeps what is left and appends whole blocks."""
        key = (kind, per_row)
        slot = self._bufs.get(key)
        left = 0 if slot is None else slot[0].shape[1] - slot[1]
        if left < n:
            width = self.n * per_row
            more = -(-(n - left) // self.block) * self.block
            buf = np.empty((len(self.gens), left + more, width))
            for r, g in enumerate(self.gens):
                if left:
                    buf[r, :left] = slot[0][r, slot[1]:]
                buf[r, left:] = (g.standard_normal((more, width)) if kind == "normal" else g.random((more, width)))
            slot = self._bufs[key] = [buf, 0]
        return slot

    def _next(self, kind: str, per_row: int) -> np.ndarray:
        slot = self._take(kind, per_row, 1)
        out = slot[0][:, slot[1]]
        slot[1] += 1
        return out.reshape(self.batch, per_row)

    def window(self, kind: str, per_row: int, n: int) -> np.ndarray:
        """The next ``n`` (at least) calls' draws at once, ``(R, >= n, rows_per_run * per_row)``,
        not consumed until :meth:`advance`: what a compiled loop reads call by call. A run's
        values are those its calls would get one at a time (each Generator draws in order)."""
        slot = self._take(kind, per_row, n)
        return slot[0][:, slot[1]:]

    def advance(self, kind: str, per_row: int, used: int) -> None:
        """Consume ``used`` calls' draws of a :meth:`window`."""
        self._bufs[(kind, per_row)][1] += int(used)

    def normal(self, per_row: int) -> np.ndarray:
        """(R * n, per_row) standard normals."""
        return self._next("normal", per_row)

    def uniform(self, per_row: int) -> np.ndarray:
        """(R * n, per_row) uniforms on [0, 1)."""
        return self._next("uniform", per_row)


def _draw(rng, B: int, per_row: int, kind: str) -> np.ndarray:
    """(B, per_row) draws of ``kind`` ("normal" | "uniform") from a Generator or a :class:`RunStreams`."""
    if isinstance(rng, RunStreams):
        if rng.batch != B:
            raise ValueError(f"RunStreams serves {rng.batch} rows, asked for {B}")
        return rng.normal(per_row) if kind == "normal" else rng.uniform(per_row)
    return rng.standard_normal((B, per_row)) if kind == "normal" else rng.random((B, per_row))


def draw_normal(rng, B: int, per_row: int) -> np.ndarray:
    """(B, per_row) standard normals from a Generator or a :class:`RunStreams`."""
    return _draw(rng, B, per_row, "normal")


def draw_uniform(rng, B: int, per_row: int) -> np.ndarray:
    """(B, per_row) uniforms on [0, 1) from a Generator or a :class:`RunStreams`."""
    return _draw(rng, B, per_row, "uniform")


def _nonzero(sigma) -> bool:
    """``np.any(sigma)`` for a float or an array, without the np.any dispatch per call."""
    if isinstance(sigma, np.ndarray):
        return bool(sigma.any())
    return sigma != 0 if isinstance(sigma, float) else bool(np.any(sigma))


#: the receiver clock: when fixes were and are due (one record)
CLOCK = np.dtype([("held", np.bool_), ("t_next", np.float64), ("n_fix", np.int64), ("t_first", np.float64),
                  ("t_fix", np.float64), ("has_true", np.bool_)], align=True)

#: one receiver (one row of the batch): its noise and what it holds
RECEIVER = np.dtype([("sigma_pos", np.float64), ("sigma_psi", np.float64), ("sigma_vel", np.float64),
                     ("pos_hat", np.float64, (3,)), ("psi_hat", np.float64),
                     ("vel_hat", np.float64, (3,)),    # receiver velocity (NED m/s)
                     ("pos_true", np.float64, (3,))], align=True)   # true position at the last fix


class Receivers(NamedTuple):
    """The batch's receivers as the compiled law reads them (:meth:`Sensors.receivers`)."""
    noisy: bool           # a fix draws noise
    width: int            # standard normals per row and fix
    filtered: bool        # complementary navigation filter
    tau: float            # s, its time constant
    rate: float           # Hz (0: a fix every call)
    clock: np.ndarray     # (1,) CLOCK
    rows: np.ndarray      # (B,) RECEIVER


@njit(inline="always")
def measure_row(rx, row, y, nz, have_prev, dt_fix, wind):
    """One receiver's fix (module docstring) in place from the true outputs ``y = [n, e, d,
    psi, v, ...]``: ``row.pos_hat`` holds the previous output on entry (used by the filter) and
    the new one on return; returns psi_hat. ``row.vel_hat`` is the receiver's velocity.

    ``x̂ = x + sigma_pos n[0:3]``, ``ψ̂ = wrap(ψ + sigma_psi n[3])``; with the filter and a
    previous fix ``dt_fix`` ago: ``u = (x - x_prev) / dt_fix + sigma_vel n[4:7]`` (the mean true
    velocity over the interval), ``x̄ = x̂_prev + u dt_fix``, ``x̂ = x̄ + k (z - x̄)``,
    ``k = min(dt_fix / tau, 1)``. The receiver velocity ``row.vel_hat`` is what an autopilot
    reports (GLOBAL_POSITION_INT vx, vy, vz, as simplant/world.py does): horizontally the true
    ground velocity ``v (cos ψ, sin ψ) + wind`` (``+ sigma_vel n[4:6]`` with the filter; ``wind``
    the air's velocity at the aircraft, simplant/wind.py), vertically the mean over the interval
    (0 at the first fix).
    """
    k = min(dt_fix / rx.tau, 1.0)
    pos_hat, vel_hat = row.pos_hat, row.vel_hat
    use_noise = rx.noisy
    for a in range(3):
        z = y[a] + row.sigma_pos * nz[a] if use_noise else y[a]
        if have_prev:
            u = (y[a] - row.pos_true[a]) / dt_fix           # mean true velocity over the interval
            if rx.filtered:
                if use_noise:
                    u = u + row.sigma_vel * nz[4 + a]
                x = pos_hat[a] + u * dt_fix
                z = x + k * (z - x)
            w = u if a == 2 else 0.0
        else:
            w = 0.0
        if a < 2:                                           # horizontal: the instantaneous ground velocity
            w = y[4] * (math.cos(y[3]) if a == 0 else math.sin(y[3])) + wind[a]
            if rx.filtered and use_noise:
                w = w + row.sigma_vel * nz[4 + a]
        vel_hat[a] = w
        pos_hat[a] = z
    return wrap_pi(y[3] + row.sigma_psi * nz[3]) if use_noise else wrap_pi(y[3])


@njit(borrowed=True)
def measure_batch(t, y, noise, cursor, rows_per_run, rx, wind) -> int:
    """One call of the sensors at time ``t`` for the batch (true outputs ``y (B, >= 5)`` =
    ``[n, e, d, psi, v, ...]``; ``wind (B, 3)`` the air's velocity at each), in place on ``rx``
    (:class:`Receivers`); returns the noise calls used (0 or 1).
    ``noise (R, calls, rows_per_run * width)``: row b reads ``noise[b // rows_per_run, cursor]``.
    ``rx.rate = 0``: a fix every call.
    """
    clock = rx.clock[0]
    rate = rx.rate
    held = clock.held
    if held and rate > 0 and t < clock.t_next - 1e-9:      # between fixes: hold the last one
        return 0
    have_prev = held and clock.has_true and t > clock.t_fix
    dt_fix = t - clock.t_fix
    width = rx.width
    for b in range(y.shape[0]):
        nz = noise[b // rows_per_run, cursor, (b % rows_per_run) * width:(b % rows_per_run + 1) * width]
        row = rx.rows[b]
        row.psi_hat = measure_row(rx, row, y[b], nz, have_prev, dt_fix, wind[b])
        row.pos_true[0], row.pos_true[1], row.pos_true[2] = y[b, 0], y[b, 1], y[b, 2]
    t_first = clock.t_first if held else t
    clock.t_first = t_first
    # fix k is due at t_first + k / rate; skip slots missed by a slow caller
    clock.t_next = t if rate <= 0 else t_first + (math.floor((t - t_first) * rate + 1e-9) + 1.0) / rate
    clock.n_fix = clock.n_fix + 1 if held else 1
    clock.t_fix = t
    clock.has_true = True
    clock.held = True
    return 1 if rx.noisy else 0


@dataclass
class SensorHold:
    """What the receiver holds between fixes: the last fix and when the next one is due."""

    pos_hat: np.ndarray   # (B, 3)
    psi_hat: np.ndarray   # (B,)
    t_next: float         # time the next fix is due (s)
    n_fix: int = 0        # fixes produced so far
    t_first: float = 0.0  # time of the first fix (fix k is due at t_first + k / rate)
    t_fix: float = 0.0    # time of the last fix
    pos_true: np.ndarray | None = None   # true position at the last fix
    vel_hat: np.ndarray | None = None    # (B, 3) receiver velocity at the last fix


@dataclass
class Sensors:
    """GPS position (sigma_pos, m, per axis), heading (sigma_psi, rad), fix rate (Hz).

    ``sigma_pos`` and ``sigma_psi`` are scalars or (B,) arrays (one value per row, e.g. a
    noise sweep flown as one batch).
    """

    sigma_pos: float | np.ndarray = 0.0
    sigma_psi: float | np.ndarray = 0.0
    rate: float | None = None
    nav_filter: str = "none"          # "none" (the paper) | "complementary" (module docstring)
    filter_tau: float = 1.0           # s, complementary filter time constant
    sigma_vel: float | np.ndarray = 0.1   # m/s per axis, receiver velocity noise

    FILTERS = ("none", "complementary")

    def __post_init__(self):
        if self.nav_filter not in self.FILTERS:
            raise ValueError(f"sensors: nav_filter = {self.nav_filter!r} must be one of {', '.join(self.FILTERS)}")
        tau = float(self.filter_tau)
        if not (np.isfinite(tau) and tau > 0):
            raise ValueError(f"sensors: filter_tau = {self.filter_tau} must be finite and > 0 (s)")
        self.filter_tau = tau
        for k in ("sigma_pos", "sigma_psi", "sigma_vel"):
            v = np.asarray(getattr(self, k), dtype=float)
            if v.ndim > 1 or not (np.all(np.isfinite(v)) and np.all(v >= 0)):
                raise ValueError(f"sensors: {k} = {getattr(self, k)} must be finite and >= 0")
            setattr(self, k, float(v) if v.ndim == 0 else v)
        if self.rate is not None:
            r = float(self.rate)
            if not (np.isfinite(r) and r >= 0):
                raise ValueError(f"sensors: rate = {self.rate} must be finite and >= 0 (Hz)")
            self.rate = r if r > 0 else None

    @classmethod
    def from_spec(cls, spec, sigma_pos: float | None = None) -> "Sensors":
        """From the scenario's ``sensors`` table; ``sigma_pos`` overrides it when given."""
        from .airframes import spec_to_dict

        d = spec_to_dict(spec)
        sp = d.get("sigma_pos", 0.0) if sigma_pos is None else sigma_pos
        return cls(sigma_pos=sp, sigma_psi=d.get("sigma_psi", 0.0), rate=d.get("rate"),
                   nav_filter=d.get("nav_filter", "none"), filter_tau=d.get("filter_tau", 1.0),
                   sigma_vel=d.get("sigma_vel", 0.1))

    def fix_due(self, t: float, held: SensorHold | None) -> bool:
        """True when the call at time ``t`` produces a new fix (1e-9 s tolerance)."""
        return held is None or self.rate is None or t >= held.t_next - 1e-9

    @property
    def filtered(self) -> bool:
        return self.nav_filter == "complementary"

    @property
    def width(self) -> int:
        """Standard normals per row and fix: 4 (n, e, d, psi), 7 with the filter (+ velocity)."""
        return 7 if self.filtered else 4

    @property
    def noisy(self) -> bool:
        """Whether a fix draws noise (some sigma not zero, ``sigma_vel`` with the filter)."""
        return bool(_nonzero(self.sigma_pos) or _nonzero(self.sigma_psi)
                    or (self.filtered and _nonzero(self.sigma_vel)))

    def receivers(self, B: int) -> Receivers:
        """B fresh receivers (nothing held yet) with this model's noise, for :func:`measure_batch`."""
        rows = records(np.zeros(B, RECEIVER))
        for k in ("sigma_pos", "sigma_psi", "sigma_vel"):
            rows[k] = np.broadcast_to(np.asarray(getattr(self, k), float), (B,))
        return Receivers(self.noisy, self.width, self.filtered, self.filter_tau,
                         0.0 if self.rate is None else float(self.rate), records(np.zeros(1, CLOCK)), rows)

    def measure(self, rng, t: float, pos: np.ndarray, psi: np.ndarray,
                held: SensorHold | None = None, v=None, wind=None):
        """(pos_hat (B,3), psi_hat (B,), held) at time ``t`` from true ``pos``, ``psi`` (and
        airspeed ``v``, for the first fix's velocity, and the air's velocity ``wind (B, 3)``;
        :func:`measure_batch`); the receiver velocity is ``held.vel_hat``.

        Draws 4 standard normals per row (n, e, d, psi) at each fix when some sigma is
        not zero, none between fixes; with the navigation filter, 7 per row (the same four,
        then the receiver velocity's n, e, d) when some sigma, ``sigma_vel`` included, is
        not zero, so that what a run draws does not depend on the rest of its batch.
        """
        if not self.fix_due(t, held):
            return held.pos_hat, held.psi_hat, held
        pos = np.asarray(pos, dtype=float).reshape(-1, 3)
        B = pos.shape[0]
        y = np.zeros((B, 5))
        y[:, 0:3], y[:, 3] = pos, np.asarray(psi, dtype=float).reshape(-1)
        if v is not None:
            y[:, 4] = np.broadcast_to(np.asarray(v, dtype=float).reshape(-1), (B,))
        w, noisy = self.width, self.noisy
        noise = (draw_normal(rng, B, w) if noisy else np.zeros((B, w))).reshape(1, 1, B * w)
        rx = self.receivers(B)
        c, rows = rx.clock, rx.rows
        if held is not None:
            c["held"], c["t_next"], c["n_fix"], c["t_first"], c["t_fix"] = True, held.t_next, held.n_fix, \
                held.t_first, held.t_fix
            c["has_true"] = True
            rows["pos_hat"], rows["psi_hat"], rows["pos_true"] = held.pos_hat, held.psi_hat, held.pos_true
        measure_batch(float(t), y, noise, 0, B, rx, np.zeros((B, 3)) if wind is None else np.asarray(wind, float).reshape(B, 3))
        pos_hat, psi_hat = np.array(rows["pos_hat"]), np.array(rows["psi_hat"])
        return pos_hat, psi_hat, SensorHold(pos_hat, psi_hat, float(c["t_next"][0]), int(c["n_fix"][0]),
                                            float(c["t_first"][0]), float(t), np.array(rows["pos_true"]),
                                            np.array(rows["vel_hat"]))
