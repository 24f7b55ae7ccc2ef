"""The network of one kernel-mode flight (docs/network.md, "Kernel mode"): namespaces, veths,
addresses and the impairment backend (netem qdisc or a cls_bpf random drop), torn down always.

:func:`kernel_support` probes which backend the kernel offers; :class:`Topology` builds and
removes one run's namespaces; :func:`netem_args` / :func:`bpf_drop_bytecode` are the kernel
configuration of an impairment. The flights themselves are :mod:`tools.netsweep.netns`.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time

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
