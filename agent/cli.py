"""``uav-agent``: one UAV's on-board guidance process (docs/sitl.md).

    uav-agent --connect udpin:0.0.0.0:14550 --sysid 1 --scenario paper-collision \\
              [--method safe (default) | hybrid | pid | heuristic | decpomdp] [--policy default] \\
              [--loss 0.1 --delay 5ms --jitter 1ms] [--lockstep] [--log DIR] [--key fleet.key]

The vehicle link locks onto the first source of our vehicle's packets; a second source is
ignored and said (agent/link/vehicle.py).

Bad options print one line naming the option and the value and exit with status 2.
"""
from __future__ import annotations

import argparse
import math
import sys

from agent.impairment import ImpairmentConfig, parse_duration, parse_probability
from agent.link.vehicle import check_connection_string, parse_hostport
from agent.multiplexer import METHODS  # safe: ours (docs/safety.md); the rest: the paper's


class OneLineParser(argparse.ArgumentParser):
    """argparse whose errors are a single line on stderr, status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def _typed(fn, option: str):
    def conv(text):
        try:
            return fn(text, option)
        except ValueError as e:     # argparse prefixes "argument OPTION: " itself
            msg = str(e)
            if msg.startswith(option):
                msg = msg[len(option):].lstrip(":").strip()
            raise argparse.ArgumentTypeError(msg) from None
    conv.__name__ = option
    return conv


def _int_range(lo: int, hi: int):
    def conv(text, option):
        try:
            v = int(text)
        except ValueError:
            raise ValueError(f"{option} {text!r}: not an integer") from None
        if not lo <= v <= hi:
            raise ValueError(f"{option} {text!r}: must lie in {lo}..{hi}")
        return v
    return conv


def int_at_least(lo: int):
    """``(text, option) -> int`` >= ``lo`` for :func:`_typed` (shared by the tools' CLIs)."""
    def conv(text, option):
        try:
            v = int(text)
        except ValueError:
            raise ValueError(f"{option} {text!r}: not an integer") from None
        if v < lo:
            raise ValueError(f"{option} {text!r}: must be >= {lo}")
        return v
    return conv


def finite_positive(text, option):
    """``(text, option) -> float``, finite and > 0, for :func:`_typed` (shared by the tools' CLIs)."""
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{option} {text!r}: not a number") from None
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{option} {text!r}: must be a finite number > 0")
    return v


def _positive(text, option):
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{option} {text!r}: not a number") from None
    if not v > 0:
        raise ValueError(f"{option} {text!r}: must be > 0")
    return v


def add_impairment_options(p: argparse.ArgumentParser) -> None:
    """The peer-link impairment options, shared with fleet-launch."""
    g = p.add_argument_group("peer-link impairment (applied by the sender, docs/sitl.md)")
    g.add_argument("--loss", type=_typed(parse_probability, "--loss"), default=0.0,
                   help="packet loss probability (0.1 or 10%%)")
    g.add_argument("--delay", type=_typed(parse_duration, "--delay"), default=0.0,
                   help="fixed delay (5ms, 200us, 0.005)")
    g.add_argument("--jitter", type=_typed(parse_duration, "--jitter"), default=0.0,
                   help="uniform jitter +/- (1ms)")
    g.add_argument("--duplicate", type=_typed(parse_probability, "--duplicate"), default=0.0)
    g.add_argument("--reorder", type=_typed(parse_probability, "--reorder"), default=0.0,
                   help="probability a packet is held --reorder-extra longer")
    g.add_argument("--reorder-extra", type=_typed(parse_duration, "--reorder-extra"), default=0.01)
    g.add_argument("--burst-enter", type=_typed(parse_probability, "--burst-enter"), default=0.0,
                   help="Gilbert-Elliott P(good->bad) per packet")
    g.add_argument("--burst-exit", type=_typed(parse_probability, "--burst-exit"), default=1.0,
                   help="Gilbert-Elliott P(bad->good) per packet")
    g.add_argument("--burst-loss", type=_typed(parse_probability, "--burst-loss"), default=1.0,
                   help="loss probability in the bad state")


def impairment_from_args(a: argparse.Namespace) -> ImpairmentConfig:
    return ImpairmentConfig(loss=a.loss, delay=a.delay, jitter=a.jitter, duplicate=a.duplicate,
                            reorder=a.reorder, reorder_extra=a.reorder_extra,
                            burst_enter=a.burst_enter, burst_exit=a.burst_exit,
                            burst_loss=a.burst_loss)


def build_parser() -> OneLineParser:
    p = OneLineParser(prog="uav-agent", description="One UAV's formation-flight guidance process: the safe "
                      "guidance by default (docs/safety.md); --method hybrid, pid, heuristic or decpomdp flies "
                      "the paper's pipeline (Hybrid Dec-POMDP/PID).")
    p.add_argument("--connect", default="udpin:0.0.0.0:14550",
                   type=_typed(lambda s, o: check_connection_string(s, o), "--connect"),
                   help="vehicle link, MAVProxy style (udpin:/udpout:/tcp:/tcpin:HOST:PORT, /dev/...[,BAUD])")
    p.add_argument("--sysid", required=True, type=_typed(_int_range(1, 255), "--sysid"),
                   help="MAVLink system id of our vehicle (agent index + 1)")
    p.add_argument("--scenario", default="paper-collision", help="shipped name or TOML path")
    p.add_argument("--policy", default=None, help='policy file, or "default" (the scenario\'s)')
    p.add_argument("--method", default=None, choices=METHODS,
                   help="guidance method (default: the scenario's, safe in every shipped scenario)")
    p.add_argument("--peer-radio", default="127.0.0.1:15550",
                   type=_typed(parse_hostport, "--peer-radio"), help="the world's radio HOST:PORT")
    p.add_argument("--peer-port", default=0, type=_typed(_int_range(0, 65535), "--peer-port"),
                   help="local UDP port of our radio socket (0: any)")
    p.add_argument("--lockstep", action="store_true", help="world-driven simulated time (docs/sitl.md)")
    p.add_argument("--log", default=None, metavar="DIR", help="write agentN.csv (+ vehicleN.tlog) here")
    p.add_argument("--tlog", action=argparse.BooleanOptionalAction, default=True,
                   help="with --log, also write a .tlog of the vehicle link")
    p.add_argument("--seed", default=0, type=_typed(_int_range(0, 2**63 - 1), "--seed"),
                   help="seed of the impairment generator (mixed with --sysid)")
    p.add_argument("--duration", default=None, type=_typed(_positive, "--duration"),
                   help="exit once vehicle time passes this (s); default: run until stopped")
    p.add_argument("--silence-timeout", default=5.0, type=_typed(_positive, "--silence-timeout"),
                   help="exit when the vehicle has been silent this long (s, wall) after first contact")
    p.add_argument("--startup-timeout", default=60.0, type=_typed(_positive, "--startup-timeout"),
                   help="exit when nothing is heard from the vehicle for this long after start (s)")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--key", default=None, metavar="PATH",
                   help="fleet signing key file (fleet-key new PATH): sign and require MAVLink 2 signing")
    p.add_argument("--vehicle-link-id", default=None, type=_typed(_int_range(0, 255), "--vehicle-link-id"),
                   help="with --key: the signature link id of our vehicle's frames (default: the emulated "
                        "world's, 0 over UDP, 4 over its TCP port; ArduPilot: the MAVLink channel number)")
    p.add_argument("--ref-time-offset", default=0.0, type=_typed(_finite_seconds, "--ref-time-offset"),
                   help="s added to our clock when computing the virtual leader (clock-offset studies)")
    p.add_argument("--partition", default=None, metavar="T0:T1", type=_typed(_window, "--partition"),
                   help="cut our peer link both ways for vehicle time T0 <= t < T1 (s)")
    add_impairment_options(p)
    from agent.adapters.options import add_hardware_options
    add_hardware_options(p)             # --autopilot, safety gates, --time-source (docs/hardware.md)
    return p


