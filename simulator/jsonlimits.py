"""How deeply JSON input may nest: checked (without recursion) right after parsing, before anything that
recurses over the data (``copy.deepcopy`` in :mod:`simulator.resolve`, validators), so that a list nested a few
hundred deep is a clear input error, not a ``RecursionError``. Scenes nest about 6 deep; 64 leaves room."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

MAX_DEPTH = 64
"""Deepest nesting of arrays and objects a scene file or request body may have."""


def nesting_depth(data: Any, stop_at: int | None = None) -> int:
    """The nesting depth of JSON data (a scalar: 0, ``[]``: 1), found with an explicit stack; stops counting once
    ``stop_at`` is passed."""
    deepest = 0
    stack: list[tuple[Any, int]] = [(data, 0)]
    while stack:
        node, depth = stack.pop()
        children: Iterable[Any]
        if isinstance(node, dict):
            children = node.values()
        elif isinstance(node, list):
            children = node
        else:
            continue
        depth += 1
        if depth > deepest:
            deepest = depth
            if stop_at is not None and deepest > stop_at:
                return deepest
        stack.extend((c, depth) for c in children if isinstance(c, (dict, list)))
    return deepest


def depth_problem(data: Any, limit: int = MAX_DEPTH) -> str | None:
    """A message when ``data`` nests deeper than ``limit``, else None."""
    depth = nesting_depth(data, stop_at=limit)
    if depth > limit:
        return f"nested more than {limit} levels deep (arrays and objects); at most {limit}"
    return None
