"""Resting poses besides the upright one: a box-like object may also lie on its sides.

A resting pose is a rotation of the object's upright frame, applied before the yaw about
the vertical, as a unit quaternion (w, x, y, z). Every object has the upright pose
:data:`UPRIGHT`; a box-like object (its volume fills most of its bounding box, so its
faces are flat) also rests on the faces that turning it a quarter about x or y puts down,
and each of those poses has a flat face on top for a suction cup. Rounder objects keep the
upright pose only: lying on a flank they roll, and their top is curved.
"""

from __future__ import annotations

import math

import numpy as np

from planner.meshgen import TriangleMesh

Quaternion = tuple[float, float, float, float]

UPRIGHT: Quaternion = (1.0, 0.0, 0.0, 0.0)
"""The object as it stands (no rotation)."""

_HALF = math.sqrt(0.5)
SIDE_POSES: tuple[Quaternion, ...] = ((_HALF, _HALF, 0.0, 0.0), (_HALF, 0.0, _HALF, 0.0))
"""A quarter turn about x (lying on the face that was its -y side) and about y."""

BOX_FILL = 0.85
"""Smallest volume / bounding-box volume of an object that may lie on its sides."""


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


def resting_poses(mesh: TriangleMesh, cell_z: float) -> tuple[Quaternion, ...]:
    """The poses ``mesh`` may rest in: :data:`UPRIGHT` first, then, for a box-like mesh
    (volume >= :data:`BOX_FILL` of its bounding box), each side pose whose height differs
    by at least one z voxel ``cell_z`` [m] from the poses before it (a cube lying on a side
    is the upright cube turned)."""
    extents = mesh.extents
    if mesh.volume < BOX_FILL * float(np.prod(extents)):
        return (UPRIGHT,)
    poses, heights = [UPRIGHT], [float(extents[2])]
    for pose in SIDE_POSES:
        v = mesh.vertices @ quaternion_matrix(pose).T
        height = float(v[:, 2].max() - v[:, 2].min())
        if all(abs(height - h) >= cell_z for h in heights):
            poses.append(pose)
            heights.append(height)
    return tuple(poses)
