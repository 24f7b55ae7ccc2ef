"""The T, O and R lines of a ``.dpomdp`` text, read into dense tables (:class:`Parser`).

Format rules: :mod:`policy_solver.dpomdp_io`; the header and index fields:
:mod:`policy_solver.dpomdp_header`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .dpomdp_header import Header
from .dpomdp_lex import _ALL, DpomdpError, _records
from .model import DecPOMDP, ModelError

#: Refuse tables larger than this many entries (T, O, or the reward kept as R(a,s,s',jo)).
MAX_ENTRIES = 60_000_000
_FIELDS = {"T": ("action", "state", "state"), "O": ("action", "state", "observation"),
           "R": ("action", "state", "state", "observation")}
_SPECIAL = {"T": ("uniform", "identity"), "O": ("uniform",)}
_FORMS = {"T": "'T: ja : s : s' : p', 'T: ja : s :' + row or 'T: ja :' + matrix/uniform/identity",
          "O": "'O: ja : s' : jo : p', 'O: ja : s' :' + row or 'O: ja :' + matrix/uniform",
          "R": "'R: ja : s : s' : jo : v', 'R: ja : s : s' :' + row or 'R: ja : s :' + matrix"}


class Parser(Header):
    """A whole ``.dpomdp`` text: the header (:class:`Header`), then the T/O/R records."""

    def setup_tables(self):
        for k in ("agents", "states", "actions", "observations"):
            if k not in self.head:
                raise self.err(f"header key '{k}:' is missing before the first T/O/R line")
        S, A, Z = len(self.states), int(np.prod([len(a) for a in self.actions])), int(np.prod([len(o) for o in self.obs]))
        for what, size in (("T", A * S * S), ("O", S * Z)):
            if size > MAX_ENTRIES:
                raise self.err(f"{what} needs {size:.3g} entries (limit {MAX_ENTRIES:.3g})")
        self.S, self.A, self.Z = S, A, Z
        dims = {"action": A, "state": S, "observation": Z}
        self.tails = {k: [tuple(dims[f] for f in kinds[n:]) for n in range(len(kinds) + 1)] for k, kinds in _FIELDS.items()}
        self.T = np.zeros((A, S, S))
        self.O = np.zeros((1, S, Z))     # kept (1, S, Z) while every O line has joint action '*'
        self.R = np.zeros((1, S))        # likewise
        self.R4 = None                   # R(a, s, s', jo), created by the first line that needs it

    def _expand(self, arr, field):
        """Give ``arr`` an action axis of length A once a line names a specific joint action."""
        return np.repeat(arr, self.A, axis=0) if arr.shape[0] == 1 and field is not _ALL else arr

    def values(self, toks, n, what, prob, special=()):
        if len(toks) == 1 and toks[0] in special:
            return toks[0]
        if len(toks) != n:
            raise self.err(f"{what}: expected {n} value{'s' * (n != 1)}"
                           f"{' or ' + ' / '.join(special) if special else ''}, got {len(toks)}")
        v = self.floats(toks, what, prob)
        return v[0] if n == 1 else v

    def stray_line(self, key, toks, n, special, cont):
        """A continuation line that starts after the record already has its values is a stray line:
        name it (its own line number), not the record before it."""
        if not cont:
            return
        done = len(toks) - sum(len(text.split()) for _, text in cont)      # tokens on the key line
        for ln, text in cont:
            if done == n or (done == 1 and toks[0] in special):
                raise self.err(f"stray line {text.strip()[:40]!r}: the {key} record of line {self.ln} "
                               f"is already complete", ln)
            done += len(text.split())

    def body(self, key, rest, cont):
        """One T/O/R record: index fields, then the value(s) for the remaining axes."""
        fields = rest.split(":")
        toks = fields[-1].split()
        self.tok_lines = None
        if cont:
            self.tok_lines = [self.ln] * len(toks)
            for ln, text in cont:
                more = text.split()
                toks.extend(more)
                self.tok_lines.extend([ln] * len(more))
        idx, kinds = fields[:-1], _FIELDS[key]
        if not (2 if key == "R" else 1) <= len(idx) <= len(kinds):
            raise self.err(f"{key}: expected {_FORMS[key]}, got {len(idx)} index field{'s' * (len(idx) != 1)}")
        pos = tuple(self.state(f) if k == "state" else self.joint(f, k) for k, f in zip(kinds, idx))
        tail = self.tails[key][len(idx)]
        special = _SPECIAL.get(key, ()) if len(idx) == 1 else ()
        self.stray_line(key, toks, _prod(tail), special, cont)
        v = self.values(toks, _prod(tail), key, key != "R", special)
        if isinstance(v, str):
            v = np.eye(self.S) if v == "identity" else np.full(tail, 1.0 / tail[-1])
        elif tail:
            v = v.reshape(tail)
        a = pos[0]
        if key == "T":
            _assign(self.T, pos, v)
            return
        if key == "O":
            self.O = self._expand(self.O, a)
            _assign(self.O, (0 if self.O.shape[0] == 1 else a,) + pos[1:], v)
            return
        if self.R4 is None and len(idx) == 4 and pos[2] is _ALL and pos[3] is _ALL:
            self.R = self._expand(self.R, a)                 # the usual R(a, s) line
            _assign(self.R, (0 if self.R.shape[0] == 1 else a, pos[1]), v)
            return
        if self.R4 is None:                                  # first line that needs R(a, s, s', jo)
            self.R4 = np.broadcast_to(self.R[:, :, None, None], self.R.shape + (self.S, self.Z))
        n_a = self.A if (self.R4.shape[0] > 1 or a is not _ALL) else 1
        if n_a * self.S * self.S * self.Z > MAX_ENTRIES:
            raise self.err(f"R depends on s' or jo: R(a,s,s',jo) needs {n_a * self.S ** 2 * self.Z:.3g} entries "
                           f"(limit {MAX_ENTRIES:.3g})")
        self.R4 = np.array(np.broadcast_to(self.R4, (n_a,) + self.R4.shape[1:]))
        _assign(self.R4, (0 if n_a == 1 else a,) + pos[1:], v)

    def expected_reward(self) -> np.ndarray:
        if self.R4 is None:
            return self.R
        A = self.A
        out = np.empty((A, self.S))
        for a in range(A):
            o = self.O[a if self.O.shape[0] > 1 else 0]
            r4 = self.R4[a if self.R4.shape[0] > 1 else 0]
            out[a] = np.einsum("ij,jk,ijk->i", self.T[a], o, r4)
        return out

    def run(self) -> DecPOMDP:
        for ln, key, rest, cont in _records(self.text, self.name):
            self.ln = ln
            if key in ("T", "O", "R"):
                if self.T is None:
                    self.setup_tables()
                self.body(key, rest, cont)
            else:
                if self.T is not None:
                    raise self.err(f"header key '{key}:' after the first T/O/R line")
                toks = rest.split()
                if key not in ("actions", "observations"):
                    for _, text in cont:
                        toks.extend(text.split())
                self.header(key, toks, cont)
        if self.T is None:
            self.setup_tables()
        b0 = self.start()
        R = self.expected_reward()
        if self.cost:
            R = -R
        O = self.O
        if O.shape[0] > 1 and np.array_equal(O, np.broadcast_to(O[:1], O.shape)):
            O = O[:1].copy()
        if R.shape[0] > 1 and np.array_equal(R, np.broadcast_to(R[:1], R.shape)):
            R = R[:1].copy()
        meta = {"source": self.name}
        if self.agent_names:
            meta["agent_names"] = self.agent_names
        try:
            return DecPOMDP(self.n_agents, self.states, tuple(self.actions), tuple(self.obs), self.T, O, R, b0,
                            self.discount, name=Path(self.name).stem, meta=meta)
        except ModelError as e:
            raise DpomdpError(f"{self.name}: {e}") from None


def _prod(shape) -> int:
    n = 1
    for d in shape:
        n *= d
    return n


def _assign(arr: np.ndarray, pos: tuple, value) -> None:
    """``arr[pos] = value`` where ``pos`` holds ints, slices and index arrays (outer product)."""
    if sum(isinstance(p, np.ndarray) for p in pos) >= 2:
        pos = np.ix_(*[np.arange(n)[p] if isinstance(p, slice) else np.atleast_1d(p)
                       for p, n in zip(pos, arr.shape)])
    arr[pos] = value
