"""Depth frames from files: ``.npy``, 16-bit PNG, and ROS 1 / ROS 2 bags (``rosbags``).

Every frame comes back as ``float32[H, W]`` depth along the optical axis in [m], NaN where
the camera gave no depth (0, NaN, inf or a negative value).

A bag gives every ``sensor_msgs/msg/Image`` message of its depth topic, in time order (a
rehearsal scans with all of them, as with several frame files); more than
:data:`MAX_BAG_FRAMES` is an error rather than gigabytes of frames. ROS 2 bags are a folder
with ``metadata.yaml``, or one of its ``.db3``/``.mcap`` files (read through the folder when
its ``metadata.yaml`` is beside it, otherwise on its own with the ROS 2 message types).
"""

from __future__ import annotations

import contextlib
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from planner.npzfile import NpzProblem, read_npy
from realcell.camera_info import DEFAULT_DEPTH_SCALE, CameraInfo
from realcell.errors import JobError, one_line

MIN_VALID_FRACTION = 0.01  # a frame with fewer finite positive pixels is all-invalid
MAX_MEDIAN_DEPTH = 20.0  # [m] a larger median depth is millimetres given as metres
MIN_MEDIAN_DEPTH = 0.05  # [m] a smaller median depth is 1000x too small
MAX_BAG_FRAMES = 100  # more images on a bag's depth topic is a recording, not a scan
IMAGE_TYPE = "sensor_msgs/msg/Image"
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"
BAG_SUFFIXES = (".bag", ".db3", ".mcap")
_ENCODINGS = {"16UC1": "u2", "mono16": "u2", "32FC1": "f4"}
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_COLOURS = {0: "greyscale", 2: "RGB", 3: "palette", 4: "greyscale+alpha", 6: "RGBA"}


def is_bag(path: str | Path) -> bool:
    """True for a ROS bag: a ``.bag``, ``.db3`` or ``.mcap`` file, or a folder with
    ``metadata.yaml``."""
    path = Path(path)
    return path.suffix.lower() in BAG_SUFFIXES or (path / "metadata.yaml").is_file()


def load_depth_frames(path: str | Path, info: CameraInfo | None, topic: str | None = None,
                      source: str | None = None) -> list[np.ndarray]:
    """Reads the depth frames of one file or bag.

    Float ``.npy`` (``[H, W]`` or ``[H, W, 1]``, float16/32/64) is metres; integer ``.npy``
    and 16-bit greyscale PNG are scaled by ``info.depth_scale`` (0.001 without ``info``);
    a bag's ``16UC1`` (or ``mono16``) images are scaled so too, ``32FC1`` is metres.
    ``.npy`` files are opened with ``allow_pickle=False``: an object array is an error and
    is never unpickled.

    Args:
        path: ``.npy``, ``.png``, ``.bag``, ``.db3``, ``.mcap`` or a ROS 2 bag folder.
        info: the camera; with it each frame is checked (:func:`check_depth_frame`).
        topic: a bag's depth image topic; default its only ``sensor_msgs/msg/Image`` topic.
        source: the name of the file in messages (default: its name).

    Returns:
        One ``float32[H, W]`` depth image [m] (NaN for missing pixels) for a file, every
        image message of the topic (at most :data:`MAX_BAG_FRAMES`) for a bag.

    Raises:
        JobError: unreadable or unsupported file, wrong dtype, shape, PNG bit depth or image
            encoding, or (with ``info``) a frame :func:`check_depth_frame` rejects.
    """
    path = Path(path)
    source = source or path.name
    scale = info.depth_scale if info is not None else DEFAULT_DEPTH_SCALE
    if not path.exists():
        raise JobError(source, None, "file does not exist")
    if is_bag(path):
        frames = [(f"{source}: {label}", image) for label, image in
                  _bag_images(path, topic, scale, source)]
    elif path.suffix.lower() == ".npy":
        frames = [(source, _npy_depth(path, scale, source))]
    elif path.suffix.lower() == ".png":
        frames = [(source, _png_depth(path, scale, source))]
    else:
        raise JobError(source, None, f"unknown depth file type {path.suffix or '(none)'!r}; give "
                                     ".npy, 16-bit .png, a ROS bag (.bag, .db3, .mcap) or a ROS 2 "
                                     "bag folder")
    if info is None:
        return [_missing_as_nan(image) for _, image in frames]
    return [check_depth_frame(image, info, label) for label, image in frames]


