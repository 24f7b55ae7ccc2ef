"""Kernel impairment mode of net-sweep (docs/network.md, "Kernel mode"): real packets, real stack.
The flights (:func:`fly`, :func:`fly_sender_side`, the sweep rows); the namespaces, veths and
kernel impairment they run in are :mod:`tools.netsweep.topology`.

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
import signal
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path
from types import SimpleNamespace

from .topology import (BASE_PORT, PORT_STEP, RADIO_PORT, WORLD_ADDR, Topology, kernel_support,
                       list_namespaces, netem_args)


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
                        raise RuntimeError(f"{c.name} did not start: {c.last_line()}")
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
                        if dead[0].poll() == 0 and procs.world_ends(world, 5.0):   # the world's end
                            break
                        failure = f"{dead[0].name} exited with status {dead[0].poll()}: {dead[0].last_line()}"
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
        last = (r.stderr.strip().splitlines() or ["(no output)"])[-1][:300]
        raise RuntimeError(f"fleet-launch exit {r.returncode}: {last}") from None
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
