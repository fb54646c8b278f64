"""Job files of a real-cell rehearsal: what the cell sees and what arrives next.

A job (JSON or YAML; paths relative to the job file's folder)::

    container: {size: [W, D, H], pose: POSE}     # inner size [m]; T_base_container
    camera:    {info: camera_info.json, pose: POSE, topic: /camera/depth/image_rect_raw}
    frames:    [depth_0.npy, ...]                # files, or bags (every image of the topic)
    objects:   builtin                           # or a folder of meshes
    buffer:    [name, ...]                       # 1..10 objects arriving next, in order
    method: sdf
    order: controllable                          # fixed | decreasing | controllable
    pick:      {pose: POSE}                      # optional: T_base_object at the pick
    rehearse:  {candidates: 5}                   # optional, 1..50

``POSE`` is ``{translation: [x, y, z], rotation_xyzw: [x, y, z, w]}`` or ``{matrix: 4x4}``
(:func:`realcell.poses.parse_pose`). The camera pose is of its ROS optical frame (z forward,
x right, y down). ``camera.info`` may be left out when a frame is a bag with a
``sensor_msgs/CameraInfo`` topic (``camera.info_topic`` names it when there are several);
it may also be the camera info's fields inline. Unknown fields are errors.
"""

from __future__ import annotations

import math
import types
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, Union, get_args, get_origin

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StrictFloat,
    StrictInt,
    StrictStr,
    StringConstraints,
    ValidationError,
)

from planner.depth import DepthFrame
from realcell.camera_info import CameraInfo, load_camera_info, parse_document, read_document
from realcell.errors import JobError
from realcell.frames import (
    check_depth_frame,
    depth_from_array,
    is_bag,
    load_depth_frames,
    read_bag_camera_info,
)
from realcell.poses import gl_from_optical, invert, parse_pose, pose_record

ORDERS = ("fixed", "decreasing", "controllable")
CONTAINER_SIDE_RANGE = (0.05, 3.0)  # [m] each inner side in (min, max]
MAX_BUFFER = 10
MAX_CANDIDATES = 50

Name = Annotated[StrictStr, StringConstraints(strip_whitespace=True, min_length=1)]


class _Section(BaseModel):
    """A part of the job file: unknown fields are errors."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class ContainerModel(_Section):
    """``container``: inner size [m] and ``T_base_container``."""

    size: list[StrictFloat] = Field(min_length=3, max_length=3)
    pose: dict[str, Any]


class CameraModel(_Section):
    """``camera``: intrinsics file (or fields), optical-frame pose, bag topics."""

    info: Any = None
    pose: dict[str, Any]
    topic: Name | None = None
    info_topic: Name | None = None


class PickModel(_Section):
    """``pick``: ``T_base_object`` where the robot finds each object."""

    pose: dict[str, Any]


class RobotModel(_Section):
    """``robot``: the arm's joint positions when the plan starts (and where it ends)."""

    start: list[StrictFloat] = Field(min_length=7, max_length=7)


class RehearseModel(_Section):
    """``rehearse``: how many candidates to try in physics."""

    candidates: StrictInt = Field(5, ge=1, le=MAX_CANDIDATES)


class JobModel(_Section):
    """The whole job file, as written (paths not yet resolved)."""

    container: ContainerModel
    camera: CameraModel
    frames: list[Name] | None = Field(None, min_length=1)
    objects: Name = "builtin"
    buffer: list[Name] = Field(min_length=1, max_length=MAX_BUFFER)
    method: Name = "sdf"
    order: Literal["fixed", "decreasing", "controllable"] = "controllable"
    pick: PickModel | None = None
    robot: RobotModel | None = None
    rehearse: RehearseModel = RehearseModel()