def check_depth_frame(depth: Any, info: CameraInfo, source: str) -> np.ndarray:
    """Checks one depth frame against its camera and for plausible units.

    Args:
        depth: ``[height, width]`` depth in [m] (0, NaN, inf, negative: missing).
        info: the camera that took it.
        source: the frame's name, for messages.

    Returns:
        ``float32[height, width]`` depth in [m], NaN for missing pixels.

    Raises:
        JobError: not the camera's image size, fewer than 1 % finite positive pixels, or a
            median depth above 20 m (millimetres given as metres) or below 0.05 m.
    """
    depth = np.asarray(depth)
    if depth.ndim == 3 and depth.shape[2] == 1:
        depth = depth[..., 0]
    if depth.ndim != 2:
        raise JobError(source, None, f"a depth frame must be 2-D (height x width), got shape "
                                     f"{depth.shape}")
    if depth.dtype.kind not in "uif":
        raise JobError(source, None, f"depth must be numbers, got dtype {depth.dtype}")
    if depth.shape != info.shape:
        raise JobError(source, None, f"{depth.shape[0]}x{depth.shape[1]} image but camera_info "
                                     f"says {info.height}x{info.width} (height x width)")
    depth = _missing_as_nan(depth)
    valid = depth[np.isfinite(depth)]
    fraction = valid.size / depth.size
    if fraction < MIN_VALID_FRACTION:
        raise JobError(source, None, f"all-invalid frame: {fraction:.2%} of the pixels have a "
                                     f"depth (0, NaN and inf are missing; at least "
                                     f"{MIN_VALID_FRACTION:.0%} needed)")
    median = float(np.median(valid))
    if median > MAX_MEDIAN_DEPTH:
        raise JobError(source, None, f"depth values look like millimetres (median {median:.4g}, "
                                     f"read as m): give metres, or an integer image with "
                                     f"depth_scale (m per unit, 0.001 for millimetres)")
    if median < MIN_MEDIAN_DEPTH:
        raise JobError(source, None, f"depth values look 1000x too small (median {median:.4g} m; "
                                     f"at least {MIN_MEDIAN_DEPTH:g} m expected): give metres, "
                                     f"or check depth_scale")
    return depth


def _missing_as_nan(depth: np.ndarray) -> np.ndarray:
    """``float32`` depth with 0, negative, NaN and inf as NaN."""
    depth = np.asarray(depth)
    if depth.ndim == 3 and depth.shape[2] == 1:
        depth = depth[..., 0]
    out = depth.astype(np.float32)
    with np.errstate(invalid="ignore"):
        out[~(np.isfinite(out) & (out > 0))] = np.nan
    return out


def _npy_depth(path: Path, scale: float, source: str) -> np.ndarray:
    """A ``.npy`` depth frame in [m]: float as metres, integers times ``scale``."""
    try:
        with path.open("rb") as handle:
            magic = handle.read(6)
    except OSError as err:
        raise JobError(source, None, f"cannot be read: {one_line(err)}") from None
    if magic != b"\x93NUMPY":
        kind = "an .npz archive" if magic[:2] == b"PK" else "no .npy header"
        raise JobError(source, None, f"not a .npy file ({kind}); save one array with numpy.save")
    try:
        array = read_npy(path)  # never unpickled; the header checked against the file's size
    except NpzProblem as err:
        if "object array" in str(err):
            raise JobError(source, None, "holds an object array (pickled data, never loaded "
                                         "here); save a float or uint16 array") from None
        raise JobError(source, None, f"not a readable .npy file: {one_line(err)}") from None
    return depth_from_array(array, scale, source)


