"""``fleet-launch``: fly a scenario in SITL: the world and N ``uav-agent`` processes.

    fleet-launch --n 3 --loss 0.1                       # paper-collision, shipped policy, real time
    fleet-launch --n 3 --loss 0.1 --delay 5ms --lockstep --duration 60 --json
    fleet-launch --n 10 --lockstep --duration 60                # any N up to 50 on the default ports
    fleet-launch --scenario my5.toml --lockstep                 # a scenario file: its own N

Starts the agents (each in its own process group), waits until they listen, starts the world
(``simplant-world``) with a ground-station stream to us, shows a live status line (sim time,
per-agent vehicle mode / guidance block and formation error, minimum separation so far), and
stops everything at the end, on Ctrl-C or on a failure, leaving no process behind. Then it
writes the run folder (``--out``; default ``runs/fleet-<time>``): ``agents/agentN.csv|json``
(the agents' truth-free logs), ``tlog/vehicleN.tlog`` (each vehicle's MAVLink traffic),
``truth.csv``, ``estimates.csv``, ``metrics.json``, ``figures/`` (tools/sim/figures.py), the
processes' stderr, ``fleet.key`` (the run's signing key: every link is signed unless
``--no-sign``); and prints the metrics (tools/sim/metrics.py), or one JSON object with
``--json``. ``--scenario FILE`` flies the file's own N; ``--n`` resizes a shipped scenario.
The ports (tools/launch/ports.py) are planned and checked before anything starts. Every user
error (option, scenario, policy file, port, an agent that does not start): one line on
stderr, exit status 2, the run folder kept (docs/fleet.md).
"""
from __future__ import annotations

import json
import math
import signal
import sys
import time
from pathlib import Path

import numpy as np

from agent.cli import (METHODS, OneLineParser, add_impairment_options, impairment_from_args, key_from_args,
                       scenario_from_args)
from agent.guidance import load_policy
from agent.shapes import PLACE_SPACING
from agent.scenario_schema import MAX_SAFE_AGENTS as MAX_AGENTS
from agent.scenario_specs import parse_fault
from tools.launch import procs, runfolder
from tools.launch.faults import FaultPlan




