"""``policy-solve``: solve the paper's formation Dec-POMDP (or a ``.dpomdp`` problem) and write a policy file.

Examples::

    policy-solve                                   # paper's model, N = 3, h = 3, JESP -> policy.json
    policy-solve --agents 3 --horizon 2 -o h2.json --plot tree.png
    policy-solve dectiger --horizon 4 --solver optimal --json
    policy-solve problems/foo.dpomdp --horizon 3 --solver jesp --restarts 50 --seed 7

``--json`` prints exactly one JSON object on stdout (``value, bound, bound_kind, bound_note,
optimal, stopped, stop_reason, seconds, solver, horizon, output, ...``); progress bars go to stderr
and appear only for solves longer than a second.

The run never dies at the edge of the problem sizes: ``--memory`` (default
:data:`policy_solver.budget.DEFAULT_FRACTION` of the RAM) bounds every table, and at
``--time-limit`` or when the memory runs short the best policy found so far is written with its
exact value, the best bound and ``"optimal": false, "stopped": "time" | "memory"``. The bound is
the strongest that fits (:func:`policy_solver.bounds.best_bound`; ``bound_note`` says why a
stronger one was not had). With a time limit the solver gets 90 % of it and the bound the rest;
the stronger bounds never get longer than the solve took (at least :data:`BOUND_MIN_SECONDS`).

Bad arguments, missing or malformed problem files, sizes the model cannot hold and solvers that
refuse (too many candidates, not even one policy within the memory budget) give one line on
stderr and exit code 2, before anything is written; an unforeseen out-of-memory exits 1.
"""
from __future__ import annotations

import argparse
import json
import math
import sys

SOLVERS = ("jesp", "jesp-exhaustive", "optimal", "bruteforce")


