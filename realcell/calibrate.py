"""The container's pose from the depth frames themselves: its floor, inner walls and rim.

A cell's hand-eye calibration is off by a few millimetres and about a degree; 0.7 m from
the camera a degree is 12 mm, more than a heightmap cell. The container is in every frame,
so the frame can correct the pose: :func:`refine_container_pose` fits the container's
surfaces to the frame's points by robust point-to-plane ICP and returns the corrected
``T_container_camera`` (planner convention, :mod:`planner.scan`: OpenGL camera, looks
along -z, y up). :func:`calibrate_container_pose` finds ``T_base_container`` when the
guess is centimetres and degrees off (``sdfpack calibrate``), from a frame of the empty
tote, or of one whose floor shows in places.

The model (container frame: origin at the inner floor corner, x/y along the walls, z up):
the floor ``z = 0`` inside ``[0, W] x [0, D]``; four inner wall faces rising from the
floor's edges and leaning outwards by the same ``slope`` (a tote's draft; given, or fitted
with the rest), so the opening at the rim is ``W + 2 H tan(slope)`` by
``D + 2 H tan(slope)`` around the floor's centre; and the rim, the top of the walls from
the opening's edge at ``z = H`` outwards (square to the walls, or level). Each point counts
for the surface it is nearest to, with a Tukey weight whose cut-off shrinks to a few noise
sigmas, so objects in the container, the table around it and flying pixels drop out; the
floor may be covered. The rim and the floor
fix the tilt and the height, the walls (and the rim's inner edge, where the walls end) the
yaw and the x, y position: points anywhere on the tall wall faces, not only the rim's edge
pixels, so the fit averages over tens of thousands of points.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from planner.container import ContainerSpec
from planner.depth import DepthFrame, backproject
from planner.errors import InvalidInputError
from realcell.camera_info import CameraInfo
from realcell.poses import gl_from_optical, invert

MAX_TRANSLATION = 0.03  # [m] a refinement that moves the camera more than this is rejected
MAX_ROTATION_DEG = 5.0  # [deg] ... or turns it more than this
CALIBRATE_TRANSLATION = 0.06  # [m] how far off a calibration's guess may be
CALIBRATE_ROTATION_DEG = 12.0  # [deg] ... and how much turned
MIN_POINTS = 500  # points a feature (rim, the walls along x, along y) needs
MAX_CORNER_SD = 0.001  # [m] a fit whose container corners are less certain is degenerate
FEATURES = ("floor", "wall_x0", "wall_x1", "wall_y0", "wall_y1", "rim")
"""The surfaces of the model, in the order of :attr:`PoseFit.points`."""

RIM_SHAPES = ("square", "level")
"""The rim's top face: square to the leaning walls, or level."""

_CUT_START = 0.03  # [m] the first Tukey cut-off (a degree at 0.7 m is 12 mm)
_CUT_MIN = 0.003  # [m] the smallest cut-off
_REGION = 0.08  # [m] points farther than this outside the container's box are dropped
_RIM_REACH = 0.05  # [m] rim points lie at most this far outside the opening
_ITERATIONS = 60
_RIM = 5


ContainerSize = ContainerSpec | Sequence[float]
"""A container's inner size: a :class:`ContainerSpec` or ``(W, D, H)`` [m]."""


class CalibrationError(InvalidInputError):
    """The frames do not determine the container's pose (one line naming what is missing)."""

    def __init__(self, problem: str) -> None:
        self.problem = problem
        super().__init__(f"container.pose: {problem}")

    def __reduce__(self) -> tuple[type, tuple[str]]:
        return CalibrationError, (self.problem,)


class FrameLike(Protocol):
    """What :func:`refine_container_pose` reads of a frame (:class:`planner.depth.DepthFrame`)."""

    depth: np.ndarray
    intrinsics: np.ndarray
    T_container_camera: np.ndarray


