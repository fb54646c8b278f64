"""The scanned surface between pixels: where it crosses the sides of the heightmap's cells."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from planner.container import ContainerSpec

if TYPE_CHECKING:
    from planner.scan import ImagePoints

SURFACE_MIN_ANGLE_DEG = 5.0
"""Two neighbouring pixels whose joining segment lies within this angle [deg] of the viewing
ray see two different surfaces (a depth edge), not one (:func:`surface_crossings`)."""


def surface_crossings(points: ImagePoints, container: ContainerSpec
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where the surface between two neighbouring pixels crosses a cell side.

    Pixels sample the surface ~1.4 mm apart; on a steep surface a cell's highest point, on
    its side, can lie several millimetres above the nearest pixel inside the cell. Between
    two neighbouring pixels (along image rows and columns) that lie in different cells, the
    surface is taken as the straight segment joining them, and its point on the cell side
    counts for the cells on both sides. Pixels whose segment runs within
    :data:`SURFACE_MIN_ANGLE_DEG` of the viewing ray are a depth edge (the camera looks past
    one surface onto another), not joined.

    Returns:
        ``float64[M, 3]`` the crossing points [m] and ``int64[M]`` ``ix``, ``iy`` of the
        cell each counts for (every crossing twice, once per side).
    """
    cell, counts = container.cell_xy, (container.nx, container.ny)
    sin_min = np.sin(np.radians(SURFACE_MIN_ANGLE_DEG))
    found: list[np.ndarray] = []
    cells: list[np.ndarray] = []
    for a, b, usable in ((points.grid[:, :-1], points.grid[:, 1:],
                          points.inside[:, :-1] & points.inside[:, 1:]),
                         (points.grid[:-1], points.grid[1:],
                          points.inside[:-1] & points.inside[1:])):
        p, q = a[usable], b[usable]
        d = q - p
        ray = 0.5 * (p + q) - points.camera_origin
        ray /= np.linalg.norm(ray, axis=1, keepdims=True)
        length = np.linalg.norm(d, axis=1)
        along = np.abs(np.einsum("ij,ij->i", d, ray))
        across = np.sqrt(np.maximum(length ** 2 - along ** 2, 0.0))
        joined = across >= sin_min * length
        p, d = p[joined], d[joined]
        for axis in (0, 1):
            side = np.floor(p[:, axis] / cell)
            other_side = np.floor((p[:, axis] + d[:, axis]) / cell)
            crosses = np.abs(other_side - side) == 1
            upper = np.maximum(side, other_side)[crosses]
            s = (upper * cell - p[crosses, axis]) / d[crosses, axis]
            crossing = p[crosses] + s[:, None] * d[crosses]
            across_index = np.clip(np.floor(crossing[:, 1 - axis] / cell), 0,
                                   counts[1 - axis] - 1).astype(np.int64)
            for index in (upper - 1, upper):
                along_index = np.clip(index, 0, counts[axis] - 1).astype(np.int64)
                found.append(crossing)
                if axis == 0:
                    cells.append(np.stack([along_index, across_index], axis=1))
                else:
                    cells.append(np.stack([across_index, along_index], axis=1))
    ij = np.concatenate(cells)
    return np.concatenate(found), ij[:, 0], ij[:, 1]
