"""A newcomer's next steps with fleet-launch, run as a user runs them: any N on the default
ports, a scenario file's own N, one-line errors (exit 2, run folder kept), signed by default."""
from __future__ import annotations

import json
import os
import stat
import subprocess
import sys

import pytest

from tools.launch import procs
from tools.launch.ports import DEFAULTS, busy, plan
from world_helpers import ensure_stopped

ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


def fleet_launch(args, timeout=150):
    return subprocess.run([sys.executable, "-m", "tools.fleet_launch", *args], capture_output=True, text=True,
                          timeout=timeout, env=ENV)


def defaults_free(n: int) -> bool:
    return not busy(n, DEFAULTS["base"], 10, DEFAULTS["radio"], DEFAULTS["gcs"])


@pytest.mark.parametrize("n", [1, 5, 6, 10, 11, 25, 50])
def test_default_port_plan_has_no_clash_up_to_50(n):
    """ArduPilot's vehicle ports 14550 + 10 i and TCP 5760 + 10 i; the radio and the ground
    station outside every vehicle's block (issue: vehicle 6 was on the ground station's 14600)."""
    base, gcs, radio = DEFAULTS["base"], DEFAULTS["gcs"], DEFAULTS["radio"]
    vehicles = [base + 10 * i for i in range(n)]
    assert not base <= gcs <= vehicles[-1] + 9 and not base <= radio <= vehicles[-1] + 9
    assert len({*vehicles, gcs, radio}) == n + 2
    assert not any("is both" in s for s in busy(n, base, 10, radio, gcs))
    ports, note = plan(n, None)
    assert len({*ports["vehicles"], ports["radio"], ports["gcs"]}) == n + 2
    if note is None:
        assert ports["vehicles"] == vehicles and ports["gcs"] == gcs and ports["tcp"] == 5760


def test_a_plan_whose_roles_share_a_port_is_refused_by_name():
    problems = busy(6, 14550, 10, 15550, 14600)            # the old ground station port
    assert "14600/udp is both vehicle 6 and ground station" in problems


def _flight(args, tmp_path, timeout=150):
    out = tmp_path / "run"
    free = defaults_free(10)
    r = fleet_launch([*args, "--out", str(out), "--json", "--quiet", "--no-figures",
                      "--wall-timeout", str(timeout - 20)], timeout)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "Traceback" not in r.stderr
    res = json.loads(r.stdout.strip().splitlines()[-1])
    for name, pid in res["pids"].items():
        assert not procs.alive(pid), f"{name} (pid {pid}) left behind"
    if free:                                                  # nobody else on this machine had them
        assert res["ports"]["base"] == 14550 and res["ports"]["gcs"] == 15560, res["ports"]
    else:
        assert "ports in use:" in r.stderr
    return res, out, r


def test_n6_on_the_default_ports_flies(tmp_path):
    res, out, _ = _flight(["--n", "6", "--duration", "2"], tmp_path)
    assert res["failure"] is None and res["n"] == 6 and res["samples"] >= 90
    assert res["live_min_sep"] == pytest.approx(res["mdba"], abs=0.05), (res["live_min_sep"], res["mdba"])
    assert all(not a.get("missing") and a["exit_code"] == 0 for a in res["agents"]), res["agents"]
    assert not res["collision"]


def test_n10_lockstep_on_the_default_ports_flies_signed(tmp_path):
    res, out, _ = _flight(["--n", "10", "--lockstep", "--duration", "2"], tmp_path)
    assert res["failure"] is None and res["samples"] == 100 and res["world"]["periods"] == 100
    assert res["signed"] is True and not res["collision"]
    key = out / "fleet.key"
    assert stat.S_IMODE(key.stat().st_mode) == 0o600 and len(bytes.fromhex(key.read_text().strip())) == 32
    sig = res["world"]["signing"]["vehicles"]
    assert len(sig) == 10 and all(s["good"] > 0 and s["unsigned"] == 0 for s in sig), sig
    assert all(a["signing"]["vehicle"]["good"] > 0 for a in res["agents"])
    # the live status line's "min sep" is the final MDBA (same definition: same stamp, 3-D)
    assert res["live_min_sep"] == pytest.approx(res["mdba"], abs=1e-6), (res["live_min_sep"], res["mdba"])


def test_the_safe_default_flies_past_ten_and_refuses_past_63_with_a_hint(tmp_path):
    """Its advisories are addressed per peer, so 12 aircraft fly the safe default; 64 exceed its
    plan's bit masks: one line, exit 2, before anything starts, naming the method that flies more."""
    r = fleet_launch(["--n", "64", "--out", str(tmp_path / "refused")], 60)
    line = r.stderr.strip()
    assert r.returncode == 2 and line.count("\n") == 0 and "at most 63" in line and "--method pid" in line, line
    res, _, _ = _flight(["--n", "12", "--lockstep", "--duration", "1"], tmp_path)
    assert res["failure"] is None and res["n"] == 12 and res["method"] == "safe" and res["samples"] == 50


