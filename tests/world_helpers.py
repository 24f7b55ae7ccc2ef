"""Helpers of the world tests: free port blocks, an in-process World in a thread, scripted
agents (plain pymavlink encoders on UDP sockets) and a lockstep driver."""
from __future__ import annotations

import asyncio
import math
import random
import socket
import threading
import time
from contextlib import contextmanager

from agent.scenario import load_scenario
from simplant.mavlink_vehicle import mavlink
from simplant.world import World, WorldOptions

SCN = load_scenario("paper-collision")
T = mavlink
# what the agent sends: z, vx, vy, yaw_rate used; x, y, vz, accelerations, yaw ignored
AGENT_MASK = (T.POSITION_TARGET_TYPEMASK_X_IGNORE | T.POSITION_TARGET_TYPEMASK_Y_IGNORE
              | T.POSITION_TARGET_TYPEMASK_VZ_IGNORE | T.POSITION_TARGET_TYPEMASK_AX_IGNORE
              | T.POSITION_TARGET_TYPEMASK_AY_IGNORE | T.POSITION_TARGET_TYPEMASK_AZ_IGNORE
              | T.POSITION_TARGET_TYPEMASK_YAW_IGNORE)


def free_ports(n: int) -> list[int]:
    """n distinct UDP ports free on loopback, consecutive (the world's --port-step 1)."""
    for _ in range(200):
        base = random.randint(20000, 60000)
        socks = []
        try:
            for p in range(base, base + n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", p))
            return list(range(base, base + n))
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free port block")


@contextmanager
def running_world(n=2, **kw):
    """A World in a thread; yields (world, ports) with ports = vehicle ports + [radio, gcs]."""
    ports = free_ports(n + 2)
    kw.setdefault("radio_port", ports[n])
    opts = WorldOptions(n=n, base_port=ports[0], port_step=1, **kw)
    world = World(SCN, opts)
    loop = asyncio.new_event_loop()
    out = {}

    def target():
        asyncio.set_event_loop(loop)
        out["summary"] = loop.run_until_complete(world.run())

    th = threading.Thread(target=target, daemon=True)
    th.start()
    t0 = time.monotonic()
    while world._stop is None or not world.ports:
        assert time.monotonic() - t0 < 5 and th.is_alive(), "world did not start"
        time.sleep(0.005)
    try:
        yield world, ports
    finally:
        loop.call_soon_threadsafe(world.stop)
        th.join(5)
        assert not th.is_alive(), "world thread did not stop"
        loop.close()
        world.final = out.get("summary")


class Agent:
    """A scripted agent: listens on its vehicle's port, answers with setpoints and markers."""

    def __init__(self, port: int, sysid: int, radio_port: int | None = None):
        self.sysid = sysid
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.radio = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.radio.bind(("127.0.0.1", 0))
        self.radio_addr = ("127.0.0.1", radio_port) if radio_port else None
        self.enc = mavlink.MAVLink(None, sysid, 191)
        self.world = None
        self.backlog: list = []

    def close(self):
        self.sock.close()
        self.radio.close()

    def recv(self, timeout: float, sock=None) -> list:
        sock = sock or self.sock
        sock.settimeout(timeout)
        try:
            data, addr = sock.recvfrom(65535)
        except socket.timeout:
            return []
        if sock is self.sock:
            self.world = addr
        return mavlink.MAVLink(None).parse_buffer(data) or []

    def wait(self, pred, timeout: float = 5.0, sock=None):
        deadline = time.monotonic() + timeout
        while True:
            if sock is None:
                for i, m in enumerate(self.backlog):
                    if pred(m):
                        del self.backlog[: i + 1]
                        return m
                self.backlog.clear()
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            msgs = self.recv(left, sock)
            if sock is None:
                self.backlog.extend(msgs)
            else:
                for m in msgs:
                    if pred(m):
                        return m

    def gpi(self, t_ms: int, timeout: float = 5.0):
        m = self.wait(lambda m: m.get_type() == "GLOBAL_POSITION_INT" and m.time_boot_ms == t_ms, timeout)
        assert m is not None, f"sysid {self.sysid}: no GLOBAL_POSITION_INT for t = {t_ms} ms"
        return m

    def send(self, msg):
        self.sock.sendto(msg.pack(self.enc), self.world)

    def setpoint(self, t_ms, v, omega, alt=100.0, mask=AGENT_MASK, course=0.0):
        self.send(self.enc.set_position_target_local_ned_encode(
            t_ms, self.sysid, 1, T.MAV_FRAME_LOCAL_NED, mask, 0, 0, -alt, v * math.cos(course),
            v * math.sin(course), 0, 0, 0, 0, 0, omega))

    def radio_send(self, msg):
        self.radio.sendto(msg.pack(self.enc), self.radio_addr)

    def marker(self, t_ms):
        self.radio_send(self.enc.system_time_encode(0, t_ms))


@contextmanager
def agents(ports, n, radio=True):
    ags = [Agent(ports[i], i + 1, ports[n] if radio else None) for i in range(n)]
    try:
        yield ags
    finally:
        for a in ags:
            a.close()


def lockstep(ags, steps, policy, k0=0):
    """Answer ``steps`` periods; returns [(t_ms, sysid, lat, lon, alt, hdg, vx, vy)]."""
    traj = []
    for k in range(k0, k0 + steps):
        for a in ags:
            g = a.gpi(20 * k)
            traj.append((g.time_boot_ms, a.sysid, g.lat, g.lon, g.alt, g.hdg, g.vx, g.vy))
        for a in ags:
            v, w, mask = policy(k, a.sysid)
            a.marker(20 * k)
            a.setpoint(20 * k, v, w, mask=mask)
    for a in ags:                                   # the world took the last answers
        a.gpi(20 * (k0 + steps))
    return traj


def ensure_stopped(proc) -> None:
    """Kill a child process that is still running and reap it (a test's ``finally``)."""
    if proc.poll() is None:
        proc.kill()
        proc.communicate()
