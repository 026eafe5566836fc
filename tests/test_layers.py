"""Data flows one way: each subpackage imports only the layers below it.

The flow is datasets -> preprocess -> store -> (train | predict) -> trajectories -> eval: a lower
layer never imports a higher one, geometry imports nothing of hapose, only the CLI and the API
facade (``hapose.api``) import the pipelines, and nothing imports the CLI. :data:`ALLOWED` spells
out, for each layer, the layers it may import (CONTRIBUTING.md points here).

Read from the source (every ``import hapose.X`` and ``from hapose.X import``, at any depth), so a
lazy import inside a function counts too.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "hapose"

#: What each layer may import of hapose. Lower layers first; nothing imports pipelines but the CLI,
#: and nothing imports the CLI.
ALLOWED = {
    "errors": set(),
    "config": {"errors"},
    "geometry": set(),
    "datasets": {"errors", "geometry", "config"},
    "preprocess": {"errors", "config", "geometry"},
    "store": {"errors", "config", "geometry", "preprocess"},
    "trajectories": {"errors", "geometry", "datasets"},
    "registration": {"errors", "config", "geometry"},
    "model": {"errors", "config", "geometry"},
    "eval": {"errors", "config", "geometry"},
    "mapping": {"geometry"},
    "baselines": {"errors", "config", "geometry", "preprocess", "trajectories"},
    "pipelines": {"errors", "config", "geometry", "datasets", "preprocess", "store", "trajectories",
                  "registration", "model", "eval", "baselines", "mapping"},
    "api": {"errors", "config", "preprocess", "model", "registration", "trajectories", "pipelines"},
    "cli": {"errors", "config", "datasets", "preprocess", "store", "registration", "eval", "pipelines"},
    "__init__": {"errors", "api"},
    # ``python -m hapose`` (as torchrun starts it): the command line's entry point, like the console script
    "__main__": {"cli"},
}


def _imports() -> dict[str, set[str]]:
    found: dict[str, set[str]] = defaultdict(set)
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE).parts
        layer = parts[0][:-3] if len(parts) == 1 else parts[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                if name.startswith("hapose.") and name.split(".")[1] != layer:
                    found[layer].add(name.split(".")[1])
    return found


def test_every_layer_imports_only_layers_below_it():
    found = _imports()
    assert set(found) <= set(ALLOWED), f"layers without a rule: {sorted(set(found) - set(ALLOWED))}"
    wrong = {layer: sorted(deps - ALLOWED[layer]) for layer, deps in found.items() if deps - ALLOWED[layer]}
    assert wrong == {}, f"imports against the flow of data: {wrong}"


def test_the_rules_have_no_cycle():
    seen: dict[str, int] = {}

    def depth(layer: str, path: tuple[str, ...] = ()) -> int:
        assert layer not in path, f"cycle: {' -> '.join(path + (layer,))}"
        if layer not in seen:
            seen[layer] = 1 + max((depth(d, path + (layer,)) for d in ALLOWED[layer]), default=0)
        return seen[layer]

    for layer in ALLOWED:
        depth(layer)
    assert depth("cli") > depth("pipelines") > depth("model") > depth("config") > depth("errors")
