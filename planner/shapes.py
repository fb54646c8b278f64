"""Object shapes as the planner sees them: heightmaps per yaw at the container's grid."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from planner.container import ContainerSpec
from planner.errors import InvalidInputError, ObjectTooLargeError
from planner.rests import UPRIGHT, Quaternion

DEFAULT_YAWS: tuple[float, ...] = (0.0, math.pi / 4, math.pi / 2, 3 * math.pi / 4)
"""Default in-plane rotations in [rad] (paper: every pi/4 in [0, pi))."""

FULL_TURN_YAWS: tuple[float, ...] = tuple(k * math.pi / 4 for k in range(8))
"""Every pi/4 in [0, 2 pi): the default yaws and their half turns, which differ from them
for an object whose footprint is not symmetric under a half turn (a drill, a mug)."""


@dataclass(frozen=True)
class OrientedShape:
    """One object at one yaw, rasterised on the container's xy grid.

    The footprint grid's corner (cell (0, 0), lower x and y) is the corner of the rotated
    object's axis-aligned bounding box; heights are measured up from the bounding box's bottom.

    Attributes:
        yaw: rotation about z in [rad].
        top: ``float32[W, D]`` top surface height above the object's bottom in [m]; 0 where
            the object does not cover the cell.
        bottom: ``float32[W, D]`` bottom surface height above the object's bottom in [m];
            ``+inf`` where the object does not cover the cell.
        height: object height in [m].
        com_xy: centre of mass in the footprint grid's frame (x, y) in [m].
        origin: position of the object's own frame origin in the footprint grid's frame
            (x, y, z above the bottom) in [m]; turns a placement into an object pose.
        voxel_count: number of z voxels the object fills at this yaw (paper's ``V_o``).
        rest: the resting pose as a unit quaternion (w, x, y, z) turning the object's upright
            frame before the yaw (:mod:`planner.rests`); the upright pose by default.
    """

    yaw: float
    top: np.ndarray
    bottom: np.ndarray
    height: float
    com_xy: tuple[float, float]
    origin: tuple[float, float, float]
    voxel_count: int
    rest: Quaternion = UPRIGHT

    @property
    def upright(self) -> bool:
        """Whether this is the object's upright pose (every method plans with those; the
        others only methods that turn objects onto their sides)."""
        return self.rest == UPRIGHT

    @property
    def mask(self) -> np.ndarray:
        """``bool[W, D]``: cells the object covers."""
        return np.isfinite(self.bottom)

    @property
    def footprint(self) -> tuple[int, int]:
        """Footprint size ``(W, D)`` in cells."""
        return self.top.shape  # type: ignore[return-value]


@dataclass(frozen=True)
class ObjectShape:
    """An object type as the planner needs it.

    Attributes:
        name: unique object name (refers to the object set it came from).
        volume: true volume in [m^3].
        extents: upright axis-aligned size (x, y, z) at yaw 0 in [m].
        orientations: one :class:`OrientedShape` per yaw of the upright pose, then per yaw
            of each other resting pose (if any).
        cell_xy: grid cell size the heightmaps were made at in [m].
        cell_z: voxel size in z the voxel counts were made at in [m].
    """

    name: str
    volume: float
    extents: tuple[float, float, float]
    orientations: tuple[OrientedShape, ...]
    cell_xy: float
    cell_z: float
    metadata: dict = field(default_factory=dict, compare=False, hash=False)

    def __post_init__(self) -> None:
        if not self.name:
            raise InvalidInputError("object name must be a non-empty string")
        if not (math.isfinite(self.volume) and self.volume > 0):
            raise InvalidInputError(
                f"object '{self.name}': volume must be positive, got {self.volume}"
            )
        if not self.orientations or not self.orientations[0].upright:
            raise InvalidInputError(f"object '{self.name}' has no upright orientation")
        for o in self.orientations:
            if o.top.ndim != 2 or o.top.shape != o.bottom.shape:
                raise InvalidInputError(
                    f"object '{self.name}': top and bottom heightmaps must be 2-D arrays of one "
                    f"shape, got {o.top.shape} and {o.bottom.shape}"
                )
            if np.isnan(o.top).any() or np.isnan(o.bottom).any():
                raise InvalidInputError(f"object '{self.name}': heightmap contains NaN")
            if not o.mask.any():
                raise InvalidInputError(f"object '{self.name}': empty footprint at yaw {o.yaw:.3f}")

    @cached_property
    def first_copy(self) -> tuple[int, ...]:
        """For each orientation, the index of the first one it copies (its own if none).

        A copy has the same resting pose, heightmaps and centre of mass as an earlier
        orientation (a half turn of a symmetric footprint, any yaw of a can): it is the same
        placement, so the planner scores it once.
        """
        first: list[int] = []
        for i, o in enumerate(self.orientations):
            first.append(next((j for j in range(i) if first[j] == j
                               and _same_placement(self.orientations[j], o)), i))
        return tuple(first)

    @property
    def height(self) -> float:
        """Object height in [m]."""
        return float(self.extents[2])

    @property
    def bbox_volume(self) -> float:
        """Axis-aligned bounding box volume of the upright object in [m^3]."""
        return float(np.prod(self.extents))

    def check_fits(self, container: ContainerSpec) -> None:
        """Raises :class:`ObjectTooLargeError` if no orientation fits the empty container."""
        if (
            abs(self.cell_xy - container.cell_xy) > 1e-9
            or abs(self.cell_z - container.cell_z) > 1e-9
        ):
            raise InvalidInputError(
                f"object '{self.name}' was rasterised at {self.cell_xy} m / {self.cell_z} m cells, "
                f"the container uses {container.cell_xy} m / {container.cell_z} m"
            )
        if self.height > container.height + 1e-9:
            raise ObjectTooLargeError(
                f"object '{self.name}' is {self.height:.3f} m tall; the container is "
                f"{container.height:.3f} m deep"
            )
        if not any(
            o.footprint[0] <= container.nx and o.footprint[1] <= container.ny
            for o in self.orientations if o.upright
        ):
            w, d = self.extents[:2]
            raise ObjectTooLargeError(
                f"object '{self.name}' ({w:.3f} x {d:.3f} m) does not fit the "
                f"{container.width:.3f} x {container.depth:.3f} m container floor at any yaw"
            )


def _same_placement(a: OrientedShape, b: OrientedShape) -> bool:
    """Whether two orientations look alike to the planner: one resting pose, equal
    heightmaps, centres of mass within a micrometre."""
    return (a.rest == b.rest and a.top.shape == b.top.shape
            and math.dist(a.com_xy, b.com_xy) <= 1e-6
            and np.array_equal(a.top, b.top) and np.array_equal(a.bottom, b.bottom))
