"""GPS position and heading sensors with zero-order hold between fixes (paper Sec. 2).

Sec. 2: each UAV measures its position x̂_i = x_i + n_x,i with n_x,i zero-mean white
Gaussian noise of variance sigma^2, and its heading ψ̂_i = ψ_i + n_ψ,i with "the same type
of noise" (its size is not given: ``sigma_psi`` is a separate parameter). Here the noise is
drawn independently per axis (north, east, down) with standard deviation ``sigma_pos``, and
on the heading with ``sigma_psi`` (rad); the heading estimate is wrapped to (-pi, pi].

Fixes arrive at ``rate`` Hz (``rate = None`` or 0: a fresh fix at every call). Between fixes
the last fix is held (zero-order hold), as a GPS receiver's output is. The first call always
produces a fix; fix k is due at ``t_first + k / rate``.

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


@dataclass
class Sensors:
    """GPS position (sigma_pos, m, per axis), heading (sigma_psi, rad), fix rate (Hz).

    ``sigma_pos`` and ``sigma_psi`` are scalars or (B,) arrays (one value per row, e.g. a
    noise sweep flown as one batch).
    """

    sigma_pos: float | np.ndarray = 0.0
    sigma_psi: float | np.ndarray = 0.0
    rate: float | None = None

    def __post_init__(self):
        for k in ("sigma_pos", "sigma_psi"):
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
        return cls(sigma_pos=sp, sigma_psi=d.get("sigma_psi", 0.0), rate=d.get("rate"))

    def fix_due(self, t: float, held: SensorHold | None) -> bool:
        """True when the call at time ``t`` produces a new fix (1e-9 s tolerance)."""
        return held is None or self.rate is None or t >= held.t_next - 1e-9

    def measure(self, rng, t: float, pos: np.ndarray, psi: np.ndarray,
                held: SensorHold | None = None):
        """(pos_hat (B,3), psi_hat (B,), held) at time ``t`` from true ``pos``, ``psi``.

        Draws 4 standard normals per row (n, e, d, psi) at each fix when some sigma is
        not zero, none between fixes.
        """
        if not self.fix_due(t, held):
            return held.pos_hat, held.psi_hat, held
        pos = np.asarray(pos, dtype=float)
        psi = np.asarray(psi, dtype=float)
        B = pos.shape[0]
        sp, sh = self.sigma_pos, self.sigma_psi
        if _nonzero(sp) or _nonzero(sh):
            n = draw_normal(rng, B, 4)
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
        return pos_hat, psi_hat, SensorHold(pos_hat, psi_hat, float(t_next), n_fix, t_first)