@dataclass(frozen=True, eq=False)
class PoseFit:
    """A container pose fitted to depth frames.

    Attributes:
        T_container_camera: ``float64[4, 4]`` the corrected camera pose in the container
            frame (planner convention: looks along -z, y up).
        T_container_camera_guess: ``float64[4, 4]`` the pose it started from.
        translation: ``float64[3]`` how far the camera centre moved from the guess, in the
            container frame [m].
        rotation_deg: angle between the guessed and the fitted camera orientation [deg].
        rotation_vector_deg: ``float64[3]`` that rotation as axis times angle in the
            container frame [deg] (x, y: tilt; z: yaw).
        max_shift: the largest distance a corner of the container (floor and rim) moves in
            the camera's view between the guess and the fit [m].
        wall_slope_deg: the walls' outward lean, given or fitted [deg].
        rms: root mean square distance of the inlier points to their surfaces [m].
        residuals: per surface of :data:`FEATURES` the RMS distance of its inliers [m].
        points: per surface the number of inlier points (Tukey weight > 0).
        features: the surfaces with at least 100 inliers, in :data:`FEATURES` order.
        corner_sd: the largest standard deviation of a container corner's position that
            the fit's noise leaves [m] (small unless the geometry is degenerate).
        iterations: ICP iterations run.
    """

    T_container_camera: np.ndarray
    T_container_camera_guess: np.ndarray
    translation: np.ndarray
    rotation_deg: float
    rotation_vector_deg: np.ndarray
    max_shift: float
    wall_slope_deg: float
    rms: float
    residuals: dict[str, float]
    points: dict[str, int]
    features: tuple[str, ...]
    corner_sd: float
    iterations: int

    def applied(self, frames: Sequence[FrameLike]) -> list[DepthFrame]:
        """``frames`` with the fitted pose, for :func:`planner.scan.heightmap_from_frames`."""
        return [DepthFrame(np.asarray(f.depth), np.asarray(f.intrinsics, dtype=float),
                           self.T_container_camera.copy()) for f in frames]


@dataclass(frozen=True, eq=False)
class ContainerCalibration:
    """The container's pose in the robot base frame from the tote's frame.

    Attributes:
        T_base_container: ``float64[4, 4]`` the fitted container pose (inner floor corner).
        T_base_container_guess: ``float64[4, 4]`` the pose it started from.
        translation: ``float64[3]`` how far the container's floor centre moved from the
            guess, in the base frame [m].
        rotation_deg: angle between the guessed and the fitted orientation [deg].
        rotation_vector_deg: ``float64[3]`` that rotation as axis times angle in the base
            frame [deg].
        fit: the camera-side fit (:class:`PoseFit`, guess = the guessed container pose).
    """

    T_base_container: np.ndarray
    T_base_container_guess: np.ndarray
    translation: np.ndarray
    rotation_deg: float
    rotation_vector_deg: np.ndarray
    fit: PoseFit


def refine_container_pose(frames: Sequence[FrameLike], container_size: ContainerSize,
                          T_container_camera: Any = None, wall_slope_deg: float | None = None,
                          *, max_translation: float = MAX_TRANSLATION,
                          max_rotation_deg: float = MAX_ROTATION_DEG,
                          min_points: int = MIN_POINTS, rim: str = "square",
                          max_points: int = 80_000) -> PoseFit:
    """Corrects a camera pose that is a few millimetres and degrees off with the container
    the frames show.

    Args:
        frames: depth frames of one camera at one pose (:class:`planner.depth.DepthFrame`
            or anything with ``depth`` [m], ``intrinsics`` [px, planner convention] and
            ``T_container_camera``); their points are fitted together.
        container_size: inner ``(W, D, H)`` [m] or a :class:`ContainerSpec`.
        T_container_camera: the guessed 4x4 camera pose in the container frame (planner
            convention); default the frames' own (which must then agree).
        wall_slope_deg: the walls' outward lean [deg], or None to fit it (0-30 deg).
        max_translation: a fit that moves the camera centre farther is rejected [m].
        max_rotation_deg: a fit that turns the camera more is rejected [deg].
        min_points: inliers the rim, the walls across x and the walls across y each need.
        max_points: the valid pixels fitted at most (every k-th beyond this).
        rim: the rim's top face: ``"square"`` to the leaning walls (a moulded wall of even
            thickness, the twin's; it falls outwards by the slope) or ``"level"`` (a flat
            flange at ``z = H``). With a 5 deg slope and a 1 cm rim the two differ by
            0.9 mm at the rim's outer edge.

    Returns:
        The fitted pose and its record (:class:`PoseFit`).

    Raises:
        CalibrationError: too few points on the rim or the walls, a degenerate fit, or a
            correction beyond the limits.
        InvalidInputError: malformed frames, size, pose or slope.
    """
    size = _size(container_size)
    guess = _guess_pose(frames, T_container_camera)
    cloud = _camera_points(frames)
    if len(cloud) > max_points:  # every k-th pixel: the fit is as good, and several x faster
        cloud = cloud[:: math.ceil(len(cloud) / max_points)]
    fit = _icp(cloud, guess, size, wall_slope_deg, _rim_shape(rim))
    return _checked(fit, guess, size, max_translation, max_rotation_deg, min_points)


