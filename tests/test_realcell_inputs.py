"""realcell inputs: poses, camera info, depth frames (npy, PNG, ROS 1/2 bags) and job files.

Every file is written for real in ``tmp_path``; bags with rosbags' own writers.
"""

from __future__ import annotations

import ast
import importlib
import json
import math
import shutil
from pathlib import Path
from typing import Any

import imageio.v3 as iio
import numpy as np
import pytest
import yaml
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

import realcell
from planner.container import ContainerSpec
from planner.depth import backproject
from planner.errors import InvalidInputError
from planner.scan import heightmap_from_frames
from realcell import (
    CameraInfo,
    JobError,
    check_depth_frame,
    gl_from_optical,
    job_from_mapping,
    load_camera_info,
    load_depth_frames,
    load_job,
    matrix_from_xyzw,
    parse_pose,
    pose_record,
    read_bag_camera_info,
    xyzw_from_matrix,
)
from realcell.frames import MAX_BAG_FRAMES

W, H = 64, 48
INFO = {"width": W, "height": H, "k": [50.0, 0.0, 31.5, 0.0, 50.0, 23.5, 0.0, 0.0, 1.0],
        "d": [], "distortion_model": "plumb_bob", "depth_scale": 0.001}
CAMERA_HEIGHT = 0.9  # [m] above the container floor
DOWN = [1.0, 0.0, 0.0, 0.0]  # xyzw: optical z along base -z, x along base x, y along base -y
CONTAINER_POSE = {"translation": [0.3, -0.16, 0.0], "rotation_xyzw": [0.0, 0.0, 0.0, 1.0]}
CAMERA_POSE = {"translation": [0.46, 0.0, CAMERA_HEIGHT], "rotation_xyzw": DOWN}
DEPTH_TOPIC = "/camera/depth/image_rect_raw"
INFO_TOPIC = "/camera/depth/camera_info"
MY_MODULES = ("__init__", "errors", "poses", "camera_info", "frames", "job")


def rng(seed: int = 0) -> np.random.Generator:
    """The tests' seeded generator."""
    return np.random.default_rng(seed)


def plane(depth: float = 0.8, seed: int = 0) -> np.ndarray:
    """A ``float32[H, W]`` depth image of a plane facing the camera, with 1 mm noise [m]."""
    return (depth + 0.001 * rng(seed).standard_normal((H, W))).astype(np.float32)


def write_info(folder: Path, name: str = "camera_info.json", **changes: Any) -> Path:
    """A camera info JSON file."""
    path = folder / name
    path.write_text(json.dumps({**INFO, **changes}))
    return path


def job_data(**changes: Any) -> dict[str, Any]:
    """A complete job (as parsed) with one ``.npy`` frame."""
    data: dict[str, Any] = {
        "container": {"size": [0.32, 0.32, 0.30], "pose": CONTAINER_POSE},
        "camera": {"info": "camera_info.json", "pose": CAMERA_POSE},
        "frames": ["depth_0.npy"],
        "objects": "builtin",
        "buffer": ["cracker_box", "mustard_bottle"],
        "method": "sdf",
        "order": "controllable",
        "pick": {"pose": {"translation": [0.0, 0.5, 0.1], "rotation_xyzw": [0, 0, 0, 1]}},
        "rehearse": {"candidates": 3},
    }
    data.update(changes)
    return data


def write_job(folder: Path, data: dict[str, Any] | None = None, name: str = "job.yaml",
              frame: np.ndarray | None = None) -> Path:
    """A job file with its camera info and ``depth_0.npy`` beside it."""
    write_info(folder)
    np.save(folder / "depth_0.npy", plane() if frame is None else frame)
    path = folder / name
    data = job_data() if data is None else data
    path.write_text(json.dumps(data) if name.endswith(".json") else yaml.safe_dump(data))
    return path


def job_error(path: Path) -> str:
    """The message of the :class:`JobError` that loading ``path`` raises."""
    with pytest.raises(JobError) as info:
        load_job(path)
    message = str(info.value)
    assert "\n" not in message
    return message


# --- bags ------------------------------------------------------------------------------------

def _header(typestore: Any, ros1: bool, seconds: int) -> Any:
    types = typestore.types
    stamp = types["builtin_interfaces/msg/Time"](sec=seconds, nanosec=0)
    extra = {"seq": seconds} if ros1 else {}
    return types["std_msgs/msg/Header"](**extra, stamp=stamp, frame_id="camera_depth_optical")


def _image_message(typestore: Any, ros1: bool, seconds: int, image: np.ndarray,
                   encoding: str, pad: int = 0) -> Any:
    """A sensor_msgs/Image holding ``image`` (rows padded by ``pad`` bytes)."""
    raw = np.ascontiguousarray(image).view(np.uint8).reshape(image.shape[0], -1)
    raw = np.pad(raw, ((0, 0), (0, pad)))
    return typestore.types["sensor_msgs/msg/Image"](
        header=_header(typestore, ros1, seconds), height=image.shape[0], width=image.shape[1],
        encoding=encoding, is_bigendian=0, step=raw.shape[1], data=raw.reshape(-1))


