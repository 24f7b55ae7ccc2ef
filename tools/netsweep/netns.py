"""Kernel impairment mode of net-sweep (docs/network.md, "Kernel mode"): real packets, real stack.

Every (point, seed) builds its own network: one namespace for the world (``hf<pid>-w``) and one
per agent (``hf<pid>-a1`` .. ``-aN``), each agent joined to the world by its own veth pair,
created directly inside the namespaces (nothing is added to the caller's namespace). Addresses,
private and **only ever configured inside these namespaces** (never routed anywhere else):

- world: ``10.213.0.1/32`` on its loopback (the world binds every socket there: vehicle links,
  radio port 15550);
- agent i (1-based): veth ``vw<i>`` (world side) ``10.213.<i>.1/30`` <-> ``va`` (agent side)
  ``10.213.<i>.2/30``; the agent's default route is ``10.213.<i>.1``, the world routes
  ``10.213.<i>.0/30`` over ``vw<i>`` (connected route). No forwarding: agents only talk to the
  world.

The world (``simplant-world --host 10.213.0.1 --agent-host 10.213.1.2,...``) sends vehicle i's
stream to ``10.213.<i>.2:14550+10(i-1)``; agent i listens there (``--connect udpin:0.0.0.0:P``)
and sends its peer broadcasts to the radio ``10.213.0.1:15550``; the radio relays to the
address each agent's packets came from, so peer packets cross the veths twice.

Impairment, on the **agent-side egress** (``va``) and **only on the peer-radio traffic** (IPv4
UDP to the radio port), two backends, picked by what the kernel offers (:func:`kernel_support`):

- ``netem`` (kernel with sch_netem): a ``prio`` root qdisc whose priomap sends everything to
  band 2 (no impairment) and a u32 filter (UDP, destination port = the radio port) to band 3,
  which holds ``netem loss random X% delay Yms [jitter]`` (``loss gemodel`` for bursts). Loss,
  delay, jitter and bursts all in the kernel; the agents' own impairment is off (null).
- ``bpf`` (kernel without sch_netem but with clsact + cls_bpf, e.g. this project's CI VM):
  a classic-BPF direct-action filter on the clsact egress hook drops a radio-port packet when
  the kernel's ``prandom`` u32 (``ld rand``) is below ``loss * 2^32``. Only the **loss** is in
  the kernel; a fixed delay / jitter cannot be made without netem, so it stays with the
  sender (the agents get ``--delay/--jitter`` and loss 0). Bursts are not supported.

Either way a packet is lost once, before the radio, for every receiver at once - the same
semantics as the sender-side impairment (agent/impairment.py) - and the vehicle link and the
radio->agent direction are untouched.

Runs are real time (``--speed 1``, not lockstep: netem could drop the lockstep end-of-step
marker and stall the barrier). Teardown is unconditional (try/finally, SIGTERM turned into an
exception while a run is active): processes started in the namespaces are stopped by their
process group, any pid still inside a namespace (``ip netns pids``) is killed by pid, then
``ip netns del`` removes the namespace and its veths. Namespace names carry the pid of the
process that made them plus a per-run counter, so concurrent runs never collide.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path
from types import SimpleNamespace

SUBNET = "10.213.0.0/16"               # documented range; used inside our namespaces only
WORLD_ADDR = "10.213.0.1"
BASE_PORT, PORT_STEP, RADIO_PORT = 14550, 10, 15550
MAX_AGENTS = 250
_counter = 0


def prefix() -> str:
    """Name prefix of every namespace this process creates: ``hf<pid>``."""
    return f"hf{os.getpid()}"


def _ip(*args: str, check: bool = True, timeout: float = 10.0) -> subprocess.CompletedProcess:
    r = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=timeout)
    if check and r.returncode != 0:
        raise OSError(f"ip {' '.join(args)}: {(r.stderr or r.stdout).strip()}")
    return r


def _tc(ns: str, *args: str) -> None:
    r = subprocess.run(["ip", "netns", "exec", ns, "tc", *args], capture_output=True, text=True, timeout=10.0)
    if r.returncode != 0:
        raise OSError(f"tc {' '.join(args)} (in {ns}): {(r.stderr or r.stdout).strip()}")


def kernel_support() -> dict:
    """{"backend": "netem" | "bpf" | None, "reason": one line when None (or why not netem)}."""
    reason = _basic_reason()
    if reason:
        return {"backend": None, "reason": reason}
    ns = f"{prefix()}-probe{time.monotonic_ns() % 100000}"
    try:
        r = _ip("netns", "add", ns, check=False)
        if r.returncode != 0:
            return {"backend": None, "reason": f"ip netns add failed: {(r.stderr or r.stdout).strip()}"}
        _ip("-n", ns, "link", "set", "lo", "up")
        try:
            _tc(ns, "qdisc", "add", "dev", "lo", "root", "handle", "1:", "prio", "bands", "3")
            _tc(ns, "qdisc", "add", "dev", "lo", "parent", "1:3", "handle", "30:", "netem", "delay", "1ms")
            return {"backend": "netem", "reason": None}
        except (OSError, subprocess.TimeoutExpired) as e:
            no_netem = f"the kernel has no sch_netem/sch_prio (tc: {str(e).rsplit('Error: ', 1)[-1]})"
        try:
            _tc(ns, "qdisc", "add", "dev", "lo", "clsact")
            _tc(ns, "filter", "add", "dev", "lo", "egress", "bpf", "da", "bytecode", bpf_drop_bytecode(0.5, RADIO_PORT))
            return {"backend": "bpf", "reason": no_netem + "; loss by a cls_bpf random drop, delay by the sender"}
        except (OSError, subprocess.TimeoutExpired) as e:
            return {"backend": None, "reason": f"{no_netem} and no clsact/cls_bpf ({e})"}
    except (OSError, subprocess.TimeoutExpired) as e:
        return {"backend": None, "reason": f"ip netns add failed: {e}"}
    finally:
        _ip("netns", "del", ns, check=False)


def bpf_drop_bytecode(loss: float, port: int) -> str:
    """Classic BPF (tc ``bytecode`` syntax), direct action on an Ethernet frame: IPv4 UDP to
    ``port`` -> TC_ACT_SHOT (2) when ``ld rand`` < loss * 2^32, else TC_ACT_OK (0)."""
    thr = min(int(round(float(loss) * 2 ** 32)), 2 ** 32 - 1)
    prog = [(0x28, 0, 0, 12),            # ldh [12]            ethertype
            (0x15, 0, 8, 0x0800),        # jeq #IPv4 else ok
            (0x30, 0, 0, 23),            # ldb [23]            IP protocol
            (0x15, 0, 6, 17),            # jeq #UDP else ok
            (0xb1, 0, 0, 14),            # ldxb 4*([14]&0xf)   IP header length
            (0x48, 0, 0, 16),            # ldh [x+16]          UDP destination port
            (0x15, 0, 3, int(port)),     # jeq #port else ok
            (0x20, 0, 0, 0xfffff038),    # ld rand             (SKF_AD_OFF + SKF_AD_RANDOM)
            (0x35, 1, 0, thr),           # jge #thr -> ok
            (0x06, 0, 0, 2),             # ret #TC_ACT_SHOT
            (0x06, 0, 0, 0)]             # ok: ret #TC_ACT_OK
    return ",".join([str(len(prog))] + [f"{c} {jt} {jf} {k}" for c, jt, jf, k in prog])


def unavailable_reason() -> str | None:
    """None when kernel mode can run here (either backend); else one line saying why not."""
    return kernel_support()["reason"] if kernel_support()["backend"] is None else None


def _basic_reason() -> str | None:
    if not sys.platform.startswith("linux"):
        return f"kernel mode needs Linux network namespaces (platform {sys.platform})"
    if os.geteuid() != 0:
        return "kernel mode needs root (ip netns add, tc qdisc); run as root or use --engine sitl"
    missing = [t for t in ("ip", "tc") if shutil.which(t) is None]
    if missing:
        return (f"kernel mode needs {' and '.join(missing)} (package iproute2: apt-get install -y iproute2)")
    return None


def netem_args(imp) -> list[str]:
    """``tc ... netem`` arguments for an ImpairmentConfig-like object (loss, delay, jitter,
    burst_*); the same model as agent/impairment.py (Gilbert-Elliott: loss in good state =
    ``loss``, in bad = ``burst_loss``)."""
    def pct(x):
        return f"{100.0 * float(x):.6g}%"

    def ms(x):
        return f"{1000.0 * float(x):.6g}ms"
    a = ["netem", "limit", "10000", "delay", ms(imp.delay)]
    if imp.jitter > 0:
        a += [ms(imp.jitter)]        # no distribution table: netem draws uniformly in delay +- jitter
    if getattr(imp, "burst_enter", 0) > 0:
        a += ["loss", "gemodel", pct(imp.burst_enter), pct(imp.burst_exit), pct(imp.burst_loss), pct(imp.loss)]
    else:
        a += ["loss", "random", pct(imp.loss)]
    return a


class Topology:
    """The namespaces and veths of one run; a context manager that always tears them down."""

    def __init__(self, n: int, imp, radio_port: int = RADIO_PORT, backend: str = "netem"):
        global _counter
        if not 1 <= n <= MAX_AGENTS:
            raise ValueError(f"netns mode: 1..{MAX_AGENTS} agents, not {n}")
        if backend not in ("netem", "bpf"):
            raise ValueError(f"netns backend {backend!r}: netem or bpf")
        if backend == "bpf" and getattr(imp, "burst_enter", 0) > 0:
            raise ValueError("netns bpf backend: bursts need netem (this kernel has none)")
        _counter += 1
        self.n, self.imp, self.radio_port, self.backend = n, imp, radio_port, backend
        self.tag = f"{prefix()}r{_counter}"
        self.world = f"{self.tag}-w"
        self.agents = [f"{self.tag}-a{i}" for i in range(1, n + 1)]
        self.created: list[str] = []

    def agent_addr(self, i: int) -> str:        # i 1-based
        return f"10.213.{i}.2"

    def up(self) -> None:
        w = self.world
        for ns in [w, *self.agents]:
            _ip("netns", "add", ns)
            self.created.append(ns)
            _ip("-n", ns, "link", "set", "lo", "up")
        _ip("-n", w, "addr", "add", f"{WORLD_ADDR}/32", "dev", "lo")
        for i, ns in enumerate(self.agents, start=1):
            vw = f"vw{i}"
            _ip("-n", w, "link", "add", vw, "type", "veth", "peer", "name", "va", "netns", ns)
            _ip("-n", w, "addr", "add", f"10.213.{i}.1/30", "dev", vw)
            _ip("-n", w, "link", "set", vw, "up")
            _ip("-n", ns, "addr", "add", f"10.213.{i}.2/30", "dev", "va")
            _ip("-n", ns, "link", "set", "va", "up")
            _ip("-n", ns, "route", "add", "default", "via", f"10.213.{i}.1", "dev", "va")
            if self.backend == "bpf":    # loss only: random drop of UDP-to-radio on the egress hook
                _tc(ns, "qdisc", "add", "dev", "va", "clsact")
                _tc(ns, "filter", "add", "dev", "va", "egress", "bpf", "da", "bytecode",
                    bpf_drop_bytecode(self.imp.loss, self.radio_port))
                continue
            # egress of the agent side: band 2 (1:2) for everything, band 3 (1:3, netem) for UDP to the radio
            _tc(ns, "qdisc", "add", "dev", "va", "root", "handle", "1:", "prio", "bands", "3",
                "priomap", *(["1"] * 16))
            _tc(ns, "qdisc", "add", "dev", "va", "parent", "1:3", "handle", "30:", *netem_args(self.imp))
            _tc(ns, "filter", "add", "dev", "va", "parent", "1:0", "protocol", "ip", "prio", "1", "u32",
                "match", "ip", "protocol", "17", "0xff", "match", "ip", "dport", str(self.radio_port), "0xffff",
                "flowid", "1:3")

    def qdisc_stats(self) -> dict:
        """``tc -s qdisc`` of every agent's netem: {ns: {"sent": packets, "dropped": packets}}."""
        out = {}
        if self.backend != "netem":
            return out
        for ns in self.agents:
            r = subprocess.run(["ip", "netns", "exec", ns, "tc", "-s", "-j", "qdisc", "show", "dev", "va"],
                               capture_output=True, text=True, timeout=10.0)
            try:
                for q in json.loads(r.stdout or "[]"):
                    if q.get("kind") == "netem":
                        out[ns] = {"sent": q.get("packets"), "dropped": q.get("drops")}
            except ValueError:
                pass
        return out

    def down(self) -> None:
        """Kill any process still in our namespaces (by pid), delete them (veths go with them)."""
        for ns in reversed(self.created):
            r = _ip("netns", "pids", ns, check=False)
            for pid in (r.stdout or "").split():
                try:
                    os.kill(int(pid), signal.SIGKILL)
                except (ProcessLookupError, ValueError, PermissionError):
                    pass
        for ns in reversed(self.created):
            for _ in range(20):
                if _ip("netns", "del", ns, check=False).returncode == 0 or ns not in list_namespaces():
                    break
                time.sleep(0.1)
        self.created = [ns for ns in self.created if ns in list_namespaces()]

    def __enter__(self):
        try:
            self.up()
        except BaseException:
            self.down()
            raise
        return self

    def __exit__(self, *exc):
        self.down()
        return False