def calibrate_container_pose(frames: Sequence[Any], camera: CameraInfo | np.ndarray,
                             container_size: ContainerSize,
                             T_base_container: Any, T_base_optical: Any,
                             wall_slope_deg: float | None = None, *,
                             max_translation: float = CALIBRATE_TRANSLATION,
                             max_rotation_deg: float = CALIBRATE_ROTATION_DEG,
                             min_points: int = MIN_POINTS, rim: str = "square",
                             seed: int = 0) -> ContainerCalibration:
    """Finds the container's pose in the base frame from frames of the tote, best empty.

    The guess may be centimetres and degrees off: the floor plane levels the container
    (RANSAC among the points the guess puts over the middle of the floor; of its largest
    planes the one with the rim ``H`` above it, so box tops do not count), a Hough search
    for the walls' outline at mid-height gives the yaw and centre, and the ICP of
    :func:`refine_container_pose` finishes. Some of the floor's middle must show (measured:
    30 % of the floor in view was enough).

    Args:
        frames: ``float32[H, W]`` depth images [m] (NaN missing) of one camera, undistorted;
            or frames with a ``depth`` attribute.
        camera: the camera's :class:`CameraInfo` (ROS pixel convention), or a 3x3 pinhole
            matrix in the planner's convention (pixel centres at ``u + 0.5``).
        container_size: inner ``(W, D, H)`` [m] or a :class:`ContainerSpec`.
        T_base_container: the guessed 4x4 container pose in the robot base frame.
        T_base_optical: the 4x4 pose of the camera's ROS optical frame (z forward, x right,
            y down) in the base frame, taken as right.
        wall_slope_deg: the walls' outward lean [deg], or None to fit it.
        max_translation: a fit that moves the container centre farther is rejected [m].
        max_rotation_deg: a fit that turns the container more is rejected [deg].
        min_points: inliers the rim, the walls across x and across y, and the floor need.
        rim: the rim's top face, ``"square"`` or ``"level"`` (:func:`refine_container_pose`).
        seed: seed of the RANSAC sampling.

    Returns:
        The fitted container pose (:class:`ContainerCalibration`).

    Raises:
        CalibrationError: no floor plane, no walls, too few rim or wall points, or a
            correction beyond the limits.
        InvalidInputError: malformed frames, camera, size or poses.
    """
    size = _size(container_size)
    intrinsics = (camera.planner_intrinsics() if isinstance(camera, CameraInfo)
                  else np.asarray(camera, dtype=float))
    T_guess = _rigid(T_base_container, "T_base_container")
    T_base_gl = gl_from_optical(_rigid(T_base_optical, "T_base_optical"))
    guess = invert(T_guess) @ T_base_gl
    depth_frames = [DepthFrame(np.asarray(getattr(f, "depth", f)), intrinsics, guess)
                    for f in frames]
    cloud = _camera_points(depth_frames)
    rng = np.random.default_rng(seed)
    start = _coarse(cloud, guess, size, max_translation, max_rotation_deg, rng)
    fit = _icp(cloud, start, size, wall_slope_deg, _rim_shape(rim))
    fit = _checked(fit, guess, size, math.inf, math.inf, min_points)
    if fit.points["floor"] < min_points:
        raise CalibrationError(f"the floor is not visible in the frame: {fit.points['floor']} "
                               f"points on it, {min_points} needed (is the tote empty?)")
    T_base_fit = T_base_gl @ invert(fit.T_container_camera)
    centre = np.array([size.width / 2, size.depth / 2, 0.0, 1.0])
    moved = (T_base_fit @ centre - T_guess @ centre)[:3]
    turn = T_base_fit[:3, :3] @ T_guess[:3, :3].T
    angle = _angle_deg(turn)
    if np.linalg.norm(moved) > max_translation or angle > max_rotation_deg:
        raise CalibrationError(
            f"the fit moves the container by {np.linalg.norm(moved) * 1e3:.0f} mm and "
            f"{angle:.1f} deg from the guess (at most {max_translation * 1e3:.0f} mm and "
            f"{max_rotation_deg:g} deg): check the guessed container pose")
    return ContainerCalibration(T_base_container=T_base_fit, T_base_container_guess=T_guess,
                                translation=moved, rotation_deg=angle,
                                rotation_vector_deg=np.degrees(_rotation_vector(turn)), fit=fit)


@dataclass(frozen=True)
class _Raw:
    """An unchecked ICP result."""

    T: np.ndarray
    slope: float
    residual: np.ndarray
    weight: np.ndarray
    label: np.ndarray
    covariance: np.ndarray
    iterations: int