def build_parser() -> OneLineParser:
    from agent.cli_args import finite_positive, int_at_least, typed as _typed
    p = OneLineParser(prog="fleet-launch", description="Fly a formation scenario in SITL (world + N agents).")
    p.add_argument("--n", type=_typed(int_at_least(1), "--n"), default=None, metavar="N",
                   help="fleet size (default: the scenario's own N, 3 for the shipped scenarios); only a "
                        "shipped scenario is resized, to a ring of N places (docs/fleet.md); a scenario "
                        "file flies its own N")
    p.add_argument("--scenario", default="paper-collision",
                   help="shipped name (paper-collision, paper-tracking, zhang) or a TOML file path "
                        "(default paper-collision)")
    p.add_argument("--method", choices=METHODS, default=None,
                   help="guidance method (default: the scenario's, safe in every shipped scenario)")
    p.add_argument("--policy", default=None, help='policy file or "default"')
    p.add_argument("--duration", type=_typed(finite_positive, "--duration"), default=None,
                   help="simulated seconds (default: the scenario's)")
    p.add_argument("--lockstep", action="store_true", help="world-driven simulated time, as fast as the agents")
    p.add_argument("--speed", type=_typed(finite_positive, "--speed"), default=1.0,
                   help="real-time factor of the world when not in lockstep")
    p.add_argument("--seed", type=_typed(int_at_least(0), "--seed"), default=0,
                   help="seed of the agents' impairment generators and of the world's sensor noise (the in-process simulator's run 0 of the same seed)")
    p.add_argument("--out", default=None, help="run folder (default runs/fleet-YYYYmmdd-HHMMSS)")
    p.add_argument("--json", action="store_true", help="print one JSON object of the summary")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--quiet", action="store_true", help="no live status line")
    p.add_argument("--wall-timeout", type=_typed(finite_positive, "--wall-timeout"), default=None,
                   help="give up after this many wall seconds")
    p.add_argument("--base-port", type=_typed(int_at_least(1), "--base-port"), default=None,
                   help="first vehicle port (refused, naming what holds them, when its ports are in use; default "
                        "14550 when free and nothing sends to it, else free ports, said on stderr)")
    p.add_argument("--free-ports", action="store_true",
                   help="pick random free ports instead of the defaults (vehicles UDP 14550 + 10 i, radio "
                        "15550, ground station 15560, serial 0 TCP 5760 + 10 i)")
    p.add_argument("--key", default=None, metavar="PATH",
                   help="fleet signing key file (fleet-key new PATH), given to the world and every agent "
                        "(default: a new key for this run only, run folder fleet.key, mode 0600)")
    p.add_argument("--no-sign", action="store_true",
                   help="unsigned links (MAVLink 2 signing off: anyone on the ports can command the fleet)")
    p.add_argument("--autopilot", default="generic", choices=("generic", "ardupilot", "px4"),
                   help="personality of the emulated vehicles; the agents pick their adapter from "
                        "its HEARTBEAT (docs/hardware.md)")
    p.add_argument("--ref-time-offset", action="append", default=[], metavar="SYSID=S",
                   type=_typed(_sysid_offset, "--ref-time-offset"),
                   help="agent SYSID's virtual-leader clock runs S seconds ahead (repeatable)")
    p.add_argument("--barrier-timeout", type=_typed(lambda s, o: _nonneg(s), "--barrier-timeout"), default=None,
                   metavar="S", help="lockstep: the world drops an agent silent for S wall seconds from "
                                     "its barrier (simplant-world --barrier-timeout; default its 10 s)")
    p.add_argument("--partition", default=None, metavar="SYSID=T0:T1", type=_typed(_sysid_window, "--partition"),
                   help="cut agent SYSID's peer link both ways for T0 <= t < T1 (s)")
    p.add_argument("--fault", action="append", default=[], metavar="KIND:AGENT@T[:DURATION]",
                   type=_typed(lambda s, o: parse_fault(s), "--fault"),
                   help="a fault of one agent's process at fleet time T (s): kill:1@140 (SIGKILL), freeze:3@145:10 "
                        "(SIGSTOP for 10 s, then SIGCONT), restart:1@200 (started again, asks for GUIDED); added "
                        "to the scenario's [[faults]]; the rest of the fleet flies on (docs/fleet.md, Faults); repeatable")
    p.add_argument("--wind", default=None, metavar="SPEED@FROM_DEG",
                   help="the world's mean wind, e.g. 10@270 (10 m/s from the west; the scenario's [wind] otherwise)")
    p.add_argument("--turbulence", default=None, choices=("none", "light", "moderate", "severe"),
                   help="the world's Dryden turbulence (docs/safety.md, Wind)")
    p.add_argument("--method-of", action="append", default=[], metavar="AGENT=METHOD",
                   help="one aircraft flies another method than the fleet's, e.g. 2=pid (the scenario's fleet.methods, "
                        "written to the run folder's scenario.toml): its peers take the whole responsibility for their "
                        "pairs with it (docs/safety.md); repeatable")
    add_impairment_options(p)
    return p


def _nonneg(text):
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{text!r}: not a number") from None
    if not (math.isfinite(v) and v >= 0):
        raise ValueError(f"{text!r}: must be a finite number >= 0")
    return v


def _sysid_window(text, option):
    from agent.cli_args import window as _window
    sid, sep, win = str(text).partition("=")
    if not sep or not sid.strip().isdigit() or not 1 <= int(sid) <= 255:
        raise ValueError(f"{option} {text!r}: expected SYSID=T0:T1, e.g. 2=60:80")
    return int(sid), _window(win, option)


def _sysid_offset(text, option):
    from agent.cli_args import finite_seconds as _finite_seconds
    sid, sep, sec = str(text).partition("=")
    if not sep or not sid.strip().isdigit() or not 1 <= int(sid) <= 255:
        raise ValueError(f"{option} {text!r}: expected SYSID=SECONDS, e.g. 2=0.5")
    return int(sid), _finite_seconds(sec, option)




