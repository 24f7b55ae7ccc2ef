"""uav-agent as a process: bad options, lockstep SITL == in-process simulator, failsafe on kill.

Loopback only, free ports picked at runtime, every child in its own process group and bounded
in time; each test checks that no process it started is left.
"""
from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from agent import cli
from tools.launch import procs

ENV = {"OMP_NUM_THREADS": "1"}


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
def start_fleet(tmp: Path, n: int, lockstep: bool, duration: float, extra_agent=(), gcs=None):
    ports = procs.pick_ports(n, defaults=False)
    agents = []
    for i in range(n):
        agents.append(procs.Child(f"agent{i + 1}", procs.python_module(
            "agent.cli", "--connect", f"udpin:127.0.0.1:{ports['vehicles'][i]}", "--sysid", str(i + 1),
            "--peer-radio", f"127.0.0.1:{ports['radio']}", "--log", str(tmp / "agents"),
            "--silence-timeout", "3", "--startup-timeout", "60", *(["--lockstep"] if lockstep else []),
            *extra_agent), tmp, env=ENV))
    for c in agents:
        assert procs.wait_for_text(c, "up:", 60), c.stderr_text()
    wargv = ["--n", str(n), "--base-port", str(ports["base"]), "--radio-port", str(ports["radio"]),
             "--duration", str(duration), "--json", "--tlog-dir", str(tmp / "tlog")]
    if lockstep:
        wargv.append("--lockstep")
    if gcs is not None:
        wargv += ["--gcs", f"udpout:127.0.0.1:{gcs}"]
    world = procs.Child("world", procs.python_module("simplant.world_cli", *wargv), tmp, env=ENV)
    return world, agents, ports


def assert_all_gone(children):
    for c in children:
        assert c.p.poll() is not None, f"{c.name} still running"
        assert not procs.alive(c.pid), f"{c.name} (pid {c.pid}) left behind"


def read_log(path: Path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


# ---------------------------------------------------------------- lockstep equals the simulator
def test_lockstep_sitl_matches_in_process_simulator(tmp_path):
    from tools.sim.engine import simulate
    duration = 12.0
    world, agents, _ = start_fleet(tmp_path, 3, True, duration)
    try:
        assert world.p.wait(timeout=50) == 0, world.stderr_text()
        for c in agents:                     # they leave on the world's silence (3 s)
            assert c.p.wait(timeout=15) == 0, c.stderr_text()
    finally:
        procs.stop_all([world, *agents], grace=2)
    assert_all_gone([world, *agents])
    summary = json.loads((tmp_path / "world.out").read_text().strip().splitlines()[-1])
    assert summary["periods"] == 600 and summary["radio"]["relayed"] == 3 * 2 * 600

    res = simulate("paper-collision", duration=duration, record_dt=0.02)
    for i in range(3):
        log = read_log(tmp_path / "agents" / f"agent{i + 1}.csv")
        k = log["t"].size
        assert k == 600
        np.testing.assert_allclose(log["t"], res.gt[:k], rtol=0, atol=1e-12)
        pos = np.stack([log["north"], log["east"], log["down"]], axis=1)
        # the agent's estimate is the vehicle's GLOBAL_POSITION_INT: degE7 / mm, ~1 cm steps
        err = np.linalg.norm(pos - res.rec["pos"][0, :k, i], axis=1)
        assert err.max() < 0.03, (i, err.max())
        assert np.array_equal(log["z"].astype(int), res.z[0, :k, i]), i
        assert np.array_equal(log["s_s"].astype(int), res.s_s[0, :k, i]), i
        np.testing.assert_allclose(log["e_d"], res.e_d[0, :k, i], atol=0.03)
        # the turn command follows the simulator's to the quantisation's effect on the D term
        np.testing.assert_allclose(log["omega_cmd"], res.rec["omega_cmd"][0, :k, i], atol=0.05)
        assert (log["n_peers"][1:] == 2).all()          # every peer heard from step 1 on
        info = json.loads((tmp_path / "agents" / f"agent{i + 1}.json").read_text())
        assert info["peers"]["accepted"] == 2 * (k - 1) and info["exit_code"] == 0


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