def _rim_shape(rim: str) -> str:
    """``rim`` checked against the shapes the model knows."""
    if rim not in RIM_SHAPES:
        raise InvalidInputError(f"rim shape {rim!r} is not known. Available: "
                                f"{', '.join(RIM_SHAPES)}")
    return rim


def _size(container_size: ContainerSize) -> _Size:
    """The inner size from a :class:`ContainerSpec` or ``(W, D, H)`` [m]."""
    if isinstance(container_size, ContainerSpec):
        return _Size(container_size.width, container_size.depth, container_size.height)
    try:
        w, d, h = (float(v) for v in container_size)
    except (TypeError, ValueError):
        raise InvalidInputError(f"container size must be (W, D, H) in metres, got "
                                f"{container_size!r}") from None
    for name, value in (("width", w), ("depth", d), ("height", h)):
        if not (math.isfinite(value) and 0.0 < value <= 10.0):
            raise InvalidInputError(f"container {name} must be in (0, 10] m, got {value!r}")
    return _Size(w, d, h)


@dataclass(frozen=True)
class _Size:
    """Inner size of a container that need not be a whole number of grid cells [m]."""

    width: float
    depth: float
    height: float


def _rigid(T: Any, name: str) -> np.ndarray:
    """A checked 4x4 rigid transform."""
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise InvalidInputError(f"{name} must be a finite 4x4 transform, got shape {T.shape}")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise InvalidInputError(f"{name} does not hold a rotation")
    return T


def _guess_pose(frames: Sequence[FrameLike], T_container_camera: Any) -> np.ndarray:
    """The guessed pose: the argument, or the frames' common pose."""
    if len(frames) == 0:
        raise InvalidInputError("a pose fit needs at least one depth frame")
    if T_container_camera is not None:
        return _rigid(T_container_camera, "T_container_camera")
    poses = [_rigid(f.T_container_camera, f"frame {k}: T_container_camera")
             for k, f in enumerate(frames)]
    if any(not np.allclose(p, poses[0], atol=1e-9) for p in poses[1:]):
        raise InvalidInputError("the frames have different camera poses; fit each camera's "
                                "frames on their own")
    return poses[0]


def _camera_points(frames: Sequence[FrameLike]) -> np.ndarray:
    """``float64[N, 3]`` every valid pixel of every frame in its camera frame [m]."""
    clouds = []
    for k, frame in enumerate(frames):
        depth, K = np.asarray(frame.depth), np.asarray(frame.intrinsics, dtype=float)
        if depth.ndim != 2 or min(depth.shape) < 2 or K.shape != (3, 3):
            raise InvalidInputError(f"frame {k}: depth must be 2-D and intrinsics 3x3, got "
                                    f"shapes {depth.shape} and {K.shape}")
        points = backproject(depth, K)
        clouds.append(points[np.isfinite(points[:, 2])])
    return np.concatenate(clouds)


def _in_frame(cloud: np.ndarray, T: np.ndarray, size: _Size) -> np.ndarray:
    """The cloud in the container frame of camera pose ``T``, cut to the container's box."""
    points = cloud @ T[:3, :3].T + T[:3, 3]
    x, y, z = points.T
    keep = ((x > -_REGION) & (x < size.width + _REGION) & (y > -_REGION)
            & (y < size.depth + _REGION) & (z > -_REGION) & (z < size.height + _REGION))
    return points[keep]


