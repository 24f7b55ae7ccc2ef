"""Acceptance tests: the paper's headline claims (Secs. 5.2, 5.3) on the shipped scenarios,
guidance and policy. The evidence and the mechanism are in docs/findings.md
(``python bench/study_collision.py``).

- Sec. 5.2, Table 5: the hybrid tracks the formation: every agent settles, SSE < r_d = 7 m.
  **Holds.**
- Sec. 5.3, Table 6: PID only collides when agents 1 and 3 swap places. **Holds.**
- Sec. 5.3, Table 6: the hybrid avoids that collision (MDBA 3.99 m > r_s = 3 m), at sigma = 0
  and (Sec. 5.3.1) for all but two sigma points. **Does not hold** with the paper's alpha_vb,
  alpha_wb and the bumpless integrator: plain tests assert what we measure (the paper-literal
  hybrid collides), as regression guards of the finding.
- The safe default (ours, docs/safety.md) flies the same swap without danger and re-forms,
  and tracks the Sec. 5.2 reference at least as well as the paper-literal hybrid.
- Algorithm 1, lines 24-28 (a finding of the paper's method, docs/findings.md §7): an agent
  whose new place lies abeam or behind has e_d <= 0, the psi_e term is dropped, and PID only
  never flies the swap from a fleet at or ahead of its places (the abeam stall); from behind
  it does.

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


def test_paper_hybrid_collides_at_sigma_zero(collision):
    """Table 6, hybrid: the paper's MDBA 3.99 m is NOT reproduced (docs/findings.md §1, §3):
    the noise-free swap is mirror-symmetric, agents 1 and 3 reach the axis at the same point and
    the Dec-POMDP branch (Eq. 2 accelerations over a ~1 s stint) cannot separate them. Ours:
    MDBA 0.044 m. A regression guard of the finding."""
    m = simulate(collision, method="hybrid", record_dt=1.0).metrics()
    assert bool(m["collision"][0])
    assert m["mdba"][0] < 0.1, m["mdba"]


def test_paper_hybrid_collides_with_symmetry_broken(collision):
    """The same with heading noise sigma_psi = 1e-3 rad breaking the exact symmetry: every run
    collides (20/20 in the study, MDBA <= 0.95 m): MDBA follows the along-track offset of agents
    1 and 3 at the swap, which the policy's accelerations cannot widen in time."""
    m = simulate(collision, method="hybrid", runs=3, seed=0, sigma_psi=1e-3, record_dt=1.0).metrics()
    assert np.all(m["collision"]) and np.all(m["mdba"] < collision.formation.r_s), m["mdba"]


# ------------------------------------------------------------ the safe default (docs/safety.md)
SAFE_CUT = 215.0     # the swap at 150 s and 60 s after it, plus the 5 s of the planned climb


@pytest.mark.parametrize("runs, sigma_psi", [(1, 0.0), (20, 1e-3)])
def test_safe_default_flies_the_swap_without_danger_and_reforms(runs, sigma_psi):
    """The default method (safe) on the Sec. 5.3 swap, sigma = 0 exactly and sigma_psi = 1e-3
    over 20 seeds: no collision, MDBA >= r_p, no time in the danger zone, every agent back
    within r_d, for good, within 60 s of the swap."""
    scn = load_scenario("paper-collision").override({"duration": SAFE_CUT})
    assert scn.guidance.method == "safe"
    m = simulate(scn, runs=runs, seed=0, sigma_psi=sigma_psi, record_dt=1.0, workers=2).metrics()
    fm = scn.formation
    assert not m["collision"].any() and np.all(m["mdba"] >= fm.r_p), m["mdba"]
    assert np.all(m["danger_time_max"] == 0.0), m["danger_time_max"]
    assert np.all(m["reform_time"] <= 60.0), m["reform_time"]


