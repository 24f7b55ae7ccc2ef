"""Header of a ``.dpomdp`` text (agents, discount, values, states, start, actions, observations) and
the resolution of state / joint action / joint observation fields to indices.

:class:`Header` holds what the header declares; :class:`policy_solver.dpomdp_tables.Parser`
extends it with the T/O/R tables. Format rules: :mod:`policy_solver.dpomdp_io`.
"""
from __future__ import annotations

import numpy as np

from .dpomdp_lex import _ALL, DpomdpError, _float_ok, _is_int


class Header:
    """The header keys of one text and the lookups of names to indices (``err`` builds
    ``"file:line: message"`` errors for the current line ``ln``)."""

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
