"""fleet-launch end to end (lockstep, impaired peer link) and its option errors."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from tools import fleet_launch
from tools.launch import procs
from tools.launch.scaled import on_place_scenario

ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


@pytest.mark.parametrize("argv, needle", [
    (["--n", "0"], "--n: '0': must be >= 1"),
    (["--loss", "x"], "--loss: cannot read 'x'"),
    (["--loss", "2"], "--loss: '2' must lie in [0, 1]"),
    (["--delay", "-5ms"], "--delay"),
    (["--duration", "0"], "--duration"),
    (["--scenario", "nope"], "--scenario 'nope'"),
    (["--method", "magic"], "--method"),
    (["--n", "64"], "--n 64"),                   # the safe guidance coordinates at most 63
    (["--fault", "kil:1@140"], "--fault: 'kil:1@140': expected KIND:AGENT@T"),
    (["--fault", "restart:2@10"], "agent 2 is not dead at t = 10 s"),
    (["--fault", "kill:4@10"], "faults[0].agent = 4"),
])
def test_bad_options_one_line_exit_2(argv, needle, capsys, tmp_path):
    with pytest.raises(SystemExit) as ei:
        fleet_launch.main([*argv, "--out", str(tmp_path / "run")])
    assert ei.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("fleet-launch: error:") and needle in err, err


def launch(args, tmp_path, timeout=180):      # a bound (~15 s idle), room for busy neighbours
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "tools.fleet_launch", *args, "--out", str(out), "--json",
                        "--quiet", "--free-ports", "--no-figures", "--wall-timeout", str(timeout - 10)],
                       capture_output=True, text=True, timeout=timeout, env=ENV)
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads(r.stdout.strip().splitlines()[-1])
    for name, pid in res["pids"].items():
        assert not procs.alive(pid), f"{name} (pid {pid}) left behind"
    return res, out


def test_lockstep_impaired_flight_holds_formation_no_collision(tmp_path):
    scn = on_place_scenario("paper-collision", tmp_path / "on_place.toml")
    res, out = launch(["--n", "3", "--loss", "0.1", "--delay", "5ms", "--lockstep", "--duration", "15",
                       "--scenario", str(scn)], tmp_path)
    assert res["failure"] is None and not res["interrupted"]
    assert res["samples"] == 750 and res["world"]["periods"] == 750
    assert res["formation_achieved"] and max(res["final_error"]) < 7.0
    assert not res["collision"] and res["mdba"] > 3.0
    for a in res["agents"]:
        imp = a["impairment"]
        assert imp["submitted"] == 750 and 0.05 < imp["lost"] / imp["submitted"] < 0.15
        assert a["peers"]["accepted"] > 0.8 * 2 * 749
    for p in ("truth.csv", "estimates.csv", "metrics.json", "agents/agent1.csv", "tlog/vehicle3.tlog"):
        assert (out / p).is_file() and (out / p).stat().st_size > 0, p
    assert len((out / "truth.csv").read_text().splitlines()) == 1 + 3 * 750


def test_paper_collision_default_start_short(tmp_path):
    res, out = launch(["--n", "3", "--loss", "0.1", "--delay", "5ms", "--lockstep", "--duration", "10"],
                      tmp_path)
    assert res["scenario"] == "paper-collision" and res["samples"] == 500
    assert not res["collision"] and res["mdba"] > 3.0
    e = np.loadtxt(out / "truth.csv", delimiter=",", skiprows=1, usecols=(0,))
    assert e.size == 1500
    m = res["metrics"]
    assert len(m["sse"][0]) == 3 and m["params"]["r_d"] == 7.0
    # converging: each final error is below its starting error (27-45 m: the scenario's start, docs/guidance.md)
    assert max(res["final_error"]) < 42.0


def test_ctrl_c_stops_everything_and_still_writes_the_summary(tmp_path):
    import signal
    import time
    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "tools.fleet_launch", "--n", "3", "--duration", "60",
                          "--out", str(out), "--json", "--free-ports", "--no-figures"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    try:
        deadline = time.monotonic() + 40
        while time.monotonic() < deadline and not (out / "tlog" / "vehicle1.tlog").exists():
            time.sleep(0.2)
        time.sleep(3.0)                                   # a few seconds of real-time flight
        p.send_signal(signal.SIGINT)
        stdout, stderr = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 130, stderr[-1500:]
    res = json.loads(stdout.strip().splitlines()[-1])
    assert res["interrupted"] and res["samples"] > 50
    for name, pid in res["pids"].items():
        assert not procs.alive(pid), f"{name} (pid {pid}) left behind"
    assert "t=" in stderr                                 # the live status line was shown


# ---------------------------------------------------------------- the README's command, figures included
README_CMD = ["--n", "3", "--loss", "0.1", "--delay", "5ms", "--lockstep"]     # README "Quick start"
FIGURES = ("trajectories.png", "altitude.png", "formation_error.png", "distances.png", "selecting_signal.png")


def _readme_run(tmp_path, extra, timeout):
    """``fleet-launch`` (the installed command) as the README gives it, run where a user would:
    its run folder lands under ./runs/ of the working directory."""
    exe = os.path.join(os.path.dirname(sys.executable), "fleet-launch")
    r = subprocess.run([exe, *README_CMD, *extra], capture_output=True, text=True, timeout=timeout,
                       env=ENV, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    runs = sorted((tmp_path / "runs").glob("fleet-*"))
    assert len(runs) == 1, runs
    return r, runs[0]


def _look_at_figures(run):
    """Each figure is a real picture: PNG, sized, not blank; the trajectories show every UAV."""
    import matplotlib.image as mpimg
    metrics = json.loads((run / "metrics.json").read_text())
    assert "figures_error" not in metrics, metrics.get("figures_error")
    assert sorted(os.path.basename(f) for f in metrics["figures"]) == sorted(FIGURES)
    for name in FIGURES:
        img = mpimg.imread(run / "figures" / name)
        h, w = img.shape[:2]
        assert h >= 400 and w >= 600, (name, img.shape)
        rgb = img[..., :3].reshape(-1, 3)
        assert rgb.std() > 0.05, f"{name} is blank"
        colours = {tuple(c) for c in (rgb * 20).round().astype(int).tolist()}
        assert len(colours) > 20, (name, len(colours))
    traj = mpimg.imread(run / "figures" / "trajectories.png")[..., :3]
    tab = [(0.122, 0.467, 0.706), (1.0, 0.498, 0.055), (0.173, 0.627, 0.173)]  # UAV 1-3 (C0, C1, C2)
    for c in tab:
        near = (abs(traj - np.array(c)) < 0.08).all(axis=-1).sum()
        assert near > 200, f"no trajectory drawn in colour {c}"


def test_readme_command_writes_its_figures(tmp_path):
    """The README's command, shortened to 10 s of simulated time (the full 300 s is the slow test
    below), figures on, as printed: a metrics table, the summary line and four figures."""
    r, run = _readme_run(tmp_path, ["--duration", "10"], timeout=120)
    assert "formation" in r.stdout and f"run folder {os.path.join('runs', run.name)}" in r.stdout
    assert "figures not written" not in r.stderr
    _look_at_figures(run)


@pytest.mark.slow
def test_readme_command_verbatim_full_mission(tmp_path):
    r, run = _readme_run(tmp_path, [], timeout=600)
    _look_at_figures(run)
    assert json.loads((run / "metrics.json").read_text())["samples"] == 15000


# ---------------------------------------------------------------- a second fleet on the same ports
@pytest.fixture
def foreign_world(tmp_path):
    """A simplant-world of 3 vehicles already flying (no agents) on a port block of its own."""
    ports = procs.pick_ports(3, defaults=False)
    w = procs.Child("foreign", procs.python_module(
        "simplant.world_cli", "--n", "3", "--base-port", str(ports["base"]), "--radio-port", str(ports["radio"])),
        tmp_path, env={"OMP_NUM_THREADS": "1"})
    import socket
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", ports["base"]))
    s.settimeout(30)
    try:
        s.recvfrom(65535)                 # it streams to vehicle 1's port: it is flying
    finally:
        s.close()
    yield ports, w
    procs.stop_all([w], grace=2)


def test_a_second_fleet_on_busy_ports_is_refused_naming_them(foreign_world, tmp_path):
    ports, w = foreign_world
    r = subprocess.run([sys.executable, "-m", "tools.fleet_launch", "--base-port", str(ports["base"]),
                        "--lockstep", "--duration", "2", "--out", str(tmp_path / "run"), "--quiet"],
                       capture_output=True, text=True, timeout=60, env=ENV)
    assert r.returncode == 2, r.stderr[-1500:]
    line = r.stderr.strip()
    assert line.count("\n") == 0 and line.startswith("fleet-launch: error: --base-port"), line
    for i in range(3):
        assert f"{ports['base'] + 10 * i}/udp (vehicle {i + 1}) already flown by pid {w.pid} (simplant-world)" in line
    assert not (tmp_path / "run" / "agents" / "agent1.csv").exists()        # nothing was started


def test_busy_default_ports_are_replaced_by_free_ones_and_said(foreign_world, monkeypatch):
    from tools.launch import ports as P
    fw, w = foreign_world
    monkeypatch.setattr(P, "DEFAULTS", {"base": fw["base"], "radio": fw["radio"], "gcs": procs.free_udp_port(),
                                        "tcp": P.tcp_block(3)})
    got, note = P.plan(3, None)
    assert got["base"] != fw["base"] and got["radio"] != fw["radio"]
    assert f"{fw['radio']}/udp (radio) held by pid {w.pid} (simplant-world)" in note
    assert f"{fw['base']}/udp (vehicle 1) already flown by pid {w.pid} (simplant-world)" in note
    assert f"using free ports instead: vehicles {got['base']} + 10 i" in note