def _impairment_argv(a) -> list[str]:
    out = []
    for name in ("loss", "delay", "jitter", "duplicate", "reorder", "reorder_extra", "burst_enter",
                 "burst_exit", "burst_loss"):
        out += [f"--{name.replace('_', '-')}", repr(float(getattr(a, name)))]
    return out


class Launch:
    def __init__(self, a, scn, scn_arg: str, out: Path, ports: dict | None = None):
        self.a, self.scn, self.scn_arg, self.out = a, scn, scn_arg, out
        self.children: list[procs.Child] = []
        self.world: procs.Child | None = None
        self.agents: list[procs.Child] = []
        self.gcs = None
        self.status_last = 0.0
        self.interrupted = False
        self.failure: str | None = None
        self._tty = sys.stderr.isatty()
        from agent.geo import DEFAULT_HOME
        self.home = tuple(getattr(scn, "home", None) or DEFAULT_HOME)
        self.ports: dict = ports or {}
        self.t0 = time.monotonic()
        self.faults = FaultPlan(getattr(scn, "faults", ()))

    def start(self) -> None:
        a, n, out = self.a, self.a.n, self.out
        ports = self.ports or procs.pick_ports(n, a.base_port, 10, None, None, defaults=not a.free_ports)
        self.ports = ports
        from agent.geo import geodetic_to_ned
        home = self.home
        from tools.launch.gcs import GroundStation
        self.gcs = GroundStation(ports["gcs"], n, lambda la, lo, al: np.asarray(
            geodetic_to_ned(la, lo, al, home), dtype=float).reshape(3), guidance_dt=self.scn.guidance_dt)
        common = ["--scenario", self.scn_arg, "--peer-radio", f"127.0.0.1:{ports['radio']}",
                  "--log", str(out / "agents"), "--no-tlog", "--seed", str(a.seed),
                  "--silence-timeout", "30", *_impairment_argv(a)]
        if a.method:
            common += ["--method", a.method]
        if a.policy:
            common += ["--policy", a.policy]
        if a.lockstep:
            common.append("--lockstep")
        if a.key:
            common += ["--key", a.key]
        if any(f.kind == "freeze" for f in self.faults.faults):
            common.append("--set-mode")      # resumed, an agent asks for GUIDED again (agent/adapters/control.py)
        offsets = dict(a.ref_time_offset)
        for i in range(n):
            extra = ["--ref-time-offset", repr(offsets[i + 1])] if i + 1 in offsets else []
            if a.partition and a.partition[0] == i + 1:
                extra += ["--partition", f"{a.partition[1][0]!r}:{a.partition[1][1]!r}"]
            c = procs.Child(f"agent{i + 1}", procs.python_module(
                "agent.cli", "--connect", f"udpin:127.0.0.1:{ports['vehicles'][i]}", "--sysid", str(i + 1),
                *common, *extra), out)
            self.children.append(c)
            self.agents.append(c)
        for c in self.agents:
            if not procs.wait_for_text(c, "up:", timeout=90.0):
                raise StartError(f"{c.name} did not start: {c.last_line()}")
        wargv = ["--n", str(n), "--scenario", self.scn_arg, "--base-port", str(ports["base"]),
                 "--port-step", "10", "--radio-port", str(ports["radio"]),
                 "--gcs", f"udpout:127.0.0.1:{ports['gcs']}", "--duration", repr(self.duration),
                 "--tlog-dir", str(out / "tlog"), "--json", "--seed", str(a.seed),
                 "--tcp-base-port", str(ports.get("tcp", 0))]
        wargv += ["--lockstep"] if a.lockstep else ["--speed", repr(a.speed)]
        if getattr(a, "barrier_timeout", None) is not None:
            wargv += ["--barrier-timeout", repr(a.barrier_timeout)]
        if a.key:
            wargv += ["--key", a.key]
        if getattr(a, "autopilot", "generic") != "generic":
            wargv += ["--autopilot", a.autopilot]
        self.world = procs.Child("world", procs.python_module("simplant.world_cli", *wargv), out)
        self.children.append(self.world)
        self.t0 = time.monotonic()

    @property
    def duration(self) -> float:
        return float(self.a.duration if self.a.duration is not None else self.scn.duration)

    def status(self, force: bool = False) -> None:
        now = time.monotonic()
        if self.a.quiet or (not force and now - self.status_last < (0.5 if self._tty else 5.0)):
            return
        self.status_last = now
        g = self.gcs
        t = g.sim_time()
        parts = [f"t={t:7.2f}s"]
        e = self._live_errors(t)
        for i in range(self.a.n):
            mode = g.mode[i] or "?"
            blk = self._agent_block(i)
            parts.append(f"{i + 1}:{mode[:6]}/{blk} e={e[i]:6.2f}" if np.isfinite(e[i]) else f"{i + 1}:{mode[:6]}/{blk}")
        parts.append(f"min sep {g.min_sep:6.2f} m" if math.isfinite(g.min_sep) else "min sep -")
        line = "  ".join(parts)
        if self._tty:
            sys.stderr.write("\r" + line[:200].ljust(120))
        else:
            sys.stderr.write(line + "\n")
        sys.stderr.flush()

    def _live_errors(self, t: float) -> np.ndarray:
        """Formation error of each vehicle's last reported position against its place now."""
        if not hasattr(self, "_ref"):
            from agent.reference import reference_trajectory
            grid = np.arange(int(round(self.duration / self.scn.guidance_dt)) + 2) * self.scn.guidance_dt
            self._ref = (grid, reference_trajectory(self.scn, grid))
        from agent.safe.reconfig import places_in_force
        from tools.sim.metrics import formation_error
        grid, ref = self._ref
        k = min(int(round(t / self.scn.guidance_dt)), grid.size - 1)
        f = places_in_force(self.scn, grid[k], ref.psi[k])
        return formation_error(ref.pos[k][None, :2] + f, self.gcs.pos)

    def _agent_block(self, i: int) -> str:
        try:
            with open(self.out / "agents" / f"agent{i + 1}.csv", "rb") as f:
                f.seek(0, 2)
                f.seek(max(0, f.tell() - 400))
                lines = f.read().decode(errors="replace").strip().splitlines()
            s_s = lines[-1].split(",")[10] if len(lines) > 1 else ""
            return {"-1": "DEC", "1": "PID"}.get(s_s, "-")
        except (OSError, IndexError):
            return "-"

    def wait(self) -> None:
        a = self.a
        while True:
            self.gcs.poll()
            self.status()
            if self.world.poll() is not None:
                self.gcs.poll()
                break
            self.faults.tick(self, self.gcs.sim_time())
            for i, c in enumerate(self.agents):
                rc = c.poll()
                if rc is not None and i in self.faults.dead:
                    continue                             # killed on purpose: the fleet flies on
                if rc is not None:
                    if rc == 0 and procs.world_ends(self.world, 5.0, self.gcs.poll):   # powered off: the end
                        self.gcs.poll()
                        return
                    self.failure = f"{c.name} exited with status {rc}: {c.last_line()}"
                    return
            if a.wall_timeout is not None and time.monotonic() - self.t0 > a.wall_timeout:
                self.failure = f"wall timeout of {a.wall_timeout:g} s"
                return
            time.sleep(0.02)

    def restart_agent(self, i: int) -> None:
        """Agent ``i`` (0-based) started again with its own command and ``--set-mode`` (its
        vehicle is in CRUISE: it asks for GUIDED); its earlier logs kept as ``agentN-lifeK.*``."""
        old = self.agents[i]
        life = sum(1 for c in self.children if c.name == f"agent{i + 1}" or c.name.startswith(f"agent{i + 1}-"))
        for ext in ("csv", "json"):
            src = self.out / "agents" / f"agent{i + 1}.{ext}"
            if src.exists():
                src.rename(src.with_name(f"agent{i + 1}-life{life}.{ext}"))
        argv = old.argv if "--set-mode" in old.argv else [*old.argv, "--set-mode"]
        c = procs.Child(f"agent{i + 1}-restart{life}", argv, self.out)
        self.children.append(c)
        self.agents[i] = c

    def stop(self) -> None:
        for i in self.faults.frozen:                     # a stopped agent must run to take SIGTERM
            self.agents[i].signal_group(signal.SIGCONT)
        if self.world is not None:
            procs.stop_all([self.world])                 # world first: it flushes its tlogs
        procs.stop_all(self.agents)
        if self.gcs is not None:
            self.gcs.close()
        if not self.a.quiet:
            self.status(force=True)
            if self._tty:
                sys.stderr.write("\n")


