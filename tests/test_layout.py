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
    """A front-end (cli, batch, studio, blender) reads no parser's ``_actions`` and imports
    no private name from outside its own package (the library's ``_util`` and ``_threads``
    helpers and ``io._atomic``'s output plan aside)."""
    front = ("fiberfill.cli", "fiberfill.batch", "fiberfill.studio", "fiberfill.blender")
    shared = ("fiberfill._util", "fiberfill._threads", "fiberfill.io._atomic")
    bad = []
    for path in SRC.rglob("*.py"):
        me = _module(path)
        root = next((f for f in front if me == f or me.startswith(f + ".")), None)
        if root is None:
            continue
        package = me if path.name == "__init__.py" else me.rpartition(".")[0]
        tree = ast.parse(path.read_text("utf-8"))
        others = set()  # names bound to the library's modules outside this front-end
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level:
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(up + ([node.module] if node.module else []))
                if not base.startswith(root):
                    others.update(a.asname or a.name for a in node.names)
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and node.attr == "_actions":
                bad.append(f"{me}: parser._actions")
            if (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id in others
                and node.attr.startswith("_")
                and not node.attr.startswith("__")
            ):
                bad.append(f"{me}: {node.value.id}.{node.attr}")
            if not isinstance(node, ast.ImportFrom):
                continue
            target = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                target = ".".join(up + ([target] if target else []))
            if target.startswith(root) or target in shared:
                continue
            for a in node.names:
                private = a.name.startswith("_") and not a.name.startswith("__")
                if private and f"{target}.{a.name}" not in shared:
                    bad.append(f"{me}: {target}.{a.name}")
    assert not bad, bad


#: Functions still over the limit, each with the reason; the list may only shrink.
LONG_FUNCTIONS = {
    # A kernel driver: the band of exact distances and the winding-number sign in one pass
    # over the grid's blocks, the libigl queries and the core's kernels interleaved.
    "fiberfill.sdf._exact_values": 105,
}
#: Files still over the limit (front-ends to split); the list may only shrink.
LONG_FILES: dict[str, int] = {}
MAX_FILE_LINES = 600
MAX_FUNCTION_LINES = 80


def _code_lines(node) -> int:
    """A function's lines without its docstring."""
    n = node.end_lineno - node.lineno + 1
    body = node.body
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
        if isinstance(body[0].value.value, str):
            n -= body[0].end_lineno - body[0].lineno + 1
    return n


def test_no_file_over_600_lines_and_no_function_over_80():
    long_files, long_functions = [], []
    for path in SRC.rglob("*.py"):
        text = path.read_text("utf-8")
        if len(text.splitlines()) > LONG_FILES.get(_module(path), MAX_FILE_LINES):
            long_files.append(f"{_module(path)}: {len(text.splitlines())} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                name = f"{_module(path)}.{node.name}"
                limit = LONG_FUNCTIONS.get(name, MAX_FUNCTION_LINES)
                if _code_lines(node) > limit:
                    long_functions.append(f"{name}: {_code_lines(node)} lines")
    assert not long_files, long_files
    assert not long_functions, long_functions