@dataclass(frozen=True, eq=False)
class Job:
    """A checked rehearsal job with every path resolved and every frame loaded.

    Attributes:
        source: the job file (or, for a body, ``base_dir / source_name``).
        container_size: inner ``(width, depth, height)`` in [m].
        T_base_container: 4x4 pose of the container frame (inner floor corner, x/y along
            the walls, z up) in the robot base frame.
        camera: the depth camera's intrinsics.
        T_base_optical: 4x4 pose of the camera's ROS optical frame (z forward, x right,
            y down) in the base frame.
        frames: ``float32[H, W]`` depth images in [m], NaN for missing pixels, checked
            (:func:`realcell.frames.check_depth_frame`) and already undistorted
            (:meth:`CameraInfo.undistort_depth`): pinhole images of ``camera.K``. Read-only.
        frame_paths: the file each frame came from (a bag once per image it gave), None for
            a frame passed as an array.
        objects: ``"builtin"`` or the absolute path of an existing object folder.
        buffer: names of the objects arriving next, in order.
        method: the planner method's name (not checked here).
        order: ``"fixed"``, ``"decreasing"`` or ``"controllable"``.
        T_base_pick: 4x4 pose of the object frame at the pick in the base frame, or None.
        candidates: placements to rehearse per step, in [1, 50].
        start_q: the arm's 7 joint positions [rad] at the start (and end) of the plan, or
            None (the twin's scan posture, swung out of the camera's view).
    """

    source: Path
    container_size: tuple[float, float, float]
    T_base_container: np.ndarray
    camera: CameraInfo
    T_base_optical: np.ndarray
    frames: tuple[np.ndarray, ...]
    frame_paths: tuple[Path | None, ...]
    objects: str
    buffer: tuple[str, ...]
    method: str
    order: str
    T_base_pick: np.ndarray | None
    candidates: int
    start_q: tuple[float, ...] | None = None

    @property
    def T_container_optical(self) -> np.ndarray:
        """4x4 pose of the camera's optical frame in the container frame."""
        return invert(self.T_base_container) @ self.T_base_optical

    @property
    def T_container_camera(self) -> np.ndarray:
        """4x4 pose of the camera in the container frame, OpenGL convention (looks along -z,
        y up), as :class:`planner.depth.DepthFrame` takes it."""
        return gl_from_optical(self.T_container_optical)

    def depth_frames(self) -> list[DepthFrame]:
        """The frames as :class:`planner.depth.DepthFrame` for
        :func:`planner.scan.heightmap_from_frames` (intrinsics in the planner's pixel
        convention, :meth:`CameraInfo.planner_intrinsics`)."""
        intrinsics = self.camera.planner_intrinsics()
        pose = self.T_container_camera
        return [DepthFrame(frame, intrinsics, pose) for frame in self.frames]

    def record(self) -> dict[str, Any]:
        """The job's resolved values as JSON-ready data (for a run's record)."""
        return {
            "source": str(self.source),
            "container": {"size": list(self.container_size),
                          "pose": pose_record(self.T_base_container)},
            "camera": {"info": self.camera.record(), "pose": pose_record(self.T_base_optical)},
            "frames": [None if p is None else str(p) for p in self.frame_paths],
            "objects": self.objects,
            "buffer": list(self.buffer),
            "method": self.method,
            "order": self.order,
            "pick": None if self.T_base_pick is None else {"pose": pose_record(self.T_base_pick)},
            "rehearse": {"candidates": self.candidates},
        }


def load_job(path: str | Path) -> Job:
    """Reads and checks a job file (JSON, or YAML by its ``.yaml``/``.yml`` suffix).

    Args:
        path: the job file; the paths in it are relative to its folder.

    Returns:
        The job with every value resolved and every frame loaded (:class:`Job`).

    Raises:
        JobError: one line naming the file and the field: a syntax error (with the line),
            an unknown or missing field, a wrong type or value, a missing file, or a camera
            info or frame that cannot be used.
    """
    path = Path(path)
    source = path.name
    data = parse_document(read_document(path, source), path.suffix, source)
    return job_from_mapping(data, path.resolve().parent, source)


