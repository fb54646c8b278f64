"""Placement records: what the planner proposes and what a robot executes."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.container import ContainerSpec
from planner.rests import UPRIGHT, Quaternion, quaternion_matrix, quaternion_product
from planner.shapes import ObjectShape


@dataclass(frozen=True)
class Placement:
    """One candidate placement of a buffered object.

    Attributes:
        buffer_index: index of the object in the buffer handed to ``propose``.
        object_name: the object's name.
        yaw_index: index into the object's orientations.
        yaw: rotation about z in [rad].
        ix: footprint corner cell along x.
        iy: footprint corner cell along y.
        z: height of the object's bottom above the container floor in [m].
        cost: the method's objective (lower is better).
        position: object frame origin in the container frame (x, y, z) in [m].
        rest: the resting pose (w, x, y, z) the object is turned into before the yaw
            (:mod:`planner.rests`); upright by default.
    """

    buffer_index: int
    object_name: str
    yaw_index: int
    yaw: float
    ix: int
    iy: int
    z: float
    cost: float
    position: tuple[float, float, float]
    rest: Quaternion = UPRIGHT

    @property
    def quaternion(self) -> tuple[float, float, float, float]:
        """Orientation as a (w, x, y, z) quaternion: the resting pose, then the yaw about
        the container's z axis."""
        yaw = (math.cos(self.yaw / 2), 0.0, 0.0, math.sin(self.yaw / 2))
        return yaw if self.rest == UPRIGHT else quaternion_product(yaw, self.rest)

    @property
    def rotation(self) -> np.ndarray:
        """``float64[3, 3]`` orientation in the container frame (see :attr:`quaternion`)."""
        return quaternion_matrix(self.quaternion)

    def to_dict(self) -> dict:
        """JSON-ready record."""
        return {
            "buffer_index": self.buffer_index,
            "object_name": self.object_name,
            "yaw_index": self.yaw_index,
            "yaw": self.yaw,
            "ix": self.ix,
            "iy": self.iy,
            "z": self.z,
            "cost": self.cost,
            "position": list(self.position),
            "quaternion": list(self.quaternion),
            **({} if self.rest == UPRIGHT else {"rest": list(self.rest)}),
        }


def make_placement(
    shape: ObjectShape,
    container: ContainerSpec,
    buffer_index: int,
    yaw_index: int,
    ix: int,
    iy: int,
    z: float,
    cost: float,
) -> Placement:
    """Builds a :class:`Placement`, computing the object pose from the grid position."""
    oriented = shape.orientations[yaw_index]
    ox, oy, oz = oriented.origin
    position = (ix * container.cell_xy + ox, iy * container.cell_xy + oy, z + oz)
    return Placement(
        buffer_index=buffer_index,
        object_name=shape.name,
        yaw_index=yaw_index,
        yaw=float(oriented.yaw),
        ix=int(ix),
        iy=int(iy),
        z=float(z),
        cost=float(cost),
        position=tuple(float(v) for v in position),
        rest=oriented.rest,
    )


def top_positions(cost: np.ndarray, k: int) -> list[tuple[int, int, float]]:
    """The ``k`` lowest finite entries of a cost map as (ix, iy, cost), best first.

    Ties keep scan order (x, then y), so results are deterministic.
    """
    flat = cost.ravel()
    finite = np.flatnonzero(np.isfinite(flat))
    if finite.size == 0:
        return []
    k = min(k, finite.size)
    order = finite[np.argsort(flat[finite], kind="stable")[:k]]
    ny = cost.shape[1]
    return [(int(i // ny), int(i % ny), float(flat[i])) for i in order]
