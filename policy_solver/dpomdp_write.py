"""Writer of the MADP Toolbox ``.dpomdp`` text format (public API and reader: :mod:`policy_solver.dpomdp_io`)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .dpomdp_lex import DpomdpError, _is_int
from .model import DecPOMDP, mixed_radix_decode


def _check_names(names, what) -> None:
    for n in names:
        if not n or _is_int(n) or n == "*" or any(c in n for c in " \t\r\n:#,"):
            raise DpomdpError(f"cannot write {what} name {n!r}: names must be non-empty, not integers or '*', "
                              f"and contain no whitespace, ':', '#' or ','")
    if len(set(names)) != len(names):
        raise DpomdpError(f"cannot write {what}: duplicate names")


def _names_line(names, what) -> str:
    if tuple(names) == tuple(str(i) for i in range(len(names))):
        return str(len(names))
    _check_names(names, what)
    return " ".join(names)


def _fmt(x) -> str:
    return repr(float(x))


def _row(v) -> str:
    return " ".join(map(repr, np.asarray(v, dtype=float).tolist()))


def dumps_dpomdp(model: DecPOMDP, comment: str = "") -> str:
    """The model as ``.dpomdp`` text with repr-exact floats (read back by :func:`parse_dpomdp`).

    Joint actions/observations are written one index per agent; sparse rows (at most a quarter
    non-zero) as single entries, others as rows; R as ``R: ja : s : * : * : v`` for non-zero v.
    ``comment`` (may span lines) is written as ``#`` lines at the top. Reading the text back
    gives the same fingerprint, except that an O or R stored per joint action with identical
    slices comes back compressed to a leading axis of 1 (the reader's canonical form).
    Raises DpomdpError for names the format cannot hold (integers, '*', whitespace, ':', '#').
    """
    m = model.dense()
    N, S = m.n_agents, m.n_states
    out = [f"# {m.name}: written by policy_solver.dpomdp_io (MADP .dpomdp format)"]
    out += [f"# {line}" for line in comment.splitlines()]
    agent_names = m.meta.get("agent_names") if isinstance(m.meta, dict) else None
    if agent_names and len(agent_names) == N:
        _check_names(agent_names, "agent")
        out.append("agents: " + " ".join(agent_names))
    else:
        out.append(f"agents: {N}")
    out += [f"discount: {_fmt(m.discount)}", "values: reward", "states: " + _names_line(m.states, "state"),
            "start:", _row(m.b0), "actions:"]
    out += [_names_line(a, f"action (agent {k})") for k, a in enumerate(m.actions)]
    out.append("observations:")
    out += [_names_line(o, f"observation (agent {k})") for k, o in enumerate(m.observations)]

    def ja_str(a):
        return " ".join(str(int(x)) for x in mixed_radix_decode(a, m.n_actions))

    eye = np.eye(S)
    for a in range(m.n_joint_actions):
        Ta, js = m.T[a], ja_str(a)
        if np.array_equal(Ta, eye):
            out += [f"T: {js} :", "identity"]
            continue
        for s in range(S):
            nz = np.flatnonzero(Ta[s])
            if len(nz) * 4 <= S:
                out += [f"T: {js} : {s} : {t} : {_fmt(Ta[s, t])}" for t in nz.tolist()]
            else:
                out += [f"T: {js} : {s} :", _row(Ta[s])]
    jo_parts = mixed_radix_decode(np.arange(m.n_joint_obs), m.n_obs)
    jo_str = [" ".join(map(str, p)) for p in jo_parts.tolist()]
    for a in range(m.O.shape[0]):
        js = "*" if m.O.shape[0] == 1 else ja_str(a)
        for s in range(S):
            nz = np.flatnonzero(m.O[a, s])
            if len(nz) * 4 <= m.n_joint_obs:
                out += [f"O: {js} : {s} : {jo_str[z]} : {_fmt(m.O[a, s, z])}" for z in nz.tolist()]
            else:
                out += [f"O: {js} : {s} :", _row(m.O[a, s])]
    for a in range(m.R.shape[0]):
        js = "*" if m.R.shape[0] == 1 else ja_str(a)
        out += [f"R: {js} : {s} : * : * : {_fmt(m.R[a, s])}" for s in np.flatnonzero(m.R[a]).tolist()]
    return "\n".join(out) + "\n"


def write_dpomdp(model: DecPOMDP, path, comment: str = "") -> Path:
    """Write :func:`dumps_dpomdp` of ``model`` to ``path``; returns the path."""
    path = Path(path)
    path.write_text(dumps_dpomdp(model, comment))
    return path
