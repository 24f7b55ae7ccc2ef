"""Helpers shared by the agent tests: an in-process AgentProcess (``pump``) and lockstep SITL
fleets of real processes compared with the in-process simulator."""
from __future__ import annotations

import csv
import select
import time
from pathlib import Path

import numpy as np

from tools.launch import procs

ENV = {"OMP_NUM_THREADS": "1"}


def pump(proc, wait: float = 0.2) -> None:
    """Let the agent read what is waiting on its vehicle socket (up to ``wait`` s)."""
    deadline = time.monotonic() + wait
    while time.monotonic() < deadline:
        r, _, _ = select.select([proc.vehicle.fileno()], [], [], 0.02)
        if not r:
            return
        proc._on_vehicle()


def start_fleet(tmp: Path, n: int, lockstep: bool, duration: float, extra_agent=(), gcs=None,
                scenario: str | Path | None = None, extra_world=(), agent_env: dict | None = None):
    """N uav-agent processes (up and listening), then the world; returns (world, agents, ports).
    ``agent_env``: extra environment of the agents only."""
    ports = procs.pick_ports(n, defaults=False)
    scn = ["--scenario", str(scenario)] if scenario is not None else []
    agents = []
    for i in range(n):
        agents.append(procs.Child(f"agent{i + 1}", procs.python_module(
            "agent.cli", "--connect", f"udpin:127.0.0.1:{ports['vehicles'][i]}", "--sysid", str(i + 1),
            "--peer-radio", f"127.0.0.1:{ports['radio']}", "--log", str(tmp / "agents"),
            "--silence-timeout", "3", "--startup-timeout", "60", *(["--lockstep"] if lockstep else []),
            *scn, *extra_agent), tmp, env={**ENV, **(agent_env or {})}))
    for c in agents:
        assert procs.wait_for_text(c, "up:", 60), c.stderr_text()
    wargv = ["--n", str(n), "--base-port", str(ports["base"]), "--radio-port", str(ports["radio"]),
             "--duration", str(duration), "--json", "--tlog-dir", str(tmp / "tlog"), *scn, *extra_world]
    if lockstep:
        wargv.append("--lockstep")
    if gcs is not None:
        wargv += ["--gcs", f"udpout:127.0.0.1:{gcs}"]
    world = procs.Child("world", procs.python_module("simplant.world_cli", *wargv), tmp, env=ENV)
    return world, agents, ports


def run_to_end(world, agents, world_timeout: float = 60) -> None:
    """Wait for the world to finish and the agents to leave on its silence; none left behind."""
    try:
        assert world.p.wait(timeout=world_timeout) == 0, world.stderr_text()
        for c in agents:                     # they leave on the world's silence (3 s)
            assert c.p.wait(timeout=15) == 0, c.stderr_text()
    finally:
        procs.stop_all([world, *agents], grace=2)
    assert_all_gone([world, *agents])


def assert_all_gone(children):
    for c in children:
        assert c.p.poll() is not None, f"{c.name} still running"
        assert not procs.alive(c.pid), f"{c.name} (pid {c.pid}) left behind"


def read_log(path: Path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def assert_agents_match_simulator(log_dir: Path, res, n: int, steps: int, ref: str = "pos",
                                  atol_pos: float = 0.03, z_match: float = 1.0) -> list[dict]:
    """Each agent's CSV against run 0 of the simulator ``res`` (recorded every guidance step):
    same guidance times, its position estimate within ``atol_pos`` of ``res.rec[ref]`` (the
    degE7 / mm quantisation of GLOBAL_POSITION_INT and its effect on the commands), the same
    z and s_s at every step (at least a fraction ``z_match`` of them: the safe method flies no
    policy, so Algorithm 1's z only reports, and the quantisation flips it on a boundary), e_d
    within 3 cm. Returns the logs for further checks."""
    logs = []
    for i in range(n):
        log = read_log(log_dir / f"agent{i + 1}.csv")
        k = log["t"].size
        assert k == steps
        np.testing.assert_allclose(log["t"], res.gt[:k], rtol=0, atol=1e-12)
        est = np.stack([log["north"], log["east"], log["down"]], axis=1)
        err = np.linalg.norm(est - res.rec[ref][0, :k, i], axis=1)
        assert err.max() < atol_pos, (i, err.max())
        assert np.mean(log["z"].astype(int) == res.z[0, :k, i]) >= z_match, i
        assert np.mean(log["s_s"].astype(int) == res.s_s[0, :k, i]) >= z_match, i
        np.testing.assert_allclose(log["e_d"], res.e_d[0, :k, i], atol=0.03)
        log["est"] = est
        logs.append(log)
    return logs
