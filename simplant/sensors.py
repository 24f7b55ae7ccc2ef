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

from dataclasses import dataclass

import numpy as np

from .airframes import wrap_pi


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

    def _next(self, kind: str, per_row: int) -> np.ndarray:
        key = (kind, per_row)
        slot = self._bufs.get(key)
        if slot is None or slot[1] >= self.block:
            width = self.n * per_row
            buf = np.empty((len(self.gens), self.block, width))
            for r, g in enumerate(self.gens):
                buf[r] = (g.standard_normal((self.block, width)) if kind == "normal"
                          else g.random((self.block, width)))
            slot = self._bufs[key] = [buf, 0]
        out = slot[0][:, slot[1]]
        slot[1] += 1
        return out.reshape(self.batch, per_row)

    def normal(self, per_row: int) -> np.ndarray:
        """(R * n, per_row) standard normals."""
        return self._next("normal", per_row)

    def uniform(self, per_row: int) -> np.ndarray:
        """(R * n, per_row) uniforms on [0, 1)."""
        return self._next("uniform", per_row)


def draw_normal(rng, B: int, per_row: int) -> np.ndarray:
    """(B, per_row) standard normals from a Generator or a :class:`RunStreams`."""
    if isinstance(rng, RunStreams):
        if rng.batch != B:
            raise ValueError(f"RunStreams serves {rng.batch} rows, asked for {B}")
        return rng.normal(per_row)
    return rng.standard_normal((B, per_row))


def draw_uniform(rng, B: int, per_row: int) -> np.ndarray:
    """(B, per_row) uniforms on [0, 1) from a Generator or a :class:`RunStreams`."""
    if isinstance(rng, RunStreams):
        if rng.batch != B:
            raise ValueError(f"RunStreams serves {rng.batch} rows, asked for {B}")
        return rng.uniform(per_row)
    return rng.random((B, per_row))


def _nonzero(sigma) -> bool:
    """``np.any(sigma)`` for a float or an array, without the np.any dispatch per call."""
    if isinstance(sigma, np.ndarray):
        return bool(sigma.any())
    return sigma != 0 if isinstance(sigma, float) else bool(np.any(sigma))


@dataclass
class SensorHold:
    """What the receiver holds between fixes: the last fix and when the next one is due."""

    pos_hat: np.ndarray   # (B, 3)
    psi_hat: np.ndarray   # (B,)
    t_next: float         # time the next fix is due (s)
    n_fix: int = 0        # fixes produced so far
    t_first: float = 0.0  # time of the first fix (fix k is due at t_first + k / rate)
    t_fix: float = 0.0    # time of the last fix
    pos_true: np.ndarray | None = None   # true position at the last fix (navigation filter)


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

    def measure(self, rng, t: float, pos: np.ndarray, psi: np.ndarray,
                held: SensorHold | None = None):
        """(pos_hat (B,3), psi_hat (B,), held) at time ``t`` from true ``pos``, ``psi``.

        Draws 4 standard normals per row (n, e, d, psi) at each fix when some sigma is
        not zero, none between fixes; with the navigation filter, 7 per row (the same four,
        then the receiver velocity's n, e, d) when some sigma, ``sigma_vel`` included, is
        not zero, so that what a run draws does not depend on the rest of its batch.
        """
        if not self.fix_due(t, held):
            return held.pos_hat, held.psi_hat, held
        pos = np.asarray(pos, dtype=float)
        psi = np.asarray(psi, dtype=float)
        B = pos.shape[0]
        sp, sh = self.sigma_pos, self.sigma_psi
        filt = self.nav_filter == "complementary"
        n = None
        if _nonzero(sp) or _nonzero(sh) or (filt and _nonzero(self.sigma_vel)):
            n = draw_normal(rng, B, 7 if filt else 4)
            pos_hat = pos + (sp if np.ndim(sp) == 0 else sp[:, None]) * n[:, 0:3]
            psi_hat = wrap_pi(psi + sh * n[:, 3])
        else:
            pos_hat, psi_hat = pos.copy(), wrap_pi(psi)
        t_first = t if held is None else held.t_first
        if self.rate is None:
            t_next = t
        else:  # fix k is due at t_first + k / rate; skip slots missed by a slow caller
            t_next = t_first + (np.floor((t - t_first) * self.rate + 1e-9) + 1.0) / self.rate
        n_fix = 1 if held is None else held.n_fix + 1
        pos_true = None
        if filt:
            pos_true = pos.copy()
            if held is not None and held.pos_true is not None and t > held.t_fix:
                pos_hat = self._complementary(None if n is None else n[:, 4:7], pos_hat, pos, held,
                                              t - held.t_fix)
        return pos_hat, psi_hat, SensorHold(pos_hat, psi_hat, float(t_next), n_fix, t_first,
                                            float(t), pos_true)

    def _complementary(self, nv, z: np.ndarray, pos: np.ndarray, held: SensorHold,
                       dt: float) -> np.ndarray:
        """One step of the complementary filter (module docstring): predict with the
        receiver's velocity over ``dt`` (``nv``: its standard normals, or None), correct
        toward the fix ``z`` with gain dt / tau."""
        u = (pos - held.pos_true) / dt                       # mean true velocity over the interval
        sv = self.sigma_vel
        if nv is not None:
            u = u + (sv if np.ndim(sv) == 0 else sv[:, None]) * nv
        x = held.pos_hat + u * dt
        k = min(dt / self.filter_tau, 1.0)
        return x + k * (z - x)