class UsageError(Exception):
    """A bad argument: one line on stderr, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):          # one line, no usage dump
        raise UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    from .defaults import DEFAULT_SETTINGS

    p = _Parser(prog="policy-solve", description="Solve a finite-horizon Dec-POMDP and write a policy file.")
    p.add_argument("problem", nargs="?", default=None,
                   help="a .dpomdp file or a shipped problem name (dectiger, broadcastChannel); "
                        "default: the paper's formation model")
    p.add_argument("--agents", type=int, default=None, help="number of UAVs of the formation model (default 3)")
    p.add_argument("--scenario", default=None, metavar="FILE",
                   help="the formation model of a scenario's own places (a shipped name or a TOML file): "
                        "what its agents check a policy against")
    p.add_argument("--horizon", type=int, default=3, help="planning horizon h >= 1 (default 3)")
    p.add_argument("-o", "--output", default="policy.json", help="policy file to write (default policy.json)")
    p.add_argument("--solver", default="jesp", help=f"one of {', '.join(SOLVERS)} (default jesp)")
    p.add_argument("--restarts", type=int, default=DEFAULT_SETTINGS["restarts"],
                   help=f"JESP random restarts (default {DEFAULT_SETTINGS['restarts']})")
    p.add_argument("--seed", type=int, default=DEFAULT_SETTINGS["seed"], help="JESP seed (default 0)")
    p.add_argument("--no-informed-start", action="store_true",
                   help="JESP: random restarts only (default: also one start from the Q_MDP-greedy joint "
                        "action, tried first; a random restart that ties it wins)")
    p.add_argument("--discount", type=float, default=None, help="override the model's discount, in (0, 1]")
    p.add_argument("--time-limit", type=float, default=None,
                   help="seconds for the whole run: at the limit the best policy so far is written "
                        "(\"stopped\": \"time\")")
    p.add_argument("--memory", default=None, metavar="SIZE",
                   help="memory budget such as 8G or 512M (default: half the RAM); when it runs short the "
                        "best policy so far is written (\"stopped\": \"memory\")")
    p.add_argument("--heuristic", default="auto", choices=("auto", "qbg", "qpomdp", "qmdp"),
                   help="heuristic of --solver optimal (default auto: Q_POMDP, or Q_BG when it builds within "
                        "five times Q_POMDP's time, else Q_MDP)")
    p.add_argument("--plot", metavar="PNG", default=None, help="draw the policy trees (paper Fig. 19)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout, nothing else")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    return p


def _check_args(a) -> None:
    for bad, why in (
            (a.solver not in SOLVERS, f"--solver: unknown solver {a.solver!r} (choose from {', '.join(SOLVERS)})"),
            (a.horizon < 1, f"--horizon: must be >= 1, got {a.horizon}"),
            (a.restarts < 1, f"--restarts: must be >= 1, got {a.restarts}"),
            (a.seed < 0, f"--seed: must be >= 0, got {a.seed}"),
            (a.discount is not None and not 0.0 < a.discount <= 1.0, f"--discount: must be in (0, 1], got {a.discount}"),
            (a.time_limit is not None and not (a.time_limit > 0 and math.isfinite(a.time_limit)),
             f"--time-limit: must be a positive number of seconds, got {a.time_limit}")):
        if bad:
            raise UsageError(why)
    if a.memory is not None:
        from .budget import parse_size
        try:
            a.memory = parse_size(a.memory)
        except ValueError as e:
            raise UsageError(f"--memory: {e}") from None
    for bad, why in (
            (a.agents is not None and a.problem is not None,
             "--agents: applies to the formation model only, not to a .dpomdp problem"),
            (a.scenario is not None and (a.problem is not None or a.agents is not None),
             "--scenario: gives the formation model's agents and places; not with a problem or --agents"),
            (a.agents is not None and a.agents < 2, f"--agents: the formation model needs >= 2 agents, got {a.agents}"),
            (not a.output, "--output: empty file name")):
        if bad:
            raise UsageError(why)


def check_outputs(a) -> None:
    """Refuse an unusable -o or --plot path (and a bad --plot format) before any solving."""
    import os

    from .output_file import OutputError, check_target
    try:
        check_target(a.output, "--output")
        if a.plot is not None:
            from .plot_tree import check_plot_path
            check_plot_path(a.plot)
    except OutputError as e:
        raise UsageError(str(e)) from None
    if a.plot is not None and os.path.realpath(a.plot) == os.path.realpath(a.output):
        raise UsageError(f"--plot: {a.plot!r} is the same file as --output")


def load_model(a, read_places=None):
    """The model named by the arguments (formation model unless a problem is given);
    ``read_places(scenario) -> (n_agents, thetas)`` reads ``--scenario`` (ValueError: a bad one)."""
    from .model import ModelError, ModelTooLarge

    if a.problem is None:
        from .formation import paper_model
        n, thetas = a.agents or 3, None
        if a.scenario is not None:          # the places the agents check a policy against
            if read_places is None:
                raise UsageError("--scenario: run it as the installed `policy-solve` command "
                                 "(tools/policy_solve.py reads the scenario through the agent package)")
            try:
                n, thetas = read_places(a.scenario)
            except ValueError as e:
                raise UsageError(f"--scenario: {e}") from None
        try:
            return paper_model(n, thetas=thetas, discount=0.9 if a.discount is None else a.discount)
        except ModelTooLarge as e:
            raise UsageError(f"--agents: {e}") from None
        except ModelError as e:
            raise UsageError(f"formation model: {e}") from None
    try:
        from .benchmarks import load_problem
    except ImportError:                      # before benchmarks.py existed
        load_problem = None
    try:
        from .dpomdp_io import DpomdpError, read_dpomdp
    except ImportError:
        raise UsageError("reading .dpomdp files needs policy_solver.dpomdp_io, which is not installed") from None
    from pathlib import Path
    try:
        if load_problem is not None:
            model = load_problem(a.problem)
        elif Path(a.problem).is_file():
            model = read_dpomdp(Path(a.problem))
        else:
            raise UsageError(f"problem {a.problem!r}: no such file")
    except (DpomdpError, ModelError, OSError, UnicodeDecodeError) as e:
        raise UsageError(str(e).splitlines()[0] if str(e) else type(e).__name__) from None
    if a.discount is not None:
        model = model.with_discount(a.discount)
    return model


def _progress_bar(a, total, unit):
    if a.no_progress:
        return None
    from tqdm import tqdm
    return tqdm(total=total, unit=unit, file=sys.stderr, delay=1.0, leave=False, dynamic_ncols=True)


#: With --time-limit T the solver must end by 0.9 T; the bound gets the rest.
SOLVE_SHARE = 0.9
#: The stronger bounds (Q_POMDP, Q_BG) get as long as the solve took, at least this many seconds.
BOUND_MIN_SECONDS = 5.0
#: --solver optimal first runs JESP with at most this many restarts and a fifth of the time.
SEED_RESTARTS = 5


def run_solver(a, model, budget):
    """Dispatch to the chosen solver within ``budget``; returns (SolveResult, settings dict)."""
    h = a.horizon
    if a.solver in ("jesp", "jesp-exhaustive"):
        from .jesp import solve_jesp
        br = "dp" if a.solver == "jesp" else "exhaustive"
        bar = _progress_bar(a, a.restarts, "restart")
        try:
            res = solve_jesp(model, h, best_response=br, restarts=a.restarts, seed=a.seed, budget=budget,
                             progress=(lambda d, t: bar.update(1)) if bar else None,
                             informed=not a.no_informed_start)
        finally:
            if bar is not None:
                bar.close()
        st = res.stats
        settings = {k: st[k] for k in ("restarts", "best_response", "seed_derivation", "last_level_rule")}
        settings["informed_start"] = st["informed"]
        return res, settings
    dense = model.dense()
    if a.solver == "optimal":
        import time

        from .jesp import solve_jesp
        from .optimal import solve_optimal
        left = budget.seconds_left()
        seed_budget = budget.until(None if not math.isfinite(left) else time.perf_counter() + left / 5)
        first = solve_jesp(model, h, restarts=min(a.restarts, SEED_RESTARTS), seed=a.seed, budget=seed_budget,
                           informed=not a.no_informed_start)
        bar = _progress_bar(a, None, "node")

        def progress(info):
            if bar is not None and isinstance(info, dict):
                bar.set_postfix(lower=f"{info.get('lower', float('nan')):.4g}",
                                upper=f"{info.get('upper', float('nan')):.4g}", refresh=False)
                bar.update(max(0, int(info.get("expanded", bar.n)) - bar.n))   # honours tqdm's delay
        try:
            res = solve_optimal(dense, h, heuristic=a.heuristic, budget=budget, progress=progress,
                                incumbent=first.policy)
        finally:
            if bar is not None:
                bar.close()
        res.stats["first_incumbent"] = {"solver": "jesp", "restarts": first.stats["restarts_done"],
                                        "value": first.value, "seconds": first.seconds}
        res.seconds += first.seconds
        return res, {"heuristic": a.heuristic, "first_incumbent": f"jesp, {first.stats['restarts_done']} restarts"}
    from .bruteforce import solve_bruteforce
    return solve_bruteforce(dense, h), {}


def report_bound(a, model, res, budget, solve_seconds):
    """(value, kind, note): the solver's proven value or its search bound, else
    :func:`~policy_solver.bounds.best_bound` with the rest of the time."""
    if res.optimal:
        return float(res.value), res.solver, None
    if res.upper_bound is not None:                   # GMAA*-ICE's open bound (within its heuristic)
        return float(res.upper_bound), res.solver, None
    from .bounds import best_bound
    known = ((res.stats or {}).get("informed") or {}).get("qmdp_bound")
    b = best_bound(model, a.horizon, budget, strong_seconds=max(BOUND_MIN_SECONDS, solve_seconds), qmdp=known)
    return b.value, b.kind, b.note()


def _main(argv, read_places=None) -> int:
    import time

    a = build_parser().parse_args(argv)
    _check_args(a)
    check_outputs(a)
    model = load_model(a, read_places)
    from .budget import Budget, format_size
    from .jesp import JespError
    from .model import ModelError
    budget = Budget(memory=a.memory, time_limit=a.time_limit)
    solve_budget = budget if a.time_limit is None else budget.until(budget.start + SOLVE_SHARE * a.time_limit)
    try:
        res, settings = run_solver(a, model, solve_budget)
    except (JespError, ModelError, ValueError) as e:     # solver refusals: one line, exit 2
        raise UsageError(f"--solver {a.solver}: {e}") from None
    bound, bound_kind, bound_note = report_bound(a, model, res, budget, time.perf_counter() - budget.start)
    res.upper_bound = bound
    settings = dict(settings, memory_budget=budget.memory, time_limit=a.time_limit)
    from .output_file import OutputError
    from .policy_file import save_policy
    try:
        save_policy(a.output, res, model, settings, bound_kind=bound_kind)
    except OutputError as e:
        raise UsageError(str(e)) from None
    except OSError as e:
        raise UsageError(f"--output: cannot write {a.output!r} ({e.strerror or e})") from None
    if a.plot:
        from .plot_tree import plot_policy
        try:
            plot_policy(res.policy, a.plot, model=model)
        except OutputError as e:
            raise UsageError(f"{e} (the policy was written to {a.output})") from None
        except OSError as e:
            raise UsageError(f"--plot: cannot write {a.plot!r} ({e.strerror or e}); "
                             f"the policy was written to {a.output}") from None
    reason = (res.stats or {}).get("stop_reason") if res.stopped else None
    out = {"value": res.value, "bound": bound, "bound_kind": bound_kind, "bound_note": bound_note,
           "seconds": res.seconds, "wall_seconds": time.perf_counter() - budget.start,
           "solver": res.solver, "horizon": res.horizon, "output": str(a.output), "plot": a.plot,
           "model": getattr(model, "name", "dec-pomdp"), "n_agents": int(model.n_agents),
           "discount": float(model.discount), "seed": res.seed, "optimal": bool(res.optimal),
           "stopped": res.stopped, "stop_reason": reason, "restarts": settings.get("restarts"),
           "memory_budget": budget.memory, "time_limit": a.time_limit, "fingerprint": model.fingerprint()}
    if a.json:
        print(json.dumps(out, allow_nan=False))
    else:
        btxt = "n/a" if bound is None else f"{bound:.6f} ({bound_kind})"
        print(f"model {out['model']} ({out['n_agents']} agents, discount {out['discount']:g}), horizon "
              f"{res.horizon}, solver {res.solver}" + (f", {a.restarts} restarts, seed {a.seed}"
                                                        if res.solver.startswith("jesp") else ""))
        print(f"value: {res.value:.6f}" + ("  (optimal)" if res.optimal else ""))
        print(f"bound: {btxt}")
        if bound_note:
            print(f"       stronger bounds not had: {bound_note}")
        if res.stopped:
            print(f"stopped early ({res.stopped}): {reason}; the best policy so far was kept")
        print(f"time:  {res.seconds:.3f} s (memory budget {format_size(budget.memory)})")
        print(f"policy written to {a.output}" + (f", trees drawn in {a.plot}" if a.plot else ""))
    return 0
def main(argv=None, read_places=None) -> int:
    """The solve command; returns the exit code (0 ok, 2 bad arguments, 1 failure). The installed
    ``policy-solve`` (tools/policy_solve.py) passes ``read_places`` for ``--scenario``
    (:func:`load_model`): this package sits below the agent's and never imports it."""
    try:
        return _main(sys.argv[1:] if argv is None else list(argv), read_places)
    except UsageError as e:
        msg = " ".join(str(e).split())
        print(f"policy-solve: error: {msg}", file=sys.stderr)
        return 2
    except SystemExit as e:                 # --help
        return int(e.code or 0) if isinstance(e.code, int) else 0
    except MemoryError as e:
        print(f"policy-solve: error: out of memory ({e})", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("policy-solve: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
