"""docs/interfaces.md "To add X", tried for real: a new airframe through its one door.

A YF-22 variant with a slower airspeed hold, registered under a new name, is flown by the
in-process simulator from a scenario that names it. The files this took to add: this test only
(:data:`TOUCHED`). A module of its own would add one line to simplant/airframes.py's
``AIRFRAMES``; new compiled laws (not a variant) also their two branches in simplant/laws.py.
"""
from __future__ import annotations

from importlib import resources

import numpy as np
import pytest

from agent.scenario import load_scenario
from simplant.airframes import AIRFRAMES, LAWS, law_index, make_airframe, register_airframe
from simplant.yf22 import YF22
from tools.sim.engine import simulate

TOUCHED = ("tests/test_add_airframe.py",)   # the files adding the airframe touched


class SluggishYF22(YF22):
    """The YF-22 laws with a slow, weak airspeed hold (a heavier aircraft)."""
    name = "yf22-sluggish"
    DEFAULTS = {**YF22.DEFAULTS, "tau_v": 6.0, "a_max": 0.4}


@pytest.fixture
def sluggish(monkeypatch):
    monkeypatch.setitem(AIRFRAMES, "yf22-sluggish", None)     # removed again after the test
    register_airframe("yf22-sluggish", SluggishYF22)
    return load_scenario("paper-tracking").override({"airframe.model": "yf22-sluggish"})


def _max_accel(res) -> float:
    v = res.rec["v"][0]                                      # (Tr, N) every record_dt = 0.1 s
    return float(np.max(np.diff(v, axis=0)) / 0.1)


def test_a_registered_variant_flies_the_compiled_laws_with_its_own_parameters(sluggish):
    af = make_airframe(sluggish.airframe)
    assert isinstance(af, SluggishYF22) and af.params["a_max"] == 0.4
    assert law_index(af) == LAWS.index("yf22")               # the loop's compiled YF-22 law, no new branch
    assert af.params_record["tau_v"][0] == 6.0
    slow = simulate(sluggish, method="pid", duration=20.0)
    base = simulate(load_scenario("paper-tracking"), method="pid", duration=20.0)
    assert _max_accel(base) > 0.6                            # the YF-22 catches up at ~0.8 m/s^2 (a_max 4)
    assert _max_accel(slow) <= 0.4 + 1e-3                    # the variant never beyond its own a_max
    assert np.all(np.isfinite(slow.e)) and not np.allclose(slow.e, base.e)


def test_an_unknown_airframe_is_one_line_naming_airframe_model(tmp_path, capsys):
    from tools.sim.cli import main

    with pytest.raises(ValueError, match=r"^airframe.model = 'cessna': unknown airframe \(known: .*yf22"):
        simulate(load_scenario("paper-tracking").override({"airframe.model": "cessna"}), duration=0.1)
    path = tmp_path / "cessna.toml"
    text = (resources.files("agent") / "scenarios" / "paper-tracking.toml").read_text()
    path.write_text(text.replace('model = "yf22"', 'model = "cessna"'))
    assert main([str(path), "--duration", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "airframe.model = 'cessna'" in err, err
