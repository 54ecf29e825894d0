"""The code's shape as CI keeps it: no import cycle, no module past the size of a concept.

The stage order and the boundaries are import-linter contracts (``.importlinter``, run by
``scripts/test``); this module checks what a contract cannot say.
"""

from __future__ import annotations

import ast
from pathlib import Path

import grimp

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("backend", "sim", "frontend")
MAX_MODULE_LINES = 450
"""No module of the product (tests and migrations aside) is longer [lines]."""


def _cycles(adjacency: dict[str, list[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = 0
    for root in adjacency:
        if root in index:
            continue
        work = [(root, iter(adjacency[root]))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(adjacency[child])))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def test_cycle_finder_finds_a_cycle() -> None:
    assert _cycles({"a": ["b"], "b": ["c"], "c": ["a"], "d": ["a"]}) == [["a", "b", "c"]]
    assert _cycles({"a": ["b"], "b": [], "c": ["a"]}) == []


def test_no_import_cycle_at_run_time() -> None:
    graph = grimp.build_graph(*PACKAGES, exclude_type_checking_imports=True, cache_dir=None)
    modules = sorted(graph.modules)
    adjacency = {
        m: sorted(graph.find_modules_directly_imported_by(m) & graph.modules) for m in modules
    }
    cycles = _cycles(adjacency)
    assert not cycles, f"import cycles (also through imports inside functions): {cycles}"


def test_no_module_over_the_size_of_one_concept() -> None:
    sizes = {
        str(path.relative_to(ROOT)): len(path.read_text(encoding="utf-8").splitlines())
        for package in (*PACKAGES, "bench", "examples")
        for path in (ROOT / package).rglob("*.py")
    }
    long = {name: n for name, n in sorted(sizes.items()) if n > MAX_MODULE_LINES}
    assert not long, f"modules over {MAX_MODULE_LINES} lines (split them by concept): {long}"


def _package(module: str) -> str:
    """``backend.<stage>`` for a backend module, else its top-level package."""
    parts = module.split(".")
    return ".".join(parts[:2]) if parts[0] == "backend" else parts[0]


def test_other_packages_use_a_backend_package_through_its_face() -> None:
    """``from backend.planning import X``, not ``from backend.planning.cspace import X``
    (backend.core, a set of independent helpers, aside): the face is the contract."""
    inward = []
    for package in (*PACKAGES, "bench", "examples"):
        for path in (ROOT / package).rglob("*.py"):
            module = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if not isinstance(node, ast.ImportFrom) or node.level or not node.module:
                    continue
                target = node.module
                if not target.startswith("backend.") or target.startswith("backend.core"):
                    continue
                if target.count(".") > 1 and _package(target) != _package(module):
                    inward.append(f"{module}:{node.lineno} imports {target}")
    assert not inward, "import these from the package's __init__:\n" + "\n".join(inward)
