"""The shipped default policies for the paper's model (``policy_solver/data/paper_N{N}_h{h}.json``).

Each file is JESP (DP best response) on ``paper_model(N)`` (discount 0.9, b0 = state 0) with
the settings in :data:`DEFAULT_SETTINGS`; ``tests/test_policy_file.py`` re-solves and compares the
trees and the value.  Regenerate with ``python -m policy_solver.defaults`` (writes every file
listed in :data:`SHIPPED`).
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

DATA_DIR = Path(__file__).resolve().parent / "data"
#: JESP settings of the shipped files (restart r draws from numpy.random.default_rng([seed, r])).
DEFAULT_SETTINGS = {"solver": "jesp", "best_response": "dp", "seed": 0, "restarts": 20}
#: (n_agents, horizon) of the shipped files.
SHIPPED = ((3, 3), (3, 2))


def default_policy_path(n_agents: int = 3, horizon: int = 3) -> Path:
    """Path of the shipped policy for ``n_agents`` and ``horizon``; FileNotFoundError if none."""
    path = DATA_DIR / f"paper_N{int(n_agents)}_h{int(horizon)}.json"
    if not path.is_file():
        have = ", ".join(f"N={n} h={h}" for n, h in SHIPPED)
        raise FileNotFoundError(f"no shipped default policy for N={n_agents}, h={horizon} (shipped: {have}); "
                                f"solve one with `policy-solve --agents {n_agents} --horizon {horizon}`")
    return path


def load_default_policy(n_agents: int = 3, horizon: int = 3, model=None):
    """``(JointPolicy, meta)`` of the shipped policy, checked against ``model`` (default: the paper's)."""
    from .formation import paper_model
    from .policy_file import load_policy

    if model is None:
        model = paper_model(n_agents)
    return load_policy(default_policy_path(n_agents, horizon), model)


def cache_dir() -> Path:
    """Where policies solved on first use are kept: ``$HF_POLICY_CACHE`` or
    ``~/.cache/hybrid-formation/policies``."""
    base = os.environ.get("HF_POLICY_CACHE")
    if base:
        return Path(base)
    return Path(os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache")) / "hybrid-formation" / "policies"


def load_or_solve(model, horizon: int, say=None):
    """``(JointPolicy, meta)`` for the paper's model of a scenario: the shipped file when it is
    this model (N = 3 on the paper's places), else the cached solution of this very model
    (keyed by its fingerprint), else solved now with :data:`DEFAULT_SETTINGS` and cached
    (``say`` is told first: a solve at N >= 5 takes seconds to minutes)."""
    from .policy_file import PolicyFileError, load_policy, save_policy

    n = int(model.n_agents)
    try:
        return load_default_policy(n, horizon, model=model)
    except (FileNotFoundError, PolicyFileError):
        pass
    path = cache_dir() / f"paper_N{n}_h{int(horizon)}_{model.fingerprint()[:16]}.json"
    if path.is_file():
        try:
            return load_policy(path, model)
        except PolicyFileError:
            pass                                  # a damaged cache entry: solve again
    if say is not None:
        say(f"solving the paper's Dec-POMDP for N = {n}, h = {horizon} on this scenario's places (first use; "
            f"JESP, {DEFAULT_SETTINGS['restarts']} restarts; cached in {path})")
    from .jesp import solve_jesp

    s = DEFAULT_SETTINGS
    result = solve_jesp(model, int(horizon), best_response=s["best_response"], restarts=s["restarts"], seed=s["seed"])
    path.parent.mkdir(parents=True, exist_ok=True)
    save_policy(path, result, model, {k: v for k, v in s.items() if k != "solver"})
    return load_policy(path, model)


def solve_default(n_agents: int = 3, horizon: int = 3):
    """Solve with :data:`DEFAULT_SETTINGS`: returns ``(SolveResult, model)``."""
    from .formation import paper_model
    from .jesp import solve_jesp

    model = paper_model(n_agents)
    s = DEFAULT_SETTINGS
    return solve_jesp(model, horizon, best_response=s["best_response"], restarts=s["restarts"],
                      seed=s["seed"]), model


def regenerate(shipped=SHIPPED) -> list[Path]:
    """Rewrite the shipped files (maintainers only)."""
    from .policy_file import save_policy

    out = []
    DATA_DIR.mkdir(parents=True, exist_ok=True)
    for n, h in shipped:
        result, model = solve_default(n, h)
        path = DATA_DIR / f"paper_N{n}_h{h}.json"
        save_policy(path, result, model)
        out.append(path)
        print(f"{path.name}: value {result.value:.6f} ({result.seconds:.3f} s)", file=sys.stderr)
    return out


if __name__ == "__main__":
    regenerate()
