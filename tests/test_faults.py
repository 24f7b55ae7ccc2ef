"""Fault tests: kill / restart an agent, restart the world (lockstep, loopback, on-place start).

Each flight is started with tools/fleet_launch's ``Launch`` (same processes and arguments as
``fleet-launch --lockstep``), driven by hand (kill, restart), bounded in wall time, and every
process it started is checked gone at the end. The world's lockstep barrier drops a dead agent
after ``--barrier-timeout`` wall seconds (simplant/world.py), so the others keep flying.
"""
from __future__ import annotations

import csv
import json
import os
import signal
import time
from pathlib import Path

import numpy as np

from tools import fleet_launch
from tools.launch import procs
from tools.launch.scaled import on_place_scenario

os.environ["OMP_NUM_THREADS"] = "1"
R_D = 7.0


class Flight:
    def __init__(self, tmp: Path, duration: float, scenario: str = "paper-collision"):
        from agent.scenario import load_scenario
        path = on_place_scenario(scenario, tmp / f"{scenario}_on_place.toml")
        self.out = tmp / "run"
        a = fleet_launch.build_parser().parse_args(
            ["--n", "3", "--scenario", str(path), "--lockstep", "--duration", str(duration), "--free-ports",
             "--quiet", "--no-figures", "--out", str(self.out), "--barrier-timeout", "1"])
        (self.out / "agents").mkdir(parents=True, exist_ok=True)
        self.L = fleet_launch.Launch(a, load_scenario(str(path)), str(path), self.out)
        self.extra: list = []
        # a bound, not an expectation: ~30 s here idle, 2-4x that beside busy neighbours
        self.deadline = time.monotonic() + 400

    def __enter__(self):
        self.L.start()
        return self

    def __exit__(self, *exc):
        self.L.stop()
        procs.stop_all(self.extra, grace=3)
        for c in self.L.children + self.extra:
            assert not procs.alive(c.pid), f"{c.name} (pid {c.pid}) left behind"

    @property
    def gcs(self):
        return self.L.gcs

    def until(self, cond, what: str) -> None:
        while True:
            self.gcs.poll()
            if cond():
                return
            assert time.monotonic() < self.deadline, f"timed out waiting for {what}"
            time.sleep(0.01)

    def until_t(self, t: float) -> None:
        self.until(lambda: self.gcs.sim_time() >= t, f"sim time {t}")

    def errors(self) -> np.ndarray:
        return self.L._live_errors(self.gcs.sim_time())

    def restart(self, child: procs.Child, name: str, *extra: str, duration: float | None = None) -> procs.Child:
        argv = list(child.argv)
        if duration is not None:                 # the same command with another --duration
            argv[argv.index("--duration") + 1] = repr(float(duration))
        if "--barrier-timeout" in argv and name.startswith("world"):
            argv[argv.index("--barrier-timeout") + 1] = "5"
        c = procs.Child(name, [*argv, *extra], self.out)
        self.extra.append(c)
        return c


