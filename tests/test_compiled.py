"""The compiled core (agent/jit.py): the same source run as plain Python gives the same flight,
and the on-disk cache follows every source file of the core."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from agent import jit
from tools.sim.engine import simulate

REPO = Path(__file__).resolve().parents[1]
FIELDS = ("e", "d", "z", "s_s", "e_d", "action", "mode")


def _flight(method: str):
    """The swap of Sec. 5.3 from the formation (tests/test_simulator.py ``quick``): the policy
    or the heuristic takes over within the first seconds."""
    from tests.test_simulator import quick

    scn = quick(duration=4.0, **{"network.loss": 0.1, "sensors.rate": 10.0})
    return simulate(scn, method=method, runs=2, sigma_pos=[0.0, 0.8], seed=7)


def test_interpreted_source_flies_the_same_flight(tmp_path):
    """NUMBA_DISABLE_JIT=1 runs every kernel as plain Python: the flight (hybrid and heuristic,
    noise, loss, 10 Hz fixes) must be the compiled one's, element for element."""
    code = ("import sys, numpy as np\n"
            f"sys.path.insert(0, {str(REPO)!r})\n"
            "from tests.test_compiled import _flight, FIELDS\n"
            "for m in ('hybrid', 'heuristic'):\n"
            "    r = _flight(m)\n"
            f"    np.savez({str(tmp_path)!r} + '/' + m + '.npz', **{{f: getattr(r, f) for f in FIELDS}},"
            " pos=r.rec['pos'], vc=r.rec['v_cmd'])\n")
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    subprocess.run([sys.executable, "-c", code], check=True, env=env, cwd=REPO, timeout=600)
    for m in ("hybrid", "heuristic"):
        r = _flight(m)
        py = np.load(tmp_path / f"{m}.npz")
        for f in FIELDS:
            np.testing.assert_array_equal(py[f], getattr(r, f), err_msg=f"{m}: {f}")
        np.testing.assert_array_equal(py["pos"], r.rec["pos"])
        np.testing.assert_array_equal(py["vc"], r.rec["v_cmd"])
        assert np.any(r.mode == (1 if m == "hybrid" else 2))     # the policy / heuristic flew


def test_cache_key_follows_every_core_source(tmp_path):
    for pkg in ("agent", "simplant", "tools"):
        shutil.copytree(REPO / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    assert jit._package_dir("tools.sim") == REPO / "tools" / "sim"     # found by package name
    dirs = {pkg: tmp_path.joinpath(*pkg.split(".")) for pkg in jit.SOURCES}
    assert jit.source_key(dirs) == jit.source_key()        # the copy hashes as the tree does
    k0 = jit.source_key(dirs)
    assert len(k0) == 16
    for rel in ("agent/pid.py", "agent/safe/barrier.py", "simplant/yf22.py", "tools/sim/network.py"):
        f = tmp_path / rel
        f.write_text(f.read_text() + "\n# edited\n")
        k1 = jit.source_key(dirs)
        assert k1 != k0, rel
        k0 = k1


def test_old_caches_are_pruned(tmp_path):
    cur = tmp_path / "numba-current"
    cur.mkdir()
    for i in range(jit.KEEP + 3):
        d = tmp_path / f"numba-old{i}"
        d.mkdir()
        os.utime(d, (1000 + i, 1000 + i))
    (tmp_path / "other").mkdir()
    jit._prune(str(cur))
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == sorted(["numba-current", "other"] + [f"numba-old{i}" for i in range(3, jit.KEEP + 3)])


def test_the_loops_per_step_kernels_borrow_their_tuples():
    """The kernels the simulator's loop calls every step with whole named tuples of arrays are
    compiled without reference counting (agent/jit.py ``borrowed``): one that allocates fails to
    compile instead of running, and one that only reads computes as usual."""
    import pytest

    if not jit.CAN_BORROW:
        pytest.skip("this numba has no _nrt option")
    from agent.guidance import guidance_kernel
    from agent.inputs import fill_input
    from simplant.laws import plant_fly, plant_outputs
    from simplant.sensors import measure_batch
    from simplant.wind import drift_rows, gust_rows
    from tools.sim import loop, network

    kernels = (guidance_kernel, fill_input, plant_fly, plant_outputs, measure_batch, drift_rows, gust_rows,
               loop.fill_inputs, loop.record_step, loop.autopilot_rows, network.deliver, network.view,
               network.send, network.adsb, network.traffic_adsb)
    assert [k.__name__ for k in kernels if k.targetoptions.get("_nrt") is not False] == []

    def allocates(n):
        a = np.empty(n)
        a[0] = 1.0
        return a[0]

    def total(a):
        s = 0.0
        for x in a:
            s += x
        return s

    assert jit.njit(allocates, cache=False)(3) == 1.0
    with pytest.raises(Exception, match="nopython"):       # no reference counting: no array may be made
        jit.njit(allocates, borrowed=True, cache=False)(3)
    assert jit.njit(total, borrowed=True, cache=False)(np.arange(5.0)) == 10.0
