"""Depth image -> container heightmap, for simulated and real top-down cameras alike.

Pure numpy: a real cell hands its camera frames to the same function as the MuJoCo twin.
Camera convention (OpenGL / MuJoCo): the camera looks along its -z axis, x to the right of
the image, y up; pixel (0, 0) is the top-left corner of the image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.container import ContainerSpec
from planner.errors import InvalidInputError

_WALL_BAND = 0.0015  # [m] points this close to a wall plane are wall, not contents

SURFACE_MIN_ANGLE_DEG = 5.0
"""Two neighbouring pixels whose joining segment lies within this angle [deg] of the viewing
ray see two different surfaces (a depth edge), not one (:func:`surface_crossings`)."""


@dataclass(frozen=True)
class ScanResult:
    """A heightmap made from one depth image.

    Attributes:
        heightmap: ``float32[nx, ny]`` top surface in the container frame in [m].
        observed: ``bool[nx, ny]`` cells that received at least one depth point.
        valid_fraction: share of pixels with a finite, positive depth.
    """

    heightmap: np.ndarray
    observed: np.ndarray
    valid_fraction: float


@dataclass(frozen=True)
class ImagePoints:
    """Every pixel of a depth frame back-projected into the container frame.

    Attributes:
        grid: ``float64[H, W, 3]`` the pixels' points [m] (NaN rows where depth is invalid).
        inside: ``bool[H, W]`` pixels whose point lies inside the container, off its walls.
        camera_origin: ``float64[3]`` the camera centre [m].
    """

    grid: np.ndarray
    inside: np.ndarray
    camera_origin: np.ndarray

    @property
    def cloud(self) -> np.ndarray:
        """``float64[N, 3]`` the points inside the container [m]."""
        return self.grid[self.inside]


@dataclass(frozen=True)
class DepthFrame:
    """One top-down depth image with its camera model and pose.

    Attributes:
        depth: ``float32[H, W]`` depth along the optical axis [m].
        intrinsics: 3x3 pinhole matrix [px].
        T_container_camera: 4x4 pose of the camera in the container frame.
    """

    depth: np.ndarray
    intrinsics: np.ndarray
    T_container_camera: np.ndarray

    def image_points(self, container: ContainerSpec) -> ImagePoints:
        """The frame's pixels in the container frame (:func:`image_points`)."""
        return image_points(self.depth, self.intrinsics, self.T_container_camera, container)

    def heightmap(self, container: ContainerSpec, points: ImagePoints | None = None,
                  cell_margin: float = 0.0) -> ScanResult:
        """The frame's heightmap on ``container``'s grid (:func:`heightmap_from_depth`;
        ``points``: this frame's :meth:`image_points` when the caller already has them)."""
        return heightmap_from_depth(self.depth, self.intrinsics, self.T_container_camera,
                                    container, points=points, cell_margin=cell_margin)


def backproject(depth: np.ndarray, intrinsics: np.ndarray) -> np.ndarray:
    """Camera-frame points ``[H*W, 3]`` from a depth image (distance along the optical axis).

    Invalid pixels (NaN, inf, zero or negative depth) come out as NaN rows.
    """
    h, w = depth.shape
    fx, fy, cx, cy = intrinsics[0, 0], intrinsics[1, 1], intrinsics[0, 2], intrinsics[1, 2]
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    d = np.where(np.isfinite(depth) & (depth > 0), depth, np.nan).astype(np.float64)
    points = np.stack([(u - cx) / fx * d, -(v - cy) / fy * d, -d], axis=-1)
    return points.reshape(-1, 3)


def image_points(depth: np.ndarray, intrinsics: np.ndarray, T_container_camera: np.ndarray,
                 container: ContainerSpec) -> ImagePoints:
    """Every pixel's point in the container frame, and which lie inside the container (points
    on the walls' inner faces and outside the walls do not)."""
    h, w = depth.shape
    rotation, origin = T_container_camera[:3, :3], T_container_camera[:3, 3]
    grid = (backproject(depth, intrinsics) @ rotation.T + origin).reshape(h, w, 3)
    x, y = grid[..., 0], grid[..., 1]
    with np.errstate(invalid="ignore"):  # NaN compares False: invalid pixels are not inside
        inside = ((x > _WALL_BAND) & (x < container.width - _WALL_BAND) & (y > _WALL_BAND)
                  & (y < container.depth - _WALL_BAND))
    return ImagePoints(grid=grid, inside=inside, camera_origin=np.array(origin, dtype=float))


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
    if not found:
        return np.empty((0, 3)), np.empty(0, np.int64), np.empty(0, np.int64)
    ij = np.concatenate(cells)
    return np.concatenate(found), ij[:, 0], ij[:, 1]