def job_from_mapping(data: Any, base_dir: str | Path, source_name: str,
                     frames: Sequence[np.ndarray] | None = None) -> Job:
    """A job from already-parsed fields (a JSON body, say), optionally with frames as arrays.

    Args:
        data: the job's fields, as in a job file.
        base_dir: the folder relative paths (camera info, frames, objects) resolve against.
        source_name: the name messages give the job (``job.yaml``, ``request body``).
        frames: depth images (``[H, W]`` float metres or integer units times
            ``depth_scale``) instead of the ``frames`` field, which must then be absent.

    Returns:
        The checked :class:`Job`.

    Raises:
        JobError: as :func:`load_job`.
    """
    base = Path(base_dir)
    source = source_name
    if not isinstance(data, Mapping):
        raise JobError(source, None, f"a job must be a mapping of fields (container, camera, "
                                     f"frames, buffer, ...), got {type(data).__name__}")
    try:
        model = JobModel.model_validate(dict(data))
    except ValidationError as err:
        raise validation_error(err, source) from None
    if frames is not None and model.frames is not None:
        raise JobError(source, "frames", "given both as files and as arrays")
    if frames is None and model.frames is None:
        raise JobError(source, "frames", "missing (one or more depth frame files)")

    size = _container_size(model.container.size, source)
    T_base_container = parse_pose(model.container.pose, "container.pose", source)
    T_base_optical = parse_pose(model.camera.pose, "camera.pose", source)
    _check_facing(T_base_container, size, T_base_optical, source)
    T_base_pick = None if model.pick is None else parse_pose(model.pick.pose, "pick.pose", source)
    objects = _objects(model.objects, base, source)

    paths = None if model.frames is None else [
        _existing(base, name, f"frames.{i}", source) for i, name in enumerate(model.frames)]
    camera = _camera_info(model.camera, base, paths, source)
    if paths is None:
        assert frames is not None
        loaded, frame_paths = _array_frames(frames, camera, source), [None] * len(frames)
    else:
        loaded, frame_paths = [], []
        for i, (name, frame_path) in enumerate(zip(model.frames or [], paths, strict=True)):
            try:
                images = load_depth_frames(frame_path, camera, model.camera.topic, source=name)
            except JobError as err:
                raise err.within(source, f"frames.{i}") from None
            loaded += images
            frame_paths += [frame_path] * len(images)
    undistorted = tuple(_read_only(camera.undistort_depth(image)) for image in loaded)
    return Job(
        source=base / source_name, container_size=size, T_base_container=_read_only(
            T_base_container), camera=camera, T_base_optical=_read_only(T_base_optical),
        frames=undistorted, frame_paths=tuple(frame_paths), objects=objects,
        buffer=tuple(model.buffer), method=model.method, order=model.order,
        T_base_pick=None if T_base_pick is None else _read_only(T_base_pick),
        candidates=model.rehearse.candidates,
        start_q=None if model.robot is None else _start_q(model.robot.start, source))


# Franka's published joint range [rad] (twin.trajectory.PANDA_LIMITS holds the same).
_Q_MIN = (-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973)
_Q_MAX = (2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973)


def _start_q(values: list[float], source: str) -> tuple[float, ...]:
    for k, (q, lo, hi) in enumerate(zip(values, _Q_MIN, _Q_MAX, strict=True)):
        if not (math.isfinite(q) and lo <= q <= hi):
            raise JobError(source, f"robot.start.{k}", f"joint{k + 1} = {q} rad is outside the "
                           f"Panda's range [{lo}, {hi}]")
    return tuple(float(q) for q in values)


def validation_error(err: ValidationError, source: str) -> JobError:
    """A pydantic error as one :class:`JobError` line: the first problem, ``(+N more)``."""
    problems = err.errors(include_url=False)
    first = problems[0]
    loc = tuple(first["loc"])
    field = ".".join(str(part) for part in loc) or None
    kind = first["type"]
    if kind == "extra_forbidden":
        allowed = _allowed_fields(loc[:-1])
        problem = "unknown field" + (f" (allowed here: {', '.join(allowed)})" if allowed else "")
    elif kind == "missing":
        problem = "missing (required)"
    else:
        message = str(first["msg"]).removeprefix("Value error, ")
        problem = f"{message}, got {_shown(first.get('input'))}"
    if len(problems) > 1:
        problem += f" (+{len(problems) - 1} more)"
    return JobError(source, field, problem)


def _allowed_fields(loc: tuple[Any, ...]) -> list[str]:
    """The field names of the section at ``loc`` of :class:`JobModel`."""
    model: Any = JobModel
    for part in loc:
        annotation = model.model_fields[part].annotation if part in model.model_fields else None
        model = _section_of(annotation)
        if model is None:
            return []
    return list(model.model_fields)