def summarize_run(launch: Launch) -> dict:
    from tools.sim.metrics import table, to_jsonable
    a, scn, out = launch.a, launch.scn, launch.out
    world = {}
    try:
        txt = (out / "world.out").read_text().strip()
        world = json.loads(txt.splitlines()[-1]) if txt else {}
    except (OSError, ValueError, IndexError):
        pass
    agents = []
    for i in range(a.n):
        try:
            agents.append(json.loads((out / "agents" / f"agent{i + 1}.json").read_text()))
        except (OSError, ValueError):
            agents.append({"sysid": i + 1, "missing": True})
    from agent.geo import geodetic_to_ned
    data = runfolder.collect(out, a.n, lambda la, lo, al: geodetic_to_ned(la, lo, al, launch.home),
                             scn.guidance_dt)
    res = {"run_dir": str(out), "scenario": scn.name, "n": a.n, "method": a.method or scn.guidance.method,
           "methods": list(scn.override({"guidance.method": a.method}).methods if a.method else scn.methods),
           "lockstep": a.lockstep, "seed": a.seed, "impairment": impairment_from_args(a).__dict__,
           "ports": launch.ports, "signed": bool(getattr(a, "key", None)), "interrupted": launch.interrupted, "failure": launch.failure,
           "world": world, "agents": agents, "samples": int(data["t"].size),
           "faults": launch.faults.log if getattr(launch, "faults", None) is not None else [],
           "pids": {c.name: c.pid for c in launch.children}}
    gcs = getattr(launch, "gcs", None)
    live = gcs.min_sep if gcs is not None else math.inf
    res["live_min_sep"] = live if math.isfinite(live) else None      # the status line's "min sep"
    wall = world.get("wall_time")
    sim = float(data["t"][-1]) if data["t"].size else 0.0
    res.update(sim_time=sim, wall_time=wall, speedup=(sim / wall) if wall else None)
    if data["t"].size > 1:
        summ, params = runfolder.metrics(scn, data)
        runfolder.write_csvs(out, data)
        m = to_jsonable(summ, params)
        e_end = data["e"][-1]
        res["metrics"] = m
        res["final_error"] = [float(x) for x in e_end]
        res["formation_achieved"] = bool(np.all(e_end <= scn.formation.r_d))
        res["collision"] = bool(m["collision"][0])
        res["mdba"] = m["mdba"][0]
        if scn.intruders:               # the fleet's true distance to the intruders (their straight lines)
            from simplant.adsb import IntruderTraffic
            q = IntruderTraffic(scn, launch.home, scn.dt).positions(data["t"])          # (T, K, 3)
            dq = np.linalg.norm(data["pos"][:, :, None, :] - q[:, None, :, :], axis=-1)
            res["traffic_min"] = float(np.nanmin(dq))
        res["table"] = table(summ)
        if not a.no_figures:
            try:
                res["figures"] = runfolder.figures(out, scn, data, res["method"])
            except Exception as e:  # noqa: BLE001 - figures never fail a flight
                res["figures_error"] = f"{type(e).__name__}: {e}"
                print(f"fleet-launch: figures not written: {res['figures_error']} (the flight's data are in "
                      f"{out})", file=sys.stderr)
    (out / "metrics.json").write_text(json.dumps({k: v for k, v in res.items() if k != "table"}, indent=1))
    return res


