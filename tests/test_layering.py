"""The package's layers (rspt_jax/__init__.py, docs/design.md): no module imports a layer above its
own, the import graph has no cycle, and project imports sit at the top of a module (where the reader
sees them) except the few listed here with the test that needs them.

The imports are read with ``ast`` (nothing is imported): ``from a.b import c`` is an edge to
``a.b.c`` where that is a module, else to ``a.b``.
"""

from __future__ import annotations

import ast
import os

import networkx as nx

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PKG = os.path.join(ROOT, "rspt_jax")

#: bottom to top; a module's layer is its sub-package (modules at the package root are the bottom)
LAYERS = ("", "sim", "perception", "predict", "sensing", "rl", "runs", "evaluate", "bench")

#: (importer, imported): the function-level project imports a test needs, and why
DEFERRED = {
    # tests/evaluate/test_deploy.py: importing the deployment API loads no MJX and no training loop;
    # only DeployedTracker.from_checkpoint reads a run folder (whose modules import the loop)
    ("rspt_jax.evaluate.deploy", "rspt_jax.runs.checkpoint"),
}


def _modules() -> dict[str, str]:
    out = {}
    for dirpath, _, files in os.walk(PKG):
        for f in files:
            if f.endswith(".py"):
                path = os.path.join(dirpath, f)
                rel = os.path.relpath(path, ROOT)[:-3].replace(os.sep, ".")
                out[rel[: -len(".__init__")] if rel.endswith(".__init__") else rel] = path
    return out


MODULES = _modules()


def _imports(name: str, path: str) -> list[tuple[str, bool]]:
    """(imported module, inside a function) for every project import of module ``name``."""
    tree = ast.parse(open(path).read())
    package = name if path.endswith("__init__.py") else name.rpartition(".")[0]
    found = []

    def visit(node, deferred):
        for child in ast.iter_child_nodes(node):
            inner = deferred or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            targets = []
            if isinstance(child, ast.Import):
                targets = [a.name for a in child.names]
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    parts = package.split(".")[: len(package.split(".")) - child.level + 1]
                    base = ".".join(parts + ([base] if base else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in child.names]
            found.extend((t, inner) for t in targets if t.split(".")[0] == "rspt_jax")
            visit(child, inner)

    visit(tree, False)
    return found


def _layer(module: str) -> int:
    parts = module.split(".")
    sub = parts[1] if len(parts) > 2 or (len(parts) == 2 and parts[1] in LAYERS) else ""
    return LAYERS.index(sub)


def _graph() -> nx.DiGraph:
    g = nx.DiGraph()
    for name, path in MODULES.items():
        g.add_node(name)
        for target, deferred in _imports(name, path):
            assert target in MODULES, f"{name} imports {target}, which is not a module of the package"
            if target != name:
                g.add_edge(name, target, deferred=deferred)
    return g


def test_every_module_has_a_layer():
    for name in MODULES:
        assert _layer(name) >= 0, name
    assert {d for d in os.listdir(PKG) if os.path.isdir(os.path.join(PKG, d)) and d != "__pycache__"
            and os.path.isfile(os.path.join(PKG, d, "__init__.py"))} == set(LAYERS[1:])


def test_no_module_imports_a_layer_above_its_own():
    up = [f"{a} ({LAYERS[_layer(a)] or 'root'}) imports {b} ({LAYERS[_layer(b)]})"
          for a, b in _graph().edges if _layer(b) > _layer(a)]
    assert not up, "\n".join(up)


def test_the_import_graph_has_no_cycle():
    g = _graph()
    try:
        cycle = nx.find_cycle(g)
    except nx.NetworkXNoCycle:
        return
    raise AssertionError(f"import cycle: {' -> '.join(a for a, _ in cycle)} -> {cycle[0][0]}")


def test_project_imports_sit_at_the_top_of_their_module():
    deferred = {(a, b) for a, b, d in _graph().edges(data="deferred") if d}
    assert deferred <= DEFERRED, sorted(deferred - DEFERRED)
