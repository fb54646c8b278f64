"""Resting poses besides the upright one: an object may also lie on a side or a flank.

A resting pose is a rotation of the object's upright frame, applied before the yaw about
the vertical, as a unit quaternion (w, x, y, z). Every object has the upright pose
:data:`UPRIGHT`. A quarter turn about x or y (:data:`QUARTER_TURNS`) is a resting pose too
when the object stays in it on a flat floor by itself:

- its bottom layer carries it: the centre of mass lies at least :data:`REST_MARGIN` inside
  the convex hull of the points within :data:`BOTTOM_LAYER` of its lowest point (the layer
  the planner's stability test counts as contact; its margin there is smaller, 5 mm);
- it falls back into the pose: tilted by :data:`TILT` in any direction, its centre of mass
  rises by at least :data:`MIN_RISE` (a tapered cup or a mug on its side sinks millimetres
  and rolls over; a can, a bottle or an apple on its flank is neutral, and rolls: in physics
  lying cans and bottles drifted on the pile and tilted what was placed on them);
- it stays on a sloping support: its tipping angle, the slope at which its centre of mass
  passes over the nearest edge of the bottom layer (``atan(margin / height of the centre of
  mass)``), is at least :data:`MIN_TIP_ANGLE`. A book, a DVD case or a chocolate bar on
  its edge tips at 9-14 deg and falls over on a pile (in physics such placements drifted
  most); a box on its side tips at 20 deg and more.

A box lies on any face, a potted-meat tin or a mustard bottle on its broad side; a can, a
bottle or a jar on its round flank, a bowl on its rim, a plate, a book on edge or a cup on
its side do not. Of quarter turns with the same height and footprint (a ball
turned, a cube on another face, a mug on its left or right side) only the steadiest (the
one whose centre of mass rises most when tilted) is kept: the others would only cost
planning time.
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

TILT = math.radians(10.0)
"""Tilt of the stay-in-pose test [rad] (:func:`tilt_rise`)."""

MIN_RISE = 0.0005
"""Smallest rise [m] of the centre of mass under :data:`TILT` of a pose that is kept
(``objectlib.pose.ROLL_RISE``: what rises less than that rolls)."""

MIN_TIP_ANGLE = math.radians(15.0)
"""Smallest tipping angle [rad] of a pose that is kept (:func:`tipping_angle`)."""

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


def tipping_angle(mesh: TriangleMesh, pose: Quaternion,
                  bottom_layer: float = BOTTOM_LAYER) -> float:
    """Slope [rad] of the support at which ``mesh``, resting in ``pose``, tips over: its
    centre of mass then lies above the nearest edge of its bottom layer
    (``atan2(support_margin, height of the centre of mass)``; negative when the centre of
    mass is outside the bottom layer)."""
    rotation = quaternion_matrix(pose)
    height = float((rotation @ mesh.centroid)[2] - (mesh.vertices @ rotation.T)[:, 2].min())
    return math.atan2(support_margin(mesh, pose, bottom_layer), height)


def tilt_rise(mesh: TriangleMesh, pose: Quaternion, angle: float = TILT,
              directions: int = 16) -> float:
    """Smallest rise [m] of ``mesh``'s centre of mass when, resting in ``pose`` on a flat
    floor, it is tilted by ``angle`` [rad] about a horizontal axis (``directions`` axes) and
    set back on the floor. Positive: it falls back into the pose; about 0: it rolls (a can
    on its flank); negative: it tips out of the pose by itself."""
    rotation = quaternion_matrix(pose)
    points = mesh.vertices @ rotation.T - rotation @ mesh.centroid
    rest = -float(points[:, 2].min())
    c, s = math.cos(angle), math.sin(angle)
    phi = np.linspace(0.0, 2.0 * math.pi, directions, endpoint=False)
    # z rows of the rotations by `angle` about the horizontal axes (cos phi, sin phi, 0)
    z_rows = np.stack([-np.sin(phi) * s, np.cos(phi) * s, np.full(directions, c)], axis=1)
    return float((-(points @ z_rows.T).min(axis=0) - rest).min())


def resting_poses(mesh: TriangleMesh, cell_z: float) -> tuple[Quaternion, ...]:
    """The poses ``mesh`` may rest in: :data:`UPRIGHT` first, then, in the order of
    :data:`QUARTER_TURNS`, each quarter turn that holds its centre of mass
    :data:`REST_MARGIN` inside its bottom layer, rises by at least :data:`MIN_RISE` when
    tilted and tips at no less than :data:`MIN_TIP_ANGLE`, the steadiest of those with the
    same height (within a z voxel ``cell_z`` [m]) and footprint (within
    :data:`SAME_FOOTPRINT`), none the same as upright."""
    def size(pose: Quaternion) -> np.ndarray:
        v = mesh.vertices @ quaternion_matrix(pose).T
        return v.max(axis=0) - v.min(axis=0)

    def same(a: np.ndarray, b: np.ndarray) -> bool:
        return abs(a[2] - b[2]) < cell_z and bool(
            np.all(np.abs(np.sort(a[:2]) - np.sort(b[:2])) < SAME_FOOTPRINT))

    upright = size(UPRIGHT)
    candidates = []  # (rise, order, pose, size) of the quarter turns an object stays in
    for order, pose in enumerate(QUARTER_TURNS):
        extent = size(pose)
        if same(extent, upright) or support_margin(mesh, pose) < REST_MARGIN \
                or tipping_angle(mesh, pose) < MIN_TIP_ANGLE:
            continue
        rise = tilt_rise(mesh, pose)
        if rise >= MIN_RISE:
            candidates.append((rise, order, pose, extent))
    kept: list[tuple[int, Quaternion, np.ndarray]] = []
    for _, order, pose, extent in sorted(candidates, key=lambda c: (-c[0], c[1])):
        if not any(same(extent, other) for _, _, other in kept):
            kept.append((order, pose, extent))
    return (UPRIGHT, *(pose for _, pose, _ in sorted(kept, key=lambda k: k[0])))
