"""Did the event a claim is about take place in the flight it is judged on? (docs/reproduce.md)

A claim about the swap is judged only on flights in which the swapping agents reached their
new places (within r_d, after the swap), a comparison of tracking errors only on flights that
formed (every agent within r_d of its place at some time), a comparison of settling times only
where every agent settled (a NaN settling time is "never", not a number), an SSE only over a
window that lies after every swap. Otherwise the claim reads "not tested" with the reason --
never "holds" or "does not hold". The events come from ``tools.sim.metrics.events`` (stored
with each row of runs.csv); a row without them was flown by an older version.

Each check takes one row and returns a :class:`Check` (ok, reason); the reason names the
method (the row's ``method``), the agents and the numbers.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

R_D = {"paper-tracking": 7.0, "paper-collision": 7.0, "zhang": 60.0}
EVENT_KEYS = ("formed_time", "swap_moved", "swap_arrival", "swap_miss", "swap_t", "sse_start")


@dataclass(frozen=True)
class Check:
    ok: bool
    reason: str

    def __bool__(self) -> bool:
        return self.ok


def _agents(idx) -> str:
    idx = [int(i) + 1 for i in idx]
    return ("agent " if len(idx) == 1 else "agents ") + ", ".join(map(str, idx))


def _their(idx) -> str:
    return "its" if len(idx) == 1 else "their"


def _s(idx) -> str:
    return "" if len(idx) == 1 else "s"


def _num(xs, d=1) -> str:
    return " / ".join("—" if not np.isfinite(x) else f"{x:.{d}f}" for x in xs)


def _r_d(row) -> str:
    r = R_D.get(row.get("scenario"))
    return f"r_d = {r:g} m" if r is not None else "r_d"


def _missing(row) -> Check | None:
    if any(k not in row for k in EVENT_KEYS):
        return Check(False, f"{row.get('method', '?')}: the row has no event record (runs.csv from an older "
                            "version: start a new --out)")
    return None


def swap(row) -> Check:
    """The swapping agents reached their new places within r_d after their swap."""
    bad = _missing(row)
    if bad is not None:
        return bad
    m = row.get("method", "?")
    moved = np.flatnonzero(np.asarray(row["swap_moved"], bool))
    if moved.size == 0:
        return Check(False, f"{m}: the flight has no swap")
    arr = np.asarray(row["swap_arrival"], float)[moved]
    t_sw = np.asarray(row["swap_t"], float)[moved]
    when = f"the swap at {np.nanmax(t_sw):g} s" if np.isfinite(t_sw).any() else "the swap"
    if np.all(np.isfinite(arr)):
        return Check(True, f"{m}: {_agents(moved)} reached {_their(moved)} new place{_s(moved)} {_num(arr)} s "
                           f"after {when}")
    late = moved[~np.isfinite(arr)]
    closest = np.asarray(row["swap_miss"], float)[late]
    if not np.isfinite(closest).any():
        return Check(False, f"{m}: {when} comes after the end of the flight")
    return Check(False, f"{m}: {_agents(late)} never came within {_r_d(row)} of {_their(late)} new place{_s(late)} "
                        f"after {when} (closest {_num(closest)} m)")


def formed(row) -> Check:
    """Every agent came within r_d of its place at some time (Algorithm 1's z = 3)."""
    bad = _missing(row)
    if bad is not None:
        return bad
    ft = np.asarray(row["formed_time"], float)
    m = row.get("method", "?")
    if np.all(np.isfinite(ft)):
        return Check(True, f"{m}: formed (every agent within {_r_d(row)} of its place by {np.max(ft):.1f} s)")
    never = np.flatnonzero(~np.isfinite(ft))
    return Check(False, f"{m}: never formed ({_agents(never)} never within {_r_d(row)} of {_their(never)} "
                        f"place{_s(never)})")


def settled(row) -> Check:
    """Every agent has a settling time (a NaN settling time is "never settled", not a number)."""
    st = np.atleast_1d(np.asarray(row["settling_time"], float))
    m = row.get("method", "?")
    if np.all(np.isfinite(st)):
        return Check(True, f"{m}: every agent settled")
    never = np.flatnonzero(~np.isfinite(st))
    return Check(False, f"{m}: {_agents(never)} never settled (settling time NaN: outside the settling band "
                        "at the end)")


def steady(row) -> Check:
    """The SSE window lies after every swap (so the SSE is a steady state, not the swap's transient)."""
    bad = _missing(row)
    if bad is not None:
        return bad
    m = row.get("method", "?")
    t0 = float(row["sse_start"])
    t_sw = np.asarray(row["swap_t"], float)
    last = float(np.nanmax(t_sw)) if np.isfinite(t_sw).any() else None
    if last is not None and t0 < last:
        return Check(False, f"{m}: the SSE window starts at {t0:g} s, before the swap at {last:g} s")
    return Check(True, f"{m}: SSE window from {t0:g} s" + (f", after the swap at {last:g} s" if last is not None else ""))


def summary(checks: dict) -> str:
    """One line for the checks of several flights {label: Check}: who passed, and why the others did not."""
    ok = [k for k, c in checks.items() if c.ok]
    out = [f"passed: {', '.join(ok)}"] if ok else []
    return "; ".join(out + [c.reason for c in checks.values() if not c.ok])


def split(rows, check):
    """(rows that pass ``check``, [(row, Check) of those that do not])."""
    ok, bad = [], []
    for r in rows:
        c = check(r)
        (ok.append(r) if c.ok else bad.append((r, c)))
    return ok, bad


def untested_note(bad, key="sigma_pos", limit=8) -> str:
    """'; n not tested (sigma = ...): first reason' for the flights a claim over many flights leaves out."""
    if not bad:
        return ""
    pts = list(dict.fromkeys((r.get("rep") or 0, r[key]) for r, _ in bad)) if key else [None] * len(bad)
    where = [f"{x:g}" for _, x in pts[:limit]] if key else []
    return (f"; {len(pts)} not tested" + (f" (sigma = {', '.join(where)}{' ...' if len(pts) > limit else ''})"
                                          if where else "") + f": {bad[0][1].reason}")