class StartError(RuntimeError):
    """A child did not start (a user's error as a rule: bad value, policy file, port clash)."""


def _check_fleet(p, a, scn) -> None:
    """``--n`` against the scenario (a file flies its own N), the options naming agents."""
    from agent.scenario import shipped_scenarios
    if a.n is None:
        a.n = scn.n_agents
    elif a.n != scn.n_agents and a.scenario not in shipped_scenarios():
        p.error(f"--n {a.n}: scenario file {a.scenario!r} flies its own N = {scn.n_agents} (its "
                f"[formation] thetas); --n resizes only the shipped scenarios ({', '.join(shipped_scenarios())}); "
                f"leave --n out")
    if a.base_port is not None and a.base_port + 10 * (a.n - 1) > 65535:
        p.error(f"--base-port {a.base_port}: vehicle {a.n}'s port {a.base_port} + 10 x {a.n - 1} = "
                f"{a.base_port + 10 * (a.n - 1)} exceeds 65535")
    if a.partition and a.partition[0] > a.n:
        p.error(f"--partition {a.partition[0]}=...: no agent {a.partition[0]} in a fleet of {a.n}")
    for sid, _ in a.ref_time_offset:
        if sid > a.n:
            p.error(f"--ref-time-offset {sid}=...: no agent {sid} in a fleet of {a.n}")


