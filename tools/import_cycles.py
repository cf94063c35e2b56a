#!/usr/bin/env python3
"""Find file-level import cycles in qbotd: exit 1 and print each cycle, or exit 0.

A file-level import is one a module makes when it is imported: its top level, including ``try``/
``if``/class bodies, excluding imports inside functions and (unless ``--with-type-imports``) under
``if TYPE_CHECKING:``, which never run.  Modules are named as installed (pyproject.toml's
``package-dir``: ``drivers/`` is ``qbotd.drivers``, ``config/`` is ``qbotd.defaults``, …).  The layers contract
(``tools/lint-imports.sh``) already rules out cycles between packages of different layers; this
also catches cycles inside one package (``a.py`` ↔ ``b.py``).

Usage: ``python tools/import_cycles.py [--with-type-imports]`` (``make test`` runs it without).
"""

from __future__ import annotations

import ast
import sys
import tomllib
from collections.abc import Iterator
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
ROOTS = {
    package: REPO / folder
    for package, folder in tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"].items()
}
"""Package → folder, as setuptools installs them (``[tool.setuptools] package-dir``)."""


def modules() -> dict[str, Path]:
    """Every module of the installed package, by dotted name."""
    found: dict[str, Path] = {}
    nested = {root for root in ROOTS.values()}
    for prefix, root in ROOTS.items():
        for path in sorted(root.rglob("*.py")):
            if any(other != root and other in path.parents and root in other.parents for other in nested):
                continue  # a folder mapped to its own package elsewhere
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join([prefix, *parts])] = path
    return found


def _is_type_checking(node: ast.stmt) -> bool:
    test = node.test if isinstance(node, ast.If) else None
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _top_level(body: list[ast.stmt], with_types: bool) -> Iterator[ast.stmt]:
    """Statements that run when the module is imported (not function bodies)."""
    for node in body:
        yield node
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        if _is_type_checking(node) and not with_types:
            continue
        for field in ("body", "orelse", "finalbody", "handlers"):
            inner = getattr(node, field, None)
            if isinstance(inner, list):
                statements = [n for n in inner if isinstance(n, ast.stmt)]
                statements += [s for h in inner if isinstance(h, ast.ExceptHandler) for s in h.body]
                yield from _top_level(statements, with_types)


def imports_of(name: str, path: Path, known: dict[str, Path], with_types: bool) -> set[str]:
    """The qbotd modules ``name`` imports at file level."""
    is_package = path.name == "__init__.py"
    out: set[str] = set()
    for node in _top_level(ast.parse(path.read_text(), str(path)).body, with_types):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = name.split(".") if is_package else name.split(".")[:-1]
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join([*anchor, base]) if base else ".".join(anchor)
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        else:
            continue
        out.update(t for t in targets if t in known and t != name)
    return out


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    found: list[list[str]] = []
    counter = 0
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            for child in children:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                    break
                if child in on_stack:
                    low[node] = min(low[node], index[child])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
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


def main() -> int:
    with_types = "--with-type-imports" in sys.argv[1:]
    known = modules()
    graph = {name: imports_of(name, path, known, with_types) for name, path in known.items()}
    found = cycles(graph)
    for component in found:
        members = set(component)
        edges = [f"    {a} -> {b}" for a in component for b in sorted(graph[a] & members)]
        print(f"import cycle among {len(component)} modules:\n" + "\n".join(edges))
    if not found:
        print(f"no file-level import cycle among {len(known)} modules")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
