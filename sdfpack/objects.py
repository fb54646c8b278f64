"""Object sets for the command line: the built-in catalogue and folders of meshes.

An object set is named by a spec string: ``"builtin"``, a folder path, or a comma list of
them (``"builtin,meshes/ycb"``). Every object, built-in or from a file, goes through the
object library pipeline (:mod:`objectlib.pipeline`): unit check, repair, stable upright pose,
suction point, optional convex decomposition, mass and planner shape, with results kept in
the content-addressed cache (``$SDFPACK_CACHE`` or ``~/.cache/sdfpack/objects``). Folder
layouts: flat mesh files, YCB, Google Scanned Objects, or a ``manifest.json`` (see
:mod:`objectlib.layouts`). An object that cannot be used is skipped with a warning naming
its file and the reason.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

from objectlib.cache import ObjectCache
from objectlib.layouts import MESH_SUFFIXES, discover
from objectlib.pipeline import Progress, builtin_entries, import_entries
from objectlib.records import ImportOptions, ProcessedObject, SkippedObject, SourceEntry
from planner.container import ContainerSpec
from planner.errors import InvalidInputError, PlannerError
from planner.shapes import DEFAULT_YAWS, ObjectShape

__all__ = ["BUILTIN", "MESH_SUFFIXES", "ObjectSetLoad", "load_object_set"]

BUILTIN = "builtin"
"""Spec name of the built-in object catalogue."""


@dataclass(frozen=True)
class ObjectSetLoad:
    """Result of loading an object set.

    Attributes:
        shapes: the usable objects by name, in load order.
        warnings: one message per skipped object (naming it and its file), plus warnings
            about objects that were changed on import (unit rescaling, voxel closing).
        objects: the processed objects by name (meshes, hulls, suction points, masses).
        skipped: the skipped objects with their reasons.
    """

    shapes: dict[str, ObjectShape]
    warnings: tuple[str, ...] = ()
    objects: dict[str, ProcessedObject] = field(default_factory=dict)
    skipped: tuple[SkippedObject, ...] = ()


_LOUD = ("implausible in metres", "voxel-closed")
"""Object warnings that :func:`load_object_set` passes on (the rest stay in the records)."""


def set_entries(spec: str) -> tuple[list[SourceEntry], list[SkippedObject]]:
    """The source entries of every part of ``spec``.

    Raises:
        InvalidInputError: empty spec, missing folder, malformed manifest, no mesh in a
            folder, or an object name defined by two parts.
    """
    parts = [p.strip() for p in spec.split(",") if p.strip()]
    if not parts:
        raise InvalidInputError(f"object set '{spec}' is empty: give 'builtin' or a mesh folder")
    entries: list[SourceEntry] = []
    skipped: list[SkippedObject] = []
    origin: dict[str, str] = {}
    for part in parts:
        found, bad = (builtin_entries(), []) if part == BUILTIN else discover(Path(part))
        for entry in found:
            if entry.name in origin:
                raise InvalidInputError(
                    f"object name '{entry.name}' is defined by both '{origin[entry.name]}' and "
                    f"'{part}'; rename one of them"
                )
            origin[entry.name] = part
            entries.append(entry)
        skipped.extend(bad)
    return entries, skipped


def load_object_set(spec: str, container: ContainerSpec,
                    yaws: Sequence[float] = DEFAULT_YAWS, *,
                    options: ImportOptions | None = None, cache: ObjectCache | None = None,
                    workers: int = 1, progress: Progress | None = None,
                    rests: bool = False) -> ObjectSetLoad:
    """Loads every object named by ``spec`` for ``container``.

    Args:
        spec: ``"builtin"``, a folder path, or a comma list of them.
        container: the container whose grid the shapes are rasterised at.
        yaws: in-plane rotations in [rad].
        options: processing settings; default: no convex decomposition (the planner needs
            only shapes). ``container`` and ``yaws`` replace the options' own.
        cache: processed-object cache (default :func:`objectlib.cache.default_cache_dir`).
        workers: processes for objects not in the cache.
        progress: called with each finished object's name.
        rests: also give the shapes their resting poses besides the upright one (for the
            methods of :data:`planner.heuristics.TURNING_METHODS`).

    Returns:
        The shapes, processed objects and warnings about skipped or changed objects.

    Raises:
        InvalidInputError: empty spec, missing folder, bad manifest, an object name defined by
            two sets, or no usable object at all.
    """
    base = options if options is not None else ImportOptions(decompose=False)
    opts = replace(base, container=container, yaws=tuple(float(y) for y in yaws))
    entries, skipped = set_entries(spec)
    summary = import_entries(entries, opts, cache or ObjectCache(), workers, progress, skipped)
    shapes: dict[str, ObjectShape] = {}
    warnings = [s.message() for s in summary.skipped]
    for name, obj in summary.objects.items():
        try:
            shapes[name] = obj.planner_shape(container, opts.yaws, rests=rests)
        except PlannerError as exc:
            warnings.append(f"skipped object '{name}' ({obj.source}): {exc}")
            continue
        warnings.extend(w for w in obj.warnings if any(k in w for k in _LOUD))
    if not shapes:
        raise InvalidInputError(f"object set '{spec}' has no usable object: {'; '.join(warnings)}")
    objects = {n: o for n, o in summary.objects.items() if n in shapes}
    return ObjectSetLoad(shapes=shapes, warnings=tuple(warnings), objects=objects,
                         skipped=summary.skipped)