def depth_from_array(array: Any, depth_scale: float, source: str) -> np.ndarray:
    """A depth frame in [m] from an array: float as metres, integers times ``depth_scale``.

    Args:
        array: ``[H, W]`` or ``[H, W, 1]`` float (metres) or integer (units) depth.
        depth_scale: [m] per unit of an integer image.
        source: the array's name, for messages.

    Returns:
        ``float32[H, W]`` depth in [m], NaN for missing pixels (0, negative, NaN, inf).

    Raises:
        JobError: not 2-D (or H x W x 1), or not a float or integer dtype.
    """
    array = np.asarray(array)
    if array.ndim == 3 and array.shape[2] == 1:
        array = array[..., 0]
    if array.ndim != 2:
        raise JobError(source, None, f"a depth frame must be H x W or H x W x 1, got shape "
                                     f"{array.shape}")
    if array.dtype.kind == "f":
        return _missing_as_nan(array)
    if array.dtype.kind in "ui":
        return _scaled(array, depth_scale)
    raise JobError(source, None, f"dtype {array.dtype} is not depth: give float metres or an "
                                 "unsigned integer image with depth_scale")


def _scaled(array: np.ndarray, scale: float) -> np.ndarray:
    """An integer depth image times ``scale`` in [m], 0 (and negative) as NaN."""
    metres = (array.astype(np.float64) * scale).astype(np.float32)
    metres[array <= 0] = np.nan
    return metres


def _png_depth(path: Path, scale: float, source: str) -> np.ndarray:
    """A 16-bit greyscale PNG depth frame times ``scale`` in [m]."""
    try:
        size = path.stat().st_size
        if size > MAX_PNG_BYTES:
            raise JobError(source, None, f"{size} bytes: larger than {MAX_PNG_BYTES}")
        data = path.read_bytes()
    except OSError as err:
        raise JobError(source, None, f"cannot be read: {one_line(err)}") from None
    header = data[:33]
    if len(header) < 33 or header[:8] != _PNG_SIGNATURE or header[12:16] != b"IHDR":
        raise JobError(source, None, "not a PNG file")
    damage = _png_damage(data)
    if damage is not None:  # decoders fill a cut-off image with zeros without a word
        raise JobError(source, None, f"damaged PNG: {damage}")
    bits, colour = header[24], header[25]
    if bits != 16 or colour != 0:
        kind = _PNG_COLOURS.get(colour, f"colour type {colour}")
        raise JobError(source, None, f"PNG is {bits}-bit {kind}; a depth PNG must be 16-bit "
                                     "single-channel (greyscale)")
    import imageio.v3 as iio  # only PNG frames need imageio (and its Pillow plugin)

    try:
        image = np.asarray(iio.imread(path))
    except Exception as err:  # decoder errors have no common base class
        raise JobError(source, None, f"cannot decode the PNG: {one_line(err)}") from None
    if image.ndim != 2 or image.dtype != np.uint16:
        raise JobError(source, None, f"PNG decoded as {image.dtype} {image.shape}, not a 16-bit "
                                     "single-channel image")
    return _scaled(image, scale)


MAX_PNG_BYTES = 2**30
"""Largest PNG depth frame read [bytes]."""


def _png_damage(data: bytes) -> str | None:
    """What is wrong with a PNG's chunk structure (a bad CRC, a cut-off chunk, no IEND,
    bytes after it), or None."""
    at = len(_PNG_SIGNATURE)
    while at + 12 <= len(data):
        length = int.from_bytes(data[at:at + 4], "big")
        kind = data[at + 4:at + 8]
        end = at + 12 + length
        if end > len(data):
            return f"chunk {kind!r} is cut off"
        crc = int.from_bytes(data[end - 4:end], "big")
        if zlib.crc32(data[at + 4:end - 4]) != crc:
            return f"chunk {kind!r} fails its CRC"
        at = end
        if kind == b"IEND":
            return None if at == len(data) else f"{len(data) - at} bytes after the end"
    return "cut off (no IEND chunk)"


