"""What one or more depth cameras leave possible in the cells none of them saw.

2.5-D space carving: a cell's column is probed at a few points per z cell; a probe the
camera saw past (a surface behind it) is free space, one behind a surface the camera saw is
hidden, one on an invalid pixel or outside the image is unknown. Several cameras combine:
free if any camera saw past it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from planner.container import ContainerSpec
from planner.depth import DepthFrame

_COLUMN_SAMPLES = np.array([[0.5, 0.5], [0.1, 0.1], [0.1, 0.9], [0.9, 0.1], [0.9, 0.9]])
"""Where in a cell (fractions of the cell) its column is probed for free space."""

UNKNOWN, HIDDEN, FREE = 0, 1, 2
"""States of a probe point, ordered so the best any camera found is the maximum."""


def probe_states(frame: DepthFrame, container: ContainerSpec, cells: np.ndarray) -> np.ndarray:
    """``int8[cells, samples, nz]`` :data:`UNKNOWN`, :data:`HIDDEN` or :data:`FREE` per probe
    of the selected cells' columns, as ``frame``'s camera sees them.

    A probe is hidden when the camera saw a surface more than one z cell in front of it
    along its pixel's ray.
    """
    ix, iy = np.nonzero(cells)
    xy = (np.stack([ix, iy], axis=1)[:, None, :] + _COLUMN_SAMPLES[None]) * container.cell_xy
    z = (np.arange(container.nz) + 0.5) * container.cell_z
    points = np.concatenate([np.broadcast_to(xy[:, :, None, :], (*xy.shape[:2], z.size, 2)),
                             np.broadcast_to(z[None, None, :, None], (*xy.shape[:2], z.size, 1))],
                            axis=-1)  # [cells, samples, nz, 3] in the container frame
    seen, distance = _seen_along_rays(points.reshape(-1, 3), frame)
    seen, distance = seen.reshape(points.shape[:-1]), distance.reshape(points.shape[:-1])
    valid = np.isfinite(seen)
    states = np.full(distance.shape, UNKNOWN, dtype=np.int8)
    states[valid] = np.where(seen[valid] < distance[valid] - container.cell_z, HIDDEN, FREE)
    return states


def past_by(points: np.ndarray, frame: DepthFrame) -> np.ndarray:
    """``float64[N]``: how far [m] behind each of ``points`` (``[N, 3]`` container frame)
    ``frame``'s camera saw a surface along its pixel's ray; 0 where it saw one in front or
    at the point, outside the image, behind the camera or on invalid pixels."""
    seen, distance = _seen_along_rays(points, frame)
    with np.errstate(invalid="ignore"):
        return np.where(np.isfinite(seen), np.maximum(seen - distance, 0.0), 0.0)


def in_view(points: np.ndarray, frame: DepthFrame, tolerance: float) -> np.ndarray:
    """``bool[N]``: nothing ``frame``'s camera saw lies more than ``tolerance`` [m] in front
    of each of ``points`` (``[N, 3]`` container frame): the camera sees the point. False
    for points outside the image, behind the camera or on invalid pixels."""
    seen, distance = _seen_along_rays(points, frame)
    with np.errstate(invalid="ignore"):
        return np.isfinite(seen) & (seen >= distance - tolerance)


def _seen_along_rays(points: np.ndarray, frame: DepthFrame) -> tuple[np.ndarray, np.ndarray]:
    """Per point the depth ``frame`` saw on its pixel (NaN outside the image, behind the
    camera or on an invalid pixel) and the point's own depth along the optical axis [m]."""
    h, w = frame.depth.shape
    k = frame.intrinsics
    rotation, origin = frame.T_container_camera[:3, :3], frame.T_container_camera[:3, 3]
    camera = (points - origin) @ rotation
    distance = -camera[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.floor(camera[:, 0] / distance * k[0, 0] + k[0, 2])
        v = np.floor(k[1, 2] - camera[:, 1] / distance * k[1, 1])
    in_image = (distance > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    u = np.where(in_image, u, 0).astype(np.int64)
    v = np.where(in_image, v, 0).astype(np.int64)
    seen = np.full(len(points), np.nan)
    seen[in_image] = frame.depth[v[in_image], u[in_image]]
    with np.errstate(invalid="ignore"):
        seen[~(seen > 0) | ~np.isfinite(seen)] = np.nan
    return seen, distance


def visibility_bound(frames: Sequence[DepthFrame], container: ContainerSpec,
                     cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Highest height in each selected cell hidden behind a surface every camera saw.

    Below the occluding rays anything may be there, above them a camera saw free space: the
    bound is the top of the highest z cell with a probe no camera saw past.

    Args:
        frames: the depth frames of the scan, one per camera.
        container: the container.
        cells: ``bool[nx, ny]`` the cells to bound.

    Returns:
        ``float64[nx, ny]`` the bound in [m] on the selected cells (0 elsewhere) and
        ``bool[nx, ny]`` the selected cells whose column has probes no camera has a valid
        pixel for (no evidence either way).
    """
    bound = np.zeros(container.grid_shape)
    unknown = np.zeros(container.grid_shape, dtype=bool)
    if not cells.any():
        return bound, unknown
    states = np.max([probe_states(frame, container, cells) for frame in frames], axis=0)
    hidden = (states == HIDDEN).any(axis=1)  # [cells, nz]
    top = np.where(hidden.any(axis=1), container.nz - np.argmax(hidden[:, ::-1], axis=1), 0)
    bound[cells] = top * container.cell_z
    unknown[cells] = (states == UNKNOWN).any(axis=(1, 2))
    return bound, unknown


def fill_unobserved(heights: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """Gives unobserved cells the maximum of their observed 8-neighbours, repeatedly (0 where
    none is observed)."""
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
