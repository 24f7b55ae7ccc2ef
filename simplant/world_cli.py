"""``simplant-world``: run the SITL world (docs/sitl.md). Bad options give one line on stderr
and exit status 2; SIGINT/SIGTERM stop it cleanly; ``--json`` prints the summary on exit."""
from __future__ import annotations

import argparse
import asyncio
import json
import math
import sys

from .world import World, WorldOptions

DEFAULT_TCP = 5760          # ArduPilot SITL: instance i's serial 0 on TCP 5760 + 10 i


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, not the usage block
        self.exit(2, f"simplant-world: error: {message}\n")


def _port(text: str) -> int:
    p = int(text)
    if not 0 < p < 65536:
        raise argparse.ArgumentTypeError(f"port {text} outside 1..65535")
    return p


def _port_or_0(text: str) -> int:
    return 0 if text.strip() == "0" else _port(text)


def _positive(text: str) -> float:
    x = float(text)
    if not (math.isfinite(x) and x > 0):
        raise argparse.ArgumentTypeError(f"{text} must be a finite number > 0")
    return x


def _nonneg_s(text: str) -> float:
    x = float(text)
    if not (math.isfinite(x) and x >= 0):
        raise argparse.ArgumentTypeError(f"{text} must be a finite number >= 0")
    return x


def _nonneg_hz(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of Hz") from None
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 0 Hz")
    return v


def _range(text: str) -> float:
    if text.lower() in ("unlimited", "inf", "none"):
        return math.inf
    return _positive(text)


def _gcs(text: str) -> tuple:
    parts = text.split(":")
    if len(parts) != 3 or parts[0] != "udpout" or not parts[1]:
        raise argparse.ArgumentTypeError(f"--gcs {text!r}: expected udpout:HOST:PORT")
    return parts[1], _port(parts[2])


def _home(text: str) -> tuple:
    try:
        lat, lon, alt = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--home {text!r}: expected LAT,LON,ALT") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180 and math.isfinite(alt)):
        raise argparse.ArgumentTypeError(f"--home {text!r}: latitude/longitude out of range")
    return lat, lon, alt


def _autopilots(text: str):
    from .personalities import KINDS
    kinds = [k.strip() for k in text.split(",")]
    bad = [k for k in kinds if k not in KINDS]
    if bad or not kinds:
        raise argparse.ArgumentTypeError(f"--autopilot {text!r}: expected {' | '.join(KINDS)} (comma list per vehicle)")
    return kinds[0] if len(kinds) == 1 else tuple(kinds)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="simplant-world", description="N emulated fixed-wing autopilots (MAVLink 2 over UDP)")
    p.add_argument("--n", type=int, default=3, help="number of vehicles (system ids 1..n)")
    p.add_argument("--scenario", default="paper-collision", help="scenario name or TOML path")
    p.add_argument("--lockstep", action="store_true", help="advance only when every agent answered")
    p.add_argument("--host", default="127.0.0.1", help="address of the agents (and sockets bound)")
    p.add_argument("--agent-host", default=None, metavar="H[,H...]",
                   help="address of agent i's vehicle port, one per vehicle (default: --host for all); "
                        "used by net-sweep --engine netns")
    p.add_argument("--base-port", type=_port, default=14550,
                   help="vehicle i's agent listens on UDP P + step i (default 14550, ArduPilot's)")
    p.add_argument("--port-step", type=int, default=10, help="(default 10)")
    p.add_argument("--radio-port", type=_port, default=15550, help="the peer radio's UDP port (default 15550)")
    p.add_argument("--tcp-base-port", type=_port_or_0, default=None, metavar="P",
                   help="ArduPilot SITL's serial 0: vehicle i listens on TCP P + 10 i (0: none; default 5760, "
                        "where a port taken is said, naming its holder, and skipped; a P given is refused "
                        "when one of its ports is taken)")
    p.add_argument("--no-radio", action="store_true", help="no peer radio")
    p.add_argument("--radio-range", type=_range, default=None,
                   help="metres, or 'unlimited' (default: the scenario's r_c)")
    p.add_argument("--gcs", type=_gcs, default=None, help="udpout:HOST:PORT for a ground station")
    p.add_argument("--seed", type=int, default=0, help="seed of the sensor noise (the scenario's [sensors]; the in-process "
                        "simulator's sensor stream of run 0 for this seed, docs/sitl.md); recorded in the summary")
    p.add_argument("--adsb-rate", type=_nonneg_hz, default=2.0, metavar="HZ",
                   help="emulated ADS-B Out of every aircraft, forwarded to the other agents as ADSB_VEHICLE "
                        "(default 2 Hz; 0: off; docs/sitl.md)")
    p.add_argument("--wind", default=None, metavar="SPEED@FROM_DEG",
                   help="mean wind, e.g. 10@270 (10 m/s from the west); default the scenario's [wind]")
    p.add_argument("--turbulence", default=None, choices=("none", "light", "moderate", "severe"),
                   help="Dryden turbulence level (default the scenario's [wind])")
    p.add_argument("--setpoint-timeout", type=_positive, default=1.0, help="s without setpoint -> failsafe")
    p.add_argument("--speed", type=float, default=1.0, help="real-time factor (0: as fast as possible)")
    p.add_argument("--duration", type=_positive, default=None, help="stop after this simulated time (s)")
    p.add_argument("--barrier-timeout", type=_nonneg_s, default=10.0, metavar="S",
                   help="lockstep: drop an agent that has not answered within S wall seconds from the "
                        "barrier (it rejoins when it answers in time again); 0 waits forever")
    p.add_argument("--peer-wait", choices=("marker", "setpoint"), default="marker",
                   help="lockstep barrier: setpoint + radio end-of-step marker (default), or setpoint only")
    p.add_argument("--home", type=_home, default=None, help="LAT,LON,ALT (default: agent.geo.DEFAULT_HOME)")
    p.add_argument("--tlog-dir", default=None, help="write vehicle<sysid>.tlog files here")
    p.add_argument("--json", action="store_true", help="print a JSON summary on exit")
    p.add_argument("--autopilot", type=_autopilots, default="generic",
                   help="vehicle personality: generic | ardupilot | px4, or one per vehicle "
                        "(comma-separated), docs/hardware.md")
    p.add_argument("--key", default=None, metavar="PATH",
                   help="fleet signing key file (fleet-key new PATH): sign and require MAVLink 2 signing")
    return p