def _window(text, option):
    a, sep, b = str(text).partition(":")
    try:
        t0, t1 = float(a), float(b)
    except ValueError:
        raise ValueError(f"{option} {text!r}: expected T0:T1 in seconds, e.g. 60:80") from None
    import math
    if not sep or not (math.isfinite(t0) and math.isfinite(t1) and 0 <= t0 < t1):
        raise ValueError(f"{option} {text!r}: expected 0 <= T0 < T1, e.g. 60:80")
    return t0, t1


def _finite_seconds(text, option):
    import math
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{option} {text!r}: not a number") from None
    if not math.isfinite(v) or abs(v) > 3600.0:
        raise ValueError(f"{option} {text!r}: must be a finite number of seconds within +-3600")
    return v


def scenario_from_args(p, name):
    """The scenario named by ``--scenario``, or a one-line parser error naming it."""
    from agent.scenario import ScenarioError, load_scenario
    try:
        return load_scenario(name)
    except ScenarioError as e:
        p.error(f"--scenario {name!r}: {e}")


def key_from_args(p, path):
    """The key in ``--key PATH`` or None; a bad file is a one-line option error."""
    if path is None:
        return None
    from agent.link.signing import KeyFileError, load_key
    try:
        return load_key(path)
    except KeyFileError as e:
        p.error(f"--key {e}")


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