def test_a_users_n5_scenario_flies_its_own_n(tmp_path):
    from agent.shapes import PLACE_SPACING
    from agent.scenario import load_scenario
    from tools.launch.scaled import scaled_scenario
    my5 = scaled_scenario(load_scenario("paper-collision"), 5, tmp_path / "my5.toml", spacing=PLACE_SPACING)
    res, out, _ = _flight(["--scenario", str(my5), "--lockstep", "--duration", "1"], tmp_path)
    assert res["n"] == 5 and res["failure"] is None and len(res["agents"]) == 5 and res["samples"] == 50
    assert not (out / "scenario.toml").exists()                    # flown as written, not re-made
    r = fleet_launch(["--scenario", str(my5), "--n", "4", "--out", str(tmp_path / "r4")], 60)
    line = r.stderr.strip()
    assert r.returncode == 2 and line.count("\n") == 0 and "flies its own N = 5" in line, line


def test_help_describes_n_and_the_signing():
    r = fleet_launch(["--help"], 30)
    text = " ".join(r.stdout.split())
    assert "--n N fleet size (default: the scenario's own N" in text and "only a shipped scenario is resized" in text
    assert "--no-sign" in text and "mode 0600" in text


def test_a_corrupted_policy_is_one_line_exit_2_and_the_run_folder_is_kept(tmp_path):
    bad = tmp_path / "policy.json"
    bad.write_text('{"format": "hybrid-formation-policy", "table": [1, 2')
    out = tmp_path / "run"
    r = fleet_launch(["--method", "hybrid", "--policy", str(bad), "--lockstep", "--duration", "1",
                      "--out", str(out)], 90)
    line = r.stderr.strip()
    assert r.returncode == 2 and line.count("\n") == 0, r.stderr
    assert line.startswith("fleet-launch: error: --policy") and str(bad) in line and "Traceback" not in line
    assert out.is_dir()


def test_a_held_vehicle_port_is_refused_naming_its_holder(tmp_path):
    import socket
    ports = procs.pick_ports(2, defaults=False)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", ports["base"]))
    try:
        r = fleet_launch(["--n", "2", "--lockstep", "--duration", "1", "--out", str(tmp_path / "run"),
                          "--base-port", str(ports["base"])], 60)
    finally:
        s.close()
    line = r.stderr.strip()
    assert r.returncode == 2 and line.count("\n") == 0, r.stderr
    assert f"{ports['base']}/udp (vehicle 1) held by pid {os.getpid()}" in line


def test_an_agent_that_does_not_start_is_one_line_exit_2(tmp_path, monkeypatch, capsys):
    """The agent's own check of its policy (fleet-launch's check skipped): its line, exit 2, the
    run folder kept, no traceback from the summary of a flight that never started."""
    from tools import fleet_launch as FL
    monkeypatch.setattr(FL, "_check_policy", lambda *a: None)
    bad = tmp_path / "policy.json"
    bad.write_text("not json")
    out = tmp_path / "run"
    rc = FL.main(["--n", "2", "--method", "hybrid", "--policy", str(bad), "--lockstep", "--duration", "1",
                  "--out", str(out), "--quiet", "--free-ports"])
    err = capsys.readouterr().err.strip().splitlines()
    err = [ln for ln in err if not ln.startswith("warm-up")]
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith("fleet-launch: error: agent") and "did not start" in err[0] and "--policy" in err[0]
    assert f"run folder {out} kept" in err[0] and (out / "agent1.err").is_file()