def make_world(args) -> World:
    from agent.scenario import load_scenario
    if args.n < 1:
        raise ValueError(f"--n {args.n} must be >= 1")
    if args.seed < 0:
        raise ValueError(f"--seed {args.seed} must be >= 0")
    if args.port_step < 1:
        raise ValueError(f"--port-step {args.port_step} must be >= 1")
    last = args.base_port + args.port_step * (args.n - 1)
    if last > 65535:
        raise ValueError(f"--base-port {args.base_port} + --port-step {args.port_step} x {args.n - 1} "
                         f"= {last} exceeds 65535")
    agent_hosts = None
    if args.agent_host is not None:
        import ipaddress
        agent_hosts = tuple(h.strip() for h in args.agent_host.split(","))
        try:
            for h in agent_hosts:
                ipaddress.IPv4Address(h)
        except ValueError:
            raise ValueError(f"--agent-host {args.agent_host!r}: expected IPv4 addresses, comma-separated") from None
        if len(agent_hosts) != args.n:
            raise ValueError(f"--agent-host: {len(agent_hosts)} addresses for --n {args.n}")
    vports = {args.base_port + args.port_step * i for i in range(args.n)}
    if not args.no_radio and args.radio_port in vports:
        raise ValueError(f"--radio-port {args.radio_port} collides with a vehicle port")
    args.tcp_explicit = args.tcp_base_port is not None
    if args.tcp_base_port is None:
        args.tcp_base_port = DEFAULT_TCP
    if args.tcp_base_port and args.tcp_base_port + 10 * (args.n - 1) > 65535:
        raise ValueError(f"--tcp-base-port {args.tcp_base_port} + 10 x {args.n - 1} exceeds 65535")
    if not (math.isfinite(args.speed) and args.speed >= 0):
        raise ValueError(f"--speed {args.speed} must be >= 0")
    key = None
    if args.key is not None:
        from agent.link.signing import KeyFileError, load_key
        try:
            key = load_key(args.key)
        except KeyFileError as e:
            raise ValueError(f"--key {e}") from None
    scn = load_scenario(args.scenario)
    over = {}
    if args.wind is not None:
        from agent.scenario_specs import parse_wind
        over.update(parse_wind(args.wind))
    if args.turbulence is not None:
        over["wind.turbulence"] = args.turbulence
    if over:
        scn = scn.override(over)
    if not isinstance(args.autopilot, str) and len(args.autopilot) != args.n:
        raise ValueError(f"--autopilot: {len(args.autopilot)} personalities for --n {args.n}")
    opts = WorldOptions(autopilot=args.autopilot, key=key, n=args.n, lockstep=args.lockstep, host=args.host, base_port=args.base_port,
                        port_step=args.port_step, radio_port=None if args.no_radio else args.radio_port,
                        radio_range=args.radio_range, gcs=args.gcs, setpoint_timeout=args.setpoint_timeout,
                        speed=args.speed, duration=args.duration, tlog_dir=args.tlog_dir,
                        peer_wait=args.peer_wait, home=args.home, agent_hosts=agent_hosts,
                        seed=args.seed, tcp_base_port=args.tcp_base_port or None)
    opts.barrier_timeout = args.barrier_timeout or None
    opts.adsb_rate = args.adsb_rate
    return World(scn, opts)


