"""Convex-hull geometry in the plane: how far a point lies inside a support polygon.

Shared by the stability test on the heightmap (:mod:`planner.feasibility`) and the resting
poses of an object (:mod:`planner.rests`). Pure numpy.
"""

from __future__ import annotations

import numpy as np


def hull_margin(points: np.ndarray) -> float:
    """Signed distance from the origin to the boundary of the convex hull of ``points``.

    Positive inside, negative outside; ``-inf`` for a hull without area (fewer than three
    non-collinear points), where no centre of mass can be strictly supported.

    Args:
        points: ``[k, 2]`` points, any order.
    """
    pts = sorted(set(map(tuple, np.asarray(points, dtype=float).tolist())))
    if len(pts) < 3:
        return -np.inf

    def cross(o, a, b) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list = []
    upper: list = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    hull = lower[:-1] + upper[:-1]  # counter-clockwise
    if len(hull) < 3:
        return -np.inf
    margin = np.inf
    for a, b in zip(hull, hull[1:] + hull[:1], strict=True):
        length = np.hypot(b[0] - a[0], b[1] - a[1])
        margin = min(margin, cross(a, b, (0.0, 0.0)) / length)
    return float(margin)
