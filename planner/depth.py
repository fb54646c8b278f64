"""Depth frames and their pixels in the container frame.

Camera convention (OpenGL / MuJoCo): the camera looks along its -z axis, x to the right of
the image, y up; pixel (0, 0) is the top-left corner of the image. :mod:`planner.scan`
turns frames into heightmaps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.container import ContainerSpec

_WALL_BAND = 0.0015  # [m] points this close to a wall plane are wall, not contents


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


