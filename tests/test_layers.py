"""The product's imports (every ``import`` statement, function-level ones included, read with ast):
the layers policy_solver < agent < simplant < tools, no import up the layers, no circle between
modules, no private name taken from another package (docs/interfaces.md, "Layers")."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
LAYERS = ("policy_solver", "agent", "simplant", "tools")   # lowest first
#: modules still importing a private name, each with its owner's pending change
PENDING_PRIVATE = {"tools.fleet_launch"}    # agent.cli's _typed/_window/_finite_seconds -> agent.cli_args


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in LAYERS:
        for f in sorted((REPO / pkg).rglob("*.py")):
            parts = list(f.relative_to(REPO).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


def _imports(mod: str, path: Path):
    """``(target module, imported names)`` of every import statement of a module."""
    is_pkg = path.name == "__init__.py"
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, ()
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = mod.split(".") if is_pkg else mod.split(".")[:-1]
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            yield target, tuple(a.name for a in node.names)


def import_graph() -> tuple[dict[str, set[str]], list[tuple[str, str, str]]]:
    """``({module: modules it imports}, [(module, source module, private name)])``; a name that is
    itself a module (``from agent import scenario``) counts as that module."""
    mods = _modules()

    def owner(name):
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name

    graph, private = {m: set() for m in mods}, []
    for m, path in mods.items():
        for target, names in _imports(m, path):
            for t in [target] + [f"{target}.{n}" for n in names]:
                o = owner(t)
                if o and o != m:
                    graph[m].add(o)
            src = owner(target)
            for n in names:
                if n.startswith("_") and not n.startswith("__") and src and src != m \
                        and f"{target}.{n}" not in mods:
                    private.append((m, src, n))
    return graph, private


def _layer(mod: str) -> int:
    return LAYERS.index(mod.split(".")[0])


def _circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
    return out


@pytest.fixture(scope="module")
def graph():
    return import_graph()


def test_the_reader_sees_every_kind_of_import(graph):
    g, _ = graph
    assert len(g) > 120
    assert "policy_solver.formation" in g["agent.scenario_specs"]        # module level
    assert "policy_solver.budget" in g["policy_solver.cli"]               # inside a function
    assert "agent.scenario_schema" in g["agent.scenario"]                 # relative, from . import
    assert "simplant.yf22" in g["simplant.airframes"] or "simplant.airframes" in g["simplant.yf22"]


def test_no_import_points_up_the_layers(graph):
    g, _ = graph
    up = sorted(f"{a} -> {b}" for a, bs in g.items() for b in bs if _layer(b) > _layer(a))
    assert up == [], "imports up the layers policy_solver < agent < simplant < tools:\n" + "\n".join(up)


def test_no_circle_between_modules(graph):
    g, _ = graph
    assert _circles(g) == []
    assert _circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_package_takes_a_private_name_of_another(graph):
    """A helper another package needs is public in its own module (agent/cli_args.py)."""
    _, private = graph
    bad = sorted(f"{m} imports {n} from {s}" for m, s, n in private
                 if m.split(".")[0] != s.split(".")[0] and m not in PENDING_PRIVATE)
    assert bad == [], "\n".join(bad)


def test_policy_solve_reads_a_scenario_through_the_tools_entry_point(capsys):
    from policy_solver.cli import main as bare
    from tools.policy_solve import main, scenario_places

    n, thetas = scenario_places("paper-collision")
    assert n == 3 and thetas == pytest.approx((3.9269908169872414, 1.5707963267948966, -0.7853981633974483))
    for solve, needle in ((main, "no such shipped scenario"), (bare, "installed `policy-solve`")):
        assert solve(["--scenario", "no-such-scenario", "--json"]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and err.startswith("policy-solve: error: --scenario") and needle in err, err


def test_one_encounter_vocabulary_the_planners():
    """The encounter Dec-POMDP's states and actions are written once (policy_solver/encounter.py,
    the lowest layer); the agent's compiled side and the tools read them."""
    import policy_solver.encounter as P
    import tools.encounter_model as T
    from agent.safe import encounter as A
    from agent.safe import sense

    assert A.STATES is P.STATES and A.ACTION_NAMES is P.ACTIONS and T.STATES is P.STATES
    assert A.ACTIONS == tuple(getattr(sense, name.upper()) for name in P.ACTIONS)
    assert (A.NMAC, A.VERTICAL, A.CLEAR_S) == (P.NMAC, P.VERTICAL, P.CLEAR)
