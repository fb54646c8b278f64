"""Pure-numpy helpers for simple 2-D polygons: validation, signed area, triangulation.

Used by the mesh generators in :mod:`planner.meshgen` (extrusion caps) and
:mod:`planner.revolution` (revolve profiles).
"""

from __future__ import annotations

import numpy as np

from planner.errors import InvalidInputError

_EPS = 1e-12


def _cross2(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """z of ``(a - o) x (b - o)`` for 2-D points (broadcasts)."""
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (
        b[..., 0] - o[..., 0]
    )


def _segments_cross(p1: np.ndarray, p2: np.ndarray, q1: np.ndarray, q2: np.ndarray) -> bool:
    """True if closed segments p1p2 and q1q2 intersect (touching counts)."""
    d1, d2 = _cross2(q1, q2, p1), _cross2(q1, q2, p2)
    d3, d4 = _cross2(p1, p2, q1), _cross2(p1, p2, q2)
    if d1 * d2 < 0 and d3 * d4 < 0:
        return True

    def on(a: np.ndarray, b: np.ndarray, p: np.ndarray, d: float) -> bool:
        return abs(d) <= _EPS and min(a[0], b[0]) - _EPS <= p[0] <= max(a[0], b[0]) + _EPS and (
            min(a[1], b[1]) - _EPS <= p[1] <= max(a[1], b[1]) + _EPS
        )

    return on(q1, q2, p1, d1) or on(q1, q2, p2, d2) or on(p1, p2, q1, d3) or on(p1, p2, q2, d4)


def check_simple(points: np.ndarray, closed: bool, what: str) -> None:
    """Raises unless no two non-adjacent edges of the polyline touch."""
    n = len(points)
    edges = [(i, i + 1) for i in range(n - 1)] + ([(n - 1, 0)] if closed else [])
    for a in range(len(edges)):
        for b in range(a + 1, len(edges)):
            (i0, i1), (j0, j1) = edges[a], edges[b]
            if len({i0, i1, j0, j1}) < 4:
                continue  # adjacent edges share a vertex
            if _segments_cross(points[i0], points[i1], points[j0], points[j1]):
                raise InvalidInputError(f"{what} intersects itself (edges {a} and {b})")


def polygon_area(polygon_xy: np.ndarray) -> float:
    """Signed area in [m^2] of a closed polygon (positive if counter-clockwise)."""
    p = np.asarray(polygon_xy, dtype=np.float64)
    return 0.5 * float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))


def counter_clockwise(points: np.ndarray, what: str, zero_area: str | None = None) -> np.ndarray:
    """Checks a closed polygon encloses an area and is simple, and turns it counter-clockwise.

    Args:
        points: ``float64[n, 2]`` closed polygon, its last point not repeating the first.
        what: what the polygon is, for the error messages (``"polygon"``).
        zero_area: the error message of a polygon without area; ``"{what} has zero area"``
            when None.

    Returns:
        ``points`` itself if counter-clockwise, else a reversed copy.

    Raises:
        InvalidInputError: the polygon has zero area or intersects itself.
    """
    area = polygon_area(points)
    if abs(area) < 1e-12:
        raise InvalidInputError(zero_area if zero_area is not None else f"{what} has zero area")
    check_simple(points, closed=True, what=what)
    return points if area > 0 else points[::-1].copy()


def clean_polygon(polygon_xy: np.ndarray) -> np.ndarray:
    """Validates a simple polygon and returns it counter-clockwise, ``float64[n, 2]``."""
    p = np.asarray(polygon_xy, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise InvalidInputError(f"polygon must have shape (n, 2), got {p.shape}")
    if not np.isfinite(p).all():
        raise InvalidInputError("polygon contains NaN or inf")
    if len(p) > 1 and np.allclose(p[0], p[-1], atol=1e-12):
        p = p[:-1]  # explicitly closed polygon
    if len(p) < 3:
        raise InvalidInputError(f"polygon needs at least 3 distinct points, got {len(p)}")
    if np.any(np.linalg.norm(p - np.roll(p, -1, axis=0), axis=1) < 1e-9):
        raise InvalidInputError("polygon has repeated consecutive points")
    return counter_clockwise(p, "polygon")


def triangulate_polygon(polygon_xy: np.ndarray) -> np.ndarray:
    """Ear-clipping triangulation of a simple counter-clockwise polygon.

    Args:
        polygon_xy: ``float[n, 2]`` simple polygon, counter-clockwise.

    Returns:
        ``int64[n - 2, 3]`` counter-clockwise triangles indexing the polygon points.
    """
    p = np.asarray(polygon_xy, dtype=np.float64)
    remaining = list(range(len(p)))
    triangles: list[tuple[int, int, int]] = []
    while len(remaining) > 3:
        for k in range(len(remaining)):
            i, j, m = remaining[k - 1], remaining[k], remaining[(k + 1) % len(remaining)]
            if _cross2(p[i], p[j], p[m]) <= _EPS:
                continue  # reflex or flat corner
            others = [r for r in remaining if r not in (i, j, m)]
            q = p[others]
            inside = (
                (_cross2(p[i], p[j], q) >= -_EPS)
                & (_cross2(p[j], p[m], q) >= -_EPS)
                & (_cross2(p[m], p[i], q) >= -_EPS)
            )
            if not inside.any():
                triangles.append((i, j, m))
                remaining.pop(k)
                break
        else:
            raise InvalidInputError("polygon could not be triangulated (degenerate corners?)")
    triangles.append((remaining[0], remaining[1], remaining[2]))
    return np.asarray(triangles, dtype=np.int64)