def heightmap_from_depth(depth: np.ndarray, intrinsics: np.ndarray, T_container_camera: np.ndarray,
                         container: ContainerSpec, min_valid_fraction: float = 0.5,
                         points: ImagePoints | None = None, cell_margin: float = 0.0,
                         interpolate: bool = True) -> ScanResult:
    """Builds the container heightmap from one top-down depth image.

    Each cell takes the highest point of the scanned surface over it (conservative: what the
    gripper must clear): the highest pixel inside it and, with ``interpolate``, where the
    surface between two neighbouring pixels crosses its sides (:func:`surface_crossings`), so
    a steep surface rising out of the cell counts up to the cell's side, not only up to the
    last pixel inside. Points on the walls' inner faces and outside the container are dropped.
    With a ``cell_margin``, points in the band that wide along a cell's border count only
    for a cell no point lands farther inside: an edge reaching a few millimetres into a cell
    does not raise the whole cell. That is for callers that check the last millimetres
    against the points themselves (the twin's nudge), not for clearance planning on the
    heightmap alone.
    A cell no point reached takes the highest point of its column hidden behind something
    the camera saw (:func:`visibility_bound`): below the occluding rays anything may be there,
    above them the camera saw free space. Where the column meets invalid pixels there is no
    evidence either way, and the cell also takes the highest of its observed neighbours.

    Args:
        depth: ``[H, W]`` depth along the optical axis in [m].
        intrinsics: 3x3 pinhole matrix in [px].
        T_container_camera: 4x4 pose of the camera in the container frame.
        container: the container.
        min_valid_fraction: fewer valid pixels than this is an error.
        points: the image's :func:`image_points`, when the caller already made them.
        cell_margin: width [m] of the border band, in [0, cell / 4].
        interpolate: also count the surface between pixels at the cell sides.

    Raises:
        InvalidInputError: wrong shapes, a non-rigid pose, too few valid depth pixels, or a
            margin out of range.
    """
    depth = np.asarray(depth)
    if depth.ndim != 2 or min(depth.shape) < 2:
        raise InvalidInputError(f"depth image must be a 2-D array, got shape {depth.shape}")
    if np.asarray(intrinsics).shape != (3, 3) or np.asarray(T_container_camera).shape != (4, 4):
        raise InvalidInputError("intrinsics must be 3x3 and T_container_camera 4x4")
    rotation = T_container_camera[:3, :3]
    if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6):
        raise InvalidInputError("T_container_camera does not hold a rotation")
    if not 0.0 <= cell_margin <= container.cell_xy / 4:  # NaN fails too
        raise InvalidInputError(f"cell_margin must be in [0, {container.cell_xy / 4:g}] m, got "
                                f"{cell_margin!r}")
    valid = np.isfinite(depth) & (depth > 0)
    fraction = float(valid.mean())
    if fraction < min_valid_fraction:
        raise InvalidInputError(
            f"depth image has only {fraction:.0%} valid pixels (NaN, inf or <= 0 elsewhere); "
            f"at least {min_valid_fraction:.0%} are needed"
        )
    if points is None:
        points = image_points(depth, intrinsics, T_container_camera, container)
    x, y, z = points.cloud.T
    ix = np.minimum((x / container.cell_xy).astype(np.int64), container.nx - 1)
    iy = np.minimum((y / container.cell_xy).astype(np.int64), container.ny - 1)
    heights = np.full(container.grid_shape, -np.inf)
    np.maximum.at(heights, (ix, iy), z)
    observed = np.isfinite(heights)
    if interpolate:
        crossings, cx, cy = surface_crossings(points, container)
        np.maximum.at(heights, (cx, cy), crossings[:, 2])
        x, y, z = np.concatenate([np.stack([x, y, z], axis=1), crossings]).T
        ix, iy = np.concatenate([ix, cx]), np.concatenate([iy, cy])
    if cell_margin > 0:
        heights = _trimmed(heights, x, y, z, ix, iy, container.cell_xy, cell_margin)

    if not observed.all():
        bound, unknown = visibility_bound(depth, intrinsics, T_container_camera, container,
                                          ~observed)
        neighbours = _fill_unobserved(heights, observed)
        heights = np.where(observed, heights, np.where(unknown, np.maximum(bound, neighbours),
                                                       bound))
    heightmap = np.clip(heights, 0.0, container.height).astype(np.float32)
    return ScanResult(heightmap=heightmap, observed=observed, valid_fraction=fraction)


def _trimmed(heights: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray, ix: np.ndarray,
             iy: np.ndarray, cell: float, margin: float) -> np.ndarray:
    """Per cell the highest point at least ``margin`` inside its border; ``heights`` (the
    highest of all its points) where no point is that far inside."""
    fx, fy = x / cell - ix, y / cell - iy
    band = margin / cell
    inner = (fx >= band) & (fx <= 1.0 - band) & (fy >= band) & (fy <= 1.0 - band)
    trimmed = np.full(heights.shape, -np.inf)
    np.maximum.at(trimmed, (ix[inner], iy[inner]), z[inner])
    return np.where(np.isfinite(trimmed), trimmed, heights)


