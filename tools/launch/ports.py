"""fleet-launch's ports, checked before anything starts (docs/fleet.md, "Ports").

A port is in use when another socket holds it (``bind`` fails), when two roles of the plan share
it, **or**, for the vehicle ports (where our agents listen and a world sends), when a world
already flies it (its claim socket, simplant/world_ports.py) or something already sends MAVLink
to it: a ``simplant-world`` running without its agents holds no vehicle port, it only sends to
them, and an agent started there would join that other flight. :func:`plan` picks the ports; a taken or
busy default is replaced by free ports and said in one line, a taken or busy explicit
``--base-port`` is refused with a line naming each port, what holds it (pid and command, from
/proc on Linux) or who sends to it.
"""
from __future__ import annotations

import select
import socket
import time

from simplant.world_ports import owners, served_by

from . import procs

DEFAULTS = {k: procs.DEFAULT_PORTS[k] for k in ("base", "radio", "gcs", "tcp")}
TCP_STEP = 10           # ArduPilot SITL: instance i's serial 0 on 5760 + 10 i
LISTEN_S = 0.3          # a world streams GLOBAL_POSITION_INT at 50 Hz: 15 datagrams in this time


class PortsInUse(OSError):
    """Explicit ports taken; the message names each one and what holds it."""


def senders(ports, wait: float = LISTEN_S, host: str = "127.0.0.1") -> dict[int, str]:
    """Of the free UDP ``ports``, those something sends to now: port -> "HOST:PORT, pid N
    (command)" of the first sender seen within ``wait`` s."""
    socks = {}
    for p in ports:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind((host, p))
            s.setblocking(False)
            socks[s] = p
        except OSError:
            s.close()
    heard: dict[int, tuple] = {}
    deadline = time.monotonic() + wait
    try:
        while socks and len(heard) < len(socks) and time.monotonic() < deadline:
            ready, _, _ = select.select(list(socks), [], [], max(0.0, deadline - time.monotonic()))
            for s in ready:
                try:
                    _, addr = s.recvfrom(65535)
                except OSError:
                    continue
                heard.setdefault(socks[s], addr)
    finally:
        for s in socks:
            s.close()
    who = owners({a[1] for a in heard.values()})
    return {p: f"{a[0]}:{a[1]}, {who[a[1]]}" for p, a in heard.items()}


def busy(n: int, base: int, step: int, radio: int, gcs: int) -> list[str]:
    """One phrase per port of this plan in use: shared by two roles, held by another socket,
    or (vehicle ports) flown by another world or already receiving datagrams."""
    vehicles = [base + step * i for i in range(n)]
    roles: dict[int, list[str]] = {}
    for i, p in enumerate(vehicles):
        roles.setdefault(p, []).append(f"vehicle {i + 1}")
    roles.setdefault(radio, []).append("radio")
    roles.setdefault(gcs, []).append("ground station")
    out = [f"{p}/udp is both {' and '.join(r)}" for p, r in roles.items() if len(r) > 1]
    roles = {p: " / ".join(r) for p, r in roles.items()}
    taken = [p for p in roles if not procs.udp_port_free(p)]
    held = owners(taken)
    flown = {p: who for (_, p), who in served_by([("127.0.0.1", p) for p in vehicles]).items()}
    out += [f"{p}/udp ({roles[p]}) held by {held[p]}" + (f", flown by {flown[p]}" if p in flown else "")
            for p in taken]
    out += [f"{p}/udp ({roles[p]}) already flown by {flown[p]}" for p in vehicles if p in flown and p not in taken]
    for p, who in sorted(senders([p for p in vehicles if p not in taken]).items()):
        if p not in flown:
            out.append(f"{p}/udp ({roles[p]}) already receives datagrams from {who}: another world")
    return out


def tcp_block(n: int, prefer: int | None = None, rng=None) -> int:
    """First port of a free TCP block ``p + 10 i`` (``prefer`` when free)."""
    import random
    rng = rng or random.Random()

    def free(b):
        return b + TCP_STEP * (n - 1) < 65536 and all(procs.tcp_port_free(b + TCP_STEP * i) for i in range(n))
    if prefer is not None and free(prefer):
        return prefer
    for _ in range(200):
        b = rng.randrange(20000, 60000 - TCP_STEP * n)
        if free(b):
            return b
    raise OSError("no free block of TCP ports for the vehicles' serial 0")


def plan(n: int, base: int | None, step: int = 10, free_ports: bool = False) -> tuple[dict, str | None]:
    """The ports of a launch and a line to say (None: nothing to say). ``free_ports``: random
    free ones, unchecked for traffic. ``base``: those, or PortsInUse naming what holds them.
    Neither: the docs' defaults when none is in use, else free ones (and the line says why)."""
    d = DEFAULTS
    if free_ports:
        ports = procs.pick_ports(n, base, step, None, None, defaults=False)
        ports["tcp"] = tcp_block(n)
        return ports, None
    if base is not None:
        ports = procs.pick_ports(n, base, step, None, None, defaults=True)
        problems = busy(n, base, step, ports["radio"], ports["gcs"])
        if problems:
            raise PortsInUse(f"--base-port {base}: {'; '.join(problems)}; stop it, or choose another "
                             f"--base-port, or --free-ports")
        ports["tcp"] = tcp_block(n, d["tcp"])
        note = None if ports["tcp"] == d["tcp"] else \
            f"TCP {d['tcp']} + {TCP_STEP} i in use ({tcp_holders(n, d['tcp'])}); serial 0 on {ports['tcp']} + {TCP_STEP} i"
        return ports, note
    problems = busy(n, d["base"], step, d["radio"], d["gcs"])
    taken_tcp = tcp_holders(n, d["tcp"])
    if taken_tcp:
        problems.append(taken_tcp)
    if not problems:
        ports = procs.pick_ports(n, d["base"], step, d["radio"], d["gcs"], defaults=True)
        ports["tcp"] = d["tcp"]
        return ports, None
    ports = procs.pick_ports(n, None, step, None, None, defaults=False)
    for _ in range(20):                  # a free block that nothing sends to either
        if not senders(ports["vehicles"], wait=0.05):
            break
        ports = procs.pick_ports(n, None, step, None, None, defaults=False)
    ports["tcp"] = tcp_block(n)
    return ports, (f"ports in use: {'; '.join(problems)}; using free ports instead: vehicles "
                   f"{ports['base']} + {step} i, radio {ports['radio']}, ground station {ports['gcs']}, "
                   f"TCP serial 0 {ports['tcp']} + {TCP_STEP} i")


def tcp_holders(n: int, base: int) -> str:
    """"" when TCP ``base + 10 i`` are all free, else the phrase naming the taken ones."""
    taken = [base + TCP_STEP * i for i in range(n) if not procs.tcp_port_free(base + TCP_STEP * i)]
    if not taken:
        return ""
    who = owners(taken, "tcp")
    return "; ".join(f"{p}/tcp (vehicle {(p - base) // TCP_STEP + 1} serial 0) held by {who[p]}" for p in taken)
