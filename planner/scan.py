"""Depth image -> container heightmap, for simulated and real top-down cameras alike.

Pure numpy: a real cell hands its camera frames to the same function as the MuJoCo twin.
Camera convention (OpenGL / MuJoCo): the camera looks along its -z axis, x to the right of
the image, y up; pixel (0, 0) is the top-left corner of the image.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from planner.container import ContainerSpec
from planner.denoise import RobustHeights
from planner.depth import DepthFrame, ImagePoints
from planner.errors import InvalidInputError
from planner.surface import surface_crossings
from planner.visibility import fill_unobserved, past_by, visibility_bound


@dataclass(frozen=True)
class ScanResult:
    """A heightmap made from the depth images of one or more cameras.

    Attributes:
        heightmap: ``float32[nx, ny]`` top surface in the container frame in [m].
        observed: ``bool[nx, ny]`` cells that received at least one depth point or surface
            crossing.
        valid_fraction: share of pixels with a finite, positive depth (the lowest of the
            frames).
    """

    heightmap: np.ndarray
    observed: np.ndarray
    valid_fraction: float


def heightmap_from_depth(depth: np.ndarray, intrinsics: np.ndarray, T_container_camera: np.ndarray,
                         container: ContainerSpec, min_valid_fraction: float = 0.5,
                         points: ImagePoints | None = None, cell_margin: float = 0.0,
                         interpolate: bool = True,
                         robust: RobustHeights | None = None) -> ScanResult:
    """Builds the container heightmap from one top-down depth image
    (:func:`heightmap_from_frames` with one frame; ``points``: its :func:`image_points`)."""
    frame = DepthFrame(np.asarray(depth), np.asarray(intrinsics), np.asarray(T_container_camera))
    return heightmap_from_frames([frame], container, min_valid_fraction,
                                 None if points is None else [points], cell_margin, interpolate,
                                 robust)


def heightmap_from_frames(frames: Sequence[DepthFrame], container: ContainerSpec,
                          min_valid_fraction: float = 0.5,
                          points: Sequence[ImagePoints] | None = None, cell_margin: float = 0.0,
                          interpolate: bool = True,
                          robust: RobustHeights | None = None) -> ScanResult:
    """Builds the container heightmap from the depth images of one or more cameras.

    Each cell takes the highest point of the scanned surface over it (conservative: what the
    gripper must clear), over all cameras: the highest pixel inside it and, with
    ``interpolate``, where the surface between two neighbouring pixels crosses its sides
    (:func:`planner.surface.surface_crossings`), so a steep surface rising out of the cell
    counts up to the cell's side, not only up to the last pixel inside. Points on the walls'
    inner faces and outside the container are dropped.
    With a ``cell_margin``, points in the band that wide along a cell's border count only
    for a cell no point lands farther inside: an edge reaching a few millimetres into a cell
    does not raise the whole cell. That is for callers that check the last millimetres
    against the points themselves (the twin's nudge), not for clearance planning on the
    heightmap alone.
    A cell no point reached takes the highest point of its column hidden behind something
    every camera saw (:func:`planner.visibility.visibility_bound`): below the occluding rays
    anything may be there, above them a camera saw free space. Where the column meets
    invalid pixels there is no evidence either way, and the cell also takes the highest of
    its observed neighbours.
    With ``robust`` (noisy frames of a real camera, cleaned by
    :func:`planner.denoise.clean_depth`), each cell takes a quantile of the top surface of
    its points and crossings, outliers above it dropped, instead of the highest
    (:class:`planner.denoise.RobustHeights`).

    Args:
        frames: one depth frame per camera, each with its intrinsics and pose.
        container: the container.
        min_valid_fraction: a frame with fewer valid pixels than this is an error.
        points: the frames' :func:`image_points`, when the caller already made them.
        cell_margin: width [m] of the border band, in [0, cell / 4].
        interpolate: also count the surface between pixels at the cell sides.
        robust: per-cell heights robust to noise (default: the highest point).

    Raises:
        InvalidInputError: no frame, wrong shapes, a non-rigid pose, too few valid depth
            pixels, a margin out of range, or ``robust`` not a :class:`RobustHeights`.
    """
    if len(frames) == 0:
        raise InvalidInputError("a scan needs at least one depth frame")
    if points is not None and len(points) != len(frames):
        raise InvalidInputError(f"{len(points)} point sets for {len(frames)} depth frames")
    if not 0.0 <= cell_margin <= container.cell_xy / 4:  # NaN fails too
        raise InvalidInputError(f"cell_margin must be in [0, {container.cell_xy / 4:g}] m, got "
                                f"{cell_margin!r}")
    if robust is not None and not isinstance(robust, RobustHeights):
        raise InvalidInputError(f"robust must be a RobustHeights or None, got {robust!r}")
    frames = [DepthFrame(np.asarray(f.depth), np.asarray(f.intrinsics, dtype=float),
                         np.asarray(f.T_container_camera, dtype=float)) for f in frames]
    fractions = [_checked(frame, min_valid_fraction, k, len(frames))
                 for k, frame in enumerate(frames)]
    if points is None:
        points = [frame.image_points(container) for frame in frames]
    x, y, z = np.concatenate([p.cloud for p in points]).T
    ix = np.minimum((x / container.cell_xy).astype(np.int64), container.nx - 1)
    iy = np.minimum((y / container.cell_xy).astype(np.int64), container.ny - 1)
    heights = np.full(container.grid_shape, -np.inf)
    if robust is None:
        np.maximum.at(heights, (ix, iy), z)
    if interpolate:
        crossings, cx, cy = _crossings(points, frames, container)
        if robust is None:
            np.maximum.at(heights, (cx, cy), crossings[:, 2])
    if interpolate and (robust is not None or cell_margin > 0):
        x, y, z = np.concatenate([np.stack([x, y, z], axis=1), crossings]).T
        ix, iy = np.concatenate([ix, cx]), np.concatenate([iy, cy])
    if robust is not None:
        heights = robust.heights(ix, iy, z, container.grid_shape)
    observed = np.isfinite(heights)
    if cell_margin > 0:
        heights = _trimmed(heights, x, y, z, ix, iy, container.cell_xy, cell_margin, robust)

    if not observed.all():
        bound, unknown = visibility_bound(frames, container, ~observed)
        neighbours = fill_unobserved(heights, observed)
        heights = np.where(observed, heights, np.where(unknown, np.maximum(bound, neighbours),
                                                       bound))
    heightmap = np.clip(heights, 0.0, container.height).astype(np.float32)
    return ScanResult(heightmap=heightmap, observed=observed, valid_fraction=min(fractions))


def _crossings(points: Sequence[ImagePoints], frames: Sequence[DepthFrame],
               container: ContainerSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every frame's surface crossings (:func:`planner.surface.surface_crossings`) without
    those another camera saw past: there the segment between the two pixels cut a corner
    through the air (the foot of a wall seen at a slant). "Past" means by more than a z
    cell plus what that camera's nearest pixel already sees past the nearer of the two
    pixels' own points, which are on the surface: on a steep surface, a pixel centre off
    the crossing's ray sees a depth that much off.

    Returns:
        ``float64[2M, 3]`` the crossings [m], each once per cell it counts for, and
        ``int64[2M]`` those cells' ``ix``, ``iy``.
    """
    found, cells_x, cells_y = [], [], []
    for k, p in enumerate(points):
        crossings = surface_crossings(p, container)
        keep = np.ones(len(crossings.points), dtype=bool)
        for j, other in enumerate(frames):
            if j != k:
                off = np.minimum(past_by(crossings.ends[:, 0], other),
                                 past_by(crossings.ends[:, 1], other))
                keep &= past_by(crossings.points, other) <= container.cell_z + off
        kept = crossings.subset(keep)
        found.append(np.repeat(kept.points, 2, axis=0))
        cells_x.append(kept.ix.reshape(-1))
        cells_y.append(kept.iy.reshape(-1))
    return np.concatenate(found), np.concatenate(cells_x), np.concatenate(cells_y)


def _checked(frame: DepthFrame, min_valid_fraction: float, index: int, count: int) -> float:
    """The frame's (arrays') share of valid pixels; raises :class:`InvalidInputError` on a
    malformed frame or one with fewer valid pixels than ``min_valid_fraction``."""
    name = "depth image" if count == 1 else f"depth image {index}"
    depth = frame.depth
    if depth.ndim != 2 or min(depth.shape) < 2:
        raise InvalidInputError(f"{name} must be a 2-D array, got shape {depth.shape}")
    if frame.intrinsics.shape != (3, 3) or frame.T_container_camera.shape != (4, 4):
        raise InvalidInputError(f"{name}: intrinsics must be 3x3 and T_container_camera 4x4")
    rotation = frame.T_container_camera[:3, :3]
    if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6):
        raise InvalidInputError(f"{name}: T_container_camera does not hold a rotation")
    fraction = float((np.isfinite(depth) & (depth > 0)).mean())
    if fraction < min_valid_fraction:
        raise InvalidInputError(
            f"{name} has only {fraction:.0%} valid pixels (NaN, inf or <= 0 elsewhere); "
            f"at least {min_valid_fraction:.0%} are needed"
        )
    return fraction


def _trimmed(heights: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray, ix: np.ndarray,
             iy: np.ndarray, cell: float, margin: float,
             robust: RobustHeights | None = None) -> np.ndarray:
    """Per cell the highest point (``robust``: the robust height of the points) at least
    ``margin`` inside its border; ``heights`` (of all its points) where no point is that far
    inside."""
    fx, fy = x / cell - ix, y / cell - iy
    band = margin / cell
    inner = (fx >= band) & (fx <= 1.0 - band) & (fy >= band) & (fy <= 1.0 - band)
    if robust is None:
        trimmed = np.full(heights.shape, -np.inf)
        np.maximum.at(trimmed, (ix[inner], iy[inner]), z[inner])
    else:
        trimmed = robust.heights(ix[inner], iy[inner], z[inner], heights.shape)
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
