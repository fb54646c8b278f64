"""Validating loaders of the files ``sdfpack bench`` reads back from its output directory.

A case record ``cases/{order}/{method}/{case:04d}.json`` (:func:`check_fields`, used by
:func:`sdfpack.bench_records.load_record`), ``config.json`` (:func:`load_config`) and
``retried.json`` (:func:`load_retried`). A damaged, truncated or hand-edited file (zero
bytes, cut-off JSON, wrong types, infinity, huge or negative counts) raises
:class:`planner.errors.InputFileError`, one line that starts with the file's path, so
``--resume`` and ``--report-only`` on a damaged directory exit 2 with that line.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, fields
from pathlib import Path
from typing import Any

from planner.errors import InputFileError
from planner.inputfiles import json_type, read_json, shown

MAX_BENCH_JSON_BYTES = 64 * 2**20
"""Largest record, config or retry list read [bytes]."""

MAX_COUNT = 10**9
"""Largest count (objects, cases, placements) a record may hold."""

MAX_MAGNITUDE = 1e12
"""Largest magnitude of a record's real number (SI units: m^3, s, m, rad)."""

CONFIG_FORMAT = 1
"""``format`` of the ``config.json`` this sdfpack writes."""


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_real(value: Any) -> bool:
    """A JSON number (NaN allowed: records write it for unknown values) of sane size."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    return math.isnan(value) or abs(value) <= MAX_MAGNITUDE


def _check_value(path: Path, where: str, kind: str, value: Any) -> None:
    if kind == "int":
        if not _is_int(value) or not 0 <= value <= MAX_COUNT:
            raise InputFileError(path, f"{where}: must be a whole number in [0, {MAX_COUNT}], "
                                       f"got {shown(value)}")
    elif kind == "float":
        if not _is_real(value):
            raise InputFileError(path, f"{where}: must be a number of magnitude up to "
                                       f"{MAX_MAGNITUDE:g}, got {shown(value)}")
    elif kind == "str":
        if not isinstance(value, str):
            raise InputFileError(path, f"{where}: must be a string, got {shown(value)}")
    elif kind == "tuple[float, ...]" and (not isinstance(value, list) or
                                          not all(_is_real(v) for v in value)):
        raise InputFileError(path, f"{where}: must be a list of numbers, got "
                                       f"{shown(value)}")
    elif kind == "tuple[bool, ...]" and (not isinstance(value, list) or
                                         not all(isinstance(v, bool) for v in value)):
        raise InputFileError(path, f"{where}: must be a list of true/false, got "
                                   f"{shown(value)}")


def check_fields(path: Path, data: Any, record_type: type, prefix: str = "",
                 skip: tuple[str, ...] = (), optional: tuple[str, ...] = ()) -> None:
    """Checks the JSON fields of a flat dataclass record against the field types.

    Args:
        path: the file (for the message).
        data: the decoded JSON object.
        record_type: the dataclass whose ``int``, ``float``, ``str``,
            ``tuple[float, ...]`` and ``tuple[bool, ...]`` fields ``data`` must hold
            (other fields: the caller's).
        prefix: dotted place of ``data`` in the file (``"twin."``).
        skip: fields checked by the caller.
        optional: fields that may be missing besides those with defaults.

    Raises:
        InputFileError: ``data`` is not an object, a field is missing or of a wrong type.
    """
    if not isinstance(data, dict):
        raise InputFileError(path, f"{prefix.rstrip('.') or 'top level'}: must be an object, "
                                   f"got {json_type(data)}")
    for field in fields(record_type):
        if field.name in skip:
            continue
        if field.name not in data:
            has_default = field.default is not MISSING or field.default_factory is not MISSING
            if has_default or field.name in optional:
                continue
            raise InputFileError(path, f"{prefix}{field.name}: missing")
        kind = field.type if isinstance(field.type, str) else \
            getattr(field.type, "__name__", str(field.type))
        _check_value(path, f"{prefix}{field.name}", kind, data[field.name])


def load_config(out: Path) -> dict | None:
    """``OUT/config.json`` of a bench directory, or None when there is none.

    Raises:
        InputFileError: a damaged file, not an object, another format, ``notes`` not a list
            of strings.
    """
    path = Path(out) / "config.json"
    if not path.exists():
        return None
    config = read_json(path, MAX_BENCH_JSON_BYTES)
    if not isinstance(config, dict):
        raise InputFileError(path, f"top level must be an object, got {json_type(config)}")
    if config.get("format") != CONFIG_FORMAT:
        raise InputFileError(path, f"format: {shown(config.get('format'))}; this sdfpack "
                                   f"reads bench configs of format {CONFIG_FORMAT}")
    notes = config.get("notes", [])
    if not isinstance(notes, list) or not all(isinstance(n, str) for n in notes):
        raise InputFileError(path, f"notes: must be a list of strings, got {shown(notes)}")
    return config


RETRY_KEYS = {"method": str, "order": str, "case": int, "error": str}
"""What each entry of ``retried.json`` holds."""


def load_retried(out: Path) -> list[dict]:
    """The first failures listed in ``OUT/retried.json`` (empty when there is none).

    Raises:
        InputFileError: a damaged file, or not a list of ``{method, order, case, error}``.
    """
    path = Path(out) / "retried.json"
    if not path.exists():
        return []
    entries = read_json(path, MAX_BENCH_JSON_BYTES)
    if not isinstance(entries, list):
        raise InputFileError(path, f"top level must be a list, got {json_type(entries)}")
    for index, entry in enumerate(entries):
        if not isinstance(entry, dict):
            raise InputFileError(path, f"{index}: must be an object, got {json_type(entry)}")
        for key, kind in RETRY_KEYS.items():
            value = entry.get(key)
            if not isinstance(value, kind) or isinstance(value, bool):
                wanted = "an integer" if kind is int else "a string"
                raise InputFileError(path, f"{index}.{key}: must be {wanted}, got "
                                           f"{shown(value)}")
    return entries