def _section_of(annotation: Any) -> type[BaseModel] | None:
    """The model class in ``annotation`` (``PickModel | None`` -> ``PickModel``)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    if get_origin(annotation) in (Union, types.UnionType):
        for option in get_args(annotation):
            if (found := _section_of(option)) is not None:
                return found
    return None


def _shown(value: Any, limit: int = 60) -> str:
    """A short repr of a bad value."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _container_size(size: list[float], source: str) -> tuple[float, float, float]:
    """The inner size, each side in (0.05, 3] m."""
    low, high = CONTAINER_SIDE_RANGE
    for i, side in enumerate(size):
        if not low < side <= high:  # NaN fails too
            raise JobError(source, f"container.size.{i}",
                           f"{side:g} m is outside ({low:g}, {high:g}] m (inner size in metres)")
    return (float(size[0]), float(size[1]), float(size[2]))


def _check_facing(T_base_container: np.ndarray, size: tuple[float, float, float],
                  T_base_optical: np.ndarray, source: str) -> None:
    """The container's floor centre must lie in front of the camera (optical z > 0): a pose
    given in the OpenGL convention (looking along -z) would put it behind."""
    centre = T_base_container @ np.array([size[0] / 2, size[1] / 2, 0.0, 1.0])
    z = float((invert(T_base_optical) @ centre)[2])
    if z <= 0:
        raise JobError(source, "camera.pose",
                       f"the container's floor centre is behind the camera (z = {z:.3g} m in "
                       "the optical frame); the pose is of the ROS optical frame: z forward, "
                       "x right, y down")


def _objects(value: str, base: Path, source: str) -> str:
    """``"builtin"`` or the absolute path of an existing folder."""
    if value == "builtin":
        return value
    folder = (base / value).resolve()
    if not folder.is_dir():
        what = "is not a folder" if folder.exists() else "does not exist"
        raise JobError(source, "objects", f"folder {value!r} {what} (give a folder of meshes "
                                          "or 'builtin')")
    return str(folder)


def _existing(base: Path, name: str, field: str, source: str) -> Path:
    """``base / name``, which must exist."""
    path = base / name
    if not path.exists():
        raise JobError(source, field, f"file {name!r} does not exist")
    return path


def _camera_info(camera: CameraModel, base: Path, frame_paths: list[Path] | None,
                 source: str) -> CameraInfo:
    """The camera info: the ``camera.info`` file or fields, else a bag frame's CameraInfo."""
    info = camera.info
    if info is not None:
        if camera.info_topic is not None:
            raise JobError(source, "camera.info_topic", "only used when camera.info is left "
                                                        "out (the camera info is then read "
                                                        "from a bag)")
        if isinstance(info, Mapping):
            return CameraInfo.from_mapping(info, f"{source}: camera.info")
        if not isinstance(info, str) or not info.strip():
            raise JobError(source, "camera.info", f"must be a camera info file or its fields, "
                                                  f"got {_shown(info)}")
        path = _existing(base, info, "camera.info", source)
        try:
            return load_camera_info(path, source=info)
        except JobError as err:
            raise err.within(source, "camera.info") from None
    bags = [(i, p) for i, p in enumerate(frame_paths or []) if is_bag(p)]
    if not bags:
        raise JobError(source, "camera.info", "missing (required unless a frame is a bag with a "
                                              "sensor_msgs/CameraInfo topic)")
    index, bag = bags[0]
    try:
        return read_bag_camera_info(bag, camera.info_topic, source=bag.name)
    except JobError as err:
        raise err.within(source, f"frames.{index}") from None


def _array_frames(frames: Sequence[np.ndarray], camera: CameraInfo,
                  source: str) -> list[np.ndarray]:
    """Frames passed as arrays, converted and checked."""
    if len(frames) == 0:
        raise JobError(source, "frames", "no frames given")
    checked = []
    for i, array in enumerate(frames):
        try:
            depth = depth_from_array(array, camera.depth_scale, "array")
            checked.append(check_depth_frame(depth, camera, "array"))
        except JobError as err:
            raise JobError(source, f"frames.{i}", err.problem) from None
    return checked


def _read_only(array: np.ndarray) -> np.ndarray:
    """``array`` (a copy when it is shared) that cannot be written."""
    array = np.array(array)
    array.setflags(write=False)
    return array
