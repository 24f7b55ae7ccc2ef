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
