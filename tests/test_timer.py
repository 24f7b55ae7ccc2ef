"""The agent's timers do not drift (issue #14, "Speed under load"; agent/timer.py): ticks stay
on the grid t0 + k period whatever their callback costs or however late the loop runs them;
ticks the loop could not run are skipped, not run in a burst. Thresholds are fractions of a
period and hold beside busy neighbours: a drifting timer is off by the sum of its delays."""
from __future__ import annotations

import asyncio
import gc
import socket
import time

import numpy as np

from agent.timer import PeriodicTimer

P = 0.05


def _run(ticks: int, work, period: float = P):
    """Run a PeriodicTimer until ``ticks`` ticks; ``work(k)`` inside each (blocking the loop)."""
    out = {"t": [], "slot": []}

    async def main():
        loop = asyncio.get_running_loop()
        done = loop.create_future()
        timer = None

        def fn():
            out["t"].append(loop.time())
            out["slot"].append(timer.k)
            work(len(out["t"]))
            if len(out["t"]) >= ticks and not done.done():
                done.set_result(None)
        timer = PeriodicTimer(loop, period, fn)
        out["t0"] = timer.t0
        timer.start()
        await done
        timer.cancel()
        out["missed"] = timer.missed
    asyncio.run(main())
    err = np.array(out["t"]) - (out["t0"] + np.array(out["slot"]) * period)
    return err, out


def test_ticks_stay_on_the_grid_whatever_the_callback_costs():
    err, out = _run(20, lambda k: time.sleep(0.6 * P))          # 60 % of a period each
    assert (err >= -1e-3).all()                                   # never early
    assert np.median(err) < 0.5 * P and err[-5:].max() < 4 * P, err   # a sleep loop: 20 x 30 ms late
    assert out["missed"] == 0 and out["slot"] == list(range(1, 21))


def test_a_late_loop_skips_ticks_instead_of_bursting():
    err, out = _run(12, lambda k: time.sleep(6.6 * P) if k == 3 else None)   # the loop stalls once
    t = np.array(out["t"])
    assert out["missed"] >= 5                                     # the slots the stall covered
    assert np.diff(t[3:]).min() > 0.4 * P                         # no burst of catch-up ticks
    assert np.median(err) < 0.5 * P


def test_the_agent_runs_heartbeat_and_watchdog_on_timers_without_automatic_gc(tmp_path):
    """In flight the agent's 1 Hz heartbeat and 10 Hz watchdog are PeriodicTimers and automatic
    garbage collection is off (the heartbeat collects between steps); both restored at the end."""
    from agent.process import AgentConfig, AgentProcess
    from agent.scenario import load_scenario
    from tools.launch import procs
    port = procs.free_udp_port()
    proc = AgentProcess(AgentConfig(connect=f"udpout:127.0.0.1:{port}", sysid=1, quiet=True,
                                    scenario=load_scenario("paper-collision"),
                                    peer_radio=("127.0.0.1", procs.free_udp_port())))
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", port))
    rx.settimeout(0.01)
    seen = {}

    async def probe():
        await asyncio.sleep(2.5)
        seen["timers"] = [(type(t).__name__, t.period) for t in proc.timers]
        seen["gc"] = gc.isenabled()
        proc._request_stop()

    async def both():
        await asyncio.gather(proc._main(), probe())
    try:
        asyncio.run(both())
    finally:
        proc.close()
    beats = 0
    try:
        while True:
            rx.recv(65535)
            beats += 1
    except (socket.timeout, BlockingIOError):
        pass
    rx.close()
    assert seen["timers"] == [("PeriodicTimer", 1.0), ("PeriodicTimer", 0.1)]
    assert seen["gc"] is False and gc.isenabled()
    assert beats == 3                                             # at 0, 1 and 2 s
