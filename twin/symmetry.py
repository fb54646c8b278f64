"""Which objects look the same after a rotation, so that rotation is not a placement error.

A ball that rolls a few degrees in place occupies exactly the space it was planned to occupy;
counting that rotation as a missed placement would punish physics for something the planner
cannot see. The twin therefore measures a ball's placement by its centre alone. A body of
revolution (a lemon lying on its side, a can) is the same after any turn about its axis: its
placement is measured by the centre and the direction of that axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.meshgen import TriangleMesh

BALL_TOLERANCE = 0.03
"""Largest spread (max - min) of a ball's surface distances from its centre, over their mean."""

REVOLUTION_TOLERANCE = 1.5
"""Surface points turned about a body of revolution's axis lie at most this many times as
far from its surface (99th percentile, against a sample that was not turned) as the sampling
itself leaves them."""

_TEST_TURNS = (np.pi / 4, np.pi / 2, 2.0)  # [rad] turns about a candidate axis


@dataclass(frozen=True)
class RevolutionAxis:
    """The symmetry axis of a body of revolution, in the object's own frame.

    Attributes:
        centre: ``float64[3]`` a point on the axis (the surface's centroid) [m].
        direction: ``float64[3]`` unit direction of the axis.
    """

    centre: np.ndarray
    direction: np.ndarray


def surface_samples(mesh: TriangleMesh, count: int = 2000, seed: int = 0) -> np.ndarray:
    """``float64[count, 3]`` points spread uniformly (by area) over the mesh surface."""
    tri = mesh.vertices[mesh.faces]  # [M, 3, 3]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    rng = np.random.default_rng(seed)
    face = rng.choice(len(tri), size=count, p=area / area.sum())
    u, v = rng.random((2, count))
    flip = u + v > 1.0
    u, v = np.where(flip, 1.0 - u, u), np.where(flip, 1.0 - v, v)
    t = tri[face]
    return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])


def ball_centre(mesh: TriangleMesh, tolerance: float = BALL_TOLERANCE) -> np.ndarray | None:
    """The centre ``float64[3]`` of a ball-shaped mesh in its own frame, or None otherwise.

    A mesh is a ball when the distances of its surface points from its bounding-box centre
    spread (max - min) by at most ``tolerance`` times their mean.
    """
    lo, hi = mesh.bounds
    centre = (lo + hi) / 2.0
    radius = np.linalg.norm(surface_samples(mesh) - centre, axis=1)
    mean = float(radius.mean())
    if mean <= 0.0 or (radius.max() - radius.min()) > tolerance * mean:
        return None
    return centre


def _turn(points: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """``points`` turned by ``angle`` [rad] about the unit ``axis`` through the origin."""
    c, s = np.cos(angle), np.sin(angle)
    return points * c + np.cross(axis, points) * s + np.outer(points @ axis, axis) * (1 - c)


def _surface_moments(mesh: TriangleMesh) -> tuple[np.ndarray, np.ndarray]:
    """Exact centroid ``float64[3]`` and covariance ``float64[3, 3]`` of the mesh surface."""
    tri = mesh.vertices[mesh.faces]  # [M, 3, 3]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    total = area.sum()
    corner_sum = tri.sum(axis=1)  # [M, 3]
    centre = (area[:, None] * corner_sum).sum(axis=0) / (3.0 * total)
    # integral of x x^T over a triangle: A / 12 * (sum_i v_i v_i^T + s s^T), s = sum_i v_i
    second = (np.einsum("m,mij,mik->jk", area, tri, tri)
              + np.einsum("m,mj,mk->jk", area, corner_sum, corner_sum)) / (12.0 * total)
    return centre, second - np.outer(centre, centre)


def revolution_axis(mesh: TriangleMesh, tolerance: float = REVOLUTION_TOLERANCE
                    ) -> RevolutionAxis | None:
    """The axis about which ``mesh`` is a body of revolution, or None (also for a ball, whose
    every axis is one: see :func:`ball_centre`).

    The candidates are the principal axes of the surface through its centroid; one is the
    axis when the surface, turned about it by several angles, stays on itself: turned sample
    points lie no farther from a dense sample of the surface than ``tolerance`` times as far
    as unturned ones do (99th percentiles).
    """
    from scipy.spatial import cKDTree

    if ball_centre(mesh) is not None:
        return None
    centre, covariance = _surface_moments(mesh)
    _, vectors = np.linalg.eigh(covariance)
    tree = cKDTree(surface_samples(mesh, 20000, seed=1) - centre)
    probe = surface_samples(mesh, 2000, seed=2) - centre
    spacing = float(np.percentile(tree.query(surface_samples(mesh, 2000, seed=3) - centre)[0],
                                  99))
    for k in range(3):
        axis = vectors[:, k] / np.linalg.norm(vectors[:, k])
        if all(np.percentile(tree.query(_turn(probe, axis, angle))[0], 99)
               <= tolerance * spacing for angle in _TEST_TURNS):
            return RevolutionAxis(centre=centre, direction=axis)
    return None
