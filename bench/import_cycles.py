"""Import cycles between the project's modules, read from the source with :mod:`ast` (no imports run).

Usage::

    python bench/import_cycles.py [--top-level-only] [PACKAGE ...]   # default: simulator spectra_db service

Every ``import`` / ``from ... import`` of a project module counts, wherever it stands (module level, inside a
function, under ``if TYPE_CHECKING``: ``--top-level-only`` drops the last two kinds). ``from pkg import name``
counts as an import of ``pkg.name`` when that is a module, else of ``pkg``. Importing ``a.b.c`` also runs
``a/__init__`` and ``a/b/__init__``, but those edges are not added (a package's ``__init__`` importing its own
submodules would otherwise make every package a cycle). The cycles are the strongly connected components of more
than one module (Tarjan); it prints each and their count.
"""

from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def modules(packages: list[str]) -> dict[str, Path]:
    out = {}
    for pkg in packages:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def imports(name: str, path: Path, known: dict[str, Path], top_level_only: bool) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    is_pkg = path.name == "__init__.py"
    found: set[str] = set()

    def target(mod: str) -> str | None:
        while mod and mod not in known:
            mod = mod.rpartition(".")[0]
        return mod or None

    def visit(node: ast.AST, nested: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = nested or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda) or (
                isinstance(child, ast.If) and _is_type_checking(child))
            if isinstance(child, ast.Import | ast.ImportFrom) and not (top_level_only and nested):
                if isinstance(child, ast.Import):
                    for a in child.names:
                        t = target(a.name)
                        if t:
                            found.add(t)
                else:
                    if child.level:
                        base = name.split(".") if is_pkg else name.split(".")[:-1]
                        base = base[: len(base) - (child.level - 1)]
                        mod = ".".join(base + ([child.module] if child.module else []))
                    else:
                        mod = child.module or ""
                    for a in child.names:
                        t = target(f"{mod}.{a.name}") if f"{mod}.{a.name}" in known else target(mod)
                        if t:
                            found.add(t)
            visit(child, inner)

    visit(tree, False)
    found.discard(name)
    return found


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one node (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
    return sorted(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("packages", nargs="*", default=["simulator", "spectra_db", "service"])
    ap.add_argument("--top-level-only", action="store_true", help="count module-level imports only")
    args = ap.parse_args(argv)
    known = modules(args.packages)
    graph = {m: imports(m, p, known, args.top_level_only) for m, p in known.items()}
    found = cycles(graph)
    for comp in found:
        print("cycle:", " <-> ".join(comp))
    print(f"{len(found)} import cycles among {len(known)} modules")
    return 0


if __name__ == "__main__":
    sys.exit(main())
