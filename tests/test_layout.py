"""The tree's shape: no import circle, the harness's rooms importing only downward, no
private name taken from another module, nothing under coopnav/core that opens a file,
and modules and functions of a size one reads whole (the few longer ones named here,
with why they read better whole)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("coopnav", "firmware_bridge", "sim_harness")
MAX_MODULE_LINES = 450
MAX_FUNCTION_LINES = 80

# Longer than the limits, each for a reason (a test keeps this list honest: an entry
# that is no longer long is an error too).
LONG_MODULES: dict[str, str] = {}
LONG_FUNCTIONS = {
    # Stock Rover's parameter table: data, one line a parameter, with its source file.
    "firmware_bridge/ardupilot/params.py:rover_parameters": "a table of Rover's parameters",
}


def _sources() -> dict[str, ast.Module]:
    out = {}
    for pkg in PACKAGES:
        for py in sorted((ROOT / pkg).rglob("*.py")):
            out[py.relative_to(ROOT).as_posix()] = ast.parse(py.read_text())
    return out


def _module(rel: str) -> str:
    parts = rel.removesuffix(".py").split("/")
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(tree: ast.Module, module: str, is_pkg: bool) -> list[tuple[str, str]]:
    """(module imported, name taken) for every import anywhere in the file."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, "") for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                here = module.split(".") if is_pkg else module.split(".")[:-1]
                base = ".".join(here[: len(here) - node.level + 1] + ([base] if base else []))
            out += [(base, a.name) for a in node.names]
    return out


def _graph() -> dict[str, set[str]]:
    trees = _sources()
    mods = {_module(rel): (rel, tree) for rel, tree in trees.items()}
    graph: dict[str, set[str]] = {}
    for m, (rel, tree) in mods.items():
        edges = set()
        for base, name in _imports(tree, m, rel.endswith("__init__.py")):
            target = f"{base}.{name}" if f"{base}.{name}" in mods else base
            if target in mods and target != m:
                edges.add(target)
        graph[m] = edges
    return graph


def test_no_import_circle() -> None:
    graph = _graph()
    # A package importing its own submodules (re-exports) is not a circle of concerns.
    for m in graph:
        graph[m] = {t for t in graph[m] if not (m + ".").startswith(t + ".")}
    state: dict[str, int] = {}
    circles: list[list[str]] = []

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for t in sorted(graph[m]):
            if state.get(t) == 1:
                circles.append([*path[path.index(t) :], t] if t in path else [m, t])
            elif t not in state:
                visit(t, [*path, t])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert circles == []


ROOMS = ("world", "episode", "serve", "experiments", "view", "cli")
# What each room of sim_harness may import besides itself (downward only).
ALLOWED = {
    "world": set(),
    "episode": {"world"},
    "serve": {"episode", "world"},
    # The faults bench's flood conditions run a team of processes (serve.process_team).
    "experiments": {"serve", "episode", "world"},
    # Seeing a record: its animation, the Foxglove layout.
    "view": {"episode", "world"},
    "cli": {"experiments", "serve", "view", "episode", "world"},
}


def test_the_harness_rooms_import_only_downward() -> None:
    wrong = []
    for rel, tree in _sources().items():
        parts = rel.split("/")
        if parts[0] != "sim_harness" or len(parts) < 3:
            continue
        room = parts[1]
        for base, _ in _imports(tree, _module(rel), rel.endswith("__init__.py")):
            bp = base.split(".")
            other = bp[1] if bp[0] == "sim_harness" and len(bp) > 1 else ""
            if other in ROOMS and other != room and other not in ALLOWED[room]:
                wrong.append(f"{rel} imports {base}")
    assert wrong == []


def test_nothing_imports_another_modules_private_name() -> None:
    wrong = []
    for rel, tree in _sources().items():
        for base, name in _imports(tree, _module(rel), rel.endswith("__init__.py")):
            if (
                base.split(".")[0] in PACKAGES
                and name.startswith("_")
                and not name.startswith("__")
            ):
                wrong.append(f"{rel}: from {base} import {name}")
    assert wrong == []


# Calls that read or write a file (or its folder), by name or method.
FILE_CALLS = {"open", "read_text", "read_bytes", "write_text", "write_bytes", "mkdir", "unlink"}
FILE_MODULE_CALLS = {("tomllib", "load"), ("json", "load"), ("json", "dump"), ("np", "load")}


def test_nothing_under_core_opens_a_file() -> None:
    found = []
    for rel, tree in _sources().items():
        if not rel.startswith("coopnav/core/"):
            continue
        for node in ast.walk(tree):
            if not isinstance(node, ast.Call):
                continue
            f = node.func
            if isinstance(f, ast.Name) and f.id in FILE_CALLS:
                found.append(f"{rel}:{node.lineno} {f.id}()")
            elif isinstance(f, ast.Attribute):
                owner = f.value.id if isinstance(f.value, ast.Name) else ""
                if f.attr in FILE_CALLS or (owner, f.attr) in FILE_MODULE_CALLS:
                    found.append(f"{rel}:{node.lineno} .{f.attr}()")
    assert found == []


def _functions(tree: ast.Module) -> list[tuple[str, int]]:
    out = []

    def walk(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.ClassDef):
                walk(child, f"{prefix}{child.name}.")
            elif isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                out.append((f"{prefix}{child.name}", child.end_lineno - child.lineno + 1))
                walk(child, f"{prefix}{child.name}.")

    walk(tree, "")
    return out


def test_modules_and_functions_read_whole_or_are_named_as_exceptions() -> None:
    long_modules, long_functions = {}, {}
    for rel, tree in _sources().items():
        lines = (ROOT / rel).read_text().count("\n")
        if lines > MAX_MODULE_LINES:
            long_modules[rel] = lines
        for name, n in _functions(tree):
            if n > MAX_FUNCTION_LINES:
                long_functions[f"{rel}:{name}"] = n
    assert set(long_modules) == set(LONG_MODULES), long_modules
    assert set(long_functions) == set(LONG_FUNCTIONS), long_functions
