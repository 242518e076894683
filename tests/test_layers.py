"""The package's layers: each module imports only from its own layer and those below
(core < envs < policies < integrations < tools), lazy imports inside functions
included, and no import cycle joins two modules but the known ones."""

from __future__ import annotations

import ast
import os

import pytest

ROOT = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "undulating_marl")
LAYERS = ("core", "envs", "policies", "integrations", "tools")
#: Deprecated folder -> the layer it is an alias of (it stands in that layer until it goes).
ALIASES = {"baselines": "policies"}


def _modules() -> list[tuple[str, str]]:
    out = []
    for folder in LAYERS + tuple(ALIASES):
        for dirpath, _, files in os.walk(os.path.join(ROOT, folder)):
            for f in files:
                if f.endswith(".py"):
                    out.append((ALIASES.get(folder, folder), os.path.join(dirpath, f)))
    return out


def _module_name(path: str) -> str:
    rel = os.path.relpath(path, os.path.dirname(ROOT))[: -len(".py")].replace(os.sep, ".")
    return rel[: -len(".__init__")] if rel.endswith(".__init__") else rel


def _imports(path: str) -> list[str]:
    tree = ast.parse(open(path).read(), path)
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names += [node.module] + [f"{node.module}.{a.name}" for a in node.names]
    return [n for n in names if n == "undulating_marl" or n.startswith("undulating_marl.")]


def test_every_module_is_in_a_layer():
    top = sorted(f for f in os.listdir(ROOT) if f.endswith(".py"))
    assert top == ["__init__.py"], f"modules outside the layers: {top}"
    folders = {f for f in os.listdir(ROOT) if os.path.isfile(os.path.join(ROOT, f, "__init__.py"))}
    assert folders == set(LAYERS) | set(ALIASES), f"packages that are no layer: {folders - set(LAYERS)}"
    assert len(_modules()) > 30


@pytest.mark.parametrize("layer, path", _modules(), ids=lambda x: os.path.relpath(x, ROOT) if "/" in str(x) else x)
def test_imports_stay_in_their_layer_or_below(layer, path):
    rank = LAYERS.index(layer)
    for name in _imports(path):
        parts = name.split(".")
        if len(parts) == 1:  # the facade (undulating_marl/__init__.py) pulls in envs: tools only
            assert layer == "tools", f"{path} imports the package facade `undulating_marl`"
            continue
        target = parts[1]
        if target not in LAYERS:
            continue  # a name taken from the facade, e.g. `from undulating_marl import parallel_env`
        assert LAYERS.index(target) <= rank, f"{os.path.relpath(path, ROOT)} ({layer}) imports {name} ({target})"


#: Import cycles that exist and are to go; a new one fails the test below, and a known one
#: that is resolved may simply be struck out.
KNOWN_CYCLES = {
    frozenset({"undulating_marl.envs.scenarios", "undulating_marl.envs.tasks"}):
        "scenarios, deprecated and gone in 1.0, maps its old names to tasks; tasks names its aliases",
}


def _import_graph() -> dict[str, set[str]]:
    """Module -> the package's modules it imports (lazy and TYPE_CHECKING imports included;
    a module's own parent packages left out: Python imports them first anyway)."""
    paths = {_module_name(p): p for layer in os.listdir(ROOT) if os.path.isdir(os.path.join(ROOT, layer))
             for dirpath, _, files in os.walk(os.path.join(ROOT, layer)) for p in
             [os.path.join(dirpath, f) for f in files if f.endswith(".py")]}
    graph = {}
    for name, path in paths.items():
        ancestors = {name.rsplit(".", k)[0] for k in range(1, name.count("."))}
        targets = set()
        for imported in _imports(path):
            while imported and imported not in paths:  # `from pkg.mod import name`: the module pkg.mod
                imported = imported.rpartition(".")[0]
            if imported and imported != name and imported not in ancestors:
                targets.add(imported)
        graph[name] = targets
    return graph


def _cycles(graph: dict[str, set[str]]) -> set[frozenset[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index, low, on_stack, stack, out = {}, {}, set(), [], set()
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = set()
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.add(member)
                    if member == node:
                        break
                if len(component) > 1:
                    out.add(frozenset(component))
    return out


def test_the_cycle_finder_finds_a_cycle_and_only_cycles():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == {frozenset("abc")}
    assert _cycles({"a": {"b"}, "b": set()}) == set()


def test_no_import_cycle_but_the_known_ones():
    graph = _import_graph()
    assert "undulating_marl.policies.registry" in graph["undulating_marl.policies.safe"]
    new = _cycles(graph) - set(KNOWN_CYCLES)
    assert not new, f"import cycles: {[sorted(c) for c in new]}"
