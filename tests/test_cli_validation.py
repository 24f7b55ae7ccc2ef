"""Every bad value of uav-agent, simplant-world, fleet-launch, net-sweep and fleet-key: one line on
stderr naming the option, exit status 2 (in process: each main() is called with argv)."""
from __future__ import annotations

import os

import pytest

from agent import cli as agent_cli
from simplant import world_cli
from tools import fleet_key, fleet_launch
from tools.netsweep import cli as netsweep_cli


@pytest.fixture(scope="module")
def open_key(tmp_path_factory):
    p = tmp_path_factory.mktemp("k") / "open.key"
    p.write_text("00" * 32)
    os.chmod(p, 0o644)
    return str(p)


AGENT = [("--sysid", "0"), ("--sysid", "x"), ("--sysid", "256"), ("--connect", "bogus"),
         ("--connect", "udpin:1.2.3.4:99999"), ("--peer-radio", "nohostport"), ("--peer-port", "70000"),
         ("--seed", "-1"), ("--duration", "0"), ("--duration", "nan"), ("--silence-timeout", "-1"),
         ("--startup-timeout", "x"), ("--loss", "1.5"), ("--delay", "-5ms"), ("--jitter", "5parsecs"),
         ("--duplicate", "x"), ("--reorder", "2"), ("--reorder-extra", "-1"), ("--burst-enter", "-0.1"),
         ("--burst-exit", "x"), ("--burst-loss", "101%"), ("--ref-time-offset", "inf"),
         ("--ref-time-offset", "x"), ("--partition", "5"), ("--partition", "9:3"), ("--method", "magic"),
         ("--scenario", "nope"), ("--key", "/nonexistent/key"), ("--key", "OPEN")]
WORLD = [("--n", "x"), ("--base-port", "0"), ("--base-port", "70000"), ("--radio-port", "x"),
         ("--radio-range", "-3"), ("--gcs", "udpin:1:2"), ("--setpoint-timeout", "0"), ("--duration", "-1"),
         ("--peer-wait", "never"), ("--home", "91,0,0"), ("--home", "x"), ("--seed", "x"),
         ("--speed", "x"), ("--key", "/nonexistent/key"), ("--key", "OPEN")]
WORLD_CHECKED = [("--n", "0"), ("--port-step", "0"), ("--speed", "-1"), ("--scenario", "nope"),
                 ("--key", "OPEN")]
FLEET = [("--n", "0"), ("--duration", "0"), ("--speed", "-1"), ("--seed", "-2"), ("--wall-timeout", "x"),
         ("--base-port", "0"), ("--loss", "2"), ("--delay", "x"), ("--method", "magic"), ("--scenario", "nope"),
         ("--key", "/nonexistent/key"), ("--key", "OPEN"), ("--ref-time-offset", "2"),
         ("--ref-time-offset", "9=1"), ("--partition", "2=5"), ("--partition", "7=1:2")]
SWEEP = [("--engine", "warp"), ("--scenarios", "nope"), ("--scenarios", ""), ("--kinds", "loss,bogus"),
         ("--loss-values", "x"), ("--delay-values", "-1"), ("--seeds", "0"), ("--first-seed", "-1"),
         ("--duration", "0"), ("--hold-fraction", "2"), ("--run-timeout", "-5"), ("--key", "/nonexistent/key"),
         ("--key", "OPEN")]


def _run(main, argv, capsys):
    try:
        code = main(argv)
    except SystemExit as e:
        code = e.code
    return code, capsys.readouterr().err


def _check(code, err, option, prog):
    assert code == 2, (code, err)
    assert err.count("\n") == 1 and err.startswith(f"{prog}: error:"), err
    assert option in err, (option, err)


@pytest.mark.parametrize("option, value", AGENT)
def test_uav_agent(option, value, capsys, open_key):
    value = open_key if value == "OPEN" else value
    argv = ([] if option == "--sysid" else ["--sysid", "1"]) + [option, value]
    _check(*_run(agent_cli.main, argv, capsys), option, "uav-agent")


@pytest.mark.parametrize("option, value", WORLD + WORLD_CHECKED)
def test_simplant_world(option, value, capsys, open_key):
    value = open_key if value == "OPEN" else value
    code, err = _run(world_cli.main, [option, value], capsys)
    assert code == 2 and err.count("\n") == 1 and err.startswith("simplant-world: error:"), err
    # argparse names the option; the post-parse checks name the option or the scenario value
    assert option in err or value in err, err


@pytest.mark.parametrize("option, value", FLEET)
def test_fleet_launch(option, value, capsys, open_key, tmp_path):
    value = open_key if value == "OPEN" else value
    _check(*_run(fleet_launch.main, [option, value, "--out", str(tmp_path / "r")], capsys), option,
           "fleet-launch")
    assert not (tmp_path / "r" / "agents").exists() or option in ("--ref-time-offset", "--partition")


@pytest.mark.parametrize("option, value", SWEEP)
def test_net_sweep(option, value, capsys, open_key, tmp_path):
    value = open_key if value == "OPEN" else value
    _check(*_run(netsweep_cli.main, [option, value, "--out", str(tmp_path / "s")], capsys), option,
           "net-sweep")


@pytest.mark.parametrize("argv, needle", [([], "fleet-key"), (["new"], "path"), (["frob", "x"], "frob")])
def test_fleet_key(argv, needle, capsys):
    code, err = _run(fleet_key.main, argv, capsys)
    assert code == 2 and err.count("\n") == 1 and needle in err, err
