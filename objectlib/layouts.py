"""Finding the objects of a source folder: manifest, YCB, Google Scanned Objects or flat files.

* ``manifest.json``: a list of records with ``name`` and ``file`` and optionally ``scale``,
  ``mass`` [kg], ``density`` [kg/m^3], ``upright`` (``"as_is"``, a 3x3 or 4x4 rotation or a
  ``[w, x, y, z]`` quaternion, file -> upright) and ``color_rgb``; other fields are kept as
  metadata. A record with a wrong field type or a missing file is skipped with the reason;
  a manifest that is not JSON (or holds NaN or infinity), not a list or holds no record at
  all is an :class:`planner.errors.InputFileError` naming it.
* YCB: ``NNN_name/google_16k/textured.obj`` or ``NNN_name/textured.obj``.
* Google Scanned Objects: ``name/model.obj`` or ``name/meshes/model.obj``, with convex parts
  in ``name/collision/`` (or ``name/meshes/collision/``) used as collision hulls.
* Flat: every mesh file of the folder, named after its stem.
* Nested sets: a sub-folder with its own ``manifest.json`` adds that manifest's objects (so
  a folder of object sets, such as ``shared/objects`` with ``ycb/``, imports as one set).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from objectlib.records import SkippedObject, SourceEntry
from planner.errors import InputFileError, InvalidInputError
from planner.inputfiles import file_problem, json_type, read_json, shown

MESH_SUFFIXES: tuple[str, ...] = (".obj", ".stl", ".ply", ".glb", ".gltf")
"""Mesh file types read from a folder."""

_NESTED = ("google_16k/textured.obj", "textured.obj", "google_16k/nontextured.ply",
           "google_16k/nontextured.stl", "model.obj", "meshes/model.obj")
"""Mesh paths inside an object sub-folder, in order of preference."""

MAX_MANIFEST_BYTES = 64 * 2**20
"""Largest ``manifest.json`` read [bytes]."""

_KNOWN = ("name", "file", "scale", "mass", "density", "upright", "color_rgb")


def discover(folder: Path) -> tuple[list[SourceEntry], list[SkippedObject]]:
    """Lists the objects of ``folder``.

    Returns:
        The entries to process and the records skipped already (bad manifest records).

    Raises:
        InvalidInputError: the folder does not exist, its manifest is not a JSON list, or it
            holds no mesh at all.
    """
    folder = Path(folder)
    if not folder.is_dir():
        problem = file_problem(folder)
        raise InputFileError(folder, "is not a folder (an object folder holds meshes)"
                             if problem is None else problem)
    if (folder / "manifest.json").is_file():
        return _manifest(folder)
    entries: dict[str, SourceEntry] = {}
    skipped: list[SkippedObject] = []
    for path in sorted(folder.iterdir()):
        if path.is_dir() and (path / "manifest.json").is_file():
            found, bad = _manifest(path)
            skipped.extend(bad)
        else:
            entry = _flat(path) if path.is_file() else _nested(path) if path.is_dir() else None
            found = [entry] if entry is not None else []
        for entry in found:
            if entry.name in entries:
                skipped.append(SkippedObject(entry.name, entry.source, (
                    f"'{entries[entry.name].source}' and '{entry.source}' both define object "
                    f"'{entry.name}'")))
                continue
            entries[entry.name] = entry
    if not entries and not skipped:
        raise InvalidInputError(
            f"object folder '{folder}' has no manifest.json and no "
            f"{'/'.join(MESH_SUFFIXES)} file (flat, YCB, Google Scanned Objects or nested "
            "sets with their own manifest.json)"
        )
    return list(entries.values()), skipped


def _flat(path: Path) -> SourceEntry | None:
    if path.suffix.lower() not in MESH_SUFFIXES:
        return None
    return SourceEntry(name=path.stem, path=path, source=str(path))


def _nested(folder: Path) -> SourceEntry | None:
    for rel in _NESTED:
        path = folder / rel
        if path.is_file():
            parts: list[Path] = []
            for sub in (path.parent / "collision", folder / "collision"):
                if sub.is_dir():
                    parts = sorted(p for p in sub.iterdir()
                                   if p.is_file() and p.suffix.lower() in MESH_SUFFIXES)
                    break
            return SourceEntry(name=folder.name, path=path, source=str(path),
                               collision=tuple(parts))
    return None


def _manifest(folder: Path) -> tuple[list[SourceEntry], list[SkippedObject]]:
    manifest = folder / "manifest.json"
    records = read_json(manifest, MAX_MANIFEST_BYTES)
    if not isinstance(records, list):
        raise InputFileError(manifest, f"top level must be a list of records, got "
                                       f"{json_type(records)}")
    if not any(isinstance(record, dict) for record in records):  # not one record to skip
        raise InputFileError(manifest, f"holds no record (each must be a JSON object with "
                                       f"'name' and 'file'), got {shown(records)}")
    entries: dict[str, SourceEntry] = {}
    skipped: list[SkippedObject] = []
    for index, record in enumerate(records):
        name = record.get("name") if isinstance(record, dict) else None
        label = name if isinstance(name, str) and name else f"record {index}"
        try:
            entry = _record(folder, record, index)
        except InvalidInputError as exc:
            skipped.append(SkippedObject(label, str(manifest), str(exc)))
            continue
        if entry.name in entries:
            skipped.append(SkippedObject(entry.name, str(manifest),
                                         f"object '{entry.name}' is listed twice"))
            continue
        entries[entry.name] = entry
    return list(entries.values()), skipped


def _record(folder: Path, record: Any, index: int) -> SourceEntry:
    """One manifest record -> entry; raises InvalidInputError naming the bad field."""
    if not isinstance(record, dict):
        raise InvalidInputError(f"record {index} is {json_type(record)}, not an object")
    for key in ("name", "file"):
        if not isinstance(record.get(key), str) or not record[key]:
            raise InvalidInputError(
                f"record {index} needs a non-empty string field '{key}', got {record.get(key)!r}"
            )
    path = folder / record["file"]
    problem = file_problem(path)
    if problem is not None:
        raise InvalidInputError(f"mesh file '{path}': {problem}")
    numbers = {k: _positive(record, k) for k in ("scale", "mass", "density")}
    metadata = {k: v for k, v in record.items() if k not in _KNOWN}
    return SourceEntry(
        name=record["name"], path=path, source=str(path), scale=numbers["scale"],
        mass=numbers["mass"], density=numbers["density"], upright=_upright(record.get("upright")),
        color_rgb=_color(record.get("color_rgb")), metadata=metadata,
    )


def _positive(record: dict, key: str) -> float | None:
    value = record.get(key)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or \
            not math.isfinite(value) or value <= 0:
        raise InvalidInputError(f"field '{key}' must be a positive number, got {value!r}")
    return float(value)


def _color(value: Any) -> tuple[float, float, float] | None:
    if value is None:
        return None
    if not (isinstance(value, list) and len(value) == 3 and all(
            isinstance(c, (int, float)) and not isinstance(c, bool) and 0 <= c <= 1
            for c in value)):
        raise InvalidInputError(f"field 'color_rgb' must be 3 numbers in [0, 1], got {value!r}")
    return (float(value[0]), float(value[1]), float(value[2]))


def _upright(value: Any) -> Any:
    """``None``, ``'as_is'`` or a proper rotation ``float64[3, 3]``."""
    if value is None or value == "as_is":
        return value
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        array = np.zeros(0)
    if array.shape == (4,) and np.isfinite(array).all() and np.linalg.norm(array) > 1e-9:
        w, x, y, z = array / np.linalg.norm(array)
        array = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                          [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                          [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    elif array.shape == (4, 4):
        array = array[:3, :3]
    ok = array.shape == (3, 3) and np.isfinite(array).all() and \
        np.allclose(array @ array.T, np.eye(3), atol=1e-4) and np.linalg.det(array) > 0
    if not ok:
        raise InvalidInputError(
            "field 'upright' must be 'as_is', a [w, x, y, z] quaternion or a 3x3/4x4 "
            f"rotation matrix, got {value!r}"
        )
    return array
