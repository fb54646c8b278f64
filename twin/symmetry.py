"""Which objects look the same after any rotation (balls), so their tilt is not an error.

A ball that rolls a few degrees in place occupies exactly the space it was planned to occupy;
counting that rotation as a missed placement would punish physics for something the planner
cannot see. The twin therefore measures a ball's placement by its centre alone.
"""

from __future__ import annotations

import numpy as np

from planner.meshgen import TriangleMesh

BALL_TOLERANCE = 0.03
"""Largest spread (max - min) of a ball's surface distances from its centre, over their mean."""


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
