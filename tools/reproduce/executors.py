"""Where tasks run: in-process (``jobs=1``), a local process pool, or a Dask cluster.

All three expose ``submit(fn, arg) -> future``, ``wait_any(futures) -> done`` and
``close(cancel)``; futures have ``result()`` and ``cancel()``. Dask is imported only when a
scheduler is given (``pip install hybrid-formation[dask]``).
"""
from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os


class _Done:
    """An already-finished future (the in-process executor)."""

    def __init__(self, fn, arg):
        try:
            self._value, self._error = fn(arg), None
        except Exception as e:          # noqa: BLE001  (re-raised by result())
            self._value, self._error = None, e

    def result(self):
        if self._error is not None:
            raise self._error
        return self._value

    def cancel(self):
        return False


class Serial:
    name = "serial"
    workers = 1

    def submit(self, fn, arg):
        return _Done(fn, arg)

    def wait_any(self, futures):
        return set(futures)

    def close(self, cancel: bool = False):
        pass


class LocalPool:
    """``ProcessPoolExecutor`` (spawned workers, OMP_NUM_THREADS=1 unless set)."""

    name = "local"

    def __init__(self, jobs: int):
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        self.workers = int(jobs)
        self.ex = cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=mp.get_context("spawn"))

    def submit(self, fn, arg):
        return self.ex.submit(fn, arg)

    def wait_any(self, futures):
        return cf.wait(futures, return_when=cf.FIRST_COMPLETED).done

    def close(self, cancel: bool = False):
        self.ex.shutdown(wait=not cancel, cancel_futures=cancel)


class DaskPool:
    """A ``dask.distributed.Client`` for a scheduler address (``tcp://host:8786``) or a
    ready Client / LocalCluster (tests)."""

    name = "dask"

    def __init__(self, scheduler):
        try:
            from dask.distributed import Client
        except ImportError:
            raise ValueError("--scheduler needs dask.distributed: pip install 'hybrid-formation[dask]'") from None
        if isinstance(scheduler, str):
            self.client, self._own = Client(scheduler, timeout="10s"), True
        elif hasattr(scheduler, "submit"):
            self.client, self._own = scheduler, False
        else:
            self.client, self._own = Client(scheduler), True
        info = self.client.scheduler_info()
        self.workers = max(1, sum(int(w.get("nthreads", 1)) for w in info.get("workers", {}).values()))

    def submit(self, fn, arg):
        return self.client.submit(fn, arg, pure=False)

    def wait_any(self, futures):
        from dask.distributed import wait
        return set(wait(list(futures), return_when="FIRST_COMPLETED").done)

    def close(self, cancel: bool = False):
        if self._own:
            self.client.close()


def make_executor(jobs: int | None = None, scheduler=None):
    if scheduler is not None:
        return DaskPool(scheduler)
    jobs = (os.cpu_count() or 1) if jobs is None else int(jobs)
    return Serial() if jobs <= 1 else LocalPool(jobs)