def _model(Q: np.ndarray, size: _Size, slope: float,
           rim: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each point's nearest model surface, its signed distance [m] and the Jacobian row.

    Returns:
        ``label`` (index into :data:`FEATURES`, -1: none near), ``residual`` [m] and
        ``jacobian`` ``[N, 7]`` of the residual by a left rotation (3), translation (3) of
        the points and the slope [rad].
    """
    W, D, H = size.width, size.depth, size.height
    n_points = len(Q)
    x, y, z = Q.T
    c, s = math.cos(slope), math.sin(slope)
    reach = H * math.tan(slope)
    # per wall: the coordinate across it (inwards from its foot) and its gradient
    across = np.stack([x, W - x, y, D - y])
    gradients = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0]])
    candidates = np.full((6, n_points), np.inf)
    inside = (x > 0) & (x < W) & (y > 0) & (y < D)
    candidates[0] = np.where(inside, z, np.inf)
    upright = (z > -0.01) & (z < H + 0.01)
    along_y = upright & (y > -reach) & (y < D + reach)
    along_x = upright & (x > -reach) & (x < W + reach)
    for k, ok in enumerate((along_y, along_y, along_x, along_x)):
        candidates[1 + k] = np.where(ok, c * across[k] + s * z, np.inf)
    nearest = np.argmin(across, axis=0)  # the wall whose rim a point outside is on
    a = across[nearest, np.arange(n_points)]
    outside = c * a + s * H  # < 0 outside the opening at the rim's height
    on_rim = (outside < 0) & (outside > -_RIM_REACH)
    square = rim == "square"  # the walls' top face, square to the leaning wall; or level
    rim_residual = -s * (a + H * math.tan(slope)) + c * (z - H) if square else z - H
    candidates[5] = np.where(on_rim, rim_residual, np.inf)
    label = np.argmin(np.abs(candidates), axis=0)
    residual = candidates[label, np.arange(n_points)]
    found = np.isfinite(residual)
    label = np.where(found, label, -1)
    residual = np.where(found, residual, 0.0)

    normal = np.zeros((n_points, 3))
    normal[:, 2] = 1.0  # floor, and a level rim
    d_slope = np.zeros(n_points)
    for k in range(4):
        on = label == 1 + k
        normal[on] = c * gradients[k] + [0.0, 0.0, s]
        d_slope[on] = -s * across[k][on] + c * z[on]
    if square:
        on = label == _RIM
        normal[on] = -s * gradients[nearest[on]] + [0.0, 0.0, c]
        d_slope[on] = (-a[on] - H * math.tan(slope) - s * H / c**2 - s * (z[on] - H))
    jacobian = np.column_stack([np.cross(Q, normal), normal, d_slope])
    return label, residual, jacobian


def _icp(cloud: np.ndarray, guess: np.ndarray, size: _Size, wall_slope_deg: float | None,
         rim: str) -> _Raw:
    """Robust point-to-plane ICP (Gauss-Newton, Tukey weights) of the container model to
    the camera-frame points ``cloud`` from camera pose ``guess``; the cut-off shrinks from
    3 cm by 30 % an iteration, and to 4.685 robust sigmas, until the steps vanish."""
    free_slope = wall_slope_deg is None
    if not free_slope and not 0.0 <= wall_slope_deg <= 30.0:  # type: ignore[operator]
        raise InvalidInputError(f"wall slope must be in [0, 30] deg, got {wall_slope_deg!r}")
    slope = 0.0 if free_slope else math.radians(wall_slope_deg)  # type: ignore[arg-type]
    cut = _CUT_START
    points = _in_frame(cloud, guess, size)
    if len(points) < 7:
        raise CalibrationError(f"only {len(points)} points of the frame fall near the "
                               f"container: check the guessed pose")
    delta = np.eye(4)  # maps the guess's container frame onto the fitted one
    columns = slice(0, 7 if free_slope else 6)
    iterations = 0
    for iterations in range(1, _ITERATIONS + 1):  # noqa: B007 (reported)
        Q = points @ delta[:3, :3].T + delta[:3, 3]
        label, residual, jacobian = _model(Q, size, slope, rim)
        weight = _tukey(residual, cut) * (label >= 0)
        J = jacobian[:, columns]
        A = J.T @ (J * weight[:, None])
        b = J.T @ (weight * residual)
        if not np.isfinite(A).all() or np.linalg.matrix_rank(A) < A.shape[0]:
            break
        step = -np.linalg.solve(A + 1e-12 * np.trace(A) * np.eye(len(A)), b)
        delta = _twist(step[:3], step[3:6]) @ delta
        if free_slope:
            slope = float(np.clip(slope + step[6], 0.0, math.radians(30.0)))
        inliers = np.abs(residual[weight > 0])
        sigma = 1.4826 * float(np.median(inliers)) if len(inliers) else cut
        small = np.linalg.norm(step[:3]) < 1e-7 and np.linalg.norm(step[3:6]) < 1e-7
        new_cut = max(_CUT_MIN, min(cut, 4.685 * sigma, 0.7 * cut if cut > 0.008 else cut))
        if small and new_cut >= cut:
            break
        cut = new_cut
    Q = points @ delta[:3, :3].T + delta[:3, 3]
    label, residual, jacobian = _model(Q, size, slope, rim)
    weight = _tukey(residual, cut) * (label >= 0)
    J = jacobian[:, columns]
    A = J.T @ (J * weight[:, None])
    dof = max(float(weight.sum()) - A.shape[0], 1.0)
    variance = float((weight * residual**2).sum()) / dof
    try:
        covariance = variance * np.linalg.inv(A)[:6, :6]
    except np.linalg.LinAlgError:
        covariance = np.full((6, 6), np.inf)
    return _Raw(T=delta @ guess, slope=slope, residual=residual, weight=weight, label=label,
                covariance=covariance, iterations=iterations)


def _tukey(residual: np.ndarray, cut: float) -> np.ndarray:
    """Tukey's biweight of each residual for cut-off ``cut`` [m]."""
    u = residual / cut
    return np.where(np.abs(u) < 1.0, (1.0 - u * u) ** 2, 0.0)


def _twist(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """The 4x4 transform of a rotation vector [rad] followed by a translation [m]."""
    T = np.eye(4)
    T[:3, :3] = _rotation(rotation)
    T[:3, 3] = translation
    return T


def _rotation(vector: np.ndarray) -> np.ndarray:
    """Rodrigues: the rotation matrix of a rotation vector [rad]."""
    angle = float(np.linalg.norm(vector))
    if angle < 1e-15:
        return np.eye(3)
    k = np.asarray(vector, dtype=float) / angle
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def _rotation_vector(R: np.ndarray) -> np.ndarray:
    """The rotation vector [rad] of a rotation matrix (angles below 180 deg)."""
    angle = math.acos(float(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)))
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-12:
        return axis / 2
    return axis * angle / (2 * math.sin(angle))


def _angle_deg(R: np.ndarray) -> float:
    """The angle of a rotation matrix [deg]."""
    return math.degrees(math.acos(float(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))))