def _info_message(typestore: Any, ros1: bool, info: dict[str, Any]) -> Any:
    """A sensor_msgs/CameraInfo with ROS 1 (``K``) or ROS 2 (``k``) field names."""
    types = typestore.types
    roi = types["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                    do_rectify=False)
    arrays = {"d": np.array(info["d"], float), "k": np.array(info["k"], float),
              "r": np.eye(3).reshape(-1), "p": np.zeros(12)}
    if ros1:
        arrays = {key.upper(): value for key, value in arrays.items()}
    return types["sensor_msgs/msg/CameraInfo"](
        header=_header(typestore, ros1, 0), height=info["height"], width=info["width"],
        distortion_model=info["distortion_model"], **arrays, binning_x=0, binning_y=0, roi=roi)


def write_bag(path: Path, images: list[np.ndarray], encoding: str, kind: str = "sqlite3",
              info: dict[str, Any] | None = INFO, topic: str = DEPTH_TOPIC, pad: int = 0,
              extra_topic: str | None = None) -> Path:
    """A ROS 1 (``kind="ros1"``) or ROS 2 (``"sqlite3"``, ``"mcap"``) bag of depth images,
    with a CameraInfo topic unless ``info`` is None (and a second image topic if asked)."""
    ros1 = kind == "ros1"
    typestore = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    serialize = typestore.serialize_ros1 if ros1 else typestore.serialize_cdr
    if ros1:
        writer: Any = Writer1(path)
    else:
        plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
    image_type, info_type = "sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo"
    with writer:
        connection = writer.add_connection(topic, image_type, typestore=typestore)
        other = (writer.add_connection(extra_topic, image_type, typestore=typestore)
                 if extra_topic else None)
        if info is not None:
            info_connection = writer.add_connection(INFO_TOPIC, info_type, typestore=typestore)
            writer.write(info_connection, 1, serialize(_info_message(typestore, ros1, info),
                                                       info_type))
        for i, image in enumerate(images):
            message = _image_message(typestore, ros1, i + 1, image, encoding, pad)
            writer.write(connection, (i + 1) * 10**9, serialize(message, image_type))
            if other is not None:
                writer.write(other, (i + 1) * 10**9 + 1, serialize(message, image_type))
    return path


# --- package ---------------------------------------------------------------------------------

def test_every_public_name_imports() -> None:
    module = importlib.import_module("realcell")
    for name in realcell.__all__:
        assert getattr(module, name) is not None, name
    assert issubclass(JobError, InvalidInputError)


def test_input_modules_import_no_simulation() -> None:
    folder = Path(realcell.__file__).parent
    for name in MY_MODULES:
        tree = ast.parse((folder / f"{name}.py").read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                roots = [alias.name.split(".")[0] for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                roots = [(node.module or "").split(".")[0]]
            else:
                continue
            assert not set(roots) & {"mujoco", "twin", "web", "sdfpack"}, (name, roots)


def test_job_error_survives_a_round_trip_through_its_args() -> None:
    err = JobError("job.yaml", "buffer.2", "empty\nname")
    assert str(err) == "job.yaml: buffer.2: empty name"
    assert str(JobError(*err.args)) == str(err)
    assert str(err.within("outer.yaml", "jobs.0")) == "outer.yaml: jobs.0: job.yaml: buffer.2: " \
                                                      "empty name"


# --- poses -----------------------------------------------------------------------------------

def test_quaternion_and_matrix_poses_agree() -> None:
    generator = rng(1)
    for _ in range(20):
        q = generator.standard_normal(4)
        q /= np.linalg.norm(q)
        t = generator.uniform(-1, 1, 3)
        T = parse_pose({"translation": t.tolist(), "rotation_xyzw": q.tolist()}, "p")
        R = T[:3, :3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(T[:3, 3], t)
        from_matrix = parse_pose({"matrix": T.tolist()}, "p")
        np.testing.assert_allclose(from_matrix, T, atol=1e-12)
        record = pose_record(T)
        np.testing.assert_allclose(parse_pose(record, "p"), T, atol=1e-12)
        assert record["rotation_xyzw"][3] >= 0
        np.testing.assert_allclose(matrix_from_xyzw(xyzw_from_matrix(R)), R, atol=1e-12)


def test_quaternion_is_xyzw_and_normalised() -> None:
    # 90 deg about z, given 0.05 % too long
    T = parse_pose({"translation": [0, 0, 0],
                    "rotation_xyzw": [0, 0, 1.0005 * math.sqrt(0.5), 1.0005 * math.sqrt(0.5)]},
                   "p")
    np.testing.assert_allclose(T[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-12)


def test_nearly_rigid_matrix_is_orthonormalised() -> None:
    T = np.eye(4)
    T[:3, :3] = matrix_from_xyzw([0.1, 0.2, 0.3, 0.9])
    T[0, 0] += 5e-5
    parsed = parse_pose({"matrix": T.tolist()}, "p")
    np.testing.assert_allclose(parsed[:3, :3] @ parsed[:3, :3].T, np.eye(3), atol=1e-12)


@pytest.mark.parametrize(("value", "field", "words"), [
    ({"translation": [0, 0, 0], "rotation_xyzw": [0, 0, 0, 1.01]}, "camera.pose.rotation_xyzw",
     "quaternion norm is 1.01"),
    ({"matrix": (1.1 * np.eye(4)).tolist()}, "camera.pose.matrix", "last row must be 0 0 0 1"),
    ({"matrix": np.diag([1.1, 1.1, 1.1, 1.0]).tolist()}, "camera.pose.matrix",
     "not a rigid transform (R R^T deviates by 0.21"),
    ({"matrix": np.diag([1.0, 1.0, -1.0, 1.0]).tolist()}, "camera.pose.matrix", "det R = -1"),
    ({"matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}, "camera.pose.matrix", "4x4 nested list"),
    ({"matrix": [[1, 0, 0, 0], [0, 1, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}, "camera.pose.matrix",
     "ragged"),
    ({"translation": [0, 0, float("nan")], "rotation_xyzw": DOWN}, "camera.pose.translation",
     "finite"),
    ({"translation": [0, 0, "1"], "rotation_xyzw": DOWN}, "camera.pose.translation",
     "list of 3 numbers"),
    ({"translation": [0, 0, True], "rotation_xyzw": DOWN}, "camera.pose.translation",
     "list of 3 numbers"),
    ({"translation": [0, 0], "rotation_xyzw": DOWN}, "camera.pose.translation", "shape (2,)"),
    ({"translation": [0, 0, 900], "rotation_xyzw": DOWN}, "camera.pose.translation",
     "in metres"),
    ({"translation": [0, 0, 0], "rotation": DOWN}, "camera.pose", "unknown key 'rotation'"),
    ({"translation": [0, 0, 0]}, "camera.pose", "either translation + rotation_xyzw"),
    ([0, 0, 0], "camera.pose", "must be a mapping"),
])
def test_bad_poses(value: Any, field: str, words: str) -> None:
    with pytest.raises(JobError) as info:
        parse_pose(value, "camera.pose", "job.yaml")
    assert str(info.value).startswith(f"job.yaml: {field}: ")
    assert words in str(info.value)


def test_optical_to_opengl_with_the_planner_backprojection() -> None:
    # camera 0.9 m above the base origin looking down; pixel right of and below the
    # principal point sees a floor point at +x and -y of the base (x right, y down)
    T_base_optical = parse_pose({"translation": [0, 0, 0.9], "rotation_xyzw": DOWN}, "p")
    info = CameraInfo.from_mapping(INFO, "info")
    depth = np.full((H, W), 0.9, dtype=np.float32)
    points = backproject(depth, info.planner_intrinsics()).reshape(H, W, 3)
    T_base_gl = gl_from_optical(T_base_optical)
    at = lambda v, u: T_base_gl[:3, :3] @ points[v, u] + T_base_gl[:3, 3]  # noqa: E731
    np.testing.assert_allclose(at(23, 31) + [0.9 * 0.5 / 50, -0.9 * 0.5 / 50, 0], 0, atol=1e-6)
    u, v = 31 + 10, 23 + 5  # ROS: 9.5 px right, 4.5 px down of the principal point
    np.testing.assert_allclose(at(v, u), [0.9 * 9.5 / 50, -0.9 * 4.5 / 50, 0.0], atol=1e-6)


# --- camera info ----------------------------------------------------------------------------

def test_camera_info_json_and_planner_intrinsics(tmp_path: Path) -> None:
    info = load_camera_info(write_info(tmp_path))
    assert (info.width, info.height, info.shape) == (W, H, (H, W))
    assert info.distortion_model == "plumb_bob" and info.depth_scale == 0.001
    assert not info.K.flags.writeable
    K = info.planner_intrinsics()
    assert (K[0, 2], K[1, 2]) == (32.0, 24.0)
    # the principal point's pixel (ROS integer centre 31.5 is between pixels 31 and 32): with
    # the planner's u + 0.5 centres, pixel 31's ray is 0.5 px left of the axis, as in ROS
    ray = backproject(np.ones((H, W), np.float32), K).reshape(H, W, 3)[23, 31]
    np.testing.assert_allclose(ray, [(31 - 31.5) / 50, -(23 - 23.5) / 50, -1.0])


def test_camera_info_ros1_names_yaml_and_calibration_format(tmp_path: Path) -> None:
    upper = {key: value for key, value in INFO.items() if key not in ("k", "d")}
    upper.update(K=[[50, 0, 31.5], [0, 50, 23.5], [0, 0, 1]], D=[0.1, 0, 0, 0, 0],
                 header={"frame_id": "x"}, P=[0] * 12, binning_x=1, distortion_model=None)
    (tmp_path / "info.yaml").write_text(yaml.safe_dump(upper))
    with pytest.raises(JobError, match=r"info.yaml: d: 5 coefficients for distortion model "):
        load_camera_info(tmp_path / "info.yaml")
    upper["distortion_model"] = "plumb_bob"
    (tmp_path / "info.yaml").write_text(yaml.safe_dump(upper))
    info = load_camera_info(tmp_path / "info.yaml")
    np.testing.assert_array_equal(info.D, [0.1, 0, 0, 0, 0])
    assert info.distorted
    calibration = {"image_width": W, "image_height": H, "camera_name": "depth",
                   "camera_matrix": {"rows": 3, "cols": 3, "data": INFO["k"]},
                   "distortion_model": "plumb_bob",
                   "distortion_coefficients": {"rows": 1, "cols": 5, "data": [0] * 5},
                   "rectification_matrix": {"rows": 3, "cols": 3, "data": [1, 0, 0] * 3},
                   "projection_matrix": {"rows": 3, "cols": 4, "data": [0] * 12}}
    (tmp_path / "calib.yml").write_text(yaml.safe_dump(calibration))
    calib = load_camera_info(tmp_path / "calib.yml")
    np.testing.assert_array_equal(calib.K, np.reshape(INFO["k"], (3, 3)))
    assert not calib.distorted
    assert CameraInfo.from_mapping(calib.record(), "r").record() == calib.record()


@pytest.mark.parametrize(("changes", "field", "words"), [
    ({"width": 0}, "width", "[1, 8192]"),
    ({"width": 9000}, "width", "[1, 8192]"),
    ({"height": 48.0}, "height", "whole number"),
    ({"k": [-50, 0, 31.5, 0, 50, 23.5, 0, 0, 1]}, "k", "fx and fy must be > 0"),
    ({"k": [50, 0, 31.5, 0, 50, 23.5, 0, 0]}, "k", "list of 9"),
    ({"k": [50, 0, 90, 0, 50, 23.5, 0, 0, 1]}, "k", "principal point (90, 23.5) px lies outside"),
    ({"k": [50, 1, 31.5, 0, 50, 23.5, 0, 0, 1]}, "k", "no skew"),
    ({"k": [50, 0, 31.5, 0, 50, float("inf"), 0, 0, 1]}, "k", "finite"),
    ({"depth_scale": 0}, "depth_scale", "(0, 1]"),
    ({"depth_scale": 1000}, "depth_scale", "(0, 1]"),
    ({"distortion_model": "fisheye"}, "distortion_model", "Available: plumb_bob"),
    ({"d": [0.1, 0.2]}, "d", "2 coefficients"),
    ({"d": "none"}, "d", "list of numbers"),
    ({"binning_x": 2}, "binning_x", "not supported"),
    ({"distortion": [0]}, "distortion", "unknown field"),
])
def test_bad_camera_info(tmp_path: Path, changes: dict[str, Any], field: str, words: str) -> None:
    with pytest.raises(JobError) as info:
        load_camera_info(write_info(tmp_path, **changes))
    assert str(info.value).startswith(f"camera_info.json: {field}: ")
    assert words in str(info.value)


def test_camera_info_missing_field_and_bad_json(tmp_path: Path) -> None:
    (tmp_path / "camera_info.json").write_text(json.dumps({"width": W, "height": H}))
    with pytest.raises(JobError, match=r"^camera_info.json: k: missing$"):
        load_camera_info(tmp_path / "camera_info.json")
    (tmp_path / "camera_info.json").write_text('{"width": 64,\n "height": }')
    with pytest.raises(JobError, match=r"^camera_info.json: line 2, column 12: invalid JSON"):
        load_camera_info(tmp_path / "camera_info.json")


# --- undistortion ---------------------------------------------------------------------------

PLUMB_BOB = {"distortion_model": "plumb_bob", "d": [-0.12, 0.03, 0.001, -0.0015, 0.0]}
RATIONAL = {"distortion_model": "rational_polynomial",
            "d": [-0.3, 0.05, 0.001, 0.002, 0.0, 0.1, 0.0, 0.0]}
EQUIDISTANT = {"distortion_model": "equidistant", "d": [0.05, -0.01, 0.002, 0.0]}


def _ideal(info: CameraInfo, xd: np.ndarray, yd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverts the lens model by fixed-point iteration (as OpenCV's undistortPoints)."""
    x, y = xd.copy(), yd.copy()
    for _ in range(200):
        fx, fy = info.distort_normalised(x, y)
        x, y = x + (xd - fx), y + (yd - fy)
    return x, y


TILT = 0.3  # the plane Z = 0.8 + TILT * X, in the optical frame [m]


def _tilted_plane_images(info: CameraInfo) -> tuple[np.ndarray, np.ndarray]:
    """Depth of the plane ``Z = 0.8 + TILT X`` as the distorting camera records it, and as
    the ideal pinhole camera of the same K does."""
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    K = info.K
    xd, yd = (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]
    x, _ = _ideal(info, xd, yd)
    distorted = 0.8 / (1 - TILT * x)
    ideal = 0.8 / (1 - TILT * xd)
    return distorted.astype(np.float32), ideal.astype(np.float32)


def _column_error(info: CameraInfo, depth: np.ndarray) -> np.ndarray:
    """[px] how far left or right of its pixel each depth of the tilted plane belongs."""
    u = np.broadcast_to(np.arange(W, dtype=float), (H, W))
    x = (1 - 0.8 / depth.astype(np.float64)) / TILT
    return np.abs(x * info.K[0, 0] + info.K[0, 2] - u)


def test_forward_model_by_hand() -> None:
    info = CameraInfo.from_mapping({**INFO, "d": [-0.3, 0, 0, 0, 0]}, "i")
    xd, yd = info.distort_normalised(np.array([0.2]), np.array([0.1]))
    np.testing.assert_allclose([xd[0], yd[0]], [0.2 * 0.985, 0.1 * 0.985])
    fisheye = CameraInfo.from_mapping({**INFO, **EQUIDISTANT, "d": [0.1, 0, 0, 0]}, "i")
    theta = math.atan(0.5)
    xd, _ = fisheye.distort_normalised(np.array([0.5]), np.array([0.0]))
    assert xd[0] == pytest.approx(theta * (1 + 0.1 * theta**2))


@pytest.mark.parametrize("model", [PLUMB_BOB, RATIONAL, EQUIDISTANT])
def test_undistortion_keeps_a_constant_plane_constant(model: dict[str, Any]) -> None:
    info = CameraInfo.from_mapping({**INFO, **model}, "i")
    undistorted = info.undistort_depth(np.full((H, W), 0.75, dtype=np.float32))
    finite = np.isfinite(undistorted)
    assert finite.mean() > 0.9
    np.testing.assert_array_equal(undistorted[finite], np.float32(0.75))


@pytest.mark.parametrize("model", [PLUMB_BOB, RATIONAL, EQUIDISTANT])
def test_undistortion_of_a_tilted_plane_matches_the_pinhole_image(model: dict[str, Any]) -> None:
    info = CameraInfo.from_mapping({**INFO, **model}, "i")
    distorted, ideal = _tilted_plane_images(info)
    undistorted = info.undistort_depth(distorted)
    finite = np.isfinite(undistorted)
    assert finite.mean() > 0.9
    # nearest neighbour: half a distorted pixel off at most, which is up to ~1.4 ideal pixels
    # where the lens compresses the image by 30 %
    error = _column_error(info, undistorted)[finite]
    assert error.max() < 1.5 and np.median(error) < 0.5
    np.testing.assert_allclose(_column_error(info, ideal), 0, atol=1e-3)
    assert _column_error(info, distorted).max() > 2.0  # the distortion was there to remove


@pytest.mark.parametrize("model", [PLUMB_BOB, RATIONAL, EQUIDISTANT])
def test_a_known_point_lands_on_its_pinhole_pixel(model: dict[str, Any]) -> None:
    info = CameraInfo.from_mapping({**INFO, **model}, "i")
    u0, v0 = 55, 8  # near a corner, where distortion is largest
    z = 0.7
    point = np.array([(u0 - 31.5) / 50 * z, (v0 - 23.5) / 50 * z, z])
    ud, vd = info.project(point)[0]
    assert math.hypot(ud - u0, vd - v0) > 1.0
    distorted = np.full((H, W), 1.0, dtype=np.float32)
    distorted[round(vd), round(ud)] = 0.5
    undistorted = info.undistort_depth(distorted)
    assert undistorted[v0, u0] == np.float32(0.5)


def test_no_distortion_is_the_identity() -> None:
    info = CameraInfo.from_mapping({**INFO, "d": [0.0] * 5}, "i")
    depth = plane()
    depth[3, 4] = np.nan
    np.testing.assert_array_equal(info.undistort_depth(depth), depth)


# --- depth frames ---------------------------------------------------------------------------

def test_npy_float_frames(tmp_path: Path) -> None:
    info = CameraInfo.from_mapping(INFO, "i")
    depth = plane().astype(np.float64)
    depth[0, 0], depth[0, 1], depth[0, 2], depth[0, 3] = 0.0, np.nan, np.inf, -1.0
    for name, array in (("a.npy", depth), ("b.npy", depth[..., None]),
                        ("c.npy", depth.astype(np.float16))):
        np.save(tmp_path / name, array)
        (frame,) = load_depth_frames(tmp_path / name, info)
        assert frame.dtype == np.float32 and frame.shape == (H, W)
        assert np.isnan(frame[0, :4]).all()
        np.testing.assert_allclose(frame[1:], depth[1:], rtol=1e-3)


def test_integer_npy_and_png_are_scaled(tmp_path: Path) -> None:
    info = CameraInfo.from_mapping({**INFO, "depth_scale": 0.0005}, "i")
    units = rng(2).integers(1400, 1800, (H, W)).astype(np.uint16)
    units[5, 5] = 0
    np.save(tmp_path / "d.npy", units)
    iio.imwrite(tmp_path / "d.png", units)
    for name in ("d.npy", "d.png"):
        (frame,) = load_depth_frames(tmp_path / name, info)
        assert np.isnan(frame[5, 5])
        expected = units * 0.0005
        expected[5, 5] = np.nan
        np.testing.assert_allclose(frame, expected, rtol=1e-6)
    # without a camera: millimetres
    (frame,) = load_depth_frames(tmp_path / "d.png", None)
    assert frame[0, 0] == pytest.approx(units[0, 0] * 0.001)


@pytest.mark.parametrize(("image", "words"), [
    (np.full((H, W), 200, np.uint8), "PNG is 8-bit greyscale; a depth PNG must be 16-bit"),
    (np.full((H, W, 3), 80, np.uint8), "PNG is 8-bit RGB"),
])
def test_wrong_png_bit_depth(tmp_path: Path, image: np.ndarray, words: str) -> None:
    iio.imwrite(tmp_path / "depth_0.png", image)
    with pytest.raises(JobError, match=r"^depth_0.png: ") as info:
        load_depth_frames(tmp_path / "depth_0.png", CameraInfo.from_mapping(INFO, "i"))
    assert words in str(info.value)


class _Tripwire:
    """Creates a file when unpickled."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        return Path.touch, (self.path,)


def test_pickled_npy_is_refused_and_never_unpickled(tmp_path: Path) -> None:
    marker = tmp_path / "unpickled"
    array = np.empty((2, 2), dtype=object)
    array[0, 0] = _Tripwire(marker)
    np.save(tmp_path / "depth_0.npy", array, allow_pickle=True)
    with pytest.raises(JobError) as info:
        load_depth_frames(tmp_path / "depth_0.npy", CameraInfo.from_mapping(INFO, "i"))
    assert str(info.value).startswith("depth_0.npy: holds an object array")
    assert not marker.exists()


@pytest.mark.parametrize(("make", "words"), [
    (lambda: plane()[:40], "40x64 image but camera_info says 48x64 (height x width)"),
    (lambda: np.full((H, W), np.nan, np.float32), "all-invalid frame: 0.00% of the pixels"),
    (lambda: np.where(np.arange(H * W).reshape(H, W) < 20, 0.8, 0.0), "all-invalid frame"),
    (lambda: plane() * 1000, "depth values look like millimetres (median 800"),
    (lambda: plane() / 1000, "depth values look 1000x too small"),
    (lambda: np.zeros((3, H, W)), "H x W or H x W x 1"),
    (lambda: np.ones((H, W), bool), "dtype bool is not depth"),
])
def test_bad_frames(tmp_path: Path, make: Any, words: str) -> None:
    np.save(tmp_path / "depth_0.npy", make())
    with pytest.raises(JobError) as info:
        load_depth_frames(tmp_path / "depth_0.npy", CameraInfo.from_mapping(INFO, "i"))
    assert str(info.value).startswith("depth_0.npy: ")
    assert words in str(info.value)


def test_check_depth_frame_direct() -> None:
    info = CameraInfo.from_mapping(INFO, "i")
    depth = plane()
    depth[:, :W - 1] = 0  # 48 of 3072 pixels valid: 1.6 % is enough
    checked = check_depth_frame(depth, info, "frame")
    assert np.isfinite(checked).sum() == H
    with pytest.raises(JobError, match=r"^frame: 48x63 image"):
        check_depth_frame(depth[:, 1:], info, "frame")


def test_unknown_and_missing_frame_files(tmp_path: Path) -> None:
    (tmp_path / "depth.tif").write_bytes(b"II*\0")
    with pytest.raises(JobError, match=r"^depth.tif: unknown depth file type '.tif'"):
        load_depth_frames(tmp_path / "depth.tif", None)
    with pytest.raises(JobError, match=r"^gone.npy: file does not exist$"):
        load_depth_frames(tmp_path / "gone.npy", None)
    (tmp_path / "broken.npy").write_bytes(b"not numpy")
    with pytest.raises(JobError, match=r"^broken.npy: not a .npy file \(no .npy header\)"):
        load_depth_frames(tmp_path / "broken.npy", None)
    (tmp_path / "broken.bag").write_bytes(b"#ROSBAG V2.0\nrubbish")
    with pytest.raises(JobError, match=r"^broken.bag: cannot read the bag"):
        load_depth_frames(tmp_path / "broken.bag", None)


# --- bags -----------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["sqlite3", "mcap", "ros1"])
@pytest.mark.parametrize("encoding", ["16UC1", "32FC1"])
def test_bag_frames_and_camera_info(tmp_path: Path, kind: str, encoding: str) -> None:
    metres = [plane(0.8, seed=3), plane(0.6, seed=4)]
    images = ([np.round(m * 1000).astype(np.uint16) for m in metres] if encoding == "16UC1"
              else metres)
    images[1][2, 3] = 0
    path = tmp_path / ("cam.bag" if kind == "ros1" else "cam")
    write_bag(path, images, encoding, kind, pad=6 if encoding == "16UC1" else 0)
    info = read_bag_camera_info(path)
    np.testing.assert_array_equal(info.K, np.reshape(INFO["k"], (3, 3)))
    assert (info.width, info.height, info.depth_scale) == (W, H, 0.001)
    frames = load_depth_frames(path, info)
    assert len(frames) == 2  # every image message of the topic, in time order
    for frame, expected in zip(frames, metres, strict=True):
        assert frame.dtype == np.float32 and frame.shape == (H, W)
        finite = np.isfinite(frame)
        np.testing.assert_allclose(frame[finite], expected[finite], atol=6e-4)
    assert np.isnan(frames[1][2, 3]) and finite.sum() == H * W - 1


@pytest.mark.parametrize("kind", ["sqlite3", "mcap"])
def test_ros2_storage_file_with_and_without_its_metadata(tmp_path: Path, kind: str) -> None:
    folder = write_bag(tmp_path / "cam", [plane()], "32FC1", kind)
    (storage,) = [p for p in folder.iterdir() if p.suffix in (".db3", ".mcap")]
    (frame,) = load_depth_frames(storage, None)
    np.testing.assert_allclose(frame, plane(), rtol=1e-6)
    bare = tmp_path / f"bare{storage.suffix}"
    shutil.copy(storage, bare)
    (frame,) = load_depth_frames(bare, CameraInfo.from_mapping(INFO, "i"))
    np.testing.assert_allclose(frame, plane(), rtol=1e-6)
    assert read_bag_camera_info(bare).width == W


def test_bag_topic_choice(tmp_path: Path) -> None:
    path = write_bag(tmp_path / "two.bag", [plane()], "32FC1", "ros1",
                     extra_topic="/camera/aligned_depth")
    with pytest.raises(JobError, match=r"^two.bag: several sensor_msgs/Image topics "
                                       r"\(/camera/aligned_depth, /camera/depth/image_rect_raw\)"):
        load_depth_frames(path, None)
    assert len(load_depth_frames(path, None, topic="/camera/aligned_depth")) == 1
    with pytest.raises(JobError, match=r"topic '/nope' is not in the bag. sensor_msgs/Image "
                                       r"topics: /camera/aligned_depth, "):
        load_depth_frames(path, None, topic="/nope")
    with pytest.raises(JobError, match=r"carries sensor_msgs/msg/CameraInfo, not "
                                       r"sensor_msgs/msg/Image"):
        load_depth_frames(path, None, topic=INFO_TOPIC)
    bare = write_bag(tmp_path / "noinfo", [plane()], "32FC1", info=None)
    with pytest.raises(JobError, match=r"^noinfo: no sensor_msgs/CameraInfo topic in the bag "
                                       r"\(topics: /camera/depth/image_rect_raw "):
        read_bag_camera_info(bare)


def test_bag_with_a_colour_image_and_a_wrong_size(tmp_path: Path) -> None:
    path = write_bag(tmp_path / "rgb", [np.zeros((H, W, 3), np.uint8)], "rgb8")
    with pytest.raises(JobError, match=r"^rgb: /camera/depth/image_rect_raw message 0: encoding "
                                       r"'rgb8' is not a depth image"):
        load_depth_frames(path, None)
    small = write_bag(tmp_path / "small", [plane()[:24, :32]], "32FC1")
    with pytest.raises(JobError, match=r"^small: /camera/depth/image_rect_raw message 0: 24x32 "
                                       r"image but camera_info says 48x64"):
        load_depth_frames(small, read_bag_camera_info(small))


def test_a_bag_with_too_many_images_is_refused(tmp_path: Path) -> None:
    image = np.full((4, 4), 0.8, np.float32)
    path = write_bag(tmp_path / "long", [image] * (MAX_BAG_FRAMES + 1), "32FC1", info=None)
    with pytest.raises(JobError, match=rf"^long: topic {DEPTH_TOPIC} has more than "
                                       rf"{MAX_BAG_FRAMES} images"):
        load_depth_frames(path, None)


# --- jobs -----------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["job.yaml", "job.json"])
def test_job_file(tmp_path: Path, name: str) -> None:
    job = load_job(write_job(tmp_path, name=name))
    assert job.source == tmp_path.resolve() / name
    assert job.container_size == (0.32, 0.32, 0.30)
    np.testing.assert_allclose(job.T_base_container[:3, 3], [0.3, -0.16, 0.0])
    np.testing.assert_allclose(job.T_base_optical[:3, :3], np.diag([1.0, -1.0, -1.0]))
    assert job.camera.width == W
    assert len(job.frames) == 1 and job.frames[0].dtype == np.float32
    assert not job.frames[0].flags.writeable
    assert job.frame_paths == (tmp_path.resolve() / "depth_0.npy",)
    assert (job.objects, job.buffer, job.method, job.order, job.candidates) == (
        "builtin", ("cracker_box", "mustard_bottle"), "sdf", "controllable", 3)
    assert job.T_base_pick is not None
    np.testing.assert_allclose(job.T_base_pick[:3, 3], [0.0, 0.5, 0.1])
    json.dumps(job.record())


def test_job_defaults_and_yaml_float_exponent(tmp_path: Path) -> None:
    write_job(tmp_path)
    (tmp_path / "job.yaml").write_text(
        "container: {size: [0.32, 0.32, 0.3], pose: {translation: [0.3, -0.16, 1e-3],\n"
        "            rotation_xyzw: [0, 0, 0, 1]}}\n"
        f"camera: {{info: camera_info.json, pose: {json.dumps(CAMERA_POSE)}}}\n"
        "frames: [depth_0.npy]\nbuffer: [a]\n")
    job = load_job(tmp_path / "job.yaml")
    assert job.T_base_container[2, 3] == pytest.approx(1e-3)
    assert (job.method, job.order, job.candidates, job.T_base_pick, job.objects) == (
        "sdf", "controllable", 5, None, "builtin")


def test_job_frames_give_the_right_heightmap(tmp_path: Path) -> None:
    # four quadrants at different heights: image right = container +x, image top = +y; a
    # 160 x 160 camera (3.75 mm pixels on the floor) so that every 1 cm cell gets pixels
    side, f = 160, 200.0
    u, v = np.meshgrid(np.arange(side) + 0.0, np.arange(side) + 0.0)
    centre = (side - 1) / 2
    heights = np.where(u > centre, 0.2, 0.1) + np.where(v < centre, 0.05, 0.0)
    path = write_job(tmp_path, frame=(CAMERA_HEIGHT - heights).astype(np.float32))
    write_info(tmp_path, width=side, height=side, k=[f, 0, centre, 0, f, centre, 0, 0, 1])
    job = load_job(path)
    scan = heightmap_from_frames(job.depth_frames(), ContainerSpec(0.32, 0.32, 0.30))
    hm = scan.heightmap  # [ix, iy]
    expected = {(5, 5): 0.1, (26, 5): 0.2, (5, 26): 0.15, (26, 26): 0.25}
    for (ix, iy), height in expected.items():
        assert scan.observed[ix, iy]
        assert hm[ix, iy] == pytest.approx(height, abs=1e-4), (ix, iy)


def test_job_with_frames_from_a_bag_and_its_camera_info(tmp_path: Path) -> None:
    write_bag(tmp_path / "cell", [plane(0.8, 1), plane(0.8, 2), plane(0.8, 3)], "32FC1")
    data = job_data(frames=["cell"], camera={"pose": CAMERA_POSE, "topic": DEPTH_TOPIC})
    (tmp_path / "job.yaml").write_text(yaml.safe_dump(data))
    job = load_job(tmp_path / "job.yaml")
    assert len(job.frames) == 3 and job.frame_paths == (tmp_path.resolve() / "cell",) * 3
    assert job.camera.width == W
    data["camera"]["info_topic"] = "/other"
    (tmp_path / "job.yaml").write_text(yaml.safe_dump(data))
    assert job_error(tmp_path / "job.yaml") == (
        "job.yaml: frames.0: cell: topic '/other' is not in the bag. sensor_msgs/CameraInfo "
        f"topics: {INFO_TOPIC}")


def test_job_frames_are_undistorted(tmp_path: Path) -> None:
    write_job(tmp_path, frame=_tilted_plane_images(CameraInfo.from_mapping(
        {**INFO, **PLUMB_BOB}, "i"))[0])
    write_info(tmp_path, **PLUMB_BOB)
    job = load_job(tmp_path / "job.yaml")
    raw = np.load(tmp_path / "depth_0.npy")
    np.testing.assert_array_equal(job.frames[0], job.camera.undistort_depth(raw))


def test_job_from_mapping_with_arrays_and_inline_info(tmp_path: Path) -> None:
    data = job_data(camera={"info": INFO, "pose": CAMERA_POSE})
    del data["frames"]
    units = np.full((H, W), 800, np.uint16)
    job = job_from_mapping(data, tmp_path, "request", frames=[plane(), units])
    assert job.frame_paths == (None, None)
    np.testing.assert_allclose(job.frames[1], 0.8)
    with pytest.raises(JobError, match=r"^request: frames.1: 40x64 image but camera_info says "
                                       r"48x64"):
        job_from_mapping(data, tmp_path, "request", frames=[plane(), plane()[:40]])
    with pytest.raises(JobError, match=r"^request: frames: given both as files and as arrays$"):
        job_from_mapping({**data, "frames": ["depth_0.npy"]}, tmp_path, "request",
                         frames=[plane()])
    with pytest.raises(JobError, match=r"^request: frames: missing"):
        job_from_mapping(data, tmp_path, "request")
    bad = job_data(camera={"info": {**INFO, "k": [0] * 9}, "pose": CAMERA_POSE})
    del bad["frames"]
    with pytest.raises(JobError, match=r"^request: camera.info: k: fx and fy must be > 0"):
        job_from_mapping(bad, tmp_path, "request", frames=[plane()])


def _changed(data: dict[str, Any], dotted: str, value: Any) -> dict[str, Any]:
    """``data`` with the field at ``dotted`` set to ``value`` (deleted for ``...``)."""
    data = json.loads(json.dumps(data))
    *parents, last = dotted.split(".")
    target: Any = data
    for part in parents:
        target = target[int(part)] if isinstance(target, list) else target[part]
    if value is ...:
        del target[last]
    elif isinstance(target, list):
        target[int(last)] = value
    else:
        target[last] = value
    return data


@pytest.mark.parametrize(("dotted", "value", "expected"), [
    ("camera.pos", CAMERA_POSE,
     "job.yaml: camera.pos: unknown field (allowed here: info, pose, topic, info_topic)"),
    ("buffers", ["a"], "job.yaml: buffers: unknown field (allowed here: container, camera, "
                       "frames, objects, buffer, method, order, pick, robot, rehearse)"),
    ("rehearse.candidate", 3, "job.yaml: rehearse.candidate: unknown field (allowed here: "
                              "candidates)"),
    ("rehearse.candidates", "five", "job.yaml: rehearse.candidates: Input should be a valid "
                                    "integer, got 'five'"),
    ("rehearse.candidates", 51, "job.yaml: rehearse.candidates: Input should be less than or "
                                "equal to 50, got 51"),
    ("rehearse.candidates", 2.0, "job.yaml: rehearse.candidates: Input should be a valid "
                                 "integer, got 2.0"),
    ("buffer.1", " ", "job.yaml: buffer.1: String should have at least 1 character, got ' '"),
    ("buffer", [f"o{i}" for i in range(11)], "job.yaml: buffer: List should have at most 10 "
                                             "items after validation, not 11, got ['o0'"),
    ("buffer", [], "job.yaml: buffer: List should have at least 1 item after validation, not 0"),
    ("buffer.0", 7, "job.yaml: buffer.0: Input should be a valid string, got 7"),
    ("order", "random", "job.yaml: order: Input should be 'fixed', 'decreasing' or "
                        "'controllable', got 'random'"),
    ("camera.pose", ..., "job.yaml: camera.pose: missing (required)"),
    ("container.size", [0.32, 0.32], "job.yaml: container.size: List should have at least 3 "
                                     "items"),
    ("container.size", [0.32, 32, 0.3], "job.yaml: container.size.1: 32 m is outside (0.05, 3] m "
                                        "(inner size in metres)"),
    ("container.size", [0.32, 0.32, 0.04], "job.yaml: container.size.2: 0.04 m is outside"),
    ("camera.pose", {"matrix": np.diag([1.1, -1.1, -1.1, 1]).tolist()},
     "job.yaml: camera.pose.matrix: not a rigid transform (R R^T deviates by 0.21"),
    ("camera.pose.rotation_xyzw", [1, 0, 0, 0.3],
     "job.yaml: camera.pose.rotation_xyzw: quaternion norm is 1.04403, not 1"),
    ("camera.pose.rotation_xyzw", [0, 0, 0, 1],
     "job.yaml: camera.pose: the container's floor centre is behind the camera (z = -0.9 m"),
    ("pick.pose.translation", [0, 0, "up"],
     "job.yaml: pick.pose.translation: must be a list of 3 numbers"),
    ("frames.0", "depth_1.npy", "job.yaml: frames.0: file 'depth_1.npy' does not exist"),
    ("camera.info", "info.json", "job.yaml: camera.info: file 'info.json' does not exist"),
    ("camera.info", ..., "job.yaml: camera.info: missing (required unless a frame is a bag"),
    ("camera.info_topic", "/x", "job.yaml: camera.info_topic: only used when camera.info is left"),
    ("objects", "meshes", "job.yaml: objects: folder 'meshes' does not exist"),
])
def test_job_errors_name_file_and_field(tmp_path: Path, dotted: str, value: Any,
                                        expected: str) -> None:
    path = write_job(tmp_path, _changed(job_data(), dotted, value))
    assert job_error(path).startswith(expected)


def test_job_error_counts_the_other_problems(tmp_path: Path) -> None:
    data = job_data(order="random", method=3, buffer=[""])
    assert job_error(write_job(tmp_path, data)) == (
        "job.yaml: buffer.0: String should have at least 1 character, got '' (+2 more)")


def test_job_file_syntax_errors(tmp_path: Path) -> None:
    write_job(tmp_path)
    (tmp_path / "job.yaml").write_text("container:\n  size: [0.3, 0.3\nbuffer: [a]\n")
    assert job_error(tmp_path / "job.yaml").startswith("job.yaml: line 3, column 7: invalid YAML")
    (tmp_path / "job.yaml").write_text("buffer: [a]\nframes: [x.npy]\nbuffer: [b]\n")
    assert job_error(tmp_path / "job.yaml") == (
        "job.yaml: line 3, column 1: invalid YAML: key 'buffer' appears twice")
    (tmp_path / "job.yaml").write_text("- a\n- b\n")
    assert job_error(tmp_path / "job.yaml").startswith("job.yaml: a job must be a mapping")
    (tmp_path / "job.json").write_text('{"buffer": ["a"],\n\n "frames": [}')
    assert job_error(tmp_path / "job.json").startswith("job.json: line 3, column 13: invalid JSON")
    assert job_error(tmp_path / "nothing.yaml") == "nothing.yaml: file does not exist"
    (tmp_path / "job.toml").write_text("")
    assert job_error(tmp_path / "job.toml").startswith("job.toml: unknown file type '.toml'")


def test_job_errors_inside_referenced_files(tmp_path: Path) -> None:
    path = write_job(tmp_path, frame=plane()[:, :60])
    assert job_error(path) == ("job.yaml: frames.0: depth_0.npy: 48x60 image but camera_info "
                               "says 48x64 (height x width)")
    path = write_job(tmp_path, frame=plane() * 1000)
    assert job_error(path).startswith("job.yaml: frames.0: depth_0.npy: depth values look like "
                                      "millimetres (median 800")
    write_job(tmp_path)
    write_info(tmp_path, width=9000)
    assert job_error(path) == "job.yaml: camera.info: camera_info.json: width: must be in " \
                              "[1, 8192] px, got 9000"


def test_objects_folder_is_resolved_against_the_job(tmp_path: Path) -> None:
    (tmp_path / "meshes").mkdir()
    job = load_job(write_job(tmp_path, job_data(objects="meshes")))
    assert job.objects == str((tmp_path / "meshes").resolve())