def fuse_prediction(scan: ScanResult, predicted: np.ndarray) -> np.ndarray:
    """The scan where the camera saw a cell; elsewhere the planner's prediction, capped by
    what the scan leaves possible there.

    One top-down camera cannot see behind tall objects. What is hidden is almost always what
    the planner put there (``Packer.commit`` predicts it), and the visibility bound of
    :func:`heightmap_from_depth` caps it, so an object that fell into the shadow still shows
    up to the height of the occluding rays.

    Args:
        scan: the latest scan.
        predicted: ``[nx, ny]`` heightmap the planner expects, in [m].

    Returns:
        ``float32[nx, ny]`` fused heightmap in [m].
    """
    predicted = np.asarray(predicted, dtype=np.float32)
    if predicted.shape != scan.heightmap.shape:
        raise InvalidInputError(f"predicted heightmap has shape {predicted.shape}, the scan "
                                f"{scan.heightmap.shape}")
    return np.where(scan.observed, scan.heightmap,
                    np.minimum(scan.heightmap, predicted)).astype(np.float32)


_COLUMN_SAMPLES = np.array([[0.5, 0.5], [0.1, 0.1], [0.1, 0.9], [0.9, 0.1], [0.9, 0.9]])
"""Where in a cell (fractions of the cell) its column is probed for free space."""


def visibility_bound(depth: np.ndarray, intrinsics: np.ndarray, T_container_camera: np.ndarray,
                     container: ContainerSpec, cells: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Highest height in each selected cell hidden behind a surface the camera saw.

    Points of the cell's column (five vertical lines, one per z cell) are projected into the
    image. A point is hidden when the camera saw a surface more than one z cell in front of
    it along its pixel's ray, unknown on an invalid pixel or outside the image, else free.
    The bound is the top of the highest z cell with a hidden point: 2.5-D space carving.

    Args:
        depth: ``[H, W]`` depth along the optical axis in [m].
        intrinsics: 3x3 pinhole matrix in [px].
        T_container_camera: 4x4 pose of the camera in the container frame.
        container: the container.
        cells: ``bool[nx, ny]`` the cells to bound.

    Returns:
        ``float64[nx, ny]`` the bound in [m] on the selected cells (0 elsewhere) and
        ``bool[nx, ny]`` the selected cells whose column has unknown points.
    """
    bound = np.zeros(container.grid_shape)
    unknown = np.zeros(container.grid_shape, dtype=bool)
    ix, iy = np.nonzero(cells)
    if ix.size == 0:
        return bound, unknown
    h, w = depth.shape
    xy = (np.stack([ix, iy], axis=1)[:, None, :] + _COLUMN_SAMPLES[None]) * container.cell_xy
    z = (np.arange(container.nz) + 0.5) * container.cell_z
    points = np.concatenate([np.broadcast_to(xy[:, :, None, :], (*xy.shape[:2], z.size, 2)),
                             np.broadcast_to(z[None, None, :, None], (*xy.shape[:2], z.size, 1))],
                            axis=-1)  # [cells, samples, nz, 3] in the container frame
    rotation, origin = T_container_camera[:3, :3], T_container_camera[:3, 3]
    camera = (points - origin) @ rotation  # container -> camera frame
    distance = -camera[..., 2]  # along the optical axis
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.floor(camera[..., 0] / distance * intrinsics[0, 0] + intrinsics[0, 2])
        v = np.floor(intrinsics[1, 2] - camera[..., 1] / distance * intrinsics[1, 1])
    in_image = (distance > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    seen = np.full(distance.shape, np.nan)
    seen[in_image] = depth[v[in_image].astype(np.int64), u[in_image].astype(np.int64)]
    valid = np.isfinite(seen) & (seen > 0)
    hidden = (valid & (seen < distance - container.cell_z)).any(axis=1)  # [cells, nz]
    top = np.where(hidden.any(axis=1), container.nz - np.argmax(hidden[:, ::-1], axis=1), 0)
    bound[ix, iy] = top * container.cell_z
    unknown[ix, iy] = (~valid).any(axis=(1, 2))
    return bound, unknown


def _fill_unobserved(heights: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """Gives unobserved cells the maximum of their observed 8-neighbours, repeatedly."""
    heights = heights.copy()
    missing = ~observed
    for _ in range(max(heights.shape)):
        if not missing.any():
            break
        padded = np.pad(heights, 1, constant_values=-np.inf)
        windows = np.lib.stride_tricks.sliding_window_view(padded, (3, 3))
        neighbours = windows.max(axis=(2, 3))
        fill = missing & np.isfinite(neighbours)
        if not fill.any():
            break
        heights[fill] = neighbours[fill]
        missing &= ~fill
    heights[~np.isfinite(heights)] = 0.0
    return heights