def test_safe_default_tracks_as_well_as_the_paper_hybrid_and_the_filter_rests():
    """Sec. 5.2 reference tracking with the default: the barrier filter acts in < 1 % of the
    steps (only while the fleet converges from its start), and every agent's SSE is no worse
    than the paper-literal hybrid's + 0.2 m (ours 0.80 / 0.30 / 0.80 m against 1.37 / 1.22 /
    1.41 m)."""
    scn = load_scenario("paper-tracking")
    safe = simulate(scn, record_dt=1.0).metrics()
    paper = simulate(scn, method="hybrid", record_dt=1.0).metrics()
    assert np.all(safe["filter_fraction"] < 0.01), safe["filter_fraction"]
    assert np.all(safe["sse"][0] <= paper["sse"][0] + 0.2), (safe["sse"], paper["sse"])
    assert np.all(safe["settled"][0]) and not bool(safe["collision"][0])


def test_hybrid_tracking_settles_with_sse_below_r_d():
    """Table 5 / Sec. 5.2 at sigma = 0: every agent settles (2 m band) and SSE < r_d = 7 m
    (paper 0.92 / 0.53 / 0.91 m; ours ~1.4 / 1.2 / 1.4 m)."""
    scn = load_scenario("paper-tracking")
    m = simulate(scn, method="hybrid", record_dt=1.0).metrics()
    assert np.all(m["settled"][0]), m["settling_time"]
    assert np.all(m["sse"][0] < scn.formation.r_d), m["sse"]
    assert not bool(m["collision"][0])


# ---- Algorithm 1's e_d <= 0 branch: the abeam stall (docs/findings.md §7) ------------------
def _abeam(ahead: float, t_swap: float = 30.0):
    """paper-collision with the fleet ``ahead`` m ahead of its places (negative: behind) and the
    Sec. 5.3 swap at ``t_swap``: agents 1 and 3 exchange places that lie exactly abeam."""
    from tools.launch.scaled import places_start
    scn = load_scenario("paper-collision")
    pos = places_start(scn.raw)["fleet.positions"]
    return scn.override({"duration": t_swap + 10.0, "formation.swaps": [{"t": t_swap, "agents": [1, 3]}],
                         "fleet.positions": [[p[0] + ahead, p[1], p[2]] for p in pos]})


def test_abeam_stall_pid_only_never_flies_a_sideways_swap_from_ahead():
    """Paper-literal PID only (Algorithm 1 + the Sec. 5.2 gains): an agent whose new place lies
    abeam or behind has e_d = ||f_d|| cos(psi_e - psi) <= 0, and line 26 then drops the psi_e
    term (e_psi = psi_r - psi = 0): it never turns toward the place, and its speed loop brings
    e_d to 0 from below without overshoot, so it never will. From 1 m ahead of the places the
    swapping agents hold their old places 15 sqrt(2) = 21.2 m from the new ones."""
    scn = _abeam(1.0)
    r = simulate(scn, method="pid", record_dt=0.1)
    m = r.metrics()
    after, g_after = r.t >= 30.0, r.gt >= 30.0
    e13 = r.e[0][after][:, [0, 2]]
    assert np.all(e13 > 21.2) and np.all(e13 < 21.3)                  # never near the new places
    assert float(np.max(r.e_d[0][g_after][:, [0, 2]])) <= 0.0           # the e_d <= 0 branch throughout
    r_after = r.rt >= 30.0
    assert float(np.max(np.abs(r.rec["e_psi"][0][r_after][:, [0, 2]]))) < 1e-3   # no 0.25 psi_e ~ 0.39 rad term
    assert m["mdba"][0] == pytest.approx(15 * 2 ** 0.5, abs=0.01) and not bool(m["collision"][0])


def test_abeam_stall_needs_e_d_le_0_from_behind_the_swap_is_flown():
    """The same flight from 1 m *behind* the places: e_d > 0 at the swap, the psi_e term turns
    the agents toward their new places, they reach them (within r_d) and collide."""
    scn = _abeam(-1.0)
    r = simulate(scn, method="pid", record_dt=1.0)
    after = r.t >= 30.0
    assert np.all(r.e[0][after][:, [0, 2]].min(axis=0) < scn.formation.r_d)
    assert bool(r.metrics()["collision"][0])
