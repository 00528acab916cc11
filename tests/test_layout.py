"""The layout: the import graph of the sources has no cycle, and front-ends reach the
library only through its public API and the settings schema."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "fiberfill"


def _module(path: Path) -> str:
    parts = path.relative_to(SRC.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """Every fiberfill module ``path`` imports, at any depth (a function's import too)."""
    me = _module(path)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text("utf-8"))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(up + ([base] if base else []))
            # "from . import io": the module fiberfill.io; "from .io import read": the
            # module fiberfill.io (``_graph`` maps a name that is no module to its module).
            names = [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        out.update(n for n in names if n.startswith("fiberfill"))
    return out


def _graph() -> dict[str, set[str]]:
    paths = {_module(p): p for p in SRC.rglob("*.py")}
    graph = {}
    for name, path in paths.items():
        # "from . import io" names the module fiberfill.io; a name that is not a module
        # (a function) stands for the module it is in.
        graph[name] = {n if n in paths else n.rpartition(".")[0] for n in _imports(path)} & set(
            paths
        ) - {name}
    return graph


def _cycle(graph):
    """One cycle of the graph, or None (depth-first search)."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for m in sorted(graph[n]):
            if m == "fiberfill" or m.endswith("__init__"):
                continue
            if state.get(m) == 1:
                return stack[stack.index(m) :] + [m]
            if m not in state and (found := visit(m)):
                return found
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state and (found := visit(n)):
            return found
    return None


def test_the_import_graph_has_no_cycle():
    graph = _graph()
    assert len(graph) > 50 and "fiberfill.settings" in graph["fiberfill.cli"]
    cycle = _cycle(graph)
    assert cycle is None, " -> ".join(cycle)


def test_the_cycle_finder_finds_one():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_front_ends_use_no_private_name_of_another_module():
    front = ("fiberfill.cli", "fiberfill.batch", "fiberfill.studio", "fiberfill.blender")
    bad = []
    for path in SRC.rglob("*.py"):
        me = _module(path)
        if not me.startswith(front):
            continue
        tree = ast.parse(path.read_text("utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and node.attr == "_actions":
                bad.append(f"{me}: parser._actions")
            if isinstance(node, ast.ImportFrom) and node.module:
                for a in node.names:
                    private = a.name.startswith("_") and not a.name.startswith("__")
                    own = (node.module or "").lstrip(".").startswith(me.split(".")[-1])
                    if (
                        private
                        and node.module.lstrip(".") not in ("_util", "_threads", "io._atomic")
                        and not own
                    ):
                        bad.append(f"{me}: {node.module}.{a.name}")
    assert not bad, bad
