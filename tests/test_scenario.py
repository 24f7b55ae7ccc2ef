"""Scenario loader (shipped files, validation) and the virtual leader (reference.py)."""
from __future__ import annotations

import copy
import math
import tomllib
from importlib import resources

import numpy as np
import pytest

from agent.reference import ReferenceState, reference_step, reference_trajectory
from agent.scenario import ScenarioError, load_scenario, scenario_from_dict, shipped_scenarios

PI = math.pi


def raw(name="paper-tracking") -> dict:
    return tomllib.loads((resources.files("agent") / "scenarios" / f"{name}.toml").read_text())


def test_shipped_files_load_with_the_papers_values():
    assert shipped_scenarios() == ["paper-collision", "paper-tracking", "zhang"]
    tr = load_scenario("paper-tracking")
    f = tr.formation
    assert (f.r_r, f.r_d, f.r_p, f.r_c, f.r_s) == (15.0, 7.0, 5.0, 150.0, 3.0)
    np.testing.assert_allclose(f.thetas, [5 * PI / 4, PI / 2, -PI / 4])
    g = tr.guidance
    assert (g.kp_v, g.ki_v, g.kd_v, g.kp_w, g.ki_w, g.kd_w) == (0.03, 0.0, 1.0, 5.0, 0.0, 3.0)
    assert (g.alpha_vb, g.alpha_wb, g.horizon, g.d_filter_n) == (1.0, pytest.approx(2 * PI / 100), 3, 100.0)
    assert tr.dt == 0.01 and tr.n_agents == 3
    # v_r = 42; omega_r = 0.05 sin(0.23 t) for t > 25 s, else 0
    np.testing.assert_allclose(tr.v_r([0.0, 100.0]), [42.0, 42.0])
    np.testing.assert_allclose(tr.omega_r([10.0, 25.0, 30.0]), [0.0, 0.0, 0.05 * math.sin(6.9)])
    co = load_scenario("paper-collision")
    assert co.formation.swaps[0].t == 150.0 and co.formation.swaps[0].agents == (1, 3)
    np.testing.assert_allclose(co.omega_r([30.0, 200.0]), [0.0, 0.0])
    np.testing.assert_allclose(co.thetas_at(149.99), [5 * PI / 4, PI / 2, -PI / 4])
    np.testing.assert_allclose(co.thetas_at(150.0), [-PI / 4, PI / 2, 5 * PI / 4])
    np.testing.assert_allclose(co.thetas_at(np.array([0.0, 200.0]))[:, 0], [5 * PI / 4, -PI / 4])
    zh = load_scenario("zhang")
    assert (zh.formation.r_r, zh.formation.r_d, zh.formation.r_c) == (150.0, 60.0, 300.0)
    np.testing.assert_allclose(zh.formation.thetas, [7 * PI / 6, PI / 2, -PI / 6])
    assert (zh.guidance.kp_v, zh.guidance.ki_v, zh.guidance.kp_w, zh.guidance.ki_w) == (0.02, 0.00015, 0.2, 1.0)
    assert zh.reference.psi0 == pytest.approx(PI / 4)
    # 2 m/s, ramp to 10 over 350-370 s, to 12 over 450-460 s; omega_r = -0.1 over 250-267 s
    np.testing.assert_allclose(zh.v_r([100.0, 360.0, 400.0, 455.0, 800.0]), [2.0, 6.0, 10.0, 11.0, 12.0])
    np.testing.assert_allclose(zh.omega_r([249.99, 250.0, 266.99, 267.0]), [0.0, -0.1, -0.1, 0.0])
    for s in (tr, co, zh):                     # every shipped file keeps the fleet inside r_c and apart
        p = s.fleet.positions
        d = np.linalg.norm(p[:, None] - p[None], axis=-1)[np.triu_indices(3, 1)]
        assert np.all(d > s.formation.r_p) and np.all(d < s.formation.r_c)


