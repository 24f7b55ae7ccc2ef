"""SIGINT / SIGTERM as a clean stop, for the agent and the world (issue #14).

``loop.add_signal_handler`` is undone when ``asyncio.run`` closes its loop (the default action
comes back), so a signal arriving while the process writes its summary killed it (status -15,
the summary lost): fleet-launch stops the agents right after the world's end, and a test
stopping a world that had just finished its flight saw exactly that. :func:`stop_on_signals`
installs plain handlers that ask the loop to stop and, once the loop is closed, do nothing (the
process is finishing anyway).
"""
from __future__ import annotations

import signal


def stop_on_signals(loop, stop, sigs=(signal.SIGINT, signal.SIGTERM)) -> None:
    def handler(signum, frame):
        try:
            loop.call_soon_threadsafe(stop)
        except RuntimeError:          # the loop is closed: the process is finishing
            pass
    for s in sigs:
        signal.signal(s, handler)