def _corners(size: _Size) -> np.ndarray:
    """``float64[8, 3]`` the container's floor and rim corners (at the floor's outline)."""
    return np.array([[x, y, z] for x in (0.0, size.width) for y in (0.0, size.depth)
                     for z in (0.0, size.height)])


def _checked(raw: _Raw, guess: np.ndarray, size: _Size, max_translation: float,
             max_rotation_deg: float, min_points: int) -> PoseFit:
    """The ICP result as a :class:`PoseFit`, or a :class:`CalibrationError`."""
    inlier = raw.weight > 0
    points = {name: int((inlier & (raw.label == k)).sum()) for k, name in enumerate(FEATURES)}
    residuals = {}
    for k, name in enumerate(FEATURES):
        on = inlier & (raw.label == k)
        residuals[name] = float(np.sqrt(np.mean(raw.residual[on] ** 2))) if on.any() else math.nan
    if points["rim"] < min_points:
        raise CalibrationError(f"the rim is not visible in the frame: {points['rim']} points "
                               f"near the rim height, {min_points} needed")
    for axis, names in (("x", ("wall_x0", "wall_x1")), ("y", ("wall_y0", "wall_y1"))):
        count = points[names[0]] + points[names[1]]
        if count < min_points or min(points[names[0]], points[names[1]]) == 0:
            raise CalibrationError(
                f"the walls across {axis} are not visible in the frame: {points[names[0]]} "
                f"and {points[names[1]]} points on them, {min_points} needed")
    corners = _corners(size)
    sds = []
    for p in corners:  # a corner moves by w x p + t: its covariance through [-[p]x, I]
        A = np.hstack([-np.array([[0, -p[2], p[1]], [p[2], 0, -p[0]], [-p[1], p[0], 0]]),
                       np.eye(3)])
        sds.append(math.sqrt(max(float(np.trace(A @ raw.covariance @ A.T)), 0.0)))
    corner_sd = max(sds) if np.isfinite(sds).all() else math.inf
    if not corner_sd <= MAX_CORNER_SD:
        raise CalibrationError(f"the frame does not pin down the container's pose (its corners "
                               f"are uncertain by {corner_sd * 1e3:.1f} mm, at most "
                               f"{MAX_CORNER_SD * 1e3:g} mm): points on " + ", ".join(
                                   f"{k} {v}" for k, v in points.items()))
    T = raw.T
    translation = T[:3, 3] - guess[:3, 3]
    turn = T[:3, :3] @ guess[:3, :3].T
    angle = _angle_deg(turn)
    if np.linalg.norm(translation) > max_translation or angle > max_rotation_deg:
        raise CalibrationError(
            f"the fit moves the camera by {np.linalg.norm(translation) * 1e3:.0f} mm and "
            f"{angle:.1f} deg from the guess (at most {max_translation * 1e3:.0f} mm and "
            f"{max_rotation_deg:g} deg): the guess is too far off, or the frame shows "
            f"something else where the container should be")
    # a corner c seen by the camera: the guess puts it at guess^-1 c in the camera frame,
    # the fit at T^-1 c; the same camera point lands at guess T^-1 c in the guess's frame
    moved = (guess @ invert(T) @ np.c_[corners, np.ones(8)].T)[:3].T - corners
    inliers = raw.residual[inlier]
    return PoseFit(
        T_container_camera=T, T_container_camera_guess=guess.copy(), translation=translation,
        rotation_deg=angle, rotation_vector_deg=np.degrees(_rotation_vector(turn)),
        max_shift=float(np.linalg.norm(moved, axis=1).max()),
        wall_slope_deg=math.degrees(raw.slope),
        rms=float(np.sqrt(np.mean(inliers**2))) if len(inliers) else math.nan,
        residuals=residuals, points=points,
        features=tuple(name for name in FEATURES if points[name] >= 100),
        corner_sd=corner_sd, iterations=raw.iterations)


