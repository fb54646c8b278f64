"""Depth-camera intrinsics in ROS ``sensor_msgs/CameraInfo`` terms, and undistortion.

ROS puts pixel centres at integer image coordinates (pixel ``(u, v)`` covers
``[u - 0.5, u + 0.5]``); :func:`planner.depth.backproject` puts them at ``u + 0.5``. The same
camera therefore has ``cx + 0.5`` and ``cy + 0.5`` in the planner
(:meth:`CameraInfo.planner_intrinsics`).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from realcell.errors import JobError, one_line
from realcell.poses import numbers

MAX_SIDE_PX = 8192
DEFAULT_DEPTH_SCALE = 0.001  # [m per unit] of integer depth images (REP 118: millimetres)
DISTORTION_MODELS = ("plumb_bob", "rational_polynomial", "equidistant", "")
_COEFFICIENTS = {"plumb_bob": (4, 5), "rational_polynomial": (8,), "equidistant": (4,), "": ()}
# CameraInfo fields this loader reads past (rectification and projection, binning, ROI are
# checked below where they would change the intrinsics).
_IGNORED = {"header", "r", "R", "p", "P"}


@dataclass(frozen=True, eq=False)
class CameraInfo:
    """One depth camera's image size, pinhole model, lens distortion and depth units.

    Attributes:
        width: image width in [px].
        height: image height in [px].
        K: ``float64[3, 3]`` pinhole matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` in [px],
            ROS convention (pixel centres at integer coordinates).
        D: ``float64[n]`` distortion coefficients of ``distortion_model`` (may be empty).
        distortion_model: ``"plumb_bob"``, ``"rational_polynomial"``, ``"equidistant"`` or
            ``""`` (none).
        depth_scale: [m] per unit of an integer depth image (0.001: millimetres).
    """

    width: int
    height: int
    K: np.ndarray
    D: np.ndarray
    distortion_model: str
    depth_scale: float = DEFAULT_DEPTH_SCALE

    @classmethod
    def from_mapping(cls, data: Any, source: str) -> CameraInfo:
        """Camera info from ``sensor_msgs/CameraInfo`` fields.

        Accepts ``width``, ``height``, ``k`` (9 values row-major, or 3x3; ``K`` too), ``d``
        (``D``; may be empty), ``distortion_model`` (``none`` or null for none) and
        ``depth_scale`` (default 0.001 m per unit). ``header``, ``r``, ``p`` are read past;
        ``binning_x``/``binning_y`` above 1 and a partial ``roi`` are errors. The
        ``camera_calibration`` YAML names (``image_width``, ``image_height``,
        ``camera_matrix``, ``distortion_coefficients`` ...) are accepted as well.

        Args:
            data: the mapping.
            source: the file (or field) it came from, for messages.

        Raises:
            JobError: a missing or unknown field, or a value out of range.
        """
        if not isinstance(data, Mapping):
            raise JobError(source, None, f"camera info must be a mapping of CameraInfo fields, "
                                         f"got {type(data).__name__}")
        data = _ros_names(dict(data), source)
        known = {"width", "height", "k", "K", "d", "D", "distortion_model", "depth_scale",
                 "binning_x", "binning_y", "roi"} | _IGNORED
        if unknown := sorted(set(data) - known):
            raise JobError(source, unknown[0], "unknown field (expected width, height, k, d, "
                                               "distortion_model, depth_scale)")
        for upper, lower in (("K", "k"), ("D", "d")):
            if upper in data:
                if lower in data:
                    raise JobError(source, lower, f"given twice (as {lower} and {upper})")
                data[lower] = data.pop(upper)
        for name in ("width", "height", "k"):
            if name not in data:
                raise JobError(source, name, "missing")
        width = _side(data["width"], source, "width")
        height = _side(data["height"], source, "height")
        k = data["k"]
        K = numbers(k, (3, 3) if _nested(k) else (9,), source, "k").reshape(3, 3)
        d = data.get("d")
        d = [] if d is None else d
        if not isinstance(d, (list, tuple, np.ndarray)):
            raise JobError(source, "d", f"must be a list of numbers (may be empty), got {d!r}")
        D = numbers(d, (len(d),), source, "d")
        model = data.get("distortion_model")
        model = "" if model is None or model == "none" else model
        scale = data.get("depth_scale", DEFAULT_DEPTH_SCALE)
        _check_binning(data, width, height, source)
        info = cls(width, height, K, D, model,
                   float(scale) if _real(scale) else scale)  # type: ignore[arg-type]
        info._validate(source)
        object.__setattr__(info, "K", _frozen(K))
        object.__setattr__(info, "D", _frozen(D))
        return info

    def _validate(self, source: str) -> None:
        """Raises :class:`JobError` unless every field is in range."""
        K = self.K
        fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
        if not (fx > 0 and fy > 0):
            raise JobError(source, "k", f"fx and fy must be > 0 px, got fx={fx:g}, fy={fy:g}")
        if K[0, 1] != 0 or K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
            raise JobError(source, "k", "must be [fx, 0, cx, 0, fy, cy, 0, 0, 1] (no skew)")
        if not (-0.5 <= cx <= self.width - 0.5 and -0.5 <= cy <= self.height - 0.5):
            raise JobError(source, "k", f"principal point ({cx:g}, {cy:g}) px lies outside the "
                                        f"{self.width}x{self.height} image")
        if not isinstance(self.distortion_model, str) or (
                self.distortion_model not in DISTORTION_MODELS):
            raise JobError(source, "distortion_model",
                           f"{self.distortion_model!r} is not supported. Available: "
                           "plumb_bob, rational_polynomial, equidistant, none")
        counts = _COEFFICIENTS[self.distortion_model]
        if len(self.D) and len(self.D) not in counts:
            expected = " or ".join(map(str, counts)) if counts else "no"
            raise JobError(source, "d", f"{len(self.D)} coefficients for distortion model "
                                        f"{self.distortion_model or 'none'!r}; it takes {expected}")
        scale = self.depth_scale
        if not _real(scale) or not 0 < scale <= 1:
            raise JobError(source, "depth_scale", f"must be in (0, 1] m per unit (0.001 for "
                                                  f"millimetres), got {scale!r}")

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)`` of the camera's images in [px]."""
        return self.height, self.width

    @property
    def distorted(self) -> bool:
        """True when any distortion coefficient is non-zero."""
        return bool(np.any(self.D != 0))

    def planner_intrinsics(self) -> np.ndarray:
        """The pinhole matrix in :mod:`planner.scan`'s pixel convention.

        ROS puts pixel centres at integer coordinates, :func:`planner.depth.backproject` at
        ``u + 0.5``: the principal point moves by half a pixel.

        Returns:
            ``float64[3, 3]`` ``K`` with ``cx + 0.5`` and ``cy + 0.5`` [px].
        """
        K = np.array(self.K, dtype=np.float64)
        K[0, 2] += 0.5
        K[1, 2] += 0.5
        return K

    def distort_normalised(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The forward lens model on normalised image coordinates (``x = X / Z``, ``y = Y / Z``).

        Args:
            x: ideal normalised coordinates to the right (any shape).
            y: ideal normalised coordinates down (same shape).

        Returns:
            The distorted normalised coordinates, as OpenCV's and ROS's ``image_geometry``
            models define them.
        """
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        if not self.distorted:
            return x.copy(), y.copy()
        d = np.zeros(8)
        d[: len(self.D)] = self.D
        r2 = x * x + y * y
        if self.distortion_model == "equidistant":
            r = np.sqrt(r2)
            theta = np.arctan(r)
            t2 = theta * theta
            theta_d = theta * (1 + t2 * (d[0] + t2 * (d[1] + t2 * (d[2] + t2 * d[3]))))
            scale = np.divide(theta_d, r, out=np.ones_like(r), where=r > 1e-12)
            return x * scale, y * scale
        k1, k2, p1, p2, k3, k4, k5, k6 = d
        radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return xd, yd

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixel coordinates (ROS convention) of optical-frame points, with distortion.

        Args:
            points: ``[N, 3]`` points in the optical frame in [m] (z forward, > 0).

        Returns:
            ``float64[N, 2]`` ``(u, v)`` in [px], pixel centres at integers.
        """
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        xd, yd = self.distort_normalised(points[:, 0] / points[:, 2], points[:, 1] / points[:, 2])
        K = self.K
        return np.stack([K[0, 0] * xd + K[0, 2], K[1, 1] * yd + K[1, 2]], axis=1)

    def undistort_depth(self, depth: np.ndarray) -> np.ndarray:
        """Resamples a depth image of this (distorting) camera onto the ideal pinhole image of
        the same ``K``.

        Each ideal pixel's normalised ray goes through the forward lens model
        (:meth:`distort_normalised`) and takes the nearest distorted pixel's depth; rays
        that land outside the image are NaN. Depth along the optical axis does not change
        with the lens model, so the values are copied, not rescaled. With all-zero ``D`` the
        image comes back unchanged (a float32 copy).

        Args:
            depth: ``[height, width]`` depth image in [m] (NaN for missing pixels).

        Returns:
            ``float32[height, width]`` depth in [m], NaN where no distorted pixel maps.
        """
        depth = np.asarray(depth)
        if depth.shape != self.shape:
            raise JobError("depth image", None, f"{depth.shape[0]}x{depth.shape[1]} image "
                           f"but camera_info says {self.height}x{self.width} (height x width)"
                           if depth.ndim == 2 else f"depth must be 2-D, got shape {depth.shape}")
        depth = depth.astype(np.float32)
        if not self.distorted:
            return depth.copy()
        K = self.K
        u, v = np.meshgrid(np.arange(self.width, dtype=np.float64),
                           np.arange(self.height, dtype=np.float64))
        xd, yd = self.distort_normalised((u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1])
        with np.errstate(invalid="ignore"):
            ud = np.rint(K[0, 0] * xd + K[0, 2])
            vd = np.rint(K[1, 1] * yd + K[1, 2])
        inside = (ud >= 0) & (ud < self.width) & (vd >= 0) & (vd < self.height)
        out = np.full(self.shape, np.nan, dtype=np.float32)
        out[inside] = depth[vd[inside].astype(np.int64), ud[inside].astype(np.int64)]
        return out

    def record(self) -> dict[str, Any]:
        """The camera info as JSON-ready CameraInfo fields (:meth:`from_mapping` reads it)."""
        return {"width": self.width, "height": self.height,
                "k": [float(v) for v in self.K.reshape(-1)],
                "d": [float(v) for v in self.D], "distortion_model": self.distortion_model,
                "depth_scale": self.depth_scale}


def load_camera_info(path: str | Path, source: str | None = None) -> CameraInfo:
    """Reads a camera info file (JSON, or YAML by its ``.yaml``/``.yml`` suffix).

    Args:
        path: the file; fields as :meth:`CameraInfo.from_mapping` takes them.
        source: the name to give the file in messages (default: its file name).

    Raises:
        JobError: unreadable file, bad JSON/YAML (with the line), or bad fields.
    """
    path = Path(path)
    source = source or path.name
    return CameraInfo.from_mapping(parse_document(read_document(path, source), path.suffix,
                                                  source), source)


MAX_DOCUMENT_BYTES = 16 * 2**20
"""Largest job or camera info file read [bytes]."""


def read_document(path: Path, source: str) -> str:
    """The text of a job or camera info file.

    Raises:
        JobError: missing, a folder, larger than :data:`MAX_DOCUMENT_BYTES`, not UTF-8.
    """
    if not path.is_file():
        raise JobError(source, None, "file does not exist")
    try:
        size = path.stat().st_size
        if size > MAX_DOCUMENT_BYTES:
            raise JobError(source, None, f"{size} bytes: larger than {MAX_DOCUMENT_BYTES}")
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise JobError(source, None, f"cannot be read: {one_line(err)}") from None


def parse_document(text: str, suffix: str, source: str) -> Any:
    """Parses JSON (``.json``) or YAML (``.yaml``, ``.yml``) text.

    YAML is read safely, with duplicate keys as errors and ``1e-3`` as a number (YAML 1.1
    would make it a string).

    Raises:
        JobError: an unknown suffix, or a syntax error (message with line and column).
    """
    suffix = suffix.lower()
    if suffix == ".json":
        try:
            return json.loads(text)
        except json.JSONDecodeError as err:
            raise JobError(source, None, f"line {err.lineno}, column {err.colno}: invalid JSON: "
                                         f"{err.msg}") from None
        except (ValueError, RecursionError) as err:  # a huge integer, nesting too deep
            raise JobError(source, None, f"invalid JSON: {type(err).__name__}: "
                                         f"{one_line(err)[:200]}") from None
    if suffix in (".yaml", ".yml"):
        try:
            return yaml.load(text, Loader=_StrictLoader)  # a SafeLoader subclass
        except yaml.YAMLError as err:
            mark = getattr(err, "problem_mark", None)
            where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
            problem = getattr(err, "problem", None) or str(err)
            raise JobError(source, None, f"{where}invalid YAML: {one_line(problem)}") from None
        except RecursionError:
            raise JobError(source, None, "invalid YAML: nested too deeply") from None
    raise JobError(source, None, f"unknown file type {suffix or '(none)'!r}; give .json, .yaml "
                                 "or .yml")


class _StrictLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that rejects duplicate keys and reads ``1e-3`` as a float."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        """A mapping; a key given twice is a :class:`yaml.constructor.ConstructorError`."""
        seen: set[Any] = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"key {key!r} appears twice", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


_StrictLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def _ros_names(data: dict[str, Any], source: str) -> dict[str, Any]:
    """``camera_calibration`` YAML names (image_width, camera_matrix, ...) -> CameraInfo's."""
    if "image_width" not in data and "camera_matrix" not in data:
        return data
    renamed: dict[str, Any] = {}
    for key, value in data.items():
        if key in ("image_width", "image_height"):
            renamed[key[len("image_"):]] = value
        elif key in ("camera_matrix", "distortion_coefficients"):
            if not isinstance(value, Mapping) or "data" not in value:
                raise JobError(source, key, "must be a mapping with rows, cols and data")
            renamed["k" if key == "camera_matrix" else "d"] = value["data"]
        elif key in ("rectification_matrix", "projection_matrix", "camera_name"):
            continue
        else:
            renamed[key] = value
    return renamed


def _check_binning(data: Mapping[str, Any], width: int, height: int, source: str) -> None:
    """Binning above 1 and a partial region of interest change K: not supported."""
    for name in ("binning_x", "binning_y"):
        value = data.get(name, 0)
        if value not in (0, 1) or isinstance(value, bool):
            raise JobError(source, name, f"binning {value!r} is not supported (0 or 1)")
    roi = data.get("roi")
    if roi is None:
        return
    if not isinstance(roi, Mapping):
        raise JobError(source, "roi", f"must be a mapping, got {type(roi).__name__}")
    w, h = roi.get("width", 0), roi.get("height", 0)
    if (w, h) not in ((0, 0), (width, height)) or roi.get("x_offset", 0) or roi.get("y_offset", 0):
        raise JobError(source, "roi", "a region of interest other than the whole image is not "
                                      "supported")


def _side(value: Any, source: str, field: str) -> int:
    """An image side in [px]: an int in [1, 8192]."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise JobError(source, field, f"must be a whole number of pixels, got {value!r}")
    if not 1 <= value <= MAX_SIDE_PX:
        raise JobError(source, field, f"must be in [1, {MAX_SIDE_PX}] px, got {value}")
    return int(value)


def _nested(value: Any) -> bool:
    """True when ``value`` is a list of lists (a 3x3 K rather than 9 values)."""
    if isinstance(value, np.ndarray):
        return value.ndim == 2
    return isinstance(value, (list, tuple)) and bool(value) and isinstance(value[0], (list, tuple))


def _real(value: Any) -> bool:
    """True for a finite real non-boolean number."""
    return (isinstance(value, (int, float, np.integer, np.floating))
            and not isinstance(value, (bool, np.bool_)) and math.isfinite(value))


def _frozen(array: np.ndarray) -> np.ndarray:
    """A read-only float64 copy."""
    array = np.array(array, dtype=np.float64)
    array.setflags(write=False)
    return array
