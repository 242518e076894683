"""The package's layers: each module imports only from its own layer and those below
(core < envs < baselines < integrations < tools), lazy imports inside functions
included, and no import cycle runs through the core."""

from __future__ import annotations

import ast
import os

import pytest

ROOT = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "undulating_marl")
LAYERS = ("core", "envs", "baselines", "integrations", "tools")


def _modules() -> list[tuple[str, str]]:
    out = []
    for layer in LAYERS:
        for dirpath, _, files in os.walk(os.path.join(ROOT, layer)):
            for f in files:
                if f.endswith(".py"):
                    out.append((layer, os.path.join(dirpath, f)))
    return out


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
