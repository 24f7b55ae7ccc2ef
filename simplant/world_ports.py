"""Who holds a port, and which world already flies a vehicle port (docs/sitl.md, "Ports").

A world binds its radio port and its TCP serial-0 ports; it does not bind the vehicle ports
(its agents listen there, it sends to them). So that a second world can tell that another one
already flies those vehicles, every world keeps, per vehicle, a UDP socket *connected* to the
vehicle's address (:func:`claim`; it never sends or reads): the kernel lists it with that
remote address in /proc/net/udp, and :func:`served_by` finds it there with its process.
Linux only (/proc); elsewhere nothing is known and nothing is refused.
"""
from __future__ import annotations

import os
import socket
from pathlib import Path


def _hex_addr(text: str) -> tuple[str, int]:
    """/proc/net/udp's ``0100007F:38D6`` -> ("127.0.0.1", 14550) (IPv4 only; IPv6: ("", port))."""
    ip, port = text.rsplit(":", 1)
    if len(ip) == 8:
        ip = socket.inet_ntoa(bytes.fromhex(ip)[::-1])
    else:
        ip = ""
    return ip, int(port, 16)


def _sockets(proto: str = "udp") -> list[tuple[tuple[str, int], tuple[str, int], int]]:
    """(local (ip, port), remote (ip, port), inode) of every ``proto`` socket; [] without /proc."""
    out = []
    for name in (proto, proto + "6"):
        try:
            lines = Path(f"/proc/net/{name}").read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            f = line.split()
            try:
                out.append((_hex_addr(f[1]), _hex_addr(f[2]), int(f[9])))
            except (IndexError, ValueError):
                continue
    return out


def _pids_of_inodes(inodes: set[int]) -> dict[int, int]:
    """socket inode -> pid (the first process holding it that we may look at)."""
    want = {f"socket:[{i}]": i for i in inodes}
    found: dict[int, int] = {}
    for d in Path("/proc").iterdir() if want else ():
        if not d.name.isdigit():
            continue
        try:
            for fd in (d / "fd").iterdir():
                i = want.get(os.readlink(fd))
                if i is not None and i not in found:
                    found[i] = int(d.name)
        except OSError:                      # gone, or another user's
            continue
        if len(found) == len(want):
            break
    return found


def command(pid: int) -> str:
    """What process ``pid`` is: our commands by name, else its program's name."""
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return "?"
    argv = [a.decode(errors="replace") for a in argv if a]
    if len(argv) >= 3 and argv[1] == "-m":   # python -m module ...: the module says what it is
        return {"simplant.world_cli": "simplant-world", "agent.cli": "uav-agent",
                "tools.fleet_launch": "fleet-launch"}.get(argv[2], argv[2])
    return os.path.basename(argv[0]) if argv else "?"


def _describe(inodes: list[int], pids: dict[int, int]) -> str:
    pid = next((pids[i] for i in inodes if i in pids), None)
    return f"pid {pid} ({command(pid)})" if pid is not None else "another process"


def owners(ports, proto: str = "udp") -> dict[int, str]:
    """port -> "pid N (command)" of the process holding each local ``proto`` port (where /proc
    tells; "another process" when it does not)."""
    table: dict[int, list[int]] = {}
    for (_, lport), _, inode in _sockets(proto):
        table.setdefault(lport, []).append(inode)
    pids = _pids_of_inodes({i for p in ports for i in table.get(p, [])})
    return {p: _describe(table.get(p, []), pids) for p in ports}


def served_by(addrs, mine=()) -> dict[tuple[str, int], str]:
    """Of the vehicle addresses ``addrs`` ((host, port)), those another world's :func:`claim`
    socket is connected to: address -> "pid N (command)". ``mine``: our own claim sockets."""
    want = {(h, int(p)) for h, p in addrs}
    own = set()
    for s in mine:
        try:
            own.add(os.fstat(s.fileno()).st_ino)
        except OSError:
            pass
    hits: dict[tuple[str, int], list[int]] = {}
    for _, remote, inode in _sockets("udp"):
        if remote in want and inode not in own:
            hits.setdefault(remote, []).append(inode)
    pids = _pids_of_inodes({i for v in hits.values() for i in v})
    return {a: _describe(v, pids) for a, v in hits.items()}


def claim(addrs) -> list[socket.socket]:
    """One UDP socket connected to each vehicle address (see the module's docstring); an
    address the kernel cannot route to is skipped."""
    out = []
    for host, port in addrs:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.connect((host, int(port)))
        except OSError:
            s.close()
            continue
        out.append(s)
    return out


def port_free(kind: int, port: int, host: str = "127.0.0.1") -> bool:
    """Whether a socket of ``kind`` (SOCK_DGRAM / SOCK_STREAM) could bind ``host:port`` now (a
    TCP port with SO_REUSEADDR, as the world binds it)."""
    s = socket.socket(socket.AF_INET, kind)
    if kind == socket.SOCK_STREAM:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        s.bind((host, port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def udp_free(host: str, port: int) -> bool:
    return port_free(socket.SOCK_DGRAM, port, host)


def tcp_free(host: str, port: int) -> bool:
    return port_free(socket.SOCK_STREAM, port, host)


def in_use(host: str, vehicles, radio: int | None, tcp=()) -> list[str]:
    """One phrase per port of a world in use: the radio and TCP ports held by a socket, the
    vehicle addresses another world already flies."""
    out = []
    if radio and not udp_free(host, radio):
        out.append(f"{radio}/udp (radio) held by {owners([radio])[radio]}")
    taken = [p for p in tcp if not tcp_free(host, p)]
    who = owners(taken, "tcp")
    out += [f"{p}/tcp (vehicle {i + 1} serial 0) held by {who[p]}" for i, p in enumerate(tcp) if p in taken]
    served = served_by(vehicles)
    for i, a in enumerate(vehicles):
        if tuple(a) in served:
            out.append(f"{a[1]}/udp (vehicle {i + 1}) already flown by {served[tuple(a)]}")
    return out