def _coarse(cloud: np.ndarray, guess: np.ndarray, size: _Size, max_translation: float,
            max_rotation_deg: float, rng: np.random.Generator) -> np.ndarray:
    """A camera pose within a few millimetres and a degree of the tote's, from a guess
    up to ``max_translation`` and ``max_rotation_deg`` off: level on the floor plane, then
    yaw and centre from the walls' outline (:func:`_outline`)."""
    W, D, H = size.width, size.depth, size.height
    points = cloud @ guess[:3, :3].T + guess[:3, 3]
    x, y, z = points.T
    inner = (x > 0.2 * W) & (x < 0.8 * W) & (y > 0.2 * D) & (y < 0.8 * D)
    inner &= np.abs(z) < max_translation + 0.5 * math.hypot(W, D) * math.radians(
        max_rotation_deg) + 0.01
    floor = points[inner]
    if len(floor) < MIN_POINTS:
        raise CalibrationError(f"the floor is not visible in the frame: {len(floor)} points "
                               f"where the guess puts its middle, {MIN_POINTS} needed")
    reach = max_translation + 0.5 * math.hypot(W, D) * math.sin(math.radians(max_rotation_deg))
    around = points[(x > -2 * reach) & (x < W + 2 * reach) & (y > -2 * reach)
                    & (y < D + 2 * reach)]
    normal, offset = _floor_plane(floor, around, H, math.radians(max_rotation_deg + 5.0), rng)
    level = np.eye(4)  # turns the plane's normal onto z (the least turn) and lifts it to z = 0
    axis = np.cross(normal, [0.0, 0.0, 1.0])
    level[:3, :3] = _rotation(axis / max(np.linalg.norm(axis), 1e-15)
                              * math.acos(float(np.clip(normal[2], -1.0, 1.0))))
    level[2, 3] = -offset
    points = points @ level[:3, :3].T + level[:3, 3]
    x, y, z = points.T
    wall = ((z > 0.25 * H) & (z < 0.75 * H) & (x > -2 * reach) & (x < W + 2 * reach)
            & (y > -2 * reach) & (y < D + 2 * reach))
    if wall.sum() < MIN_POINTS:
        raise CalibrationError(f"the walls are not visible in the frame: {int(wall.sum())} "
                               f"points at mid-height around the floor, {MIN_POINTS} needed")
    yaw, centre = _outline(points[wall] - [W / 2, D / 2, 0.0], W, D, reach,
                           math.radians(max_rotation_deg + 2.0))
    place = np.eye(4)  # turns the found outline by -yaw about its centre onto the model's
    place[:2, :2] = _turn2(-yaw)
    place[:2, 3] = [W / 2, D / 2] - place[:2, :2] @ (centre + [W / 2, D / 2])
    return place @ level @ guess


