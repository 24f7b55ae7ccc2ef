"""Reader and writer of the MADP Toolbox ``.dpomdp`` text format.

Format source: MADP Toolbox ``problems/example.dpomdp`` and its parser (Oliehoek et al., "The
MADP Toolbox", JMLR 18, 2017). What is read:

* Header keys ``agents`` (count or names, space or comma separated), ``discount``, ``values``
  (``reward`` | ``cost``; cost negates R), ``states`` (count or names), ``start`` (``|S|``
  probabilities, one state, ``uniform``, ``start include: ...``, ``start exclude: ...``;
  absent -> uniform), ``actions`` / ``observations`` followed by one line per agent (count or
  names). Each key at most once; ``agents``, ``states``, ``actions``, ``observations`` are
  required, before any T/O/R line. Missing ``discount`` -> 1, ``values`` -> reward.
* ``T: ja : s : s' : p``, ``T: ja : s :`` + row, ``T: ja :`` + matrix | ``uniform`` |
  ``identity``; ``O: ja : s' : jo : p``, ``O: ja : s' :`` + row, ``O: ja :`` + matrix |
  ``uniform``; ``R: ja : s : s' : jo : v``, ``R: ja : s : s' :`` + row over jo,
  ``R: ja : s :`` + ``|S| x |Z|`` matrix. Values may continue on the following lines.
* Every field may be ``*``; joint actions/observations are one element per agent (name,
  index or ``*``) or one joint index (last agent fastest). Names are looked up first; a name
  may not be an integer; a count ``n`` gives the names ``'0'..'n-1'``. Later lines overwrite
  earlier ones; unset T/O/R entries are 0.
  ``#`` starts a comment anywhere on a line; blank lines are ignored.

The result is a :class:`~policy_solver.model.DecPOMDP`. When a reward line depends on ``s'``
or ``jo`` the reward is kept as ``R(a, s, s', jo)`` while reading and stored as its expectation
``R(a, s) = sum_{s', jo} T(s'|s,a) O(jo|a,s') R(a, s, s', jo)`` -- the only quantity a
finite-horizon planner needs. ``O`` (resp. ``R``) equal for every joint action is stored with
a leading axis of length 1. Every error is a :class:`DpomdpError` ``"file:line: message"``.
"""
from __future__ import annotations

from pathlib import Path

from .dpomdp_lex import DpomdpError
from .dpomdp_tables import MAX_ENTRIES, Parser
from .dpomdp_write import dumps_dpomdp, write_dpomdp
from .model import DecPOMDP

__all__ = ["DpomdpError", "read_dpomdp", "parse_dpomdp", "write_dpomdp", "dumps_dpomdp", "MAX_ENTRIES"]


def parse_dpomdp(text: str, name: str = "<text>") -> DecPOMDP:
    """Parse ``.dpomdp`` text; ``name`` (a file name) is used in error messages and as model name."""
    p = Parser(text, name)
    try:
        return p.run()
    except DpomdpError:
        raise
    except (ValueError, IndexError, KeyError, TypeError, OverflowError) as e:   # defensive: never leak others
        raise p.err(f"cannot read this line ({type(e).__name__}: {e})") from None


def read_dpomdp(path_or_text) -> DecPOMDP:
    """Read a ``.dpomdp`` file (a path) or text (a string holding a newline)."""
    if isinstance(path_or_text, str) and "\n" in path_or_text:
        return parse_dpomdp(path_or_text)
    path = Path(path_or_text)
    try:
        text = path.read_text()
    except OSError as e:
        raise DpomdpError(f"{path}: cannot read file ({e.strerror or e})") from None
    except UnicodeDecodeError as e:
        raise DpomdpError(f"{path}: not a text file ({e.reason} at byte {e.start})") from None
    return parse_dpomdp(text, name=str(path))
