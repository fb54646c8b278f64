"""Reading the JSON documents users hand in (or that a command reads back) without trusting
them: a size limit, UTF-8, no NaN or infinity (nor numbers that overflow to them), no
recursion bomb. Problems are :class:`planner.errors.InputFileError` (``PATH: problem``).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

from planner.errors import InputFileError

MAX_JSON_BYTES = 256 * 2**20
"""Largest JSON document read [bytes]."""


def file_problem(path: Path) -> str | None:
    """Why ``path`` is not a readable regular file (missing, a folder, a path through a
    regular file), or None."""
    try:
        if path.is_file():
            return None
        if path.exists():
            return "is not a file"
    except OSError as exc:  # e.g. a name too long
        return f"cannot be read: {exc.strerror or exc}"
    parent = path.parent
    while parent != parent.parent and not parent.exists():
        parent = parent.parent
    if parent.exists() and not parent.is_dir():
        return f"does not exist ('{parent}' is a regular file, not a folder)"
    return "does not exist"


def read_json(path: str | os.PathLike, max_bytes: int = MAX_JSON_BYTES,
              allow_nan: bool = False) -> Any:
    """A JSON document.

    Args:
        path: the file.
        max_bytes: largest size read [bytes].
        allow_nan: accept ``NaN`` (Python's JSON writes it for unknown values); infinity
            and numbers that overflow are refused all the same.

    Raises:
        InputFileError: missing, a folder, too large, empty, not UTF-8, not JSON, NaN,
            infinity, nested too deeply.
    """
    path = Path(path)
    problem = file_problem(path)
    if problem is not None:
        raise InputFileError(path, problem)
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise InputFileError(path, f"{size} bytes: larger than {max_bytes}")
        text = path.read_bytes().decode("utf-8")
        if not text.strip():
            raise InputFileError(path, "empty file: not JSON")
        return json.loads(text, parse_constant=_constant(allow_nan), parse_float=_finite_float)
    except InputFileError:
        raise
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise InputFileError(path, f"not valid JSON: {type(exc).__name__}: {exc}") from None


def _constant(allow_nan: bool):
    def parse(name: str) -> float:
        if allow_nan and name == "NaN":
            return math.nan
        raise ValueError(f"{name} is not a JSON number")

    return parse


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"number {text[:40]} overflows")
    return value


def json_type(value: Any) -> str:
    """What a decoded JSON value is, in JSON's words ("a number", "a string", ...)."""
    for kind, name in ((bool, "a boolean"), ((int, float), "a number"), (str, "a string"),
                       (list, "an array"), (dict, "an object")):
        if isinstance(value, kind):
            return name
    return "null"


def shown(value: Any, limit: int = 60) -> str:
    """``value`` as JSON, cut to ``limit`` characters."""
    try:
        text = json.dumps(value)
    except (TypeError, ValueError, RecursionError):
        text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."
