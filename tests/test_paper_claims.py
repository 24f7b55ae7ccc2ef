"""Acceptance tests: the paper's headline claims (Secs. 5.2, 5.3) on the shipped scenarios,
guidance and policy. The evidence and the mechanism are in docs/findings.md
(``python bench/study_collision.py``).

- Sec. 5.2, Table 5: the hybrid tracks the formation: every agent settles, SSE < r_d = 7 m.
  **Holds.**
- Sec. 5.3, Table 6: PID only collides when agents 1 and 3 swap places. **Holds.**
- Sec. 5.3, Table 6: the hybrid avoids that collision (MDBA 3.99 m > r_s = 3 m), at sigma = 0
  and (Sec. 5.3.1) for all but two sigma points. **Does not hold** with the paper's alpha_vb,
  alpha_wb and the bumpless integrator: strict xfails with the measured numbers.

The collision flights are paper-collision cut to 165 s: the swap is at 150 s and agents 1 and
3 cross the axis at about 152 s (docs/findings.md).
"""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("agent.guidance", reason="guidance core absent")

from agent.scenario import load_scenario  # noqa: E402
from tools.sim.engine import simulate  # noqa: E402

CUT = 165.0


@pytest.fixture(scope="module")
def collision():
    return load_scenario("paper-collision").override({"duration": CUT})


def test_scenario_swap_and_cut(collision):
    """The cut keeps the Sec. 5.3 swap (agents 1 and 3 at 150 s) and its crossing."""
    (swap,) = collision.formation.swaps
    assert swap.t == 150.0 and tuple(swap.agents) == (1, 3)
    assert collision.duration == CUT > swap.t + 10.0


def test_pid_only_collides_at_sigma_zero(collision):
    """Table 6, PID only: collision (paper MDBA 0.31 m). Ours: MDBA ~0.003 m."""
    m = simulate(collision, method="pid", record_dt=1.0).metrics()
    assert bool(m["collision"][0])
    assert m["mdba"][0] < collision.formation.r_s


@pytest.mark.xfail(strict=True, reason=(
    "paper claim does not hold (docs/findings.md): hybrid at sigma = 0 flies MDBA 0.044 m "
    "(paper 3.99 m). The noise-free swap is mirror-symmetric, so agents 1 and 3 reach the axis "
    "at the same point; the Dec-POMDP branch (bumpless integrator, alpha_wb = 2pi/100 rad/s^2) "
    "changes the turn-rate command by ~0.06 rad/s in its ~1 s stint, while that command sits "
    "above the airframe's bank-limited 0.23 rad/s"))
def test_hybrid_avoids_collision_at_sigma_zero(collision):
    m = simulate(collision, method="hybrid", record_dt=1.0).metrics()
    assert m["mdba"][0] > collision.formation.r_s
    assert not bool(m["collision"][0])


@pytest.mark.xfail(strict=True, reason=(
    "paper claim does not hold (docs/findings.md): with the exact symmetry broken by heading "
    "noise sigma_psi = 1e-3 rad the hybrid still collides in every run (20/20 in the study, "
    "MDBA <= 0.95 m): MDBA follows the longitudinal offset of agents 1 and 3 at the swap, which "
    "the policy's accelerations cannot widen in time"))
def test_hybrid_avoids_collision_with_symmetry_broken(collision):
    m = simulate(collision, method="hybrid", runs=3, seed=0, sigma_psi=1e-3, record_dt=1.0).metrics()
    assert np.all(m["mdba"] > collision.formation.r_s), m["mdba"]


def test_hybrid_tracking_settles_with_sse_below_r_d():
    """Table 5 / Sec. 5.2 at sigma = 0: every agent settles (2 m band) and SSE < r_d = 7 m
    (paper 0.92 / 0.53 / 0.91 m; ours ~1.4 / 1.2 / 1.4 m)."""
    scn = load_scenario("paper-tracking")
    m = simulate(scn, method="hybrid", record_dt=1.0).metrics()
    assert np.all(m["settled"][0]), m["settling_time"]
    assert np.all(m["sse"][0] < scn.formation.r_d), m["sse"]
    assert not bool(m["collision"][0])
