"""Child processes of fleet-launch: free ports, start in own process groups, stop, no orphans."""
from __future__ import annotations

import os
import random
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path


from simplant.world_ports import port_free as _port_free


def udp_port_free(port: int, host: str = "127.0.0.1") -> bool:
    return _port_free(socket.SOCK_DGRAM, port, host)


def tcp_port_free(port: int, host: str = "127.0.0.1") -> bool:
    return _port_free(socket.SOCK_STREAM, port, host)


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port the kernel says is free now."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((host, 0))
    port = s.getsockname()[1]
    s.close()
    return port


#: The port plan's defaults (docs/fleet.md, "Ports"): ArduPilot's conventions -- vehicle i
#: (0-based) on UDP 14550 + 10 i (sim_vehicle.py's MAVProxy outputs) and TCP 5760 + 10 i (SITL
#: serial 0) -- with the peer radio and the ground station above the largest vehicle block we
#: fly (MAX_FLEET vehicles: 14550 ... 15040), so no two roles ever share a port.
DEFAULT_PORTS = {"base": 14550, "step": 10, "radio": 15550, "gcs": 15560, "tcp": 5760}
MAX_FLEET = 50


def pick_ports(n: int, base: int | None = None, step: int = 10, radio: int | None = None,
               gcs: int | None = None, rng: random.Random | None = None, defaults: bool = True) -> dict:
    """Vehicle port block ``base + step * i``, radio and GCS ports, all free and all distinct
    (chosen at runtime when not given; with ``defaults`` :data:`DEFAULT_PORTS` when free)."""
    rng = rng or random.Random()
    d = DEFAULT_PORTS

    def block_free(b):
        return b + step * (n - 1) < 65536 and all(udp_port_free(b + step * i) for i in range(n))

    if base is None:
        base = d["base"] if defaults and block_free(d["base"]) else None
        for _ in range(200):
            if base is not None:
                break
            b = rng.randrange(20000, 60000 - step * n)
            base = b if block_free(b) else None
        if base is None:
            raise OSError("no free block of UDP ports for the vehicles")
    vehicle = [base + step * i for i in range(n)]
    taken = set(vehicle)

    def other(default):
        if defaults and default not in taken and udp_port_free(default):
            return default
        while True:
            p = free_udp_port()
            if p not in taken:
                return p

    radio = radio if radio is not None else other(d["radio"])
    taken.add(radio)
    gcs = gcs if gcs is not None else other(d["gcs"])
    if len({*vehicle, radio, gcs}) != n + 2:
        raise OSError(f"port plan clash: vehicles {base} + {step} i (N = {n}), radio {radio}, "
                      f"ground station {gcs} share a port")
    return {"base": base, "step": step, "vehicles": vehicle, "radio": radio, "gcs": gcs}


class Child:
    """One subprocess in its own process group, stdout/stderr to files."""

    def __init__(self, name: str, argv: list[str], out_dir: Path, env: dict | None = None):
        self.name = name
        self.argv = argv
        self.out_path = out_dir / f"{name}.out"
        self.err_path = out_dir / f"{name}.err"
        self._out = open(self.out_path, "wb")
        self._err = open(self.err_path, "wb")
        e = dict(os.environ)
        e.setdefault("OMP_NUM_THREADS", "1")
        e.setdefault("PYTHONUNBUFFERED", "1")
        if env:
            e.update(env)
        self.p = subprocess.Popen(argv, stdout=self._out, stderr=self._err, stdin=subprocess.DEVNULL,
                                  start_new_session=True, env=e)
        self.pid = self.p.pid

    def poll(self):
        return self.p.poll()

    def signal_group(self, sig: int) -> None:
        if self.p.poll() is None:
            try:
                os.killpg(self.pid, sig)
            except ProcessLookupError:
                pass

    def stderr_text(self) -> str:
        try:
            return self.err_path.read_text(errors="replace")
        except OSError:
            return ""

    def last_line(self, limit: int = 300) -> str:
        """The last non-empty line of the child's stderr, whole (cut at ``limit`` characters,
        "..." marking the cut), for one-line failure messages; "(no output)" when there is none."""
        lines = [ln.strip() for ln in self.stderr_text().replace("\r", "\n").splitlines() if ln.strip()]
        if not lines:
            return "(no output)"
        line = lines[-1]
        return line if len(line) <= limit else line[:limit - 3] + "..."

    def close_files(self) -> None:
        for f in (self._out, self._err):
            if not f.closed:
                f.close()


def world_ends(world: "Child", grace: float, tick=None) -> bool:
    """True when ``world`` exits with status 0 within ``grace`` s (``tick()`` called while
    waiting): an agent that left with status 0 just before was seeing its vehicle power off at
    the world's end, not failing."""
    deadline = time.monotonic() + grace
    while time.monotonic() < deadline:
        rc = world.poll()
        if rc is not None:
            return rc == 0
        if tick is not None:
            tick()
        time.sleep(0.02)
    return False


def python_module(mod: str, *args: str) -> list[str]:
    return [sys.executable, "-m", mod, *args]


def stop_all(children: list[Child], grace: float = 5.0) -> None:
    """SIGTERM every group still running, wait ``grace`` s, SIGKILL what is left, reap all."""
    for c in children:
        c.signal_group(signal.SIGTERM)
    deadline = time.monotonic() + grace
    for c in children:
        try:
            c.p.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    for c in children:
        if c.p.poll() is None:
            c.signal_group(signal.SIGKILL)
            try:
                c.p.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                pass
        # the group may hold grandchildren even when the leader is gone
        try:
            os.killpg(c.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        c.close_files()


def wait_for_text(child: Child, text: str, timeout: float) -> bool:
    """Wait until ``text`` appears in the child's stderr (or it exits / the time runs out)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if text in child.stderr_text():
            return True
        if child.poll() is not None:
            return False
        time.sleep(0.05)
    return False


def alive(pid: int) -> bool:
    """True when ``pid`` exists and is not a zombie (no psutil: /proc on Linux, else kill 0)."""
    stat = Path(f"/proc/{pid}/stat")
    if stat.exists():
        try:
            return stat.read_text().rsplit(")", 1)[1].split()[0] != "Z"
        except (OSError, IndexError):
            return False
    try:
        os.kill(pid, 0)
        return True
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
