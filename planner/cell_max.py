"""Exact highest point of a triangle mesh over each cell of a grid: the analytic heightmap.

z is linear on a triangle, so its maximum over the convex polygon where the triangle meets a
cell lies at one of that polygon's corners: a triangle vertex inside the cell, a triangle
edge crossing a cell side, or a cell corner inside the triangle's projection. Testing those
19 candidates per (triangle, cell) pair gives the exact maximum, vertical faces and slivers
narrower than any ray spacing included. This is the reference a scan is measured against
(:mod:`benchmarks.scan_settled`, ``tests/test_scan_settled.py``).

A mesh is over a cell where it reaches into the cell's interior: a face that only touches a
cell's side (within :data:`SIDE_TOL`), as the side of a box placed flush with the grid does,
is not over the cell beyond. That is the planner's convention (:mod:`planner.rasterize`
gives an object the cells whose open interior it overlaps, so two objects can stand flush
on either side of a cell side) and the box scenes' (:func:`twin.box_scene.box_heightmap`).
"""

from __future__ import annotations

import numpy as np

from planner.rasterize import box_pairs, pair_chunks

_TOL = 1e-12  # [m] a point this close to a cell side counts as on it
SIDE_TOL = 1e-6
"""[m] a face this close to a cell side only touches the cell: the cells are shrunk by it
(far below any pixel spacing; settled poses and meshes carry float error)."""


def cell_max_heights(vertices: np.ndarray, faces: np.ndarray, size: tuple[int, int],
                     cell: float, margin: float = 0.0) -> np.ndarray:
    """Highest point of the mesh over each cell of a ``size`` grid of ``cell`` [m] (its
    interior: shrunk by :data:`SIDE_TOL`; with ``margin`` [m], shrunk by that much more on
    every side).

    Args:
        vertices: ``[N, 3]`` in the grid frame (cell (0, 0) spans ``[0, cell]^2``) [m].
        faces: ``[M, 3]`` triangle indices.
        size: cells along x and y.
        cell: cell size [m].
        margin: border band left out of every cell [m], below ``cell / 2``.

    Returns:
        ``float64[size]`` heights [m]; ``-inf`` where no part of the mesh is over the cell.
        Parts of the mesh outside the grid are ignored.
    """
    return cell_max_points(vertices, faces, size, cell, margin)[0]


def cell_max_points(vertices: np.ndarray, faces: np.ndarray, size: tuple[int, int],
                    cell: float, margin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """:func:`cell_max_heights` and where each cell's highest point is.

    Returns:
        ``float64[size]`` heights [m] (``-inf`` where the mesh is not over the cell) and
        ``float64[*size, 3]`` the highest points [m] (NaN there).
    """
    top = np.full(size[0] * size[1], -np.inf)
    where = np.full((size[0] * size[1], 3), np.nan)
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    lo = np.floor((tri[:, :, :2].min(axis=1) - _TOL) / cell).astype(np.int64)
    hi = np.floor((tri[:, :, :2].max(axis=1) + _TOL) / cell).astype(np.int64)
    lo, hi = np.maximum(lo, 0), np.minimum(hi, np.array(size) - 1)
    inset = margin + SIDE_TOL
    counts = np.maximum(hi - lo + 1, 0).prod(axis=1)
    for part in pair_chunks(counts):
        item, i, j = box_pairs(lo[part], hi[part])
        if item.size:
            points = _max_over_cells(tri[part][item], i * cell + inset, j * cell + inset,
                                     cell - 2.0 * inset)
            index = i * size[1] + j
            order = np.argsort(points[:, 2], kind="stable")
            index, points = index[order], points[order]
            cells, last = np.unique(index[::-1], return_index=True)  # each cell's highest
            points = points[len(index) - 1 - last]
            higher = points[:, 2] > top[cells]
            top[cells[higher]] = points[higher, 2]
            where[cells[higher]] = points[higher]
    return top.reshape(size), where.reshape(*size, 3)


def _max_over_cells(t: np.ndarray, x0: np.ndarray, y0: np.ndarray, cell: float) -> np.ndarray:
    """Per pair, the highest point ``[x, y, z]`` of triangle ``t[k]`` over the cell at
    ``(x0[k], y0[k])`` (z ``-inf`` where they do not meet)."""
    x1, y1 = x0 + cell, y0 + cell
    best = np.full((len(t), 3), np.nan)
    best[:, 2] = -np.inf

    def inside(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return ((x >= x0 - _TOL) & (x <= x1 + _TOL) & (y >= y0 - _TOL) & (y <= y1 + _TOL))

    def keep(ok: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> None:
        better = ok & (z > best[:, 2])
        best[better] = np.stack([x, y, z], axis=1)[better]

    for k in range(3):  # vertices inside the cell
        keep(inside(t[:, k, 0], t[:, k, 1]), t[:, k, 0], t[:, k, 1], t[:, k, 2])
    for k in range(3):  # edges crossing a cell side
        a, b = t[:, k], t[:, (k + 1) % 3]
        d = b - a
        for axis, sides in ((0, (x0, x1)), (1, (y0, y1))):
            for side in sides:
                with np.errstate(divide="ignore", invalid="ignore"):
                    s = (side - a[:, axis]) / d[:, axis]
                    p = a + s[:, None] * d
                p[:, axis] = side
                ok = np.isfinite(s) & (s >= 0.0) & (s <= 1.0) & inside(p[:, 0], p[:, 1])
                keep(ok, p[:, 0], p[:, 1], p[:, 2])
    e1, e2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    det = e1[:, 0] * e2[:, 1] - e2[:, 0] * e1[:, 1]
    proper = np.abs(det) > 1e-18  # vertical triangles: their edges gave every candidate
    safe = np.where(proper, det, 1.0)
    for cx, cy in ((x0, y0), (x0, y1), (x1, y0), (x1, y1)):  # cell corners in the triangle
        px, py = cx - t[:, 0, 0], cy - t[:, 0, 1]
        u = (px * e2[:, 1] - e2[:, 0] * py) / safe
        v = (e1[:, 0] * py - px * e1[:, 1]) / safe
        ok = proper & (u >= -1e-9) & (v >= -1e-9) & (u + v <= 1.0 + 1e-9)
        keep(ok, cx, cy, t[:, 0, 2] + u * e1[:, 2] + v * e2[:, 2])
    return best