def test_load_by_path_and_override(tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text((resources.files("agent") / "scenarios" / "zhang.toml").read_text())
    assert load_scenario(p).name == "zhang" and load_scenario(str(p)).duration == 800.0
    s = load_scenario("paper-tracking").override({"guidance.method": "pid", "sensors.sigma_pos": 1.5})
    assert s.guidance.method == "pid" and s.sensors.sigma_pos == 1.5
    with pytest.raises(ScenarioError, match=r"^guidance\.method = 'fast': must be one of"):
        load_scenario("paper-tracking").override({"guidance.method": "fast"})


def _set(d, key, value):
    *head, last = key.split(".")
    for h in head:
        d = d.setdefault(h, {})
    if value is DELETE:
        del d[last]
    else:
        d[last] = value


DELETE = object()
BAD = [
    ("colour", "red", "unknown key"),
    ("guidance.kp_vv", 1.0, "unknown key"),
    ("reference.omega_sine.phase", 0.0, "unknown key"),
    ("duration", "long", "expected a number"),
    ("guidance.kp_v", True, "expected a number"),
    ("formation.r_p", -5.0, "must be > 0"),
    ("guidance.ki_w", -1.0, "must be >= 0"),
    ("guidance.method", "magic", "must be one of"),
    ("guidance.horizon", 2.5, "expected an integer"),
    ("network.loss", 1.5, "must be in [0, 1]"),
    ("sensors.rate", 0.0, "must be > 0"),
    ("formation.thetas", [0.0, 1.0], None),                       # then fleet.positions has 3 rows
    ("fleet.speeds", [42.0, 42.0], "expected 3 entries"),
    ("fleet.positions", [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]], "expected 3 entries"),
    ("reference.v_r", [[0.0, 42.0], [10.0, 40.0], [5.0, 30.0]], "non-decreasing"),
    ("reference.pos0", [0.0, 0.0], "expected 3 entries"),
    ("formation.swaps", [{"t": 1.0, "agents": [1, 4]}], "expected two different agents"),
    ("guidance_dt", 0.015, "whole multiple of dt"),
    ("guidance.decision_period", 0.01, "must be >= guidance_dt"),
    ("airframe.v_max", 20.0, "must exceed v_min"),
    ("airframe.model", 3, "expected a non-empty string"),   # the name: simplant.airframes checks it
    ("airframe.params", {"tau_v": [1, 2]}, "expected a number, boolean or string"),
    ("fleet.altitude", 120.0, "must equal the reference altitude"),
    ("formation.r_c", 10.0, "must exceed r_r"),
    ("guidance.kp_v", DELETE, "missing (required)"),
]


@pytest.mark.parametrize("key,value,why", BAD, ids=[b[0] for b in BAD])
def test_bad_key_or_value_gives_one_line_error_naming_it(key, value, why):
    d = copy.deepcopy(raw())
    _set(d, key, value)
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d)
    msg = str(ei.value)
    assert "\n" not in msg
    if key == "formation.thetas":                  # 2 places: the fleet's 3 rows are what is wrong
        assert msg.startswith("fleet.positions = ") and "expected 2 entries" in msg
        return
    assert msg.startswith(key), msg
    assert why in msg, msg
    if value is not DELETE and not isinstance(value, (list, dict)):
        assert repr(value) in msg or repr(float(value)) in msg, msg


def test_element_errors_name_the_element_and_file_errors_name_the_file(tmp_path):
    d = copy.deepcopy(raw())
    d["fleet"]["headings"] = [0.0, "north", 0.0]
    with pytest.raises(ScenarioError, match=r"^fleet\.headings\[1\] = 'north': expected a number$"):
        scenario_from_dict(d)
    p = tmp_path / "broken.toml"
    p.write_text("name = \n")
    with pytest.raises(ScenarioError, match="broken.toml: not valid TOML"):
        load_scenario(p)
    with pytest.raises(ScenarioError, match="no such shipped scenario"):
        load_scenario("paper-tracknig")


# ------------------------------------------------------------------------------ reference
def test_reference_rk4_matches_the_circle_and_the_line():
    # constant v, omega: N = (v/w) sin(w t), E = (v/w)(1 - cos(w t)), psi = w t
    d = copy.deepcopy(raw("paper-tracking"))
    d["reference"]["omega_r"] = [[0.0, 0.1]]
    del d["reference"]["omega_sine"]
    s = scenario_from_dict(d)
    t = np.arange(0.0, 60.0 + 1e-9, 0.5)
    ref = reference_trajectory(s, t)
    v, w = 42.0, 0.1
    np.testing.assert_allclose(ref.pos[:, 0], v / w * np.sin(w * t), atol=1e-6)
    np.testing.assert_allclose(ref.pos[:, 1], v / w * (1 - np.cos(w * t)), atol=1e-6)
    np.testing.assert_allclose(np.cos(ref.psi), np.cos(w * t), atol=1e-9)
    assert np.all(ref.pos[:, 2] == -100.0) and np.all(np.abs(ref.psi) <= PI)
    # the batched one-step form gives the same numbers
    st = ReferenceState(np.array([[0.0, 0.0, -100.0], [5.0, 5.0, -100.0]]), np.zeros(2))
    for _ in range(50):
        st = reference_step(st, np.full(2, v), np.full(2, w), 0.01)
    one = reference_trajectory(s, np.array([0.0, 0.5]))
    np.testing.assert_allclose(st.pos[0], one.pos[1], atol=1e-12)
    np.testing.assert_allclose(st.pos[1] - [5.0, 5.0, 0.0], one.pos[1], atol=1e-12)      # translated copy
    # Sec. 5.2 reference: straight North at 42 m/s until the sine starts at 25 s
    tr = reference_trajectory(load_scenario("paper-tracking"), np.array([0.0, 25.0]))
    np.testing.assert_allclose(tr.pos[1], [42.0 * 25.0, 0.0, -100.0], atol=1e-9)