def _outline(points: np.ndarray, W: float, D: float, reach: float, max_yaw: float,
             pixel: float = 0.004, layer: float = 0.01) -> tuple[float, np.ndarray]:
    """Where a ``W`` x ``D`` rectangle of walls stands among ``points`` (x, y around its
    guessed centre, at most ``reach`` [m] and ``max_yaw`` [rad] off; z up): the yaw [rad]
    and centre offset [m] whose outline, blurred by a centimetre, meets the most wall.

    Each ``pixel`` column counts the ``layer``-thick height slices with points in it, so
    a wall counts many times, a level surface beside the container (a stand, a table)
    once. A Hough search: FFT correlation over the offsets, yaw by yaw.
    """
    half = np.array([W / 2, D / 2]) + 2 * reach
    shape = tuple(int(v) for v in np.ceil(2 * half / pixel))
    half = np.array(shape) * pixel / 2
    grid = [(np.arange(n) + 0.5) * pixel - h for n, h in zip(shape, half, strict=True)]
    gx, gy = np.meshgrid(*grid, indexing="ij")
    gap = np.maximum(np.abs(gx) - W / 2, np.abs(gy) - D / 2)  # signed distance, outside > 0
    inner = np.minimum(W / 2 - np.abs(gx), D / 2 - np.abs(gy))
    distance = np.where(gap > 0, np.hypot(np.maximum(np.abs(gx) - W / 2, 0),
                                           np.maximum(np.abs(gy) - D / 2, 0)), inner)
    template = np.fft.rfft2(np.exp(-0.5 * (distance / 0.01) ** 2))
    reachable = (np.abs(gx) <= reach) & (np.abs(gy) <= reach)
    reachable = np.fft.ifftshift(reachable)

    z_bins = max(int(np.ptp(points[:, 2]) / layer), 1)
    z_range = (float(points[:, 2].min()), float(points[:, 2].max()) + 1e-9)

    def best(yaw: float) -> tuple[float, np.ndarray]:
        turned = points[:, :2] @ _turn2(-yaw).T
        voxels, _ = np.histogramdd(np.column_stack([turned, points[:, 2]]),
                                   bins=(*shape, z_bins),
                                   range=[(-half[0], half[0]), (-half[1], half[1]), z_range])
        image = (voxels > 0).sum(axis=2).astype(float)
        score = np.fft.irfft2(np.fft.rfft2(image) * np.conj(template), s=shape)
        score = np.where(reachable, score, -np.inf)
        i, j = np.unravel_index(int(np.argmax(score)), shape)
        shift = np.array([i if i < shape[0] // 2 else i - shape[0],
                          j if j < shape[1] // 2 else j - shape[1]]) * pixel
        return float(score[i, j]), _turn2(yaw) @ shift

    found = (-np.inf, 0.0, np.zeros(2))
    for span, step in ((max_yaw, math.radians(0.5)), (math.radians(0.5), math.radians(0.05))):
        for yaw in found[1] + np.arange(-span, span + step / 2, step):
            score, centre = best(float(yaw))
            if score > found[0]:
                found = (score, float(yaw), centre)
    return found[1], found[2]


def _turn2(angle: float) -> np.ndarray:
    """2x2 rotation by ``angle`` [rad]."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def _floor_plane(floor: np.ndarray, around: np.ndarray, height: float, max_tilt: float,
                 rng: np.random.Generator, band: float = 0.004) -> tuple[np.ndarray, float]:
    """The floor's plane: of the three largest planes through ``floor`` (sequential RANSAC,
    each tilted less than ``max_tilt`` [rad]) the one with the most points of ``around``
    at the rim, ``height`` [m] above it (a box top in the tote has none), refined by least
    squares; its upward unit normal and offset (``normal . p = offset`` on it)."""
    sample = floor if len(floor) <= 20000 else floor[rng.choice(len(floor), 20000,
                                                                replace=False)]
    best, best_rim, remaining = None, 0, sample
    for _ in range(3):
        found = _ransac_plane(remaining, max_tilt, rng, band)
        if found is None or found[2] < 0.05 * len(sample):
            break
        normal, offset, _ = found
        rim = int((np.abs(around @ normal - offset - height) < band).sum())
        if rim > best_rim:
            best, best_rim = (normal, offset), rim
        remaining = remaining[np.abs(remaining @ normal - offset) >= band]
    if best is None or best_rim < MIN_POINTS:
        raise CalibrationError(
            f"the floor is not visible in the frame: no plane where the guess puts the floor "
            f"has the rim {height * 100:g} cm above it ({best_rim} points there, {MIN_POINTS} "
            f"needed); is the tote empty, and the guess within limits?")
    normal, offset = best
    for _ in range(3):
        near = floor[np.abs(floor @ normal - offset) < band]
        centre = near.mean(axis=0)
        normal = np.linalg.svd(near - centre, full_matrices=False)[2][2]
        normal = normal * (1 if normal[2] >= 0 else -1)
        offset = float(normal @ centre)
    return normal, offset


def _ransac_plane(points: np.ndarray, max_tilt: float, rng: np.random.Generator, band: float,
                  trials: int = 300) -> tuple[np.ndarray, float, int] | None:
    """The plane through most ``points`` (within ``band`` [m]) tilted less than ``max_tilt``
    [rad]: upward unit normal, offset and inlier count; None when there is none."""
    best: tuple[np.ndarray, float, int] | None = None
    if len(points) < 3:
        return None
    for _ in range(trials):
        a, b, c = points[rng.choice(len(points), 3, replace=False)]
        normal = np.cross(b - a, c - a)
        length = np.linalg.norm(normal)
        if length < 1e-9:
            continue
        normal = normal / length * (1 if normal[2] >= 0 else -1)
        if math.acos(min(normal[2], 1.0)) > max_tilt:
            continue
        count = int((np.abs(points @ normal - normal @ a) < band).sum())
        if best is None or count > best[2]:
            best = (normal, float(normal @ a), count)
    return best