def list_namespaces(pfx: str | None = None) -> list[str]:
    r = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, timeout=10.0)
    names = [line.split()[0] for line in (r.stdout or "").splitlines() if line.strip()]
    return [x for x in names if pfx is None or x.startswith(pfx)]


@contextmanager
def _sigterm_raises():
    """While a run is active, SIGTERM raises KeyboardInterrupt so the finally blocks run."""
    import threading
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def h(signum, frame):
        raise KeyboardInterrupt
    old = signal.signal(signal.SIGTERM, h)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _in_ns(ns: str, argv: list[str]) -> list[str]:
    return ["ip", "netns", "exec", ns, *argv]


def fly(scenario: str, imp, seed: int, duration: float, out: Path, n: int | None = None,
        timeout: float = 300.0, no_figures: bool = True, backend: str | None = None) -> dict:
    """One real-time flight in namespaces with netem on the peer-radio traffic; fleet-launch's
    JSON summary (tools/fleet_launch.summarize_run) plus ``netns`` (names, netem counters)."""
    from agent.impairment import ImpairmentConfig
    from agent.scenario import load_scenario
    from tools.fleet_launch import summarize_run
    from tools.launch import procs

    scn = load_scenario(scenario)
    n = n or scn.n_agents
    if n != scn.n_agents:
        raise ValueError("netns mode flies the scenario's own fleet size")
    out = Path(out)
    (out / "agents").mkdir(parents=True, exist_ok=True)
    py = sys.executable
    failure, interrupted = None, False
    agents: list = []
    world = None
    if backend is None:
        ks = kernel_support()
        if ks["backend"] is None:
            raise OSError(f"kernel mode not available: {ks['reason']}")
        backend = ks["backend"]
    topo = Topology(n, imp, backend=backend)
    sender = [] if backend == "netem" else ["--delay", repr(float(imp.delay)), "--jitter", repr(float(imp.jitter))]
    stats: dict = {}
    t0 = time.monotonic()
    with _sigterm_raises():
        try:
            with topo:
                common = ["--scenario", scenario, "--peer-radio", f"{WORLD_ADDR}:{RADIO_PORT}",
                          "--log", str(out / "agents"), "--no-tlog", "--seed", str(seed),
                          "--silence-timeout", "30", "--startup-timeout", "60", *sender]
                for i in range(1, n + 1):
                    port = BASE_PORT + PORT_STEP * (i - 1)
                    c = procs.Child(f"agent{i}", _in_ns(topo.agents[i - 1], [
                        py, "-m", "agent.cli", "--connect", f"udpin:0.0.0.0:{port}", "--sysid", str(i),
                        *common]), out, env={"OMP_NUM_THREADS": "1"})
                    agents.append(c)
                for c in agents:
                    if not procs.wait_for_text(c, "up:", timeout=90.0):
                        raise RuntimeError(f"{c.name} did not start: {c.stderr_text().strip()[-300:]}")
                world = procs.Child("world", _in_ns(topo.world, [
                    py, "-m", "simplant.world_cli", "--n", str(n), "--scenario", scenario,
                    "--host", WORLD_ADDR, "--agent-host", ",".join(topo.agent_addr(i) for i in range(1, n + 1)),
                    "--base-port", str(BASE_PORT), "--port-step", str(PORT_STEP), "--radio-port", str(RADIO_PORT),
                    "--duration", repr(float(duration)), "--tlog-dir", str(out / "tlog"), "--json",
                    "--seed", str(seed), "--speed", "1"]), out, env={"OMP_NUM_THREADS": "1"})
                t0 = time.monotonic()
                while world.poll() is None:
                    dead = [c for c in agents if c.poll() is not None]
                    if dead:
                        failure = f"{dead[0].name} exited with status {dead[0].poll()}: " \
                                  f"{dead[0].stderr_text().strip()[-300:]}"
                        break
                    if time.monotonic() - t0 > timeout:
                        failure = f"wall timeout of {timeout:g} s"
                        break
                    time.sleep(0.05)
                stats = topo.qdisc_stats()
                procs.stop_all([world] if world else [])
                procs.stop_all(agents)
        except KeyboardInterrupt:
            interrupted = True
        except (RuntimeError, OSError, subprocess.TimeoutExpired) as e:
            failure = str(e)
        finally:
            procs.stop_all(([world] if world else []) + agents, grace=2.0)
    a = SimpleNamespace(n=n, method=None, lockstep=False, seed=seed, no_figures=no_figures,
                        **{k: getattr(imp, k) for k in ("loss", "delay", "jitter", "duplicate", "reorder",
                                                        "reorder_extra", "burst_enter", "burst_exit",
                                                        "burst_loss")})
    launch = SimpleNamespace(a=a, scn=scn, out=out, home=_home(scn), interrupted=interrupted, failure=failure,
                             ports={"vehicles": [BASE_PORT + PORT_STEP * i for i in range(n)],
                                    "radio": RADIO_PORT, "world": WORLD_ADDR},
                             children=([world] if world else []) + agents)
    try:
        res = summarize_run(launch)
    except Exception as e:  # noqa: BLE001 - e.g. no tlog when the world never started
        res = {"run_dir": str(out), "scenario": scenario, "n": n, "failure": failure or f"{type(e).__name__}: {e}",
               "agents": [], "world": {}}
    res["mode"] = "netns"
    res["netns"] = {"backend": backend, "namespaces": [topo.world, *topo.agents],
                    "kernel": netem_args(imp) if backend == "netem" else
                    {"bpf_drop": imp.loss, "sender_delay": imp.delay, "sender_jitter": imp.jitter},
                    "qdisc": stats, "left": list_namespaces(topo.tag)}
    res["peer_loss"] = peer_loss(res)
    if interrupted:
        raise KeyboardInterrupt
    return res


