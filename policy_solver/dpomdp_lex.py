"""Lexical level of the MADP ``.dpomdp`` format: the error type, token rules and the split of a
text into records (one header key or T/O/R line plus its continuation lines).

Used by the reader (:mod:`policy_solver.dpomdp_header`, :mod:`policy_solver.dpomdp_tables`) and
the writer (:mod:`policy_solver.dpomdp_write`); the public API is :mod:`policy_solver.dpomdp_io`.
"""
from __future__ import annotations

import re

_KEY = re.compile(r"\s*(agents|discount|values|states|start(?:\s+(?:include|exclude))?|actions|observations"
                  r"|T|O|R)\s*:(.*)$")
_INT = re.compile(r"[+-]?\d+$")
_ALL = slice(None)


class DpomdpError(ValueError):
    """A ``.dpomdp`` text that cannot be read or a model that cannot be written."""


def _is_int(tok: str) -> bool:
    return _INT.match(tok) is not None


def _float_ok(tok: str) -> bool:
    try:
        float(tok)
        return True
    except ValueError:
        return False


def _records(text: str, name: str):
    """Split the text into ``(line, key, rest, [(line, continuation text), ...])`` records."""
    recs = []
    for ln, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0] if "#" in raw else raw
        if not line.strip():
            continue
        m = _KEY.match(line)
        if m:
            recs.append((ln, " ".join(m.group(1).split()), m.group(2), []))
        elif ":" in line:              # value and name lines never hold ':'
            raise DpomdpError(f"{name}:{ln}: unknown key {line.split(':', 1)[0].strip()[:40]!r} "
                              f"(expected agents, discount, values, states, start, actions, observations, T, O, R)")
        elif recs:
            recs[-1][3].append((ln, line))
        else:
            raise DpomdpError(f"{name}:{ln}: expected a header key such as 'agents:', got {line.strip()[:40]!r}")
    return recs