# ---------------------------------------------------------------- a forger on the vehicle ports
@pytest.mark.parametrize("sign", [True, False], ids=["default-signed", "no-sign"])
def test_a_forged_heartbeat_on_a_vehicle_port_changes_nothing(tmp_path, sign):
    """One forged HEARTBEAT (our vehicle's ids, MAV_STATE_POWEROFF, CRUISE) per vehicle port, sent
    mid-flight from another socket: the default (signed) run rejects it unsigned, a --no-sign run
    as a second source (the link is locked to the world's); either way every agent flies the
    whole flight, no vehicle fails over, no agent sees its vehicle power off."""
    import socket
    import time

    from agent.link.dialect import mavlink
    from agent.peers import make_encoder
    base = DEFAULTS["base"] if defaults_free(2) else procs.pick_ports(2, defaults=False)["base"]
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "tools.fleet_launch", "--n", "2", "--lockstep", "--duration", "8",
            "--out", str(out), "--json", "--quiet", "--no-figures", "--wall-timeout", "100"]
    argv += [] if base == DEFAULTS["base"] else ["--base-port", str(base)]
    argv += [] if sign else ["--no-sign"]
    p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    forger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        deadline = time.monotonic() + 90
        csv = out / "agents" / "agent2.csv"          # mid-flight: both agents have stepped
        while time.monotonic() < deadline and p.poll() is None and not (
                csv.is_file() and len(csv.read_text().splitlines()) > 20):
            time.sleep(0.05)
        for i in range(2):
            enc = make_encoder(i + 1, 1)
            hb = enc.heartbeat_encode(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_GENERIC, 0, 7,
                                      mavlink.MAV_STATE_POWEROFF)
            forger.sendto(hb.pack(enc), ("127.0.0.1", base + 10 * i))
        stdout, stderr = p.communicate(timeout=120)
    finally:
        forger.close()
        ensure_stopped(p)
    assert p.returncode == 0, stderr[-2000:]
    res = json.loads(stdout.strip().splitlines()[-1])
    assert res["signed"] is sign and res["failure"] is None and res["samples"] == 400
    assert res["world"]["periods"] == 400
    assert all(v["failsafe_events"] == 0 for v in res["world"]["vehicles"]), res["world"]["vehicles"]
    for a in res["agents"]:
        assert a["exit_code"] == 0 and a["steps"] >= 399 and a["resyncs"] == [], a
        err = (out / f"agent{a['sysid']}.err").read_text()
        assert a["t_last"] >= 7.9, a["t_last"]                   # it flew to the world's end
        rej = a["vehicle_rejected"]
        if sign:
            assert rej["unsigned"] == 1 and rej["second_source"] == 0, rej
        else:
            assert rej["second_source"] == 1 and list(a["vehicle_second_sources"].values()) == [1], a
            assert "second source sends as vehicle" in err


def test_the_summary_line_never_says_achieved_beside_a_collision(tmp_path):
    """The paper's PID through a swap at t = 1 s (on-place start): the aircraft collide and are
    back on their places at the end; the line says COLLISION with the MDBA, not "achieved"."""
    from tools.launch.scaled import on_place_scenario
    text = on_place_scenario("paper-collision", tmp_path / "on_place.toml").read_text()
    swap1 = tmp_path / "swap1.toml"
    swap1.write_text(text.replace("swaps = [{ t = 150.0, agents = [1, 3] }]", "swaps = [{ t = 1.0, agents = [1, 3] }]"))
    assert "t = 1.0, agents" in swap1.read_text()
    out = tmp_path / "run"
    r = fleet_launch(["--scenario", str(swap1), "--method", "pid", "--lockstep", "--duration", "12",
                      "--out", str(out), "--quiet", "--no-figures", "--free-ports"], 120)
    assert r.returncode == 0, r.stderr[-2000:]
    m = json.loads((out / "metrics.json").read_text())
    assert m["collision"] and m["formation_achieved"]          # both true: the case that matters
    last = r.stdout.strip().splitlines()[-1]
    assert "achieved" not in last and f"COLLISION (MDBA {m['mdba']:.2f} m < r_s 3 m)" in last, last


def test_help_texts_are_current():
    r = subprocess.run([sys.executable, "-m", "agent.cli", "--help"], capture_output=True, text=True, timeout=30)
    text = " ".join(r.stdout.split())
    assert "the safe guidance by default" in text and "hybrid Dec-POMDP/PID guidance process" not in text
    assert "default: the scenario's, safe in every shipped scenario" in text
    r = subprocess.run([sys.executable, "-m", "simplant.world_cli", "--help"], capture_output=True, text=True,
                       timeout=30)
    text = " ".join(r.stdout.split())
    assert "default 14550" in text and "default 15550" in text and "default 5760" in text


def test_readme_examples_write_distinct_files():
    """Each example of the README writes its own file: run one after the other, none overwrites
    another's output (policy-solve writes policy.json unless -o)."""
    import re
    from pathlib import Path
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = readme.split("Examples:", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
    targets = []
    for line in block.strip().splitlines():
        cmd = line.split("#", 1)[0].split()
        if cmd[0] == "policy-solve":
            targets.append(cmd[cmd.index("-o") + 1] if "-o" in cmd else "policy.json")
        for opt in ("--plot", "--out"):
            if opt in cmd:
                targets.append(cmd[cmd.index(opt) + 1])
    assert len(targets) >= 6 and len(targets) == len(set(targets)), targets
    repo = Path(__file__).resolve().parents[1]
    if (repo / ".git").exists():                     # a clone (CI's): the outputs are never committed
        ignored = subprocess.run(["git", "check-ignore", *targets], capture_output=True, text=True, cwd=repo)
        assert sorted(ignored.stdout.split()) == sorted(targets), ignored.stdout
    assert re.search(r"fleet-launch --scenario \S+\.toml", block)
