"""Reader and writer of the MADP Toolbox ``.dpomdp`` text format.

Format source: MADP Toolbox ``problems/example.dpomdp`` and its parser (Oliehoek et al., "The
MADP Toolbox", JMLR 18, 2017), summarised in ``../shared/dpomdp/README.md``. What is read:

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

import re
from pathlib import Path

import numpy as np

from .model import DecPOMDP, ModelError, mixed_radix_decode

__all__ = ["DpomdpError", "read_dpomdp", "parse_dpomdp", "write_dpomdp", "dumps_dpomdp"]

#: Refuse tables larger than this many entries (T, O, or the reward kept as R(a,s,s',jo)).
MAX_ENTRIES = 60_000_000
_KEY = re.compile(r"\s*(agents|discount|values|states|start(?:\s+(?:include|exclude))?|actions|observations"
                  r"|T|O|R)\s*:(.*)$")
_INT = re.compile(r"[+-]?\d+$")
_HEADER_ORDER = ("agents", "discount", "values", "states", "start", "actions", "observations")
_ALL = slice(None)
_FIELDS = {"T": ("action", "state", "state"), "O": ("action", "state", "observation"),
           "R": ("action", "state", "state", "observation")}
_SPECIAL = {"T": ("uniform", "identity"), "O": ("uniform",)}
_FORMS = {"T": "'T: ja : s : s' : p', 'T: ja : s :' + row or 'T: ja :' + matrix/uniform/identity",
          "O": "'O: ja : s' : jo : p', 'O: ja : s' :' + row or 'O: ja :' + matrix/uniform",
          "R": "'R: ja : s : s' : jo : v', 'R: ja : s : s' :' + row or 'R: ja : s :' + matrix"}


class DpomdpError(ValueError):
    """A ``.dpomdp`` text that cannot be read or a model that cannot be written."""


def _is_int(tok: str) -> bool:
    return _INT.match(tok) is not None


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


class _Parser:
    def __init__(self, text: str, name: str):
        self.name = name
        self.ln = 0
        self.head: dict[str, int] = {}
        self.cache: dict = {}
        self.n_agents = 0
        self.agent_names = None
        self.discount, self.cost = 1.0, False
        self.states = self.b0_spec = None
        self.actions, self.obs = [], []
        self.T = self.tok_lines = None
        self.text = text

    # ------------------------------------------------------------ helpers
    def err(self, msg: str, ln: int | None = None) -> DpomdpError:
        return DpomdpError(f"{self.name}:{self.ln if ln is None else ln}: {msg}")

    def tok_err(self, toks, i, msg) -> DpomdpError:
        """Error about token ``i`` of ``toks``, on the line that holds it."""
        ln = self.ln if self.tok_lines is None or len(self.tok_lines) != len(toks) else self.tok_lines[i]
        return self.err(msg, ln)

    def floats(self, toks, what, prob):
        """Tokens -> float array; an error names the first bad token and its line."""
        if len(toks) == 1:                       # fast path: most lines carry one number
            try:
                x = float(toks[0])
                if x == x and abs(x) != float("inf") and (not prob or 0 <= x <= 1 + 1e-9):
                    return np.array([x])
            except ValueError:
                pass
        try:
            v = np.array(toks, dtype=float)
        except ValueError:
            i = next(i for i, t in enumerate(toks) if not _float_ok(t))
            raise self.tok_err(toks, i, f"{what}: {toks[i]!r} is not a number") from None
        for bad, msg in ((~np.isfinite(v), "non-finite value"),
                         ((v < 0) | (v > 1 + 1e-9) if prob else None, "probability")):
            if bad is not None and bad.any():
                i = int(np.argmax(bad))
                raise self.tok_err(toks, i, f"{what}: {msg} {toks[i]!r}" + (" outside [0, 1]" if msg == "probability" else ""))
        return v

    def name_list(self, toks, what):
        """A count or a list of names -> tuple of names (count n -> '0'..'n-1')."""
        if len(toks) == 1 and _is_int(toks[0]):
            n = int(toks[0])
            if n < 1:
                raise self.err(f"{what}: count must be >= 1, got {toks[0]!r}")
            if n > 10_000_000:
                raise self.err(f"{what}: count {n} is too large")
            return tuple(str(i) for i in range(n)), False
        if not toks:
            raise self.err(f"{what}: expected a count or a list of names")
        seen = set()
        for t in toks:
            if _is_int(t) or t == "*":
                raise self.err(f"{what}: {t!r} is not a valid name (names may not be integers or '*')")
            if t in seen:
                raise self.err(f"{what}: duplicate name {t!r}")
            seen.add(t)
        return tuple(toks), True

    def one(self, tok, names, lookup, what):
        """One element: '*' -> slice, name or index -> int."""
        if tok == "*":
            return _ALL
        i = lookup.get(tok)
        if i is not None:
            return i
        if _is_int(tok) and 0 <= int(tok) < len(names):
            return int(tok)
        raise self.err(f"{what}: unknown {'index' if _is_int(tok) else 'name'} {tok!r}")

    def joint(self, field, kind):
        """A joint action/observation field -> slice, int, or int array of joint indices."""
        key = (kind, field)
        hit = self.cache.get(key)
        if hit is not None:
            return hit
        per_agent = self.actions if kind == "action" else self.obs
        looks = self.act_lookup if kind == "action" else self.obs_lookup
        radices = [len(n) for n in per_agent]
        total = int(np.prod(radices))
        toks = field.split()
        if len(toks) == 1 and (toks[0] == "*" or _is_int(toks[0])):
            res = self.one(toks[0], range(total), {}, f"joint {kind}")
        elif len(toks) == self.n_agents:
            parts = [self.one(t, per_agent[k], looks[k], f"{kind} of agent {k}") for k, t in enumerate(toks)]
            if all(p is _ALL for p in parts):
                res = _ALL
            elif all(isinstance(p, int) for p in parts):
                res = 0
                for p, r in zip(parts, radices):
                    res = res * r + p
            else:
                idx = np.zeros(1, dtype=np.int64)
                for p, r in zip(parts, radices):
                    p = np.arange(r) if p is _ALL else np.array([p])
                    idx = (idx[:, None] * r + p[None, :]).ravel()
                res = idx
        else:
            raise self.err(f"joint {kind} {field.strip()!r}: expected {self.n_agents} elements (one per agent) "
                           f"or one joint index")
        self.cache[key] = res
        return res

    def state(self, field):
        hit = self.cache.get(("state", field))
        if hit is not None:
            return hit
        toks = field.split()
        if len(toks) != 1:
            raise self.err(f"state field {field.strip()!r}: expected one state name, index or '*'")
        res = self.cache[("state", field)] = self.one(toks[0], self.states, self.state_lookup, "state")
        return res

    # ------------------------------------------------------------- header
    def header(self, key, toks, cont):
        if key in self.head or (key.startswith("start") and "start" in self.head):
            raise self.err(f"header key {key!r} given twice (first on line {self.head.get(key, self.head.get('start'))})")
        self.head["start" if key.startswith("start") else key] = self.ln
        if key == "agents":
            toks = [t for t in " ".join(toks).replace(",", " ").split()]
            names, named = self.name_list(toks, "agents")
            self.n_agents = len(names)
            self.agent_names = names if named else None
        elif key == "discount":
            if len(toks) != 1:
                raise self.err(f"discount: expected one number, got {' '.join(toks)!r}")
            d = self.floats(toks, "discount", False)[0]
            if not 0 < d <= 1:
                raise self.err(f"discount: {toks[0]!r} is not in (0, 1]")
            self.discount = float(d)
        elif key == "values":
            if toks not in (["reward"], ["cost"]):
                raise self.err(f"values: expected 'reward' or 'cost', got {' '.join(toks)!r}")
            self.cost = toks == ["cost"]
        elif key == "states":
            self.states, _ = self.name_list(toks, "states")
            self.state_lookup = {s: i for i, s in enumerate(self.states)} if _ else {}
        elif key.startswith("start"):
            self.b0_spec = (key, toks, self.ln)
        else:  # actions / observations: one line per agent
            if not self.n_agents:
                raise self.err(f"{key}: 'agents:' must come first")
            lines = ([(self.ln, " ".join(toks))] if toks else []) + cont
            if len(lines) != self.n_agents:
                raise self.err(f"{key}: expected {self.n_agents} lines (one per agent), got {len(lines)}")
            out, looks = [], []
            for k, (ln, text) in enumerate(lines):
                self.ln = ln
                names, named = self.name_list(text.split(), f"{key} of agent {k}")
                out.append(names)
                looks.append({n: i for i, n in enumerate(names)} if named else {})
            if key == "actions":
                self.actions, self.act_lookup = out, looks
            else:
                self.obs, self.obs_lookup = out, looks

    def start(self):
        S = len(self.states)
        if self.b0_spec is None:
            return np.full(S, 1.0 / S)
        key, toks, self.ln = self.b0_spec
        if key != "start":
            idx = sorted({self.one(t, self.states, self.state_lookup, key) for t in toks if t != "*"} |
                         (set(range(S)) if "*" in toks else set()))
            if not toks:
                raise self.err(f"{key}: expected a list of states")
            keep = np.zeros(S, bool)
            keep[idx] = True
            if key == "start exclude":
                keep = ~keep
            if not keep.any():
                raise self.err(f"{key}: no state left to start in")
            return keep / keep.sum()
        if toks == ["uniform"]:
            return np.full(S, 1.0 / S)
        if len(toks) == 1 and (toks[0] in self.state_lookup or (_is_int(toks[0]) and (S > 1 or toks[0] == "0"))):
            b0 = np.zeros(S)
            b0[self.one(toks[0], self.states, self.state_lookup, "start")] = 1.0
            return b0
        if len(toks) != S:
            raise self.err(f"start: expected {S} probabilities, a state or 'uniform', got {len(toks)} tokens")
        b0 = self.floats(toks, "start", True)
        if abs(b0.sum() - 1) > 1e-6:
            raise self.err(f"start: probabilities sum to {b0.sum():.6g}, not 1")
        return b0

    # --------------------------------------------------------------- body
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


def _float_ok(tok: str) -> bool:
    try:
        float(tok)
        return True
    except ValueError:
        return False


def _assign(arr: np.ndarray, pos: tuple, value) -> None:
    """``arr[pos] = value`` where ``pos`` holds ints, slices and index arrays (outer product)."""
    if sum(isinstance(p, np.ndarray) for p in pos) >= 2:
        pos = np.ix_(*[np.arange(n)[p] if isinstance(p, slice) else np.atleast_1d(p)
                       for p, n in zip(pos, arr.shape)])
    arr[pos] = value


def parse_dpomdp(text: str, name: str = "<text>") -> DecPOMDP:
    """Parse ``.dpomdp`` text; ``name`` (a file name) is used in error messages and as model name."""
    p = _Parser(text, name)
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


from .dpomdp_write import dumps_dpomdp, write_dpomdp  # noqa: E402  (public API lives here too)
