"""``simplant-world`` on the command line: signals, the JSON summary, the tlog, bad options."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from world_helpers import agents, free_ports, ensure_stopped


def _cli(*args):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-m", "simplant.world_cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_cli_signal_json_and_tlog(tmp_path, sig):
    from pymavlink import mavutil
    ports = free_ports(3)
    p = _cli("--n", "2", "--base-port", str(ports[0]), "--port-step", "1", "--radio-port", str(ports[2]),
             "--json", "--tlog-dir", str(tmp_path))
    try:
        with agents(ports, 2) as ags:
            a = ags[0]
            assert a.wait(lambda m: m.get_type() == "HEARTBEAT", timeout=10) is not None
            a.send(a.enc.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
            assert a.wait(lambda m: m.get_type() == "COMMAND_ACK", timeout=3) is not None
            a.sock.sendto(b"\xfe\x00junk", a.world)
            time.sleep(0.2)
            p.send_signal(sig)
            out, err = p.communicate(timeout=10)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 0, err
    summary = json.loads(out)
    assert summary["steps"] > 0 and summary["n"] == 2
    v1 = summary["vehicles"][0]
    assert v1["received"] == 1 and v1["rejected"] >= 1 and v1["commands"] == 1
    log = mavutil.mavlink_connection(str(tmp_path / "vehicle1.tlog"))
    seen, stamps = [], []
    while (m := log.recv_match()) is not None:
        seen.append(((m.get_srcSystem(), m.get_srcComponent()), m.get_type()))
        stamps.append(m._timestamp)
    assert ((1, 191), "COMMAND_LONG") in seen and ((1, 1), "COMMAND_ACK") in seen
    assert ((1, 1), "HEARTBEAT") in seen and all(s == (1, 1) for s, t in seen if t != "COMMAND_LONG")
    assert stamps == sorted(stamps) and abs(stamps[0] - time.time()) < 60


@pytest.mark.parametrize("args, needle", [
    (["--n", "0"], "--n 0"), (["--gcs", "tcp:1:2"], "udpout:HOST:PORT"),
    (["--scenario", "nope"], "nope"), (["--radio-range", "-3"], "radio-range"),
    (["--base-port", "65530", "--n", "3"], "exceeds 65535"), (["--bogus"], "unrecognized"),
    (["--base-port", "14550", "--radio-port", "14560"], "collides"), (["--home", "91,0,0"], "--home"),
    (["--setpoint-timeout", "0"], "setpoint-timeout"), (["--speed", "-1"], "--speed"),
])
def test_cli_bad_options_one_line(args, needle, capsys):
    from simplant.world_cli import main
    try:
        rc = main(args)
    except SystemExit as e:  # argparse's own checks
        rc = e.code
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and len(err.strip().splitlines()) == 1, err


def test_cli_bad_option_subprocess():
    p = _cli("--n", "-2")
    out, err = p.communicate(timeout=20)
    assert p.returncode == 2 and err.strip() == "simplant-world: error: --n -2 must be >= 1"


# ---------------------------------------------------------------- a second world on the same ports
def test_a_second_world_on_the_vehicle_ports_is_refused_naming_them(tmp_path):
    """The first world says one line when it starts; a second one on its vehicle ports (and its
    radio port, or another radio) is refused before it sends anything, naming each port and the
    first world's pid, so it cannot take the first one's agents over."""
    import socket
    base, _, radio, radio2 = free_ports(4)        # vehicles base, base + 1
    first = _cli("--n", "2", "--base-port", str(base), "--port-step", "1", "--radio-port", str(radio),
                 "--tcp-base-port", "0")
    agent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    agent.bind(("127.0.0.1", base))             # vehicle 1's agent
    agent.settimeout(20)
    try:
        _, world_src = agent.recvfrom(65535)    # the first world flies
        for radio_arg, radio_held in ((radio, True), (radio2, False)):
            r = subprocess.run([sys.executable, "-m", "simplant.world_cli", "--n", "2", "--base-port", str(base),
                                "--port-step", "1", "--radio-port", str(radio_arg), "--tcp-base-port", "0"],
                               capture_output=True, text=True, timeout=60, env=dict(os.environ, OMP_NUM_THREADS="1"))
            line = r.stderr.strip()
            assert r.returncode == 2 and line.count("\n") == 0, r.stderr
            assert line.startswith("simplant-world: error: ports in use:"), line
            for i in range(2):
                assert f"{base + i}/udp (vehicle {i + 1}) already flown by pid {first.pid} (simplant-world)" in line
            assert (f"{radio}/udp (radio) held by pid {first.pid} (simplant-world)" in line) == radio_held, line
        agent.settimeout(0.0)
        srcs = set()
        while True:                              # nothing from a second world reached the agent
            try:
                srcs.add(agent.recvfrom(65535)[1])
            except BlockingIOError:
                break
        assert srcs == {world_src}, srcs
        first.send_signal(signal.SIGTERM)
        out, err = first.communicate(timeout=20)
    finally:
        agent.close()
        ensure_stopped(first)
    assert first.returncode == 0
    lines = err.strip().splitlines()
    assert lines[0] == (f"simplant-world: 2 vehicles (paper-collision), agents at udp 127.0.0.1:{base} + 1 i, "
                        f"radio udp {radio}, real time x1, unsigned; Ctrl-C stops"), lines
