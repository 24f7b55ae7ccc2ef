"""Fixed-step explicit integrators over batched state arrays.

The paper integrates its Simulink models with the fixed-step ``ode4`` solver (classical
fourth-order Runge-Kutta) at dt = 0.01 s (Sec. 5, first paragraph). ``rk4_step`` is that
method: for dX/dt = f(X, U) with the input U held constant over the step (zero-order hold,
as Simulink does for a discrete command feeding a continuous block),

    k1 = f(X, U),  k2 = f(X + dt/2 k1, U),  k3 = f(X + dt/2 k2, U),  k4 = f(X + dt k3, U)
    X+ = X + dt/6 (k1 + 2 k2 + 2 k3 + k4)

(Butcher 2008, "Numerical Methods for ODEs", Sec. 23). Arrays carry a leading batch axis;
``f`` must be vectorised over it.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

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
