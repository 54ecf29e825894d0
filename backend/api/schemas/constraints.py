"""Input types that hold on SQLite and PostgreSQL alike, defined once for every schema and route.

SQLite stores what it is given: NUL characters, strings past a column's ``String(N)``, and
NaN (as ``null``). PostgreSQL refuses all three with a server error. These types turn each
into a 422 naming the field before anything reaches the database:

- :data:`SafeStr`: a string without NUL (``\\x00``);
- :func:`column_length`: the ``N`` of a ``String(N)`` column, so a schema's ``max_length``
  follows the table instead of repeating a number;
- :data:`IdStr`: a row id (32 hex characters are issued; at most 32, no NUL, accepted);
- :data:`JsonParams`: a JSON object of job params: finite numbers, 64-bit integers, no NUL,
  nested at most :data:`MAX_PARAMS_DEPTH` deep and at most :data:`MAX_PARAMS_BYTES` long.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Annotated, Any

import sqlalchemy as sa
from pydantic import AfterValidator, StringConstraints
from pydantic_core import PydanticCustomError

from backend.db import Job

_TABLES = Job.metadata.tables
"""Every table: the models share one declarative base (``backend.db`` shows few models)."""

ID_LENGTH = 32
"""Length of every row id (``backend.db.new_id``: a UUID4 as hex)."""
MAX_TEXT_LENGTH = 10_000
"""Longest free text (a part's description) in characters; ``Text`` columns have no limit."""
MAX_PARAMS_BYTES = 256 * 1024
"""Longest job params, as compact UTF-8 JSON [bytes]; every job listing carries them."""
MAX_PARAMS_DEPTH = 32
"""Deepest nesting of objects and arrays in job params (the params object itself is 1)."""
MAX_INT64 = 2**63 - 1
"""Largest magnitude of an integer anywhere in the input: what a BIGINT (and a JSON reader
that maps numbers to 64-bit integers) can hold."""


def text_problem(value: str) -> str | None:
    """Why ``value`` cannot be stored as text on both databases, or ``None`` if it can.

    PostgreSQL cannot store NUL in ``text`` or ``json``, nor compare with it; neither
    database driver encodes an unpaired surrogate (``"\\ud800"`` in JSON) as UTF-8.
    """
    if "\x00" in value:
        return "must not contain NUL (\\x00) characters"
    if not value.isascii():
        try:
            value.encode("utf-8")
        except UnicodeEncodeError:
            return "must be valid Unicode text (an unpaired surrogate is not)"
    return None


NO_NUL_PATTERN = r"^[^\x00]*$"
"""A string without NUL: a pattern, so the OpenAPI document (and a fuzzer reading it) shows
it, and pydantic's length messages stay "at most N characters"."""

SafeStr = Annotated[str, StringConstraints(pattern=NO_NUL_PATTERN)]
"""A string both databases store as given; add ``Field(max_length=...)`` for its column.
(Pydantic already refuses unpaired surrogates in a ``str``; only NUL is left to refuse.)"""


def error_message(error: Mapping[str, Any]) -> str:
    """The message of one pydantic error, in words for the NUL pattern."""
    ctx = error.get("ctx") or {}
    if error.get("type") == "string_pattern_mismatch" and ctx.get("pattern") == NO_NUL_PATTERN:
        return "must not contain NUL (\\x00) characters"
    return str(error.get("msg", "invalid"))


IdStr = Annotated[str, StringConstraints(max_length=ID_LENGTH, pattern=NO_NUL_PATTERN)]
"""A row id as a client names it: at most :data:`ID_LENGTH` characters, no NUL."""


def column_length(table: str, column: str) -> int:
    """The length ``N`` of the ``String(N)`` column ``table.column``.

    Raises:
        TypeError: The column is not a string of bounded length (a schema bug).
    """
    col_type = _TABLES[table].c[column].type
    if not isinstance(col_type, sa.String) or col_type.length is None:
        raise TypeError(f"{table}.{column} is not a String(N) column")
    return col_type.length


def _where(path: list[str | int]) -> str:
    return "at " + ("".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in path) or ".")


def check_json_tree(value: dict[str, Any]) -> dict[str, Any]:
    """``value`` unchanged if it is JSON both databases store alike, else a validation error.

    Python's JSON parser lets NaN and ±Infinity through; SQLite would store them as
    ``null`` and PostgreSQL refuse them. The error message names the offending place as a
    path inside the object (``.options[2].margin``).
    """
    stack: list[tuple[Any, list[str | int]]] = [(value, [])]
    while stack:
        node, path = stack.pop()
        if isinstance(node, dict | list) and len(path) >= MAX_PARAMS_DEPTH:
            raise PydanticCustomError(
                "json_too_deep",
                "{where}: nested deeper than {limit} levels",
                {"where": _where(path), "limit": MAX_PARAMS_DEPTH},
            )
        if isinstance(node, dict):
            for key, child in node.items():
                key_problem = text_problem(key) if isinstance(key, str) else "must be a string"
                if key_problem is not None:
                    raise PydanticCustomError(
                        "string_unstorable",
                        "{where}: a key {problem}",
                        {"where": _where(path), "problem": key_problem},
                    )
                stack.append((child, [*path, key]))
        elif isinstance(node, list):
            stack.extend((child, [*path, i]) for i, child in enumerate(node))
        elif isinstance(node, str) and (text := text_problem(node)) is not None:
            raise PydanticCustomError(
                "string_unstorable", "{where}: {problem}", {"where": _where(path), "problem": text}
            )
        elif isinstance(node, float) and not math.isfinite(node):
            raise PydanticCustomError(
                "finite_number",
                "{where}: must be a finite number, not {got}",
                {"where": _where(path), "got": str(node)},
            )
        elif isinstance(node, int) and not isinstance(node, bool) and abs(node) > MAX_INT64:
            raise PydanticCustomError(
                "int_too_large",
                "{where}: integers must lie within ±(2^63 − 1)",
                {"where": _where(path)},
            )
    size = len(json.dumps(value, separators=(",", ":"), ensure_ascii=False).encode())
    if size > MAX_PARAMS_BYTES:
        raise PydanticCustomError(
            "json_too_large",
            "is {size} bytes as JSON; at most {limit} are allowed",
            {"size": size, "limit": MAX_PARAMS_BYTES},
        )
    return value


JsonParams = Annotated[dict[str, Any], AfterValidator(check_json_tree)]
"""Job params: a JSON object that :func:`check_json_tree` accepts."""
