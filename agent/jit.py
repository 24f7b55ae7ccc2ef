"""The one compiler setting of the guidance core and the plant (docs/guidance.md, "Speed").

Every law of Fig. 5 and of the airframes is written once, as a numba ``@njit`` function over
arrays with a leading batch axis (plain loops over the rows, scalar arithmetic inside). The
in-process simulator, the SITL world and the agent process (a batch of one) all call the same
compiled code, so they compute the same numbers bit for bit. ``NUMBA_DISABLE_JIT=1`` runs the
very same source as plain Python (slow; for a debugger).

Settings: ``cache=True`` (compiled code is kept on disk, so an agent process starts in well
under a second once one process has compiled), ``nogil=True``, ``error_model="numpy"``
(x / 0 gives inf or nan as numpy does, no exception), no fastmath (IEEE arithmetic, no
reassociation).

The per-agent rows that the batch kernel calls once per agent and step (``guidance_row``,
``safety_row``, ``filter_row``, ``advisory_row``, ``plan_row``, ``navigate_row``,
``measure_row``) are compiled with ``inline="always"``: numba then inlines them into the
kernel, which saves each call's argument reference counting and lets LLVM optimise across
the rows (12-15 % of a 300 s N = 10 flight, bench/bench_safe.py; the same numbers bit for bit).

The kernels that the simulator's loop calls once per step with whole named tuples of arrays (the
link, the guidance bank, the receivers, the plant, the records) are ``borrowed``: they allocate
nothing, so they are compiled without numba's reference counting. Otherwise each call would
take and release a reference to every array of its tuples (about 54 atomic operations for the
link, 0.3 us a call); without them a safe N = 10 flight runs 1.15-1.2x faster (docs/safety.md,
"Speed"). The numbers are the same bit for bit, and a function that allocates fails to compile
instead.

Cache location: numba checks only the source file of the function it loads, not the files of
the functions it calls, so after an edit of ``agent/pid.py`` a cached guidance kernel would
still hold the old PID. The cache therefore lives in a directory named after a hash of every
source file of the compiled core (:data:`SOURCES`): any edit, checkout or upgrade starts a
fresh cache. ``$HF_NUMBA_CACHE`` (default ``~/.cache/hybrid-formation``) is its parent;
``NUMBA_CACHE_DIR``, when set, is used as it is.
"""
from __future__ import annotations

import hashlib
import importlib.util
import os
from pathlib import Path

import numba

#: the packages whose modules hold compiled laws (their .py files, subpackages included, form the cache key)
SOURCES = ("agent", "simplant", "tools.sim")


def _package_dir(name: str) -> Path | None:
    """The folder of package ``name``, found by the import system without importing anything
    (None when it is not installed: on board an aircraft only ``agent`` is)."""
    top, *rest = name.split(".")
    try:
        spec = importlib.util.find_spec(top)
    except ImportError:
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    d = Path(next(iter(spec.submodule_search_locations)), *rest)
    return d if d.is_dir() else None


def source_key(dirs: dict | None = None) -> str:
    """A 16-hex-digit hash of the core's source files (names and contents); ``dirs``: the
    folder of each package of :data:`SOURCES` (default: where the import system finds it)."""
    h = hashlib.sha256(numba.__version__.encode())
    for pkg in SOURCES:
        root = _package_dir(pkg) if dirs is None else dirs.get(pkg)
        if root is None:
            continue
        h.update(pkg.encode())
        for p in sorted(root.rglob("*.py")):
            h.update(str(p.relative_to(root)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()[:16]


def _cache_dir() -> str:
    base = os.environ.get("HF_NUMBA_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "hybrid-formation")
    return os.path.join(base, "numba-" + source_key())


KEEP = 4   #: caches of other source trees kept beside the current one (most recent first)


def _prune(current: str) -> None:
    """Drop the oldest caches of earlier source trees (each edit leaves one), keeping KEEP."""
    parent = os.path.dirname(current)
    try:
        old = [os.path.join(parent, d) for d in os.listdir(parent) if d.startswith("numba-")]
        old = sorted((d for d in old if d != current), key=os.path.getmtime, reverse=True)
    except OSError:
        return
    import shutil

    for d in old[KEEP:]:
        shutil.rmtree(d, ignore_errors=True)


if not os.environ.get("NUMBA_CACHE_DIR"):
    numba.config.CACHE_DIR = _cache_dir()
    _prune(numba.config.CACHE_DIR)


def _can_borrow() -> bool:
    """Does this numba take the ``_nrt`` option (:func:`njit` ``borrowed``)?"""
    try:
        from numba.core.options import DefaultOptions
    except ImportError:
        return False
    return hasattr(DefaultOptions, "_nrt")


CAN_BORROW = _can_borrow()


def njit(*args, borrowed: bool = False, **kw):
    """``numba.njit`` with the core's settings (module docstring). ``borrowed=True``: the
    function allocates nothing and only borrows its arguments, so it is compiled without
    reference counting (numba's ``_nrt=False``, where this numba has it; else as usual)."""
    opts = dict(cache=True, nogil=True, error_model="numpy")
    if borrowed and CAN_BORROW:
        opts["_nrt"] = False
    opts.update(kw)
    if args and callable(args[0]) and len(args) == 1:
        return numba.njit(**opts)(args[0])
    return numba.njit(*args, **opts)
