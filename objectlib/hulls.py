"""Convex hulls of point sets: exact, vertex-reduced, and greedily merged parts.

Used by :mod:`objectlib.decompose` (merging the splitters' pieces), :mod:`objectlib.pose`
and the pipeline (one hull per given collision part).
"""

from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import dataclass

import numpy as np

from planner.meshgen import TriangleMesh

__all__ = ["convex_hull", "merge_hulls", "reduced_hull"]


def convex_hull(points: np.ndarray) -> TriangleMesh | None:
    """Convex hull of a point set as an outward-oriented, watertight triangle mesh.

    Args:
        points: ``float[N, 3]`` points in [m].

    Returns:
        The hull, or ``None`` if the points are (nearly) coplanar or too few.
    """
    from scipy.spatial import ConvexHull, QhullError

    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 4 or not np.isfinite(pts).all():
        return None
    try:
        hull = ConvexHull(pts)
    except (QhullError, ValueError):
        return None
    used = np.unique(hull.simplices)
    remap = np.full(len(pts), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    faces = remap[hull.simplices].astype(np.int64)
    vertices = pts[used]
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    outward = np.einsum("ij,ij->i", np.cross(b - a, c - a), hull.equations[:, :3]) < 0
    faces[outward] = faces[outward][:, ::-1]
    return TriangleMesh(vertices, faces)


def _farthest_points(points: np.ndarray, count: int) -> np.ndarray:
    """``count`` of ``points`` picked by farthest-point sampling, starting at the extremes."""
    centre = points.mean(axis=0)
    chosen = [int(np.argmax(np.linalg.norm(points - centre, axis=1)))]
    dist = np.linalg.norm(points - points[chosen[0]], axis=1)
    for _ in range(count - 1):
        k = int(np.argmax(dist))
        chosen.append(k)
        dist = np.minimum(dist, np.linalg.norm(points - points[k], axis=1))
    return points[chosen]


def reduced_hull(points: np.ndarray, max_vertices: int) -> TriangleMesh | None:
    """Convex hull with at most ``max_vertices`` vertices (farthest-point subset).

    The subset's hull lies inside the full hull; it is scaled about its centroid to the full
    hull's volume, so the reduction neither loses nor adds volume.
    """
    hull = convex_hull(points)
    if hull is None or len(hull.vertices) <= max_vertices:
        return hull
    small = convex_hull(_farthest_points(hull.vertices, max_vertices))
    if small is None or not small.volume > 0:
        return hull
    centre = small.centroid
    scale = (hull.volume / small.volume) ** (1.0 / 3.0)
    return TriangleMesh(centre + (small.vertices - centre) * scale, small.faces)


@dataclass(frozen=True, eq=False)
class _Hull:
    """A convex part while merging: its hull vertices, volume and bounding box."""

    points: np.ndarray
    volume: float
    lo: np.ndarray
    hi: np.ndarray


def _hull(points: np.ndarray) -> _Hull | None:
    from scipy.spatial import ConvexHull, QhullError

    try:
        h = ConvexHull(points)
    except (QhullError, ValueError):
        return None
    pts = points[h.vertices]
    return _Hull(pts, float(h.volume), pts.min(axis=0), pts.max(axis=0))


def _offer(queue: list, hulls: dict[int, _Hull], a: int, b: int, gap: float) -> None:
    """Queues the merge of parts ``a`` and ``b`` if their boxes are within ``gap`` [m]."""
    ha, hb = hulls[a], hulls[b]
    if not (np.all(ha.lo <= hb.hi + gap) and np.all(hb.lo <= ha.hi + gap)):
        return
    merged = _hull(np.concatenate([ha.points, hb.points]))
    if merged is not None:
        heapq.heappush(queue, (merged.volume - ha.volume - hb.volume, a, b, merged))


def merge_hulls(parts: list[np.ndarray], max_hulls: int, budget: float) -> list[np.ndarray]:
    """Merges convex parts, the pair whose merged hull adds the least volume first.

    Neighbouring parts (touching bounding boxes) are merged while the total hull volume
    stays within ``budget`` [m^3], and further while more than ``max_hulls`` remain (then
    any two parts, if no neighbours are left).

    Args:
        parts: ``float[N_k, 3]`` point sets [m], each standing for its convex hull.
        max_hulls: most parts returned.
        budget: total hull volume [m^3] voluntary merges may grow to.

    Returns:
        The hull vertices of the remaining parts (degenerate parts dropped).
    """
    hulls = {k: h for k, p in enumerate(parts) if len(p) >= 4 and (h := _hull(p)) is not None}
    if not hulls:
        return []
    scale = max(float(np.max(h.hi - h.lo)) for h in hulls.values())
    total = sum(h.volume for h in hulls.values())
    serial = max(hulls) + 1
    for gap in (1e-6 * scale, math.inf):  # neighbours first, then any pair
        queue: list[tuple[float, int, int, _Hull]] = []
        for a, b in itertools.combinations(list(hulls), 2):
            _offer(queue, hulls, a, b, gap)
        while queue:
            cost, a, b, merged = heapq.heappop(queue)
            if a not in hulls or b not in hulls:
                continue
            if len(hulls) <= max_hulls and total + cost > budget:
                break
            del hulls[a], hulls[b]
            total += cost
            hulls[serial] = merged
            for other in list(hulls)[:-1]:
                _offer(queue, hulls, other, serial, gap)
            serial += 1
        if len(hulls) <= max_hulls:
            break
    return [h.points for h in hulls.values()]
