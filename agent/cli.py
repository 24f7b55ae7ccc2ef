"""``uav-agent``: one UAV's on-board guidance process (docs/sitl.md).

    uav-agent --connect udpin:0.0.0.0:14550 --sysid 1 --scenario paper-collision \\
              [--policy default] [--method hybrid] [--loss 0.1 --delay 5ms --jitter 1ms] \\
              [--lockstep] [--log DIR]

Bad options print one line naming the option and the value and exit with status 2.
"""
from __future__ import annotations

import argparse

from agent.cli_args import (OneLineParser, add_impairment_options, finite_positive, finite_seconds,
                            impairment_from_args, int_at_least, int_range, key_from_args, positive,
                            scenario_from_args, typed, window)
from agent.link.vehicle import check_connection_string, parse_hostport
from agent.multiplexer import METHODS  # safe: ours (docs/safety.md); the rest: the paper's

# the former private names, still imported by tools/fleet_launch.py (to move to agent.cli_args)
_typed, _window, _finite_seconds = typed, window, finite_seconds
__all__ = ["METHODS", "OneLineParser", "add_impairment_options", "build_parser", "finite_positive",
           "impairment_from_args", "int_at_least", "key_from_args", "main", "scenario_from_args"]


def build_parser() -> OneLineParser:
    p = OneLineParser(prog="uav-agent", description="One UAV's hybrid Dec-POMDP/PID guidance process.")
    p.add_argument("--connect", default="udpin:0.0.0.0:14550",
                   type=typed(lambda s, o: check_connection_string(s, o), "--connect"),
                   help="vehicle link, MAVProxy style (udpin:/udpout:/tcp:/tcpin:HOST:PORT, /dev/...[,BAUD])")
    p.add_argument("--sysid", required=True, type=typed(int_range(1, 255), "--sysid"),
                   help="MAVLink system id of our vehicle (agent index + 1)")
    p.add_argument("--scenario", default="paper-collision", help="shipped name or TOML path")
    p.add_argument("--policy", default=None, help='policy file, or "default" (the scenario\'s)')
    p.add_argument("--method", default=None, choices=METHODS, help="override the scenario's method")
    p.add_argument("--peer-radio", default="127.0.0.1:15550",
                   type=typed(parse_hostport, "--peer-radio"), help="the world's radio HOST:PORT")
    p.add_argument("--peer-port", default=0, type=typed(int_range(0, 65535), "--peer-port"),
                   help="local UDP port of our radio socket (0: any)")
    p.add_argument("--lockstep", action="store_true", help="world-driven simulated time (docs/sitl.md)")
    p.add_argument("--log", default=None, metavar="DIR", help="write agentN.csv (+ vehicleN.tlog) here")
    p.add_argument("--tlog", action=argparse.BooleanOptionalAction, default=True,
                   help="with --log, also write a .tlog of the vehicle link")
    p.add_argument("--seed", default=0, type=typed(int_range(0, 2**63 - 1), "--seed"),
                   help="seed of the impairment generator (mixed with --sysid)")
    p.add_argument("--duration", default=None, type=typed(positive, "--duration"),
                   help="exit once vehicle time passes this (s); default: run until stopped")
    p.add_argument("--silence-timeout", default=5.0, type=typed(positive, "--silence-timeout"),
                   help="exit when the vehicle has been silent this long (s, wall) after first contact")
    p.add_argument("--startup-timeout", default=60.0, type=typed(positive, "--startup-timeout"),
                   help="exit when nothing is heard from the vehicle for this long after start (s)")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--key", default=None, metavar="PATH",
                   help="fleet signing key file (fleet-key new PATH): sign and require MAVLink 2 signing")
    p.add_argument("--vehicle-link-id", default=None, type=typed(int_range(0, 255), "--vehicle-link-id"),
                   help="with --key: the signature link id of our vehicle's frames (default: the emulated "
                        "world's, 0 over UDP, 4 over its TCP port; ArduPilot: the MAVLink channel number)")
    p.add_argument("--ref-time-offset", default=0.0, type=typed(finite_seconds, "--ref-time-offset"),
                   help="s added to our clock when computing the virtual leader (clock-offset studies)")
    p.add_argument("--partition", default=None, metavar="T0:T1", type=typed(window, "--partition"),
                   help="cut our peer link both ways for vehicle time T0 <= t < T1 (s)")
    add_impairment_options(p)
    from agent.adapters.options import add_hardware_options
    add_hardware_options(p)             # --autopilot, safety gates, --time-source (docs/hardware.md)
    return p


def main(argv: list[str] | None = None) -> int:
    p = build_parser()
    a = p.parse_args(argv)
    try:
        imp = impairment_from_args(a)
    except ValueError as e:
        p.error(str(e))
    scn = scenario_from_args(p, a.scenario)
    key = key_from_args(p, a.key)
    if a.sysid > scn.n_agents:
        p.error(f"--sysid {a.sysid}: scenario {scn.name!r} has {scn.n_agents} agents (ids 1..{scn.n_agents})")
    from agent.process import AgentConfig, AgentProcess
    from agent.runner import PolicyLoadError
    cfg = AgentConfig(connect=a.connect, sysid=a.sysid, scenario=scn, method=a.method,
                      policy=a.policy, impairment=imp, lockstep=a.lockstep, log_dir=a.log,
                      tlog=a.tlog, peer_radio=a.peer_radio, peer_port=a.peer_port, seed=a.seed,
                      duration=a.duration, silence_timeout=a.silence_timeout,
                      startup_timeout=a.startup_timeout, quiet=a.quiet, key=key,
                      vehicle_link_id=a.vehicle_link_id,
                      ref_time_offset=a.ref_time_offset, partition=a.partition)
    from agent.adapters.options import hardware_from_args
    try:
        cfg.hardware = hardware_from_args(a)
    except ValueError as e:
        p.error(str(e))
    try:
        proc = AgentProcess(cfg)
    except PolicyLoadError as e:
        p.error(f"--policy {a.policy!r}: {e}")
    except OSError as e:
        p.error(f"--connect {a.connect!r} / --peer-port {a.peer_port}: {e}")
    return proc.run()


if __name__ == "__main__":
    raise SystemExit(main())
