"""The import graph follows the layer order: no upward edge, no module-level cycle.

The layer order is written here once (CONTRIBUTING.md explains it).  A module may import from its
own package, from the packages of the layers below it, never from a layer above; packages that
share a layer are independent of each other.  Every ``import`` counts, at module level or inside a
function (an import deferred into a function is still a dependency); module-level imports must
also form no cycle (a cycle makes the import order matter).
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: top to bottom; the packages of one layer are independent of each other
LAYERS: list[tuple[str, ...]] = [
    ("__main__",),
    ("cli",),
    ("experiments",),
    ("sites.distributed",),
    ("sites.lab", "sites.recording"),
    ("sites.loop",),
    ("config",),
    ("analysis",),
    ("controllers",),
    ("identification",),
    ("emulator",),
    ("structures", "bus"),
    ("seams", "errors"),
]
#: upward edges still to remove (the generic sites' branches on the MR damper experiment), as
#: ``(module, imported module)``; each must exist, so this list only shrinks
PENDING: set[tuple[str, str]] = set()
#: packages that only group others (their ``__init__`` is a map of them, with no import)
GROUPS = {"rths", "rths.sites"}
#: folders of the repository that are not the package
NOT_PACKAGE = {"tests", "bench", "examples", "docs", ".ci", ".venv", "build", "rths.egg-info"}


def _modules() -> dict[str, Path]:
    mods = {}
    for path in ROOT.rglob("*.py"):
        rel = path.relative_to(ROOT)
        if rel.parts[0] in NOT_PACKAGE or rel.parts[0].startswith("."):
            continue
        name = ".".join(("rths",) + rel.with_suffix("").parts).removesuffix(".__init__")
        mods[name] = path
    return mods


def _imports(name: str, path: Path, mods: dict[str, Path]):
    """``(imported module, line, at module level)`` for every import of an rths module."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    tree = ast.parse(path.read_text(), str(path))

    def resolve(target: str) -> str | None:
        while target and target not in mods:
            target = target.rpartition(".")[0]
        return target or None

    def visit(node, top: bool):
        for child in ast.iter_child_nodes(node):
            inner = top and not isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                targets = [a.name for a in child.names]
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    parts = package.split(".")[: len(package.split(".")) - child.level + 1]
                    base = ".".join(parts + ([child.module] if child.module else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in child.names]
            else:
                yield from visit(child, inner)
                continue
            for t in targets:
                if t == "rths" or t.startswith("rths."):
                    r = resolve(t)
                    if r is not None and r not in GROUPS:
                        yield r, child.lineno, top
    return list(visit(tree, True))


def _layer_of(module: str) -> tuple[int, str]:
    rest = module.removeprefix("rths.")
    for i, layer in enumerate(LAYERS):
        for pkg in layer:
            if rest == pkg or rest.startswith(pkg + "."):
                return i, pkg
    raise AssertionError(f"{module} is in no layer: add its package to LAYERS in {__file__}")


def _graph():
    mods = _modules()
    return mods, {name: _imports(name, path, mods) for name, path in mods.items()}


def test_every_module_has_a_layer():
    mods, _ = _graph()
    for name in mods:
        if name not in GROUPS:
            _layer_of(name)


def test_no_upward_or_sideways_import():
    _, graph = _graph()
    bad, pending = [], set()
    for name, imports in graph.items():
        if name in GROUPS:
            assert not imports, f"{name} groups packages: it imports nothing"
            continue
        mine, pkg = _layer_of(name)
        for target, line, _top in imports:
            theirs, tpkg = _layer_of(target)
            if (name, target) in PENDING:
                pending.add((name, target))
            elif theirs < mine or (theirs == mine and tpkg != pkg):
                bad.append(f"{name}:{line} imports {target} ({tpkg} is {'above' if theirs < mine else 'beside'} {pkg})")
    assert not bad, "imports against the layer order:\n  " + "\n  ".join(sorted(bad))
    assert pending == PENDING, f"gone from the code, drop them from PENDING: {sorted(PENDING - pending)}"


def test_no_module_level_cycle():
    _, graph = _graph()
    edges = defaultdict(set)
    for name, imports in graph.items():
        for target, _line, top in imports:
            if top and target != name and not name.startswith(target + "."):   # a package's own __init__
                edges[name].add(target)
    cycles, state = [], {}

    def walk(node, stack):
        state[node] = 1
        stack.append(node)
        for nxt in sorted(edges[node]):
            if state.get(nxt) == 1:
                cycles.append(" -> ".join(stack[stack.index(nxt):] + [nxt]))
            elif nxt not in state:
                walk(nxt, stack)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            walk(node, [])
    assert not cycles, "module-level import cycles:\n  " + "\n  ".join(cycles)
