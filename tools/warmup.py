"""Build the compiled core once, before processes that need it start (agent/jit.py).

numba keeps compiled code on disk, keyed by the core's sources; a fresh install or an edited
tree has none, and then every process compiles for itself (~20 s on this machine's cores).
:func:`warm_up` compiles, in the calling process, every kernel an agent, the world and the
in-process simulator call, so the processes fleet-launch (or a test session) starts next load
them from the cache in well under a second.
"""
from __future__ import annotations

import sys
import time

import numpy as np


def warm_up(verbose: bool = False) -> float:
    """Compile or load every kernel (module docstring); returns the seconds it took."""
    t0 = time.perf_counter()
    from agent.runner import GuidanceRunner
    from agent.scenario import load_scenario
    from simplant.airframes import LAWS, make_airframe
    from simplant.sensors import Sensors
    from tools.sim.engine import simulate

    scn = load_scenario("paper-collision")
    GuidanceRunner(scn, 0)                                   # the agent's kernel (compiled in __init__)
    from agent.geo import DEFAULT_HOME, geodetic_to_ned, mavlink_to_ned, ned_to_mavlink
    fix = ned_to_mavlink(np.zeros((2, 3)), DEFAULT_HOME)     # the world's fixes, the agents' positions
    mavlink_to_ned(*fix[:3], DEFAULT_HOME)
    geodetic_to_ned(DEFAULT_HOME[0], DEFAULT_HOME[1], DEFAULT_HOME[2], DEFAULT_HOME)
    for model in LAWS:                                       # the world's plant calls
        af = make_airframe(model)
        X = af.init_state(np.zeros((2, 3)), np.zeros(2), np.full(2, 0.5 * (af.v_min + af.v_max)))
        U = np.tile([af.v_min, 0.1, 100.0], (2, 1))
        af.outputs(af.step(X, U, 0.01))
        af.derivatives(X, U)
    Sensors(0.5, 0.01).measure(np.random.default_rng(0), 0.0, np.zeros((2, 3)), np.zeros(2))
    Sensors(0.5, 0.01, nav_filter="complementary").measure(np.random.default_rng(0), 0.0, np.zeros((2, 3)),
                                                           np.zeros(2))
    simulate(scn, duration=0.1)                              # the simulator's loop
    from agent.traffic import ROW, intruder_states, turn_rate
    turn_rate(40.0, 0.0, 0.0, 40.0, 1.0, 1.0)                # the peer table's ADS-B turn rate
    intruder_states(np.zeros((1, ROW)), np.zeros(1))         # the world's intruders
    from agent.scenario_specs import WindSpec
    from simplant.wind import drift_rows, gust_rows, turbulence
    air = turbulence(WindSpec(10.0, 0.0, "light", 20.0), 2, 42.0, 100.0, 0.02, np.zeros((1, 15)), rows_per_run=2)
    gust_rows(air, np.zeros(2), np.zeros((1, 15)), np.zeros((2, 3)))   # the world's gusts
    drift_rows(np.zeros((2, 7)), np.zeros((2, 3)), 0.01, 1, np.zeros((1, 2, 3)))
    took = time.perf_counter() - t0
    if verbose and took > 3.0:
        print(f"compiled the guidance core and the plant in {took:.0f} s (once after an install or an "
              f"edit; cached in {numba_cache_dir()})", file=sys.stderr, flush=True)
    return took


def numba_cache_dir() -> str:
    import numba

    import agent.jit  # noqa: F401  (sets the cache directory)
    return numba.config.CACHE_DIR
