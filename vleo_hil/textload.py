"""TOML and JSON parsing with a bound on nesting (threat class 9).

``tomllib`` and ``json`` recurse once per nesting level, so a document of a few
thousand ``[`` escapes as ``RecursionError`` (not a ``ValueError``), from any
loader. Every loader of files and requests parses through here instead: a
document nested deeper than :data:`MAX_DEPTH` raises :class:`NestingError`, a
``ValueError`` the loader turns into its own error naming the file.
"""

from __future__ import annotations

import json
import tomllib
from typing import Any

#: deeper than any file of the project (the harness and scenarios use 3 levels)
MAX_DEPTH = 32


class NestingError(ValueError):
    """A document nested deeper than allowed."""


def depth(obj: Any) -> int:
    """Nesting depth of parsed data (a scalar is 0), without recursion."""
    best = 0
    stack: list[tuple[Any, int]] = [(obj, 0)]
    while stack:
        o, d = stack.pop()
        if isinstance(o, dict):
            o = list(o.values())
        if isinstance(o, list):
            d += 1
            best = max(best, d)
            stack.extend((x, d) for x in o if isinstance(x, (dict, list)))
    return best


def _check(doc: Any, max_depth: int) -> Any:
    if depth(doc) > max_depth:
        raise NestingError(f"nested deeper than {max_depth} levels")
    return doc


def loads_toml(text: str, max_depth: int = MAX_DEPTH) -> dict[str, Any]:
    """``tomllib.loads`` (raises ``tomllib.TOMLDecodeError``) or :class:`NestingError`."""
    try:
        doc = tomllib.loads(text)
    except RecursionError:
        raise NestingError(f"nested deeper than {max_depth} levels") from None
    return dict(_check(doc, max_depth))


def loads_json(text: str | bytes, max_depth: int = MAX_DEPTH) -> Any:
    """``json.loads`` (raises ``ValueError``) or :class:`NestingError`."""
    try:
        doc = json.loads(text)
    except RecursionError:
        raise NestingError(f"nested deeper than {max_depth} levels") from None
    return _check(doc, max_depth)