def _check_policy(p, a, scn, method) -> None:
    """The policy the agents will load, loaded once here (solved and cached when no shipped
    file fits): a bad file is one line before anything starts."""
    flown = [m for m in scn.override({"guidance.method": method}).methods if m in ("hybrid", "decpomdp")]
    if not flown:
        return
    over = {"guidance.method": flown[0]}
    if a.policy not in (None, "default"):
        over["guidance.policy"] = str(Path(a.policy).resolve())
        a.policy = over["guidance.policy"]
    try:
        load_policy(scn.override(over), say=lambda m: print(f"fleet-launch: {m}", file=sys.stderr, flush=True))
    except Exception as e:  # noqa: BLE001 - OSError, ValueError, PolicyFileError...: one line
        what = f"--policy {a.policy!r}" if a.policy not in (None, "default") else f"--n {a.n}: no policy for method {method!r}"
        p.error(f"{what}: {e}")


def _check_key(p, a) -> None:
    """A given ``--key`` checked (before the run folder exists), or refused beside --no-sign."""
    if a.no_sign and a.key:
        p.error("--key and --no-sign: choose one")
    if a.key:
        key_from_args(p, a.key)
        a.key = str(Path(a.key).resolve())


def _sign(p, a, out: Path) -> None:
    """``a.key``: the given key file, a new per-run one in the run folder, or None (--no-sign)."""
    if a.no_sign or a.key:
        return
    from agent.link.signing import new_key_file
    path = out / "fleet.key"
    try:
        new_key_file(path, force=True)     # 32 random bytes, mode 0600, this run only
    except OSError as e:
        p.error(f"--out {str(out)!r}: cannot write the run's signing key: {e.strerror or e}")
    a.key = str(path.resolve())