def _home(scn):
    from agent.geo import DEFAULT_HOME
    return tuple(getattr(scn, "home", None) or DEFAULT_HOME)


def fly_sender_side(scenario: str, imp, seed: int, duration: float, out: Path, timeout: float = 300.0) -> dict:
    """The same real-time flight over loopback with the agents' sender-side impairment
    (``fleet-launch`` without ``--lockstep``), for comparison."""
    argv = [sys.executable, "-m", "tools.fleet_launch", "--scenario", scenario, "--seed", str(seed),
            "--out", str(out), "--json", "--quiet", "--free-ports", "--no-figures",
            "--duration", repr(float(duration)), "--wall-timeout", repr(float(timeout))]
    for k in ("loss", "delay", "jitter", "burst_enter", "burst_exit", "burst_loss"):
        argv += [f"--{k.replace('_', '-')}", repr(float(getattr(imp, k)))]
    r = subprocess.run(argv, capture_output=True, text=True, timeout=timeout + 60,
                       env={**os.environ, "OMP_NUM_THREADS": "1"})
    try:
        res = json.loads(r.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        raise RuntimeError(f"fleet-launch exit {r.returncode}: {r.stderr.strip()[-300:]}") from None
    res["mode"] = "sender"
    res["peer_loss"] = peer_loss(res)
    return res


def peer_loss(res: dict) -> dict:
    """Measured peer-packet loss of a flight from the agents' JSON summaries (and the world's radio).

    ``submitted``: peer packets the agents' guidance handed to the link (the impairer's
    ``submitted``; without an impairer every packet is sent: ``radio_sent``). ``at_radio`` =
    1 - packets the radio received / submitted. ``at_receivers`` = 1 - peer packets the agents
    received / ((N - 1) submitted) (the radio relays each packet to N - 1 agents, several in one
    datagram, so the agents count frames: ``radio_packets``; a few at the start reach no one:
    ``unreachable``, counted by the world)."""
    ags = [a for a in res.get("agents", []) if not a.get("missing")]
    n = max(1, int(res.get("n", len(ags) or 1)))
    sub = sum((a.get("impairment") or {}).get("submitted", a.get("radio_sent", 0)) for a in ags)
    rcv = sum(a.get("radio_packets", a.get("radio_received", 0)) for a in ags)
    radio = (res.get("world") or {}).get("radio") or {}
    out = {"submitted": sub, "received": rcv, "radio_rx": radio.get("rx"),
           "unreachable": radio.get("unreachable", 0)}
    if sub:
        out["at_receivers"] = 1.0 - (rcv + out["unreachable"]) / ((n - 1) * sub) if n > 1 else None
        out["at_radio"] = 1.0 - radio["rx"] / sub if radio.get("rx") is not None else None
    return out


def _imp(p):
    from agent.impairment import ImpairmentConfig
    return ImpairmentConfig(loss=p.loss, delay=p.delay, jitter=p.jitter, burst_enter=p.burst_enter,
                            burst_exit=p.burst_exit, burst_loss=p.burst_loss)


def run_point_sender(p, seed: int, duration: float, timeout: float = 300.0) -> dict:
    """One net-sweep row of engine ``rt``: the real-time flight with sender-side impairment."""
    from tools.netsweep import sweep as sw
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="netsweep-rt-") as tmp:
        try:
            res = fly_sender_side(p.scenario, _imp(p), seed, duration, Path(tmp) / "run", timeout=timeout)
        except (RuntimeError, OSError, subprocess.TimeoutExpired) as e:
            return sw._row("rt", p, seed, duration, error=str(e)[-300:], wall_s=round(time.perf_counter() - t0, 3))
    row = sw.result_row("rt", p, seed, res, time.perf_counter() - t0)
    pl = res["peer_loss"]
    if pl.get("at_receivers") is not None:
        row["peer_delivery"] = 1.0 - pl["at_receivers"]
    return row


