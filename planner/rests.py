"""Resting poses besides the upright one: an object may also lie on a side or a flank.

A resting pose is a rotation of the object's upright frame, applied before the yaw about
the vertical, as a unit quaternion (w, x, y, z). Every object has the upright pose
:data:`UPRIGHT`. A quarter turn about x or y (:data:`QUARTER_TURNS`) is a resting pose too
when the object stands in it the way the planner's stability test asks of a placement on
the floor: the centre of mass lies at least :data:`REST_MARGIN` inside the convex hull of
the object's bottom layer (its points within :data:`BOTTOM_LAYER` of its lowest point). A
box lies on any face, a can or a bottle on its side (its flank's bottom strip is several
centimetres wide), a mug on its side; a bowl on its rim or a flat plate on edge does not.
A pose that gives the same height and footprint as one before it (a ball turned, a cube
on another face) is left out: it would only cost planning time.
"""

from __future__ import annotations

import math

import numpy as np

from planner.hull import hull_margin
from planner.meshgen import TriangleMesh

Quaternion = tuple[float, float, float, float]

UPRIGHT: Quaternion = (1.0, 0.0, 0.0, 0.0)
"""The object as it stands (no rotation)."""

_HALF = math.sqrt(0.5)
QUARTER_TURNS: tuple[Quaternion, ...] = ((_HALF, _HALF, 0.0, 0.0), (_HALF, -_HALF, 0.0, 0.0),
                                         (_HALF, 0.0, _HALF, 0.0), (_HALF, 0.0, -_HALF, 0.0))
"""Quarter turns about +x, -x, +y and -y: the object lies on its former -y, +y, +x or -x side."""

BOTTOM_LAYER = 0.01
"""Height of the bottom layer that supports an object in a pose [m] (the planner's
:attr:`planner.feasibility.StabilityParams.bottom_layer`)."""

REST_MARGIN = 0.01
"""Smallest distance [m] of the centre of mass inside the bottom layer's convex hull."""

SAME_FOOTPRINT = 0.005
"""Two poses whose footprint extents differ by less than this [m] (and heights by less
than a z voxel) are the same for planning."""


def quaternion_matrix(q: Quaternion) -> np.ndarray:
    """``float64[3, 3]`` rotation of a unit quaternion (w, x, y, z)."""
    w, x, y, z = (float(v) for v in q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def quaternion_product(a: Quaternion, b: Quaternion) -> Quaternion:
    """``a * b``: the rotation ``b`` followed by ``a``."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def support_margin(mesh: TriangleMesh, pose: Quaternion,
                   bottom_layer: float = BOTTOM_LAYER) -> float:
    """Distance [m] of ``mesh``'s centre of mass inside the convex hull of its bottom layer
    when it rests in ``pose`` on a flat floor; negative outside, ``-inf`` for a bottom layer
    without area (a point or an edge)."""
    rotation = quaternion_matrix(pose)
    vertices = mesh.vertices @ rotation.T
    low = vertices[vertices[:, 2] <= vertices[:, 2].min() + bottom_layer]
    centre = rotation @ mesh.centroid
    return hull_margin(low[:, :2] - centre[:2])


def resting_poses(mesh: TriangleMesh, cell_z: float) -> tuple[Quaternion, ...]:
    """The poses ``mesh`` may rest in: :data:`UPRIGHT` first, then each quarter turn of
    :data:`QUARTER_TURNS` that holds its centre of mass :data:`REST_MARGIN` inside its
    bottom layer and differs from the poses before it in height (by a z voxel ``cell_z``
    [m]) or footprint (by :data:`SAME_FOOTPRINT`)."""
    poses = [UPRIGHT]
    sizes = [mesh.extents]
    for pose in QUARTER_TURNS:
        v = mesh.vertices @ quaternion_matrix(pose).T
        size = v.max(axis=0) - v.min(axis=0)
        if any(abs(size[2] - s[2]) < cell_z
               and np.all(np.abs(np.sort(size[:2]) - np.sort(s[:2])) < SAME_FOOTPRINT)
               for s in sizes):
            continue
        if support_margin(mesh, pose) >= REST_MARGIN:
            poses.append(pose)
            sizes.append(size)
    return tuple(poses)
