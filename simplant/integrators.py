"""Fixed-step explicit integrators over batched state arrays.

The paper integrates its Simulink models with the fixed-step ``ode4`` solver (classical
fourth-order Runge-Kutta) at dt = 0.01 s (Sec. 5, first paragraph). ``rk4_step`` is that
method: for dX/dt = f(X, U) with the input U held constant over the step (zero-order hold,
as Simulink does for a discrete command feeding a continuous block),

    k1 = f(X, U),  k2 = f(X + dt/2 k1, U),  k3 = f(X + dt/2 k2, U),  k4 = f(X + dt k3, U)
    X+ = X + dt/6 (k1 + 2 (k2 + k3) + k4)

(Butcher 2008, "Numerical Methods for ODEs", Sec. 23). Arrays carry a leading batch axis;
``f`` must be vectorised over it.

Two forms of the same formula live here:

- :func:`rk4_step`, :func:`euler_step`, :func:`integrate`: generic Python over any
  vectorised ``f`` (the order tests, stand-in plants);
- :func:`rk4_row`: the compiled (numba, :mod:`agent.jit`) step of *one* batch row with the
  state as a tuple of 7 scalars. The airframes' compiled kernels (``fly`` in
  :mod:`simplant.yf22` and :mod:`simplant.zhang`, through :func:`simplant.airframes.fly_rows`)
  integrate with it: the same stages and the same order of operations as :func:`rk4_step`
  (``X + dt/2 k1``, ..., ``X + dt/6 (k1 + 2 (k2 + k3) + k4)``), with scalar temporaries
  instead of arrays, so the two agree to round-off of the derivative functions.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from agent.jit import njit

Deriv = Callable[[np.ndarray, np.ndarray], np.ndarray]


def rk4_step(f: Deriv, X: np.ndarray, U: np.ndarray, dt: float) -> np.ndarray:
    """One classical RK4 (``ode4``) step of dX/dt = f(X, U) with U held over the step."""
    h2 = 0.5 * dt
    k1 = f(X, U)
    k2 = f(X + h2 * k1, U)
    k3 = f(X + h2 * k2, U)
    k4 = f(X + dt * k3, U)
    return X + (dt / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)


def euler_step(f: Deriv, X: np.ndarray, U: np.ndarray, dt: float) -> np.ndarray:
    """Forward Euler (``ode1``), kept only as a first-order baseline for the order test."""
    return X + dt * f(X, U)


def integrate(f: Deriv, X0: np.ndarray, U: np.ndarray, dt: float, n_steps: int,
              step: Callable = rk4_step) -> np.ndarray:
    """Apply ``step`` ``n_steps`` times from ``X0`` with constant input ``U``; returns the end state."""
    X = np.array(X0, dtype=float)
    for _ in range(int(n_steps)):
        X = step(f, X, U, dt)
    return X


# --- compiled form: one batch row, state = 7-tuple of floats -----------------------------
@njit
def _axpy7(x, h, k):
    """x + h k for 7-tuples."""
    return (x[0] + h * k[0], x[1] + h * k[1], x[2] + h * k[2], x[3] + h * k[3],
            x[4] + h * k[4], x[5] + h * k[5], x[6] + h * k[6])


@njit
def _rk4_sum7(x, c, k1, k2, k3, k4):
    """x + c (k1 + 2 (k2 + k3) + k4) for 7-tuples (c = dt / 6)."""
    return (x[0] + c * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0]),
            x[1] + c * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1]),
            x[2] + c * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2]),
            x[3] + c * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3]),
            x[4] + c * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4]),
            x[5] + c * (k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5]),
            x[6] + c * (k1[6] + 2.0 * (k2[6] + k3[6]) + k4[6]))


@njit(inline="always")
def rk4_row(f, x, c, p, dt):
    """One ``ode4`` step of one row: ``f(x, c, p)`` is the row's derivative (a compiled
    function of the 7-tuple state ``x``, the prepared command tuple ``c`` held over the step
    and the parameter vector ``p``). Same formula as :func:`rk4_step`. Inlined into its
    caller (see :func:`simplant.airframes.fly_rows`)."""
    h2 = 0.5 * dt
    k1 = f(x, c, p)
    k2 = f(_axpy7(x, h2, k1), c, p)
    k3 = f(_axpy7(x, h2, k2), c, p)
    k4 = f(_axpy7(x, dt, k3), c, p)
    return _rk4_sum7(x, dt / 6.0, k1, k2, k3, k4)
