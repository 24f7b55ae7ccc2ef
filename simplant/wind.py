"""The air the aircraft fly in (a scenario's ``[wind]``): a mean wind and Dryden turbulence
(MIL-HDBK-1797 / MIL-F-8785C, low altitude), the same in the in-process simulator
(tools/sim/loop.py) and the world (simplant/world.py).

**Mean wind**: ``speed`` m/s blowing from ``from_deg`` (degrees true, the meteorological
convention): the air moves toward ``from_deg + 180``, ``W = -speed (cos from, sin from, 0)``
(NED).

**Turbulence** (Dryden, MIL-HDBK-1797 sec. 3.7, below 1000 ft): with ``h`` the altitude in
feet, ``W20`` the wind at 20 ft (light 15 kt, moderate 30 kt, severe 45 kt),

- scale lengths ``L_w = h``, ``L_u = L_v = h / (0.177 + 0.000823 h)^1.2`` (ft);
- intensities ``sigma_w = 0.1 W20``, ``sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4``;
- along the flight path at airspeed ``V`` (frozen field), the longitudinal component has the
  correlation ``sigma_u^2 exp(-V tau / L_u)`` (a first-order shaping filter), the lateral and
  vertical ones ``sigma^2 (1 - V tau / (2 L)) exp(-V tau / L)`` (second order: ``H(s) =
  sigma sqrt(L / (pi V)) (1 + sqrt(3) L s / V) / (1 + L s / V)^2``).

Each filter is discretised exactly for its sampling period (the transition matrix and the
noise covariance of the sampled process, Van Loan 1978), so the sampled gusts have the Dryden
variance and correlation at any step. The components are along the aircraft's heading (u), to
its right (v) and down (w).

**Neighbours share the air.** Two aircraft ``s`` apart fly through gusts correlated as the
Dryden correlation functions say at that distance (``rho_u = exp(-s / L_u)``, ``rho_v, rho_w =
(1 - s / 2L) exp(-s / L)``): each aircraft's gust is ``sqrt(rho) g_fleet + sqrt(1 - rho) g_own``,
``g_fleet`` one realisation the whole fleet of a run shares and ``g_own`` its own, both from the
same filters (each with the Dryden variance and time correlation). ``gust_spacing`` (the
``[wind]`` key; 20 m, the places' spacing, by default) sets ``s``; a very large one gives every
aircraft independent gusts (the most pessimistic case for separation).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from agent.jit import njit
from agent.safe.rough_air import FT, KT, LEVELS, W20_KT, dryden_params  # noqa: F401  (the one intensity table)


def mean_wind(speed: float, from_deg: float) -> np.ndarray:
    """The mean wind (NED, m/s) of ``speed`` blowing from ``from_deg`` (deg true)."""
    c = math.radians(from_deg)
    return np.array([-speed * math.cos(c), -speed * math.sin(c), 0.0])


def _second_order(T: float, sigma: float, dt: float):
    """The exact discretisation (transition, noise factor, stationary factor) of the lateral /
    vertical Dryden filter ``(1 + sqrt(3) T s) / (1 + T s)^2`` scaled to output variance
    ``sigma^2`` (module docstring)."""
    from scipy.linalg import expm, solve_continuous_lyapunov
    A = np.array([[0.0, 1.0], [-1.0 / T ** 2, -2.0 / T]])
    B = np.array([[0.0], [1.0]])
    C = np.array([1.0 / T ** 2, math.sqrt(3.0) / T])
    P = solve_continuous_lyapunov(A, -B @ B.T)
    P *= sigma ** 2 / float(C @ P @ C) if sigma > 0 else 0.0
    Phi = expm(A * dt)
    Q = P - Phi @ P @ Phi.T
    fac = lambda M: np.linalg.cholesky(0.5 * (M + M.T) + 1e-300 * np.eye(2)) if sigma > 0 else np.zeros((2, 2))
    return Phi, fac(Q), fac(P), C


#: s: the gusts are sampled this often (a zero-order hold between samples). At 42 m/s the Dryden
#: spectra hold 98.7 % (vertical, the shortest scale) to 99.7 % (longitudinal) of their variance
#: below this rate's Nyquist frequency (5 Hz), and each sample is exact for its period.
GUST_DT = 0.1


def gust_every(guidance_dt: float) -> int:
    """Guidance steps between two gust samples (:data:`GUST_DT`, at least one)."""
    return max(1, int(round(GUST_DT / guidance_dt)))


class Turbulence(NamedTuple):
    """The shaping filters of every aircraft (compiled with :func:`gust_rows`)."""
    a_u: float            # first-order transition exp(-V dt / L_u)
    g_u: float            # its noise gain sigma_u sqrt(1 - a_u^2)
    phi_v: np.ndarray     # (2, 2) lateral transition
    q_v: np.ndarray       # (2, 2) its noise factor
    c_v: np.ndarray       # (2,) its output row
    phi_w: np.ndarray     # (2, 2) vertical
    q_w: np.ndarray
    c_w: np.ndarray
    x: np.ndarray         # (B, 5) filter states of each aircraft's own gusts: u, v (2), w (2)
    xc: np.ndarray        # (R, 5) the gusts each run's fleet shares
    gc: np.ndarray        # (R, 3) scratch: the shared gusts of this step (u, v, w)
    rho: np.ndarray       # (3,) sqrt of the shared share (u, v, w) at gust_spacing
    rows_per_run: int     # N: aircraft b belongs to run b // N
    mean: np.ndarray      # (3,) the mean wind (NED)
    every: int            # guidance steps between two samples (:func:`gust_every`)


def turbulence(spec, n_rows: int, airspeed: float, altitude_m: float, dt: float, rng_rows=None,
               rows_per_run: int | None = None) -> Turbulence:
    """The shaping filters of ``n_rows`` aircraft (runs of ``rows_per_run``, default one run)
    for ``spec`` (a ``WindSpec``) at the formation's ``airspeed`` and ``altitude_m``, flown with
    guidance steps of ``dt`` s and sampled every :func:`gust_every` of them; their states drawn
    stationary from ``rng_rows`` (``(R, (N + 1) * 5)`` normals: each aircraft's five, then its
    run's shared five; zeros when None or calm)."""
    every = gust_every(dt)
    dt = dt * every
    su, sw, Lu, Lw = dryden_params(spec.turbulence, altitude_m)
    N = n_rows if rows_per_run is None else int(rows_per_run)
    R = max(n_rows // max(N, 1), 1)
    V = max(float(airspeed), 1.0)
    a_u = math.exp(-V * dt / Lu)
    phi_v, q_v, p_v, c_v = _second_order(Lu / V, su, dt)
    phi_w, q_w, p_w, c_w = _second_order(Lw / V, sw, dt)
    x, xc = np.zeros((n_rows, 5)), np.zeros((R, 5))
    if rng_rows is not None and su > 0.0:
        n = np.asarray(rng_rows, float).reshape(R, N + 1, 5)
        for st, m in ((x, n[:, :N].reshape(R * N, 5)), (xc, n[:, N])):
            st[:, 0] = su * m[:, 0]
            st[:, 1:3] = m[:, 1:3] @ p_v.T
            st[:, 3:5] = m[:, 3:5] @ p_w.T
    sp = float(spec.gust_spacing)
    rho = np.array([math.exp(-sp / Lu), (1 - sp / (2 * Lu)) * math.exp(-sp / Lu), (1 - sp / (2 * Lw)) * math.exp(-sp / Lw)])
    return Turbulence(a_u, su * math.sqrt(1.0 - a_u * a_u), phi_v, q_v, c_v, phi_w, q_w, c_w, x, xc, np.zeros((R, 3)),
                      np.sqrt(np.clip(rho, 0.0, 1.0)), N, mean_wind(spec.speed, spec.from_deg), every)


@njit
def _advance(air, x, b, nz, r, o):
    """One step of the filter states ``x[b] (5,)`` with the normals ``nz[r, o:o + 5]``: its
    (u, v, w). Indexed in place (no array views: this runs for every aircraft at every step)."""
    x[b, 0] = air.a_u * x[b, 0] + air.g_u * nz[r, o]
    x1, x2, x3, x4 = x[b, 1], x[b, 2], x[b, 3], x[b, 4]
    n1, n2, n3, n4 = nz[r, o + 1], nz[r, o + 2], nz[r, o + 3], nz[r, o + 4]
    v0 = air.phi_v[0, 0] * x1 + air.phi_v[0, 1] * x2 + air.q_v[0, 0] * n1
    v1 = air.phi_v[1, 0] * x1 + air.phi_v[1, 1] * x2 + air.q_v[1, 0] * n1 + air.q_v[1, 1] * n2
    w0 = air.phi_w[0, 0] * x3 + air.phi_w[0, 1] * x4 + air.q_w[0, 0] * n3
    w1 = air.phi_w[1, 0] * x3 + air.phi_w[1, 1] * x4 + air.q_w[1, 0] * n3 + air.q_w[1, 1] * n4
    x[b, 1], x[b, 2], x[b, 3], x[b, 4] = v0, v1, w0, w1
    return x[b, 0], air.c_v[0] * v0 + air.c_v[1] * v1, air.c_w[0] * w0 + air.c_w[1] * w1


@njit(borrowed=True)
def gust_rows(air, psi, noise, W):
    """One sampling step of every aircraft's turbulence (module docstring), in place: the filter
    states advanced with ``noise (R, (N + 1) * 5)`` standard normals (each aircraft's five, then
    its run's shared five), and ``W (B, 3)`` = the mean wind plus the gusts (the shared and the
    own parts mixed by ``rho``), turned from each aircraft's axes (heading ``psi (B,)``) to NED."""
    x, N, gc = air.x, air.rows_per_run, air.gc
    for r in range(air.xc.shape[0]):
        gc[r, 0], gc[r, 1], gc[r, 2] = _advance(air, air.xc, r, noise, r, N * 5)
    ru, rv, rw = air.rho[0], air.rho[1], air.rho[2]
    ou, ov, ow = math.sqrt(1.0 - ru * ru), math.sqrt(1.0 - rv * rv), math.sqrt(1.0 - rw * rw)
    for b in range(x.shape[0]):
        r, i = b // N, b % N
        gu, gv, gw = _advance(air, x, b, noise, r, i * 5)
        gu, gv, gw = ru * gc[r, 0] + ou * gu, rv * gc[r, 1] + ov * gv, rw * gc[r, 2] + ow * gw
        c, s = math.cos(psi[b]), math.sin(psi[b])
        W[b, 0] = air.mean[0] + gu * c - gv * s
        W[b, 1] = air.mean[1] + gu * s + gv * c
        W[b, 2] = air.mean[2] + gw


@njit(borrowed=True)
def drift_rows(X, W, dt, nsteps, pos_out):
    """The air mass carries every aircraft (simplant/airframes.py flies them in the air): after
    ``nsteps`` plant steps of ``dt`` with the wind ``W (B, 3)`` held, in place, ``X[:, 0:3] +=
    W nsteps dt`` and ``pos_out[s] += W (s + 1) dt``. Exact for the RK4 steps: position is
    integrated from velocity alone and feeds nothing back within the held command."""
    for b in range(X.shape[0]):
        for a in range(3):
            w = W[b, a]
            if w == 0.0:
                continue
            for s in range(nsteps):
                pos_out[s, b, a] += w * (s + 1) * dt
            X[b, a] += w * nsteps * dt