def main(argv: list[str] | None = None) -> int:
    p = build_parser()
    a = p.parse_args(argv)
    try:
        return _run(p, a)
    except SystemExit:
        raise
    except KeyboardInterrupt:
        print("fleet-launch: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # noqa: BLE001 - never a traceback on the terminal: one line, the rest kept
        import traceback
        out = getattr(a, "_out", None)
        where = ""
        if out is not None:
            try:
                (out / "fleet-launch.err").write_text(traceback.format_exc())
                where = f" (details in {out / 'fleet-launch.err'}; run folder kept)"
            except OSError:
                pass
        print(f"fleet-launch: error: {type(e).__name__}: {e}{where}", file=sys.stderr)
        return 1


def _run(p, a) -> int:
    try:
        impairment_from_args(a)
    except ValueError as e:
        p.error(str(e))
    scn = scenario_from_args(p, a.scenario)
    _check_fleet(p, a, scn)
    _check_key(p, a)
    out = Path(a.out) if a.out else Path("runs") / time.strftime("fleet-%Y%m%d-%H%M%S")
    method = a.method or scn.guidance.method
    if method == "safe" and a.n > MAX_AGENTS:
        p.error(f"--n {a.n}: the safe guidance coordinates at most {MAX_AGENTS} agents (its plan's bit masks); "
                f"for more, fly the PID guidance: --method pid")
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / "agents").mkdir(exist_ok=True)
    except OSError as e:
        p.error(f"--out {str(out)!r}: {e.strerror or e}")
    a._out = out
    _sign(p, a, out)
    scn_arg = a.scenario
    if a.n != scn.n_agents:
        from agent.scenario import load_scenario
        from tools.launch.scaled import scaled_scenario
        # the safe guidance wants places more than 2 D_s apart (docs/safety.md): a wider circle
        spacing = PLACE_SPACING if method == "safe" else None
        scn_arg = str(scaled_scenario(scn, a.n, out / "scenario.toml", spacing=spacing, method=a.method))
        scn = load_scenario(scn_arg)
    from tools.launch.ports import PortsInUse, plan
    try:                               # before anything starts: never join another fleet
        ports, note = plan(a.n, a.base_port, 10, a.free_ports)
    except PortsInUse as e:
        p.error(str(e))
    except OSError as e:
        p.error(f"ports: {e}")
    if note:
        print(f"fleet-launch: {note}", file=sys.stderr, flush=True)
    over = {}
    if a.method_of:                    # some aircraft fly another method: every agent reads who from the scenario
        from agent.scenario_specs import methods_with
        try:
            over["fleet.methods"] = methods_with(scn, a.method_of)
        except ValueError as e:
            p.error(str(e).splitlines()[0])
    if a.wind is not None:             # the world's air (its autopilots tell the agents the wind)
        from agent.scenario_specs import parse_wind
        try:
            over.update(parse_wind(a.wind))
        except ValueError as e:
            p.error(str(e))
    if a.turbulence is not None:
        over["wind.turbulence"] = a.turbulence
    if over:                           # written to the run folder: the world and every agent read the same file
        from tools.launch.scaled import dumps_toml
        try:
            scn = scn.override(over)
        except ValueError as e:
            p.error(str(e).splitlines()[0])
        scn_arg = str(out / "scenario.toml")
        Path(scn_arg).write_text(dumps_toml(scn.raw))
    _check_policy(p, a, scn, method)
    if a.fault:                        # the command line's faults after the scenario's own, checked alike
        try:
            scn = scn.override({"faults": list(scn.raw.get("faults", [])) + list(a.fault)})
        except ValueError as e:
            p.error(str(e).splitlines()[0])
    from tools.warmup import warm_up
    warm_up(verbose=not a.json)        # compiled once here, loaded from the cache by the children
    launch = Launch(a, scn, scn_arg, out, ports)
    code = 0
    started = False
    try:
        launch.start()
        started = True
        launch.wait()
    except KeyboardInterrupt:
        launch.interrupted = True
    except (RuntimeError, OSError) as e:
        launch.failure = str(e)
    finally:
        try:
            launch.stop()
        except KeyboardInterrupt:
            procs.stop_all(launch.children, grace=0.5)
    if launch.failure:
        print(f"fleet-launch: error: {launch.failure}" + ("" if started else f" (run folder {out} kept)"),
              file=sys.stderr)
        code = 1 if started else 2
    res = summarize_run(launch)
    if a.json:
        print(json.dumps({k: v for k, v in res.items() if k != "table"}))
    elif started:
        print(res.get("table", "(no samples)"))
        if res.get("speedup"):
            ok = res.get("formation_achieved") and not res.get("collision")
            verdict = ("formation achieved" if ok else
                       f"COLLISION (MDBA {res['mdba']:.2f} m < r_s {scn.formation.r_s:g} m)" if res.get("collision")
                       else "formation NOT achieved")
            print(f"sim {res['sim_time']:.2f} s in {res['wall_time']:.2f} s wall ({res['speedup']:.2f}x), "
                  f"{verdict}; run folder {out}")
    return code if not launch.interrupted else 130


if __name__ == "__main__":
    raise SystemExit(main())