def agent_rows(out: Path, sysid: int) -> dict:
    with open(out / "agents" / f"agent{sysid}.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in ("t", "n_peers", "e_d")}


def test_kill_and_restart_an_agent(tmp_path):
    # 300 s of flight: however long the restart takes in wall time (the world flies on without
    # the dead agent), the flight is still on when the restarted agent has flown 12 s; the test
    # then stops the world (its summary is written on SIGTERM) instead of waiting for its end
    with Flight(tmp_path, 300.0) as fl:
        fl.until_t(4.0)
        os.killpg(fl.L.agents[1].pid, signal.SIGKILL)          # agent 2 dies without a word
        t_kill = fl.gcs.sim_time()
        w0 = time.monotonic()
        fl.until_t(t_kill + 2.5)                                 # the barrier drops it, time goes on
        assert time.monotonic() - w0 < 60                        # (a stall would be forever)
        assert fl.gcs.mode[1] == "CRUISE" and fl.gcs.failsafe_text[1], (fl.gcs.mode, fl.gcs.failsafe_text)
        assert fl.gcs.mode[0] == fl.gcs.mode[2] == "GUIDED"
        e_failsafe = fl.errors()
        # its vehicle shows CRUISE (failsafe): the restarted agent must ask for GUIDED itself
        new = fl.restart(fl.L.agents[1], "agent2-restart", "--set-mode")
        assert procs.wait_for_text(new, "up:", 90), new.stderr_text()
        fl.until(lambda: "resynchronised: joining" in new.stderr_text(), "the restarted agent joining")
        import re
        t_join = float(re.search(r"joining a flight in progress at t = ([0-9.]+) s", new.stderr_text()).group(1))
        fl.until_t(t_join + 12.0)     # its first step loads the compiled core: up to 3.4 s of flight under the suite's load
        assert fl.gcs.mode == ["GUIDED"] * 3, fl.gcs.mode
        e_after = fl.errors()
        assert e_after[1] <= R_D, (e_failsafe, e_after)
        assert fl.gcs.min_sep > 3.0, fl.gcs.min_sep
        procs.stop_all([fl.L.world], grace=10)
        assert fl.L.world.p.returncode == 0, fl.L.world.stderr_text()
    world = json.loads((fl.out / "world.out").read_text().strip().splitlines()[-1])
    assert world["barrier_drops"] >= 1 and world["barrier_rejoins"] >= 1 and world["barrier_dropped"] == []
    assert world["vehicles"][1]["failsafe_events"] >= 1
    assert world["vehicles"][0]["failsafe_events"] == world["vehicles"][2]["failsafe_events"] == 0
    t_back = agent_rows(fl.out, 2)["t"][0]   # the restarted agent's first setpoint (its new log)
    assert t_join <= t_back < t_join + 6.0    # 0.3-3.4 s measured on 2 cores (the flake of two stops: 3.34 s)
    for sid in (1, 3):     # agent 2's radio went silent, then came back; its aircraft stayed heard
        r = agent_rows(fl.out, sid)   # through its ADS-B (2 Hz): in N_i only within stale_after (0.2 s)
        gone = (r["t"] > t_kill + 0.5) & (r["t"] < t_join - 0.5)   # of each report, 11 steps in 25
        back = r["t"] > t_back + 0.5
        assert gone.any() and set(np.unique(r["n_peers"][gone])) == {1, 2}, sid
        assert 0.35 < np.mean(r["n_peers"][gone] == 2) < 0.55, (sid, np.mean(r["n_peers"][gone] == 2))
        assert back.any() and (r["n_peers"][back] == 2).all(), sid
    print(f"\nkill at {t_kill:.2f} s, join at {t_join:.2f} s, streaming at {t_back:.2f} s; error at restart {np.round(e_failsafe, 2)}, "
          f"8 s after {np.round(e_after, 2)}; min separation {fl.gcs.min_sep:.2f} m")


def test_world_restart_agents_reconnect(tmp_path):
    # the first world would fly 300 s: this test stops it (at t >= 5 s, whenever it sees that:
    # on a loaded machine it may see it late), so it never reaches its end (where its vehicles
    # would power off and the agents leave); the restarted one flies 12 s
    with Flight(tmp_path, 300.0) as fl:
        fl.until_t(5.0)
        old = fl.L.world
        procs.stop_all([old], grace=10)
        assert old.p.returncode == 0
        new = fl.restart(old, "world2", duration=12.0)   # (its barrier waits 5 s: the agents first
        #     follow the new source, then confirm its clock reset on the repeats of t = 0)
        fl.L.world = new
        fl.gcs.failsafe_text = [False] * 3
        fl.until(lambda: (fl.gcs.t_ms < 4000).all(), "the new world's clock")
        fl.until_t(6.0)
        assert fl.gcs.mode == ["GUIDED"] * 3 and not any(fl.gcs.failsafe_text), fl.gcs.mode
        assert (fl.errors() <= R_D).all(), fl.errors()
        fl.until(lambda: new.poll() is not None, "the new world's end")
        assert new.p.returncode == 0, new.stderr_text()
    world = json.loads((fl.out / "world2.out").read_text().strip().splitlines()[-1])
    assert world["periods"] == 600 and world["barrier_drops"] == 0
    assert all(v["failsafe_events"] == 0 for v in world["vehicles"])
    for c in fl.L.agents:
        assert "resynchronised: vehicle clock reset" in c.stderr_text(), c.stderr_text()[-500:]
    for sid in (1, 2, 3):
        info = json.loads((fl.out / "agents" / f"agent{sid}.json").read_text())
        assert len(info["resyncs"]) == 1 and info["exit_code"] == 0
        r = agent_rows(fl.out, sid)
        k = int(np.argmax(np.diff(r["t"]) < 0)) + 1            # first row of the new clock
        assert r["t"][k] == 0.0 and (np.diff(r["t"][k:]) > 0).all() and r["t"][-1] >= 11.9
