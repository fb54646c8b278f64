"""Data records of the object library: import options, processed objects, import summaries."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from planner.container import ContainerSpec
from planner.errors import InvalidInputError
from planner.meshgen import TriangleMesh
from planner.rests import Quaternion
from planner.shapes import DEFAULT_YAWS, ObjectShape

PIPELINE_VERSION = "objectlib-5"
"""Bumped whenever processing changes its output; part of every cache key."""

SCALE_MODES: tuple[str, ...] = ("auto", "m", "cm", "mm")
"""Unit choices of an import: ``auto`` detects cm/mm files by their size."""

DEFAULT_DENSITY = 500.0
"""Density [kg/m^3] of an object whose source gives neither density nor mass."""


@dataclass(frozen=True)
class SourceEntry:
    """One object found in a source folder (or the built-in set), before processing.

    Attributes:
        name: unique object name.
        path: mesh file, or ``None`` for a built-in object given as ``mesh``.
        source: file path as text, or ``'builtin'``.
        scale: explicit scale factor (file units -> m) from a manifest, or ``None``.
        mass: mass [kg] from a manifest, or ``None``.
        density: density [kg/m^3] from a manifest or the catalogue, or ``None``.
        upright: ``float[3, 3]`` rotation file -> upright frame, ``'as_is'`` to keep the
            file's orientation, or ``None`` to choose a stable pose.
        color_rgb: display colour (each channel in [0, 1]) or ``None``.
        mesh: the mesh itself for built-in objects.
        collision: convex collision part files (GSO ``collision/``), used instead of CoACD.
        metadata: free-form JSON-ready fields copied into the planner shape.
    """

    name: str
    path: Path | None
    source: str
    scale: float | None = None
    mass: float | None = None
    density: float | None = None
    upright: Any = None
    color_rgb: tuple[float, float, float] | None = None
    mesh: TriangleMesh | None = None
    collision: tuple[Path, ...] = ()
    metadata: dict = field(default_factory=dict)


@dataclass(frozen=True)
class SkippedObject:
    """An object that was not imported.

    Attributes:
        name: object name (file stem or manifest name).
        source: file (or manifest) that defined it.
        reason: what is wrong with it.
    """

    name: str
    source: str
    reason: str

    def message(self) -> str:
        """One line naming the object, its file and the reason."""
        return f"skipped object '{self.name}' ({self.source}): {self.reason}"


@dataclass(frozen=True)
class ImportOptions:
    """Processing settings of an import; everything but ``workers`` enters the cache key.

    Attributes:
        container: container whose grid the planner shapes are made for.
        yaws: in-plane rotations [rad] of the planner shapes.
        scale: ``auto``, ``m``, ``cm`` or ``mm``.
        density: global density [kg/m^3] overriding per-object values, or ``None``.
        face_budget: largest face count of the visual mesh.
        decompose: run the convex decomposition (collision hulls).
        decomposition: ``objectlib.decompose.DecompositionParams`` or ``None`` for defaults.
        voxel_close: voxel-close meshes that cannot be repaired (else reject them).
        suction_radius: radius [m] of the flat disc a suction cup needs.
        tool_radius: radius [m] of the suction cup (``scenes/suction_tool.xml``: 21 mm);
            nothing may rise above the suction spot within it.
    """

    container: ContainerSpec = field(default_factory=ContainerSpec)
    yaws: tuple[float, ...] = DEFAULT_YAWS
    scale: str = "auto"
    density: float | None = None
    face_budget: int = 2000
    decompose: bool = True
    decomposition: Any = None
    voxel_close: bool = True
    suction_radius: float = 0.01
    tool_radius: float = 0.021

    def __post_init__(self) -> None:
        if self.scale not in SCALE_MODES:
            raise InvalidInputError(
                f"scale must be one of {', '.join(SCALE_MODES)}, got {self.scale!r}"
            )
        if self.density is not None and not (
                isinstance(self.density, (int, float)) and math.isfinite(self.density)
                and 1.0 <= self.density <= 25_000.0):
            raise InvalidInputError(
                f"density must be a number of kg/m^3 in [1, 25000], got {self.density!r}"
            )
        if not isinstance(self.face_budget, int) or self.face_budget < 12:
            raise InvalidInputError(f"face budget must be an integer >= 12, got {self.face_budget}")
        for name in ("suction_radius", "tool_radius"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                    not 0.001 <= value <= 0.1:
                raise InvalidInputError(f"{name} must be in [0.001, 0.1] m, got {value!r}")
        if not self.yaws or not all(math.isfinite(float(y)) for y in self.yaws):
            raise InvalidInputError(f"yaws must be finite radians, got {self.yaws!r}")
        object.__setattr__(self, "yaws", tuple(float(y) for y in self.yaws))

    def decomposition_params(self) -> Any:
        """The decomposition settings (defaults if none were given)."""
        if self.decomposition is not None:
            return self.decomposition
        from objectlib.decompose import DecompositionParams

        return DecompositionParams()

    def key(self) -> dict:
        """JSON-ready settings that determine the processed result (for cache hashing)."""
        c = self.container
        key: dict[str, Any] = {
            "pipeline": PIPELINE_VERSION,
            "container": [c.width, c.depth, c.height, c.cell_xy, c.cell_z],
            "yaws": [round(y, 12) for y in self.yaws], "scale": self.scale,
            "density": self.density, "face_budget": self.face_budget,
            "voxel_close": self.voxel_close, "suction_radius": self.suction_radius,
            "tool_radius": self.tool_radius,
            "decompose": self.decompose,
        }
        if self.decompose:
            key["decomposition"] = self.decomposition_params().key()
        return key


@dataclass(frozen=True, eq=False)
class ProcessedObject:
    """An object ready for the planner and the twin.

    Attributes:
        name: unique object name.
        source: mesh file path or ``'builtin'``.
        source_hash: sha256 of the source mesh bytes.
        scale: factor applied to the file's coordinates to get metres.
        transform: ``float64[4, 4]`` raw (scaled) file frame -> object frame (upright, xy
            centred, lowest point at z = 0).
        mesh: repaired closed mesh in the object frame [m].
        visual: simplified mesh for display [m].
        hulls: convex collision hulls in the object frame (empty if not decomposed).
        volume: [m^3]. density: [kg/m^3]. mass: [kg].
        com: ``float64[3]`` centre of mass in the object frame [m].
        suction_point: ``float64[3]`` suction contact on the top surface [m].
        approach: ``float64[3]`` unit approach direction, pointing down into the object.
        color_rgb: display colour.
        shape: planner shape for the import's container grid, rasterised from the hulls
            (from ``mesh`` if there are none); its metadata says whether the object
            ``rolls`` (see :mod:`objectlib.pose`).
        warnings: non-fatal problems found while processing.
    """

    name: str
    source: str
    source_hash: str
    scale: float
    transform: np.ndarray
    mesh: TriangleMesh
    visual: TriangleMesh
    hulls: tuple[TriangleMesh, ...]
    volume: float
    density: float
    mass: float
    com: np.ndarray
    suction_point: np.ndarray
    approach: np.ndarray
    color_rgb: tuple[float, float, float]
    shape: ObjectShape | None
    warnings: tuple[str, ...] = ()

    def planner_shape(self, container: ContainerSpec, yaws: tuple[float, ...] = DEFAULT_YAWS,
                      clearance: float = 0.0,
                      rests: bool | Sequence[Quaternion] = False) -> ObjectShape:
        """The planner shape for ``container``'s grid, ``yaws`` and footprint ``clearance``;
        with ``rests`` also in the resting poses besides the upright one (True: the ones
        :func:`planner.rests.resting_poses` finds; or these poses).

        The stored shape if it matches, else one rasterised again from the collision hulls
        (from ``mesh`` if there are none), see :mod:`objectlib.hullshape`.
        """
        from objectlib.hullshape import object_shape

        s = self.shape
        if s is not None and clearance == 0.0 and not rests \
                and abs(s.cell_xy - container.cell_xy) < 1e-12 \
                and abs(s.cell_z - container.cell_z) < 1e-12 and \
                [o.yaw for o in s.orientations] == [float(y) for y in yaws]:
            s.check_fits(container)
            return s
        meta = dict(s.metadata) if s is not None else {}
        return object_shape(self.name, self.mesh, self.hulls, container, yaws, meta, clearance,
                            rests)


@dataclass(frozen=True)
class ImportSummary:
    """Outcome of one import.

    Attributes:
        objects: processed objects by name, in source order.
        skipped: objects not imported, with reasons.
        cache_hits: number of objects read from the cache.
        processed: number of objects run through the pipeline.
        seconds: wall-clock time of the import [s].
        keys: cache key of each imported object by name.
    """

    objects: dict[str, ProcessedObject]
    skipped: tuple[SkippedObject, ...] = ()
    cache_hits: int = 0
    processed: int = 0
    seconds: float = 0.0
    keys: dict[str, str] = field(default_factory=dict)