def read_bag_camera_info(path: str | Path, topic: str | None = None,
                         source: str | None = None) -> CameraInfo:
    """The camera info recorded in a bag.

    Every message of the topic must agree (size, K, D, model); the bag's 16-bit depth
    images are then taken as millimetres (``depth_scale`` 0.001, REP 118).

    Args:
        path: ``.bag``, ``.db3``, ``.mcap`` or a ROS 2 bag folder.
        topic: the ``sensor_msgs/msg/CameraInfo`` topic; default the bag's only one.
        source: the bag's name in messages (default: its name).

    Raises:
        JobError: no (or several) CameraInfo topics, none on ``topic``, messages that
            disagree, or bad values.
    """
    path = Path(path)
    source = source or path.name
    if not path.exists():
        raise JobError(source, None, "file does not exist")
    with _open_bag(path, source) as bag:
        name = _pick_topic(bag, topic, CAMERA_INFO_TYPE, source)
        infos = []
        for index, message in enumerate(bag.messages(name)):
            fields = {key: getattr(message, key, None) for key in
                      ("width", "height", "distortion_model", "binning_x", "binning_y")}
            fields["k"] = _field(message, "k")
            fields["d"] = _field(message, "d")
            infos.append(CameraInfo.from_mapping(fields, f"{source}: {name} message {index}"))
    if not infos:
        raise JobError(source, None, f"topic {name} has no messages")
    first = infos[0]
    for index, other in enumerate(infos[1:], start=1):
        if (other.shape != first.shape or other.distortion_model != first.distortion_model
                or not np.array_equal(other.K, first.K) or not np.array_equal(other.D, first.D)):
            raise JobError(source, None, f"{name} message {index} differs from message 0 (the "
                                         "calibration changes within the bag)")
    return first


def _field(message: Any, name: str) -> Any:
    """A CameraInfo array field by its ROS 2 (``k``) or ROS 1 (``K``) name."""
    value = getattr(message, name, None)
    return getattr(message, name.upper(), None) if value is None else value


def _bag_images(path: Path, topic: str | None, scale: float,
                source: str) -> list[tuple[str, np.ndarray]]:
    """Every depth image of a bag's image topic, with a label for messages."""
    with _open_bag(path, source) as bag:
        name = _pick_topic(bag, topic, IMAGE_TYPE, source)
        images = []
        for index, message in enumerate(bag.messages(name)):
            if index == MAX_BAG_FRAMES:
                raise JobError(source, None, f"topic {name} has more than {MAX_BAG_FRAMES} "
                                             "images; give a bag of the scan only (trim it, "
                                             "e.g. with rosbags-convert or ros2 bag)")
            label = f"{name} message {index}"
            images.append((label, _image_depth(message, scale, f"{source}: {label}")))
    if not images:
        raise JobError(source, None, f"topic {name} has no messages")
    return images


def _image_depth(message: Any, scale: float, source: str) -> np.ndarray:
    """A ``sensor_msgs/Image`` in 16UC1/mono16 (times ``scale``) or 32FC1 as depth in [m]."""
    encoding = str(message.encoding)
    if encoding not in _ENCODINGS:
        raise JobError(source, None, f"encoding {encoding!r} is not a depth image. Available: "
                                     f"{', '.join(_ENCODINGS)}")
    kind = _ENCODINGS[encoding]
    dtype = np.dtype((">" if message.is_bigendian else "<") + kind)
    height, width, step = int(message.height), int(message.width), int(message.step)
    data = np.asarray(message.data, dtype=np.uint8).reshape(-1)
    row = width * dtype.itemsize
    if height < 1 or width < 1 or step < row or data.size < step * height:
        raise JobError(source, None, f"{height}x{width} {encoding} image with step {step} does "
                                     f"not fit its {data.size} bytes")
    rows = data[: step * height].reshape(height, step)[:, :row]
    image = np.ascontiguousarray(rows).view(dtype).reshape(height, width)
    return _missing_as_nan(image) if kind == "f4" else _scaled(image, scale)


