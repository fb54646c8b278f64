"""A real camera's frames -> the container heightmap, in the planner's conventions.

The job gives the camera pose as ROS does (optical frame: z forward, x right, y down; pixel
centres at integer coordinates) and the container pose, both in the robot base frame; its
frames are already undistorted (:meth:`realcell.camera_info.CameraInfo.undistort_depth`).
:func:`scan_frames` turns the poses into the planner's camera
convention (:func:`realcell.poses.gl_from_optical`, :meth:`realcell.camera_info.CameraInfo.
planner_intrinsics`), checks that the camera sees the whole container and scans the frames
with :func:`planner.scan.heightmap_from_frames`, after removing flying pixels and speckles
(:func:`planner.denoise.clean_depth`) and with per-cell heights robust to noise.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from planner.container import ContainerSpec
from planner.denoise import RobustHeights, clean_depth
from planner.depth import DepthFrame
from planner.scan import ScanResult, heightmap_from_frames
from realcell.calibrate import CalibrationError, refine_container_pose
from realcell.camera_info import CameraInfo
from realcell.errors import JobError
from realcell.poses import gl_from_optical, invert

MIN_VALID_FRACTION = 0.2
"""A real frame needs at least this share of valid pixels (shadows take up to a third)."""
REAL_HEIGHTS = RobustHeights()
"""Per-cell heights of a real camera's noisy points (:class:`planner.denoise.RobustHeights`)."""
REAL_INTERPOLATE = True
"""Whether :func:`scan_frames` counts the surface between pixels at the cells' sides. With
the robust heights it measured better on noisy D435-like frames (``python -m
benchmarks.noisy_scan --seeds 4 --max-objects 20 --every 5``, 16 scans: 96.78 % of the
observed cells within 5 mm, worst scan 94.93 %, p95 2.98 mm; without: 96.05 %, 92.76 %,
4.22 mm)."""


@dataclass(frozen=True)
class RealScan:
    """What the real frames show.

    Attributes:
        result: heightmap and observed cells in the container frame.
        cloud: ``float64[N, 3]`` every frame's points inside the container [m] (container
            frame).
        T_container_camera: 4x4 pose of the camera (planner convention) in the container
            frame, as used.
        frames: the frames as the planner scanned them.
    """

    result: ScanResult
    cloud: np.ndarray = field(repr=False)
    T_container_camera: np.ndarray = field(repr=False)
    frames: tuple[DepthFrame, ...] = field(repr=False)
    pose_fit: dict = field(default_factory=dict)

    def record(self) -> dict:
        """JSON-ready summary: observed share, valid pixels, the pose correction."""
        return {"observed_share": float(self.result.observed.mean()),
                "valid_fraction": float(self.result.valid_fraction),
                "frames": len(self.frames), "pose_refinement": self.pose_fit}


def check_container_in_view(info: CameraInfo, T_optical_container: np.ndarray,
                            container: ContainerSpec, source: str = "job") -> None:
    """Raises :class:`JobError` (field ``container.pose``) unless every corner of the
    container's floor and rim projects into the image in front of the camera."""
    corners = np.array([[x, y, z, 1.0] for x in (0.0, container.width)
                        for y in (0.0, container.depth) for z in (0.0, container.height)])
    in_optical = (T_optical_container @ corners.T).T[:, :3]
    for corner, point in zip(corners[:, :3], in_optical, strict=True):
        where = f"({corner[0]:g}, {corner[1]:g}, {corner[2]:g})"
        if point[2] <= 0.05:
            raise JobError(source, "container.pose", f"the camera does not see the container: "
                           f"its corner {where} m is behind the camera")
        u, v = info.project(point.reshape(1, 3))[0]
        if not (-0.5 <= u <= info.width - 0.5 and -0.5 <= v <= info.height - 0.5):
            raise JobError(source, "container.pose", f"the camera does not see the container: "
                           f"its corner {where} m projects to pixel ({u:.0f}, {v:.0f}), outside "
                           f"the {info.width}x{info.height} image")


def scan_frames(frames: Sequence[np.ndarray], info: CameraInfo, T_base_optical: np.ndarray,
                T_base_container: np.ndarray, container: ContainerSpec,
                source: str = "job", refine: bool = True,
                container_size: tuple[float, float, float] | None = None,
                interpolate: bool = REAL_INTERPOLATE) -> RealScan:
    """Scans a real camera's frames into the container heightmap.

    Args:
        frames: undistorted depth images ``[height, width]`` in [m], NaN where missing.
        info: the camera's intrinsics and lens model.
        T_base_optical: 4x4 pose of the camera's optical frame in the robot base frame.
        T_base_container: 4x4 pose of the container frame in the robot base frame.
        container: the container's inner size and grid.
        source: the job's name for error messages.
        refine: correct the camera pose with the container the frames show
            (:func:`realcell.calibrate.refine_container_pose`: its rim and walls); a frame
            where they cannot be fitted keeps the given pose (the record says why).
        container_size: the container's real inner size [m] (default ``container``'s; the
            planner's grid may be a little smaller).
        interpolate: count the surface between neighbouring pixels where it crosses a
            cell's sides (:func:`planner.scan.heightmap_from_frames`); default
            :data:`REAL_INTERPOLATE`.

    Raises:
        JobError: the camera does not see the whole container, or a frame has too few
            valid pixels.
    """
    T_container_optical = invert(T_base_container) @ np.asarray(T_base_optical, dtype=float)
    check_container_in_view(info, invert(T_container_optical), container, source)
    T_container_camera = gl_from_optical(T_container_optical)
    intrinsics = info.planner_intrinsics()
    scanned = []
    for k, depth in enumerate(frames):
        depth = clean_depth(np.asarray(depth, dtype=np.float32))
        valid = float((np.isfinite(depth) & (depth > 0)).mean())
        if valid < MIN_VALID_FRACTION:
            raise JobError(source, f"frames.{k}", f"only {valid:.0%} of the pixels are valid; "
                           f"at least {MIN_VALID_FRACTION:.0%} are needed")
        scanned.append(DepthFrame(np.nan_to_num(depth, nan=0.0), intrinsics, T_container_camera))
    pose_fit: dict = {"used": False}
    if refine:
        size = container_size or (container.width, container.depth, container.height)
        try:
            fit = refine_container_pose(scanned, size, T_container_camera)
        except CalibrationError as exc:
            pose_fit = {"used": False, "why": str(exc)}
        else:
            scanned = fit.applied(scanned)
            T_container_camera = fit.T_container_camera
            pose_fit = {"used": True, "translation_mm": [round(float(v) * 1000, 2)
                                                         for v in fit.translation],
                        "rotation_deg": round(float(fit.rotation_deg), 3),
                        "rms_mm": round(float(fit.rms) * 1000, 2),
                        "features": list(fit.features)}
    points = [frame.image_points(container) for frame in scanned]
    result = heightmap_from_frames(scanned, container, MIN_VALID_FRACTION, points=points,
                                   interpolate=interpolate, robust=REAL_HEIGHTS)
    cloud = np.concatenate([p.cloud for p in points])
    return RealScan(result=result, cloud=cloud, T_container_camera=T_container_camera,
                    frames=tuple(scanned), pose_fit=pose_fit)
