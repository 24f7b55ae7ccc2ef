"""uav-agent as a process: bad options, lockstep SITL == in-process simulator, failsafe on kill.

Loopback only, free ports picked at runtime, every child in its own process group and bounded
in time; each test checks that no process it started is left.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from agent import cli
from agent_helpers import ENV, assert_agents_match_simulator, assert_all_gone, read_log, run_to_end, start_fleet
from tools.launch import procs


# ---------------------------------------------------------------- options
@pytest.mark.parametrize("argv, needle", [
    (["--sysid", "0"], "--sysid: '0': must lie in 1..255"),
    (["--sysid", "4"], "--sysid 4"),
    (["--sysid", "1", "--connect", "bogus:1"], "--connect: 'bogus:1'"),
    (["--sysid", "1", "--connect", "udpin:0.0.0.0:99999"], "99999"),
    (["--sysid", "1", "--loss", "1.5"], "--loss: '1.5'"),
    (["--sysid", "1", "--delay", "5parsecs"], "--delay: cannot read '5parsecs'"),
    (["--sysid", "1", "--jitter", "-1ms"], "--jitter"),
    (["--sysid", "1", "--scenario", "no-such-scenario"], "--scenario 'no-such-scenario'"),
    (["--sysid", "1", "--method", "magic"], "--method"),
    (["--sysid", "1", "--peer-radio", "localhost"], "--peer-radio: 'localhost'"),
])
def test_bad_options_one_line_exit_2(argv, needle, capsys):
    with pytest.raises(SystemExit) as ei:
        cli.main(argv)
    assert ei.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("uav-agent: error:"), err
    assert needle in err, err


def test_console_script_bad_option():
    r = subprocess.run([sys.executable, "-m", "agent.cli", "--sysid", "1", "--loss", "2"],
                       capture_output=True, text=True, timeout=60, env={**os.environ, **ENV})
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--loss" in r.stderr


# ---------------------------------------------------------------- helpers
# ---------------------------------------------------------------- lockstep equals the simulator
@pytest.mark.parametrize("method", ["hybrid", "safe"])
def test_lockstep_sitl_matches_in_process_simulator(tmp_path, method):
    """The paper's pipeline exactly (z and s_s at every step); the safe default (velocities and
    advisory words over MAVLink) to the same positions and commands."""
    from tools.sim.engine import simulate
    duration = 12.0
    world, agents, _ = start_fleet(tmp_path, 3, True, duration, extra_agent=("--method", method))
    run_to_end(world, agents, world_timeout=50)
    summary = json.loads((tmp_path / "world.out").read_text().strip().splitlines()[-1])
    # every estimate relayed to both peers, and the advisory words (NAMED_VALUE_INT) of the
    # encounters of the fleet's convergence from its start with them
    assert summary["periods"] == 600 and summary["radio"]["relayed"] >= 3 * 2 * 600

    res = simulate("paper-collision", method=method, duration=duration, record_dt=0.02)
    # the agent's estimate is the vehicle's GLOBAL_POSITION_INT: degE7 / mm, ~1 cm steps; the
    # safe default's altitude command also reads its cm/s climb rate (the vertical barrier and
    # the join-up's climbs): 3.5 cm seen
    logs = assert_agents_match_simulator(tmp_path / "agents", res, 3, 600, ref="pos",
                                         atol_pos=0.03 if method == "hybrid" else 0.05,
                                         z_match=1.0 if method == "hybrid" else 0.99)
    for i, log in enumerate(logs):
        # the turn command follows the simulator's to the quantisation's effect on the D term
        # (safe: an advisory's onset or the QP's active set may flip one step on a boundary)
        close = np.abs(log["omega_cmd"] - res.rec["omega_cmd"][0, :600, i]) <= 0.05
        assert close.all() if method == "hybrid" else close.mean() >= 0.99, (i, np.flatnonzero(~close)[:10])
        assert (log["n_peers"][1:] == 2).all()          # every peer heard from step 1 on
        info = json.loads((tmp_path / "agents" / f"agent{i + 1}.json").read_text())
        assert info["peers"]["accepted"] == 2 * (600 - 1) and info["exit_code"] == 0


# ---------------------------------------------------------------- failsafe when an agent dies
def test_killing_an_agent_engages_its_vehicles_failsafe(tmp_path):
    from agent.geo import DEFAULT_HOME, geodetic_to_ned
    from tools.launch.gcs import GroundStation
    gport = procs.free_udp_port()
    gcs = GroundStation(gport, 3, lambda la, lo, al: np.asarray(
        geodetic_to_ned(la, lo, al, DEFAULT_HOME)).reshape(3))
    world, agents, _ = start_fleet(tmp_path, 3, False, 12.0, gcs=gport)
    children = [world, *agents]
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and gcs.sim_time() < 3.0:
            gcs.poll()
            time.sleep(0.02)
        assert gcs.sim_time() >= 3.0 and gcs.mode == ["GUIDED"] * 3, gcs.mode
        assert all(c.poll() is None for c in agents)
        os.killpg(agents[1].pid, signal.SIGKILL)        # agent 2 dies without a word
        t_kill = gcs.sim_time()
        while time.monotonic() < deadline and gcs.sim_time() < t_kill + 2.5:
            gcs.poll()
            time.sleep(0.02)
        assert gcs.sim_time() >= t_kill + 2.5
        assert gcs.mode[1] == "CRUISE" and gcs.failsafe_text[1], (gcs.mode, gcs.failsafe_text)
        assert gcs.mode[0] == gcs.mode[2] == "GUIDED" and not gcs.failsafe_text[0]
        for c in (agents[0], agents[2]):                 # SIGTERM: clean exit, logs flushed
            c.signal_group(signal.SIGTERM)
            assert c.p.wait(timeout=10) == 0, c.stderr_text()
    finally:
        procs.stop_all(children, grace=3)
        gcs.close()
    assert_all_gone(children)
    for i in (1, 3):
        log = read_log(tmp_path / "agents" / f"agent{i}.csv")
        assert log["t"].size > 100 and np.all(np.diff(log["t"]) > 0)
        assert json.loads((tmp_path / "agents" / f"agent{i}.json").read_text())["exit_code"] == 0
    assert (tmp_path / "agents" / "agent2.csv").exists()  # header written before the kill
