"""Formation places beyond the paper's ring (agent/shapes.py, ``[formation] offsets`` and
``shape``): spacing by construction, one-line errors, and fleets of each shape flown on the safe
default."""
from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from agent.scenario import ScenarioError, load_scenario, scenario_from_dict
from agent.shapes import SHAPES, closest_pair, shape_offsets


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(SHAPES), st.integers(1, 63), st.floats(15.0, 60.0))
def test_every_shape_keeps_its_spacing_and_is_centred(shape, n, spacing):
    p = shape_offsets(shape, n, spacing)
    assert p.shape == (n, 2) and np.isfinite(p).all()
    assert closest_pair(p)[2] >= spacing * (1 - 1e-9)
    assert np.abs(p.mean(axis=0)).max() <= 1e-6 * max(1.0, np.abs(p).max())      # centred on the leader


def _raw(**formation):
    raw = copy.deepcopy(load_scenario("paper-collision").raw)
    raw["formation"].pop("thetas")
    raw["formation"].update(formation)
    return raw


@pytest.mark.parametrize("formation, needle", [
    ({"offsets": [[0, 0], [20, 0], [5, 5]]}, "formation.offsets[2] = [5.0, 5.0]: 7.07 m from offsets[0]"),
    ({"shape": "grid", "n": 3, "spacing": 9.0}, "formation.spacing = 9.0: the safe guidance holds places at least 2 d_safe = 15 m"),
    ({"shape": "v"}, "formation.n = None: formation.shape = 'v' needs the number of places n"),
    ({"shape": "star", "n": 3}, "formation.shape = 'star': must be one of ring, two-rings, v, grid, line"),
    ({"shape": "v", "n": 3, "thetas": [0.0, 1.0, 2.0]}, "give the places one way: thetas, offsets or shape"),
    ({"offsets": [[0, 0], [20, 0], [0, 30]], "n": 3}, "formation.n = 3: goes with formation.shape"),
    ({"shape": "grid", "n": 64}, "formation.n = 64: 64 agents: the safe guidance coordinates at most 63"),
])
def test_bad_places_are_one_line_errors_naming_the_field(formation, needle):
    with pytest.raises(ScenarioError) as e:
        scenario_from_dict(_raw(**formation))
    assert needle in str(e.value) and "\n" not in str(e.value), str(e.value)


def test_the_paper_policy_methods_refuse_places_off_a_ring():
    raw = _raw(offsets=[[0, 0], [20, 0], [0, 30]])
    raw["guidance"]["method"] = "hybrid"
    with pytest.raises(ScenarioError, match="model places on a ring"):
        scenario_from_dict(raw)
    raw["guidance"]["method"] = "pid"
    assert scenario_from_dict(raw).formation.places().tolist() == [[0, 0], [20, 0], [0, 30]]


def test_setting_one_way_of_giving_places_drops_the_others():
    scn = load_scenario("paper-collision").override({"formation.shape": "line", "formation.n": 3})
    np.testing.assert_allclose(scn.formation.places(), [[-20, 0], [0, 0], [20, 0]], atol=1e-12)
    back = scn.override({"formation.thetas": [0.0, 2.0, 4.0]})
    assert back.formation.offsets is None and back.formation.places().shape == (3, 2)


@pytest.mark.parametrize("shape, n", [("v", 7), ("grid", 12), ("two-rings", 16), ("line", 5)])
def test_fleets_of_each_shape_fly_the_safe_default(tmp_path, shape, n):
    """From where the world puts N aircraft to the shape's places, then the paper's swap of
    agents 1 and 3 at 150 s: every pair beyond r_p, every aircraft back on its place (SSE)."""
    from tools.launch.scaled import scaled_scenario
    from tools.sim.engine import simulate

    base = load_scenario("paper-collision").override({"formation.shape": shape, "formation.n": 3})
    scn = load_scenario(scaled_scenario(base, n, tmp_path / "s.toml"))
    assert scn.formation.offsets is not None and scn.n_agents == n
    m = simulate(scn, record_dt=1.0).metrics()
    assert m["mdba"][0] >= scn.formation.r_p, m["mdba"]
    assert max(m["sse"][0]) < 2.0, m["sse"]
