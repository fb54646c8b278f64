"""Checks of the object cache's files (:mod:`objectlib.cache`): ``meta.json``,
``arrays.npz`` and ``index.json``.

A cache entry is derived data: one that is truncated, bit-flipped, emptied, or holds wrong
types, NaN, out-of-range face indices or a pickled array is refused here with
:class:`planner.errors.InputFileError` (``PATH: problem``); :meth:`ObjectCache.load` treats
that as a miss, so the next import rebuilds the entry. Arrays are read with
:func:`planner.npzfile.read_npz` (never unpickled).
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from planner.errors import InputFileError
from planner.inputfiles import json_type, shown
from planner.npzfile import ArraySpec, NpzProblem, check_array

MAX_HULLS = 10_000
"""Most convex hulls an entry may list."""

MAX_METRES = 100.0
"""Largest magnitude of a vertex, extent or offset of an entry [m]."""

KEY = re.compile(r"^[0-9a-f]{64}$")
"""A cache key: the hex sha256 of :func:`objectlib.cache.cache_key`."""


def _real(value: Any, low: float = -math.inf, high: float = math.inf,
          open_low: bool = False) -> bool:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    return math.isfinite(value) and (value > low if open_low else value >= low) and value <= high


def _need(path: Path, ok: bool, where: str, what: str, value: Any) -> None:
    if not ok:
        raise InputFileError(path, f"{where}: must be {what}, got {shown(value)}")


def _vector(path: Path, record: dict, key: str, length: int, where: str,
            low: float = -MAX_METRES, high: float = MAX_METRES) -> None:
    value = record.get(key)
    _need(path, isinstance(value, list) and len(value) == length and
          all(_real(v, low, high) for v in value), f"{where}{key}",
          f"{length} numbers in [{low:g}, {high:g}]", value)


def check_meta(path: Path, meta: Any) -> None:
    """Checks an entry's ``meta.json`` record (types, counts, finite positive sizes).

    Raises:
        InputFileError: the first problem, naming its field.
    """
    if not isinstance(meta, dict):
        raise InputFileError(path, f"top level must be an object, got {json_type(meta)}")
    for key in ("name", "source", "source_hash"):
        _need(path, isinstance(meta.get(key), str) and bool(meta.get(key)), key,
              "a non-empty string", meta.get(key))
    for key in ("scale", "volume", "density", "mass"):
        _need(path, _real(meta.get(key), 0.0, 1e12, open_low=True), key,
              "a positive number", meta.get(key))
    _vector(path, meta, "color_rgb", 3, "", 0.0, 1.0)
    _vector(path, meta, "extents", 3, "", 0.0)
    warnings = meta.get("warnings")
    _need(path, isinstance(warnings, list) and all(isinstance(w, str) for w in warnings),
          "warnings", "a list of strings", warnings)
    hulls = meta.get("hulls")
    _need(path, isinstance(hulls, int) and not isinstance(hulls, bool) and
          0 <= hulls <= MAX_HULLS, "hulls", f"a count in [0, {MAX_HULLS}]", hulls)
    if "shape" not in meta:
        raise InputFileError(path, "shape: missing")
    shape = meta["shape"]
    if shape is None:
        return
    _need(path, isinstance(shape, dict), "shape", "an object or null", shape)
    _need(path, isinstance(shape.get("name"), str), "shape.name", "a string", shape.get("name"))
    for key in ("volume", "cell_xy", "cell_z"):
        _need(path, _real(shape.get(key), 0.0, MAX_METRES, open_low=True), f"shape.{key}",
              "a positive number", shape.get(key))
    _vector(path, shape, "extents", 3, "shape.", 0.0)
    metadata = shape.get("metadata")
    _need(path, isinstance(metadata, dict), "shape.metadata", "an object", metadata)
    if "color_rgb" in metadata:
        _vector(path, metadata, "color_rgb", 3, "shape.metadata.", 0.0, 1.0)
    orientations = shape.get("orientations")
    _need(path, isinstance(orientations, list) and 0 < len(orientations) <= 64,
          "shape.orientations", "a list of 1 to 64 orientations", orientations)
    for i, o in enumerate(orientations):
        where = f"shape.orientations.{i}"
        _need(path, isinstance(o, dict), where, "an object", o)
        for key in ("yaw", "height"):
            _need(path, _real(o.get(key), -MAX_METRES, MAX_METRES), f"{where}.{key}",
                  "a finite number", o.get(key))
        _vector(path, o, "com_xy", 2, f"{where}.")
        _vector(path, o, "origin", 3, f"{where}.")
        count = o.get("voxel_count")
        _need(path, isinstance(count, int) and not isinstance(count, bool) and
              0 <= count <= 2**40, f"{where}.voxel_count", "a count", count)


_POINTS = ArraySpec("f", 2, finite=True, low=-MAX_METRES, high=MAX_METRES)
_FACES = ArraySpec("iu", 2, low=0)
_VECTORS = {"transform": (4, 4), "com": (3,), "suction_point": (3,), "approach": (3,)}


def check_arrays(path: Path, meta: dict, arrays: dict[str, np.ndarray]) -> None:
    """Checks an entry's ``arrays.npz`` against its (checked) ``meta.json``: every array
    present, float vertices and integer faces that index them, the heightmaps' shapes.

    Raises:
        InputFileError: the first missing or malformed array.
    """
    try:
        for key, shape in _VECTORS.items():
            _present(arrays, key)
            check_array(key, arrays[key], ArraySpec("f", len(shape), finite=True,
                                                    low=-1e6, high=1e6))
            if arrays[key].shape != shape:
                raise NpzProblem(f"array '{key}' has shape {arrays[key].shape}, expected {shape}")
        meshes = ["mesh", "visual", *(f"hull{i}" for i in range(meta["hulls"]))]
        for mesh in meshes:
            _check_mesh(arrays, mesh)
        shape = meta.get("shape")
        for i in range(len(shape["orientations"]) if shape else 0):
            top, bottom = f"o{i}_top", f"o{i}_bottom"
            _present(arrays, top)
            _present(arrays, bottom)
            check_array(top, arrays[top], ArraySpec("f", 2, finite=True, low=-MAX_METRES,
                                                    high=MAX_METRES))
            check_array(bottom, arrays[bottom], ArraySpec("f", 2, no_nan=True))
            if arrays[top].shape != arrays[bottom].shape or 0 in arrays[top].shape:
                raise NpzProblem(f"arrays '{top}' {arrays[top].shape} and '{bottom}' "
                                 f"{arrays[bottom].shape} must be one non-empty grid")
    except NpzProblem as exc:
        raise InputFileError(path, str(exc)) from None


def _present(arrays: dict[str, np.ndarray], key: str) -> None:
    if key not in arrays:
        raise NpzProblem(f"no array '{key}'")


def _check_mesh(arrays: dict[str, np.ndarray], mesh: str) -> None:
    vertices, faces = f"{mesh}_v", f"{mesh}_f"
    _present(arrays, vertices)
    _present(arrays, faces)
    check_array(vertices, arrays[vertices], _POINTS)
    check_array(faces, arrays[faces], _FACES)
    v, f = arrays[vertices], arrays[faces]
    if v.shape[1:] != (3,) or f.shape[1:] != (3,) or len(f) == 0:
        raise NpzProblem(f"mesh '{mesh}' has vertices {v.shape} and faces {f.shape}, "
                         f"expected (N, 3) and (M >= 1, 3)")
    if f.max() >= len(v):
        raise NpzProblem(f"array '{faces}' indexes vertex {int(f.max())} of {len(v)}")


def check_index(path: Path, index: Any) -> dict[str, str]:
    """Checks ``index.json``: an object of object name -> cache key.

    Raises:
        InputFileError: not an object, or a key that is not a cache key.
    """
    if not isinstance(index, dict):
        raise InputFileError(path, f"top level must be an object of name -> cache key, got "
                                   f"{json_type(index)}")
    for name, key in index.items():
        if not isinstance(key, str) or KEY.match(key) is None:
            raise InputFileError(path, f"{shown(name, 40)}: not a cache key (64 hex digits), "
                                       f"got {shown(key)}")
    return dict(index)
