"""The safe guidance's tracking errors: a look-ahead law that cannot stall (docs/safety.md).

Algorithm 1's lines 25-29 drop the bearing term when ``e_d <= 0``, so an agent whose place
lies exactly abeam has ``e_d = 0`` and ``e_psi = psi_r - psi = 0`` and never moves
(docs/findings.md, the abeam stall); its along-track loop (K_Pv = 0.03, K_Dv = 1) has a ~67 s
time constant. The look-ahead law of path following (line-of-sight guidance with a look-ahead
distance ``L``) replaces them for the safe method: with the place error ``f_d = x̄_i - x̂_i``
split along the reference's course and across it,

    e_a = f_d . t_r,   e_c = f_d . n_r,   psi_d = psi_r + atan2(e_c, L)
    e_d = e_a,         e_psi = wrap(psi_d - psi)

so the agent always steers toward a point ``L`` ahead of its place and speeds up or slows down
on the along-track error alone. Both errors feed the same PID block (Eq. 6) with the scenario's
``[tracking]`` gains.
"""
from __future__ import annotations

import math

from ..jit import njit
from ..navigation import wrap


@njit
def lookahead_row(fdn, fde, psi, psi_r, lookahead):
    """``(e_d, e_psi)`` of the look-ahead law (module docstring) for one agent."""
    tn, te = math.cos(psi_r), math.sin(psi_r)
    e_a = fdn * tn + fde * te
    e_c = -fdn * te + fde * tn
    psi_d = psi_r + math.atan2(e_c, lookahead)
    return e_a, wrap(psi_d - psi)
