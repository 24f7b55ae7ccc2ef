"""bench/bench_anchors.py as docs/safety.md runs it (tiny sizes: the figures are not checked,
the layouts and the JSON object are; a speed is never a test)."""
from __future__ import annotations

import importlib.util
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

BENCH = Path(__file__).resolve().parents[1] / "bench" / "bench_anchors.py"


def _bench():
    spec = importlib.util.spec_from_file_location("bench_anchors", BENCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_layouts_are_the_ones_the_docs_describe():
    """Random: no two agents closer than two safety distances, speed 42 m/s; circle: neighbours
    two safety distances apart, each flying at the centre (the antipode) at 42 m/s."""
    ba = _bench()
    for n in (10, 50):
        pos, vel = ba.layout("random", n, 7.5, seed=3)
        d = np.hypot(*(pos[:, None, :] - pos[None, :, :]).transpose(2, 0, 1))
        assert d[~np.eye(n, dtype=bool)].min() >= 15.0
        np.testing.assert_allclose(np.hypot(vel[:, 0], vel[:, 1]), 42.0)
        pos, vel = ba.layout("circle", n, 7.5)
        arc = np.hypot(*(pos - np.roll(pos, 1, axis=0)).T)
        assert np.all(np.abs(arc - 15.0) < 15.0 * (math.pi / n) ** 2)      # chord of a 15 m arc
        np.testing.assert_allclose(vel / 42.0, -pos / np.hypot(*pos.T)[:, None], atol=1e-12)


def test_bench_prints_one_json_object_with_every_figure():
    """``python3 bench/bench_anchors.py --json`` (the docs' command, tiny sizes): one JSON object
    with the four layouts for both methods (RVO2's null with a note when pyrvo is absent), the
    JSBSim pair, and the worst cases with every constraint binding."""
    env = {**os.environ, "PYTHONPATH": str(BENCH.parents[1]), "OMP_NUM_THREADS": "1"}
    run = subprocess.run([sys.executable, str(BENCH), "--repeat", "1", "--steps", "2", "--calls", "10",
                          "--seconds", "0.1", "--json"], capture_output=True, text=True, env=env, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    out = json.loads(run.stdout)
    keys = {"N10_random", "N10_circle", "N50_random", "N50_circle"}
    assert set(out["filter"]) == keys and all(v > 0 for v in out["filter"].values())
    assert set(out["rvo2"]) == keys
    assert all(v is None for v in out["rvo2"].values()) == ("rvo2" in out["notes"])
    assert {"bare_s", "ours_s"} <= set(out["jsbsim"])
    assert [w["peers"] for w in out["filter_worst"]] == [9, 49]
    assert [w["binding"] for w in out["filter_worst"]] == [9, 49]          # every constraint binds
    assert out["filter_binding_agents"]["N50_circle"] == 50