async def _main(world: World) -> dict:
    from agent.signals import stop_on_signals
    stop_on_signals(asyncio.get_running_loop(), world.stop)   # also safe while the summary is written
    return await world.run()


def ports_in_use(args, world: World) -> list[str]:
    """The ports this world would take that are in use (simplant/world_ports.py): its radio
    port, its TCP ports when given (--tcp-base-port), vehicles another world already flies."""
    from .world_ports import in_use
    tcp = [args.tcp_base_port + 10 * i for i in range(args.n)] if args.tcp_base_port and args.tcp_explicit else []
    return in_use(args.host, world.vehicle_addrs(), None if args.no_radio else args.radio_port, tcp)


def startup_line(args, world: World) -> str:
    """The one line the world says when it starts: what it flies, where, how."""
    v = world.vehicle_addrs()
    where = (f"{v[0][0]}:{v[0][1]} + {args.port_step} i" if args.n > 1 else f"{v[0][0]}:{v[0][1]}") \
        if not args.agent_host else f"{args.agent_host} port {args.base_port} + {args.port_step} i"
    parts = [f"{args.n} vehicle{'s' if args.n > 1 else ''} ({args.scenario}), agents at udp {where}",
             "no radio" if args.no_radio else f"radio udp {args.radio_port}"]
    if args.tcp_base_port:
        parts.append(f"serial 0 tcp {args.tcp_base_port} + 10 i")
    if args.gcs:
        parts.append(f"ground station udp {args.gcs[0]}:{args.gcs[1]}")
    parts.append("lockstep" if args.lockstep else f"real time x{args.speed:g}")
    parts.append("signed" if args.key else "unsigned")
    if args.duration:
        parts.append(f"{args.duration:g} s")
    return "simplant-world: " + ", ".join(parts) + "; Ctrl-C stops"


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        world = make_world(args)
    except Exception as exc:  # ScenarioError, ValueError from the airframe or the checks above
        print(f"simplant-world: error: {exc}", file=sys.stderr)
        return 2
    problems = ports_in_use(args, world)
    if problems:
        print(f"simplant-world: error: ports in use: {'; '.join(problems)}; stop that process, or give "
              f"other ports (--base-port, --radio-port, --tcp-base-port)", file=sys.stderr)
        return 2
    print(startup_line(args, world), file=sys.stderr, flush=True)
    try:
        summary = asyncio.run(_main(world))
    except OSError as exc:  # e.g. the radio port is taken
        print(f"simplant-world: error: {exc}", file=sys.stderr)
        return 1
    summary["seed"] = args.seed
    summary["scenario"] = args.scenario
    if args.json:
        print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