def run_point(p, seed: int, duration: float | None, timeout: float = 300.0, keep: Path | None = None,
              backend: str | None = None) -> dict:
    """One net-sweep row (tools/netsweep/sweep.py) flown in kernel mode."""
    from agent.impairment import ImpairmentConfig
    from tools.netsweep import sweep as sw
    t0 = time.perf_counter()
    if duration is None:
        from agent.scenario import load_scenario
        duration = float(load_scenario(p.scenario).duration)
    imp = ImpairmentConfig(loss=p.loss, delay=p.delay, jitter=p.jitter, burst_enter=p.burst_enter,
                           burst_exit=p.burst_exit, burst_loss=p.burst_loss)
    with tempfile.TemporaryDirectory(prefix="netsweep-netns-") as tmp:
        out = keep or Path(tmp) / "run"
        try:
            res = fly(p.scenario, imp, seed, duration, out, timeout=timeout, backend=backend)
        except (RuntimeError, OSError, ValueError) as e:
            return sw._row("netns", p, seed, duration, error=str(e)[-300:],
                           wall_s=round(time.perf_counter() - t0, 3))
    row = sw.result_row("netns", p, seed, res, time.perf_counter() - t0)
    pl = res["peer_loss"]
    if pl.get("at_receivers") is not None:
        row["peer_delivery"] = 1.0 - pl["at_receivers"]
    return row
