"""The compiled dispatch over the airframes' laws (simplant/airframes.py :data:`LAWS`): the
simulator's loop (tools/sim/loop.py) flies every compiled plant through these two calls, the law
chosen by its index (:func:`simplant.airframes.law_index`).

A new airframe that reuses a law (other parameters, e.g. a YF-22 variant) needs nothing here. A
new law adds its branch to both functions, in the order of ``LAWS``: numba compiles (and caches)
each function with its callees fixed, so the branches cannot be read from the registry at run time.
"""
from __future__ import annotations

from agent.jit import njit

from . import yf22, zhang
from .airframes import LAWS

if LAWS != ("yf22", "zhang"):       # the branches below, in order
    raise RuntimeError(f"simplant/laws.py: LAWS = {LAWS}: add the new law's branches to plant_outputs and plant_fly")


@njit(borrowed=True)
def plant_outputs(model, X, y):
    """``y (B, 7)`` = [n, e, d, psi, v, omega, phi] of the state X of law ``model``."""
    if model == 0:
        yf22.outputs(X, y)
    elif model == 1:
        zhang.outputs(X, y)


@njit(borrowed=True)
def plant_fly(model, X, U, p, dt, nsteps, pos_out):
    """``nsteps`` RK4 steps of law ``model`` with U held, positions into ``pos_out``."""
    if model == 0:
        yf22.fly(X, U, p, dt, nsteps, pos_out)
    elif model == 1:
        zhang.fly(X, U, p, dt, nsteps, pos_out)
