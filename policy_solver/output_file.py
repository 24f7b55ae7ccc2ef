"""Writing a result file without harming what is already there (``policy-solve -o`` and ``--plot``).

* A **regular file** (or a name that does not exist yet) is written atomically: a temporary file
  in the same folder, fsync, ``os.replace``. A new file gets the mode ``0666 & ~umask`` (as
  ``open()`` would give it); a file that is replaced keeps its mode (and, for root, its owner).
* A **symbolic link** is followed: the file it points to is written as above and the link stays.
* A **character device** (``/dev/null``, a terminal) or a **FIFO** is written through (opened and
  written like a shell redirection would; a FIFO waits for its reader).
* Anything else -- a directory, a block device, a socket, a folder that does not exist or
  cannot be written -- is refused with one line (:class:`OutputError`).

:func:`check_target` makes the same decisions without writing, so a command can refuse a bad
output path before it spends time solving.
"""
from __future__ import annotations

import os
import stat
import tempfile
from pathlib import Path


class OutputError(ValueError):
    """An output path that cannot be written; the one-line message names the path and why."""


def current_umask() -> int:
    """The process's umask (read from /proc when possible, so nothing is changed)."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _kind(path: Path):
    """``(kind, stat or None, target)``: kind is 'new', 'regular', 'through' or a refusal reason."""
    try:
        st = os.stat(path)                               # follows symbolic links
    except FileNotFoundError:
        target = Path(os.path.realpath(path)) if os.path.islink(path) else path
        return "new", None, target
    except OSError as e:                                 # a link loop, a component that is a file, ...
        return f"cannot be used ({e.strerror or e})", None, path
    mode = st.st_mode
    if stat.S_ISREG(mode):
        return "regular", st, Path(os.path.realpath(path))
    if stat.S_ISCHR(mode) or stat.S_ISFIFO(mode):
        return "through", st, path
    if stat.S_ISDIR(mode):
        return "is a directory", st, path
    if stat.S_ISBLK(mode):
        return "is a block device (refused: writing would overwrite the device)", st, path
    if stat.S_ISSOCK(mode):
        return "is a socket", st, path
    return "is not a regular file", st, path


def check_target(path, what: str = "--output") -> None:
    """Raise :class:`OutputError` if ``path`` could not be written by :func:`write_bytes`."""
    if not str(path):
        raise OutputError(f"{what}: empty file name")
    path = Path(path)
    kind, _, target = _kind(path)
    if kind == "through":
        if not os.access(path, os.W_OK):
            raise OutputError(f"{what}: {str(path)!r} is not writable")
        return
    if kind not in ("new", "regular"):
        raise OutputError(f"{what}: {str(path)!r} {kind}")
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise OutputError(f"{what}: folder {str(folder)!r} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"{what}: folder {str(folder)!r} is not writable")


def _atomic(target: Path, data: bytes, old: os.stat_result | None) -> None:
    folder = target.parent if str(target.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            if old is not None:
                os.fchmod(f.fileno(), stat.S_IMODE(old.st_mode))
                if os.geteuid() == 0 and (old.st_uid, old.st_gid) != (os.geteuid(), os.getegid()):
                    try:
                        os.fchown(f.fileno(), old.st_uid, old.st_gid)
                    except OSError:
                        pass
            else:
                os.fchmod(f.fileno(), 0o666 & ~current_umask())
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    try:                                                 # make the rename itself durable
        dfd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass


def write_bytes(path, data: bytes, what: str = "--output") -> Path:
    """Write ``data`` to ``path`` by the rules of the module docstring; returns the path written."""
    check_target(path, what)
    path = Path(path)
    kind, st, target = _kind(path)
    if kind == "through":
        with open(path, "wb") as f:                      # device or FIFO: no truncation, no rename
            f.write(data)
            f.flush()
        return path
    _atomic(target, data, st if kind == "regular" else None)
    return target


def write_text(path, text: str, what: str = "--output") -> Path:
    return write_bytes(path, text.encode("utf-8"), what)