class _Bag:
    """A readable bag: its topics and message types, and deserialised messages by topic."""

    def __init__(self, connections: list[Any], read: Any, deserialize: Any) -> None:
        self.connections = connections
        self._read = read
        self._deserialize = deserialize

    @property
    def topics(self) -> dict[str, str]:
        """Topic name -> message type."""
        return {c.topic: c.msgtype for c in self.connections}

    def messages(self, topic: str) -> Iterator[Any]:
        """The topic's messages in time order, deserialised."""
        connections = [c for c in self.connections if c.topic == topic]
        for connection, _, raw in self._read(connections):
            yield self._deserialize(raw, connection.msgtype)


@contextlib.contextmanager
def _open_bag(path: Path, source: str) -> Iterator[_Bag]:
    """Opens a ROS 1 or ROS 2 bag with ``rosbags``; its errors become :class:`JobError`."""
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.rosbag1 import ReaderError as Reader1Error
    from rosbags.rosbag2 import ReaderError as Reader2Error
    from rosbags.serde import SerdeError
    from rosbags.typesys import Stores, TypesysError, get_typestore

    errors = (AnyReaderError, Reader1Error, Reader2Error, SerdeError, TypesysError, OSError,
              KeyError, ValueError)

    folder = path if path.is_dir() else path.parent
    try:
        if path.suffix.lower() == ".bag" or (folder / "metadata.yaml").is_file():
            bag_path = path if path.suffix.lower() == ".bag" else folder
            with AnyReader([bag_path], default_typestore=get_typestore(Stores.LATEST)) as reader:
                yield _Bag(list(reader.connections), reader.messages, reader.deserialize)
        else:
            with _storage_reader(path) as storage:
                typestore = get_typestore(Stores.LATEST)
                yield _Bag(list(storage.connections), storage.messages,
                           typestore.deserialize_cdr)
    except JobError:
        raise
    except errors as err:  # what rosbags raises on a broken or foreign bag
        raise JobError(source, None, f"cannot read the bag: {one_line(err)}") from None


@contextlib.contextmanager
def _storage_reader(path: Path) -> Iterator[Any]:
    """A bare ROS 2 storage file (``.db3`` or ``.mcap`` without its ``metadata.yaml``)."""
    if path.suffix.lower() == ".db3":
        from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader as Storage
    else:
        from rosbags.rosbag2.storage_mcap import McapReader as Storage
    storage = Storage(path)
    storage.open()
    try:
        yield storage
    finally:
        storage.close()


def _pick_topic(bag: _Bag, topic: str | None, msgtype: str, source: str) -> str:
    """``topic`` checked against the bag, or the bag's only topic of ``msgtype``."""
    topics = bag.topics
    matching = sorted(name for name, kind in topics.items() if kind == msgtype)
    short = msgtype.replace("/msg/", "/")
    if topic is not None:
        if topic not in topics:
            raise JobError(source, None, f"topic {topic!r} is not in the bag. {short} topics: "
                                         f"{', '.join(matching) or 'none'}")
        if topics[topic] != msgtype:
            raise JobError(source, None, f"topic {topic!r} carries {topics[topic]}, not {msgtype}")
        return topic
    if len(matching) == 1:
        return matching[0]
    if not matching:
        listed = ", ".join(f"{name} ({kind})" for name, kind in sorted(topics.items()))
        raise JobError(source, None, f"no {short} topic in the bag (topics: {listed or 'none'})")
    raise JobError(source, None, f"several {short} topics ({', '.join(matching)}): name one "
                                 "(camera.topic / camera.info_topic in a job)")
