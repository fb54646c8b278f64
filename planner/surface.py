"""The scanned surface between pixels: where it crosses the sides of the heightmap's cells."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.container import ContainerSpec
from planner.depth import ImagePoints

SURFACE_MIN_ANGLE_DEG = 5.0
"""Two neighbouring pixels whose joining segment lies within this angle [deg] of the viewing
ray see two different surfaces (a depth edge), not one (:func:`surface_crossings`). From a
camera looking almost straight down (the twin's, rays within 4.5 deg of vertical) that also
leaves vertical faces unjoined: their pixels share one x, y, so they seldom straddle a cell
side, and the face's top edge counts through the pixels on top."""

STEP_SLOPE_RATIO = 3.0
STEP_MIN_SLOPE = 0.5
"""A segment steeper than ``STEP_SLOPE_RATIO`` times both its neighbours along the image
line, plus ``STEP_MIN_SLOPE`` (rise over run), is a step between two surfaces (flat, steep,
flat), however low, not a flank."""


@dataclass(frozen=True)
class Crossings:
    """Points where the scanned surface crosses cell sides.

    Attributes:
        points: ``float64[M, 3]`` the crossing points [m] (container frame).
        ends: ``float64[M, 2, 3]`` the two pixels' points each lies between [m].
        ix: ``int64[M, 2]`` x index of the two cells each counts for (one on either side).
        iy: ``int64[M, 2]`` their y index.
    """

    points: np.ndarray
    ends: np.ndarray
    ix: np.ndarray
    iy: np.ndarray

    def subset(self, keep: np.ndarray) -> Crossings:
        """The crossings where ``keep`` (``bool[M]``) holds."""
        return Crossings(self.points[keep], self.ends[keep], self.ix[keep], self.iy[keep])


def surface_crossings(points: ImagePoints, container: ContainerSpec) -> Crossings:
    """Where the surface between two neighbouring pixels crosses a cell side.

    Pixels sample the surface 0.75-2 mm apart; on a steep surface a cell's highest point, on
    its side, can lie several millimetres above the nearest pixel inside the cell. Between
    two neighbouring pixels (along image rows and columns) that lie in different cells, the
    surface is taken as the straight segment joining them, and its point on the cell side
    counts for the cells on both sides. Not joined: pixels whose segment runs within
    :data:`SURFACE_MIN_ANGLE_DEG` of the viewing ray (a depth edge: the camera looks past
    one surface onto another), and a segment much steeper than its neighbours on the same
    image line (a step, see :data:`STEP_SLOPE_RATIO`). Pixels more than a cell apart are
    not joined either.

    Returns:
        the crossings, each with the two cells it counts for.
    """
    cell, counts = container.cell_xy, (container.nx, container.ny)
    found: list[np.ndarray] = []
    ends: list[np.ndarray] = []
    cells: list[np.ndarray] = []  # [M, 2 sides, 2 (ix, iy)]
    for grid, inside in ((points.grid, points.inside),
                         (points.grid.transpose(1, 0, 2), points.inside.T)):
        p, d = _joined_segments(grid, inside, points.camera_origin)
        for axis in (0, 1):
            side = np.floor(p[:, axis] / cell)
            other_side = np.floor((p[:, axis] + d[:, axis]) / cell)
            crosses = np.abs(other_side - side) == 1
            upper = np.maximum(side, other_side)[crosses]
            s = (upper * cell - p[crosses, axis]) / d[crosses, axis]
            crossing = p[crosses] + s[:, None] * d[crosses]
            across_index = np.clip(np.floor(crossing[:, 1 - axis] / cell), 0,
                                   counts[1 - axis] - 1).astype(np.int64)
            along_index = np.clip(np.stack([upper - 1, upper], axis=1), 0,
                                  counts[axis] - 1).astype(np.int64)
            pair = np.empty((len(crossing), 2, 2), dtype=np.int64)
            pair[:, :, axis] = along_index
            pair[:, :, 1 - axis] = across_index[:, None]
            found.append(crossing)
            ends.append(np.stack([p[crosses], p[crosses] + d[crosses]], axis=1))
            cells.append(pair)
    both = np.concatenate(cells)
    return Crossings(np.concatenate(found), np.concatenate(ends), both[..., 0], both[..., 1])


def _joined_segments(grid: np.ndarray, inside: np.ndarray, camera_origin: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Start points and vectors ``[M, 3]`` of the segments joining each pixel to the next one
    along the image's rows of ``grid`` (``[H, W, 3]``) that lie on one surface."""
    a, b = grid[:, :-1], grid[:, 1:]
    usable = inside[:, :-1] & inside[:, 1:]
    d = b - a
    with np.errstate(invalid="ignore", divide="ignore"):
        ray = 0.5 * (a + b) - camera_origin
        ray /= np.linalg.norm(ray, axis=-1, keepdims=True)
        length = np.linalg.norm(d, axis=-1)
        along = np.abs(np.einsum("...i,...i->...", d, ray))
        across = np.sqrt(np.maximum(length ** 2 - along ** 2, 0.0))
        slope = np.where(usable, np.abs(d[..., 2]) / np.linalg.norm(d[..., :2], axis=-1),
                         np.nan)
    neighbours = np.full(slope.shape, np.nan)
    neighbours[:, 1:] = slope[:, :-1]
    neighbours[:, :-1] = np.fmax(neighbours[:, :-1], slope[:, 1:])
    with np.errstate(invalid="ignore"):
        step = slope > STEP_SLOPE_RATIO * np.nan_to_num(neighbours) + STEP_MIN_SLOPE
        joined = usable & (across >= np.sin(np.radians(SURFACE_MIN_ANGLE_DEG)) * length) & ~step
    return a[joined], d[joined]
