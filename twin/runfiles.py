"""One validating loader per file format of a run directory (see :mod:`twin.runlog`).

``run.json`` (:func:`load_run_json`), ``metrics.json`` (:func:`load_metrics`), a step file
``steps/NNNN.npz`` (:func:`load_step`) and ``trajectory.npz`` (:func:`load_trajectory_file`).
Each takes the file's path, and a damaged, truncated or hostile file (zero bytes, a cut-off
archive, flipped bits, wrong JSON types, NaN where a value must be finite, a pickled object
array, an absurd size) raises :class:`RunFileError` with a one-line message that starts with
the path: ``PATH: what is wrong``. Nothing is unpickled; JSON numbers must be finite.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ValidationError

from planner.container import ContainerSpec
from planner.errors import InputFileError, PlannerError
from planner.npzfile import NUMERIC_KINDS, ArraySpec, NpzProblem, check_array, read_npz
from twin.runschema import MetricsRecord, RunRecord

RUN_FORMAT = "sdfpack-run"
RUN_FORMAT_VERSION = 1
MAX_JSON_BYTES = 256 * 2**20
"""Largest ``run.json`` or ``metrics.json`` read [bytes] (a 100-step run's is about 3 MB)."""

MAX_METRES = 100.0
"""Largest magnitude of a height or point in a step file [m]."""

MAX_QPOS = 1e4
"""Largest magnitude of a trajectory's qpos entry (radians, metres, quaternion parts)."""

MAX_SECONDS = 1e7
"""Largest trajectory time [s]."""


class RunDirError(PlannerError):
    """A run directory is missing, truncated, or of an unknown format."""


class RunFileError(RunDirError, InputFileError):
    """A file of a run directory is missing, damaged or malformed: an
    :class:`~planner.errors.InputFileError` (one line that starts with the file's path) of
    a run directory.

    Attributes:
        path: the file.
        problem: what is wrong with it.
    """

    def __init__(self, path: str | os.PathLike, problem: str) -> None:
        InputFileError.__init__(self, Path(path), problem)


@dataclass(frozen=True)
class Trajectory:
    """A run's ``trajectory.npz``.

    Attributes:
        time: ``float64[T]`` frame times [s], non-decreasing.
        qpos: ``float64[T, nq]`` every body's qpos at those times.
    """

    time: np.ndarray
    qpos: np.ndarray


def read_json(path: str | os.PathLike) -> Any:
    """A JSON document; NaN, infinity and numbers that overflow to them are refused.

    Raises:
        RunFileError: missing, too large, not UTF-8, not JSON.
    """
    path = Path(path)
    if not path.is_file():
        raise RunFileError(path, "no such file" if not path.exists() else "is not a file")
    try:
        size = path.stat().st_size
        if size > MAX_JSON_BYTES:
            raise RunFileError(path, f"{size} bytes: larger than {MAX_JSON_BYTES}")
        return json.loads(path.read_bytes().decode("utf-8"), parse_constant=_no_constant,
                          parse_float=_finite_float)
    except RunFileError:
        raise
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise RunFileError(path, f"unreadable: {type(exc).__name__}: {exc}") from None


def _no_constant(name: str) -> float:
    raise ValueError(f"{name} is not a JSON number")


def _finite_float(text: str) -> float:
    value = float(text)
    if not np.isfinite(value):
        raise ValueError(f"number {text[:40]} overflows")
    return value


def _validate(path: Path, model: type[BaseModel], record: Any) -> None:
    """Validates ``record`` against ``model``; the first problem names its field."""
    try:
        model.model_validate(record)
    except ValidationError as exc:
        errors = exc.errors(include_url=False)
        first = errors[0]
        where = ".".join(str(p) for p in first["loc"]) or "top level"
        got = repr(first.get("input"))
        got = got if len(got) <= 60 else got[:57] + "..."
        more = f" (and {len(errors) - 1} more problems)" if len(errors) > 1 else ""
        message = first["msg"].removeprefix("Value error, ")
        shown = "" if first["type"] == "missing" else f", got {got}"
        raise RunFileError(path, f"{where}: {message}{shown}{more}") from None


def load_run_json(path: str | os.PathLike) -> dict:
    """``run.json``: format, version and schema (:class:`twin.runschema.RunRecord`) checked.

    Returns:
        The JSON record as it is in the file.

    Raises:
        RunFileError: a missing, damaged or malformed file, another format or version.
    """
    path = Path(path)
    run = read_json(path)
    if not isinstance(run, dict) or run.get("format") != RUN_FORMAT:
        raise RunFileError(path, "not an sdfpack run (no 'format': 'sdfpack-run')")
    if run.get("version") != RUN_FORMAT_VERSION:
        raise RunFileError(path, f"format version {run.get('version')!r}; this sdfpack reads "
                                 f"version {RUN_FORMAT_VERSION}")
    _validate(path, RunRecord, run)
    return run


def load_metrics(path: str | os.PathLike) -> dict:
    """``metrics.json`` (:class:`twin.runschema.MetricsRecord`).

    Raises:
        RunFileError: a missing, damaged or malformed file.
    """
    path = Path(path)
    metrics = read_json(path)
    _validate(path, MetricsRecord, metrics)
    return metrics


_HEIGHTS = ArraySpec("f", 2, finite=True, low=-MAX_METRES, high=MAX_METRES)
_STEP_ARRAYS: dict[str, ArraySpec] = {
    "heightmap_before": _HEIGHTS,
    "heightmap_after": _HEIGHTS,
    "observed": ArraySpec("b", 2),
    "tsdf": ArraySpec("f", 3, finite=True),
    "cloud": ArraySpec("f", 2, finite=True, low=-MAX_METRES, high=MAX_METRES),
    "trajectory_time": ArraySpec("f", 1, finite=True, low=0.0, high=MAX_SECONDS),
    "trajectory_qpos": ArraySpec("f", 2, finite=True, low=-MAX_QPOS, high=MAX_QPOS),
    "sim_state": ArraySpec("f", 1, finite=True),
    "sim_used": ArraySpec("iu", 1, low=0),
    "sim_placed": ArraySpec("iu", 1, low=0),
}
_MAP_ARRAYS: dict[str, ArraySpec] = {  # score maps: +inf cost and NaN terms where infeasible
    "cost": ArraySpec("f", 2, no_nan=True, low=-1e12),
    "z": ArraySpec("f", 2, finite=True, low=-MAX_METRES, high=MAX_METRES),
    "term": ArraySpec("f", 2),
}
_MAP_KEY = re.compile(r"^(cost|z|term_[A-Za-z0-9_]+?)_(b\d+_r\d+)$")
_REQUIRED = ("heightmap_before", "heightmap_after")
_TOGETHER = (("trajectory_time", "trajectory_qpos"), ("sim_state", "sim_used", "sim_placed"))


def load_step(path: str | os.PathLike, container: ContainerSpec | None = None,
              keys: Collection[str] | None = None) -> dict[str, np.ndarray]:
    """A step file ``steps/NNNN.npz``: keys, dtypes, shapes and values checked.

    Args:
        path: the step file.
        container: the run's container (its grid is the heightmaps' and TSDF's shape).
        keys: read only these arrays (the ones present; the file's keys are checked all
            the same); None reads all.

    Raises:
        RunFileError: a missing, damaged or malformed file.
    """
    path = Path(path)
    try:
        contents = read_npz(path, keys)
        names = set(contents.names)
        missing = [k for k in _REQUIRED if k not in names]
        if missing:
            raise NpzProblem(f"no array '{missing[0]}'")
        for group in _TOGETHER:
            if 0 < len(names.intersection(group)) < len(group):
                raise NpzProblem(f"holds only some of {', '.join(group)}")
        arrays = contents.arrays
        for key, array in arrays.items():
            check_array(key, array, _step_spec(key))
        _check_step_shapes(arrays, container)
    except NpzProblem as exc:
        raise RunFileError(path, str(exc)) from None
    return arrays


def _step_spec(key: str) -> ArraySpec:
    """The spec of a step file's array; an array a later writer may add is any numeric
    array."""
    if key in _STEP_ARRAYS:
        return _STEP_ARRAYS[key]
    match = _MAP_KEY.match(key)
    if match is not None:
        return _MAP_ARRAYS[match.group(1).split("_")[0]]
    return _ANY


_ANY = ArraySpec(NUMERIC_KINDS, None)


def _check_step_shapes(arrays: dict[str, np.ndarray], container: ContainerSpec | None) -> None:
    grid = container.grid_shape if container is not None else None
    shapes = {k: arrays[k].shape for k in ("heightmap_before", "heightmap_after", "observed")
              if k in arrays}
    for key, shape in shapes.items():
        expected = grid or next(iter(shapes.values()))
        if shape != tuple(expected):
            raise NpzProblem(f"array '{key}' has shape {shape}, expected {tuple(expected)}")
    if "tsdf" in arrays and container is not None and \
            arrays["tsdf"].shape != container.voxel_shape:
        raise NpzProblem(f"array 'tsdf' has shape {arrays['tsdf'].shape}, expected "
                         f"{container.voxel_shape}")
    if "cloud" in arrays and arrays["cloud"].shape[1:] != (3,):
        raise NpzProblem(f"array 'cloud' has shape {arrays['cloud'].shape}, expected (N, 3)")
    if "trajectory_time" in arrays:
        _check_frames("trajectory_time", arrays["trajectory_time"], "trajectory_qpos",
                      arrays.get("trajectory_qpos"), allow_empty=True)
    for key, array in arrays.items():
        match = _MAP_KEY.match(key)
        if match is None:
            continue
        cost = arrays.get(f"cost_{match.group(2)}")
        if cost is not None and array.shape != cost.shape:
            raise NpzProblem(f"array '{key}' has shape {array.shape}, its cost map "
                             f"{cost.shape}")
        if grid is not None and any(n > g for n, g in zip(array.shape, grid, strict=True)):
            raise NpzProblem(f"array '{key}' has shape {array.shape}, larger than the "
                             f"container grid {grid}")


def _check_frames(time_key: str, time: np.ndarray, qpos_key: str, qpos: np.ndarray | None,
                  allow_empty: bool) -> None:
    if not allow_empty and len(time) == 0:
        raise NpzProblem(f"array '{time_key}' is empty")
    if np.any(np.diff(time) < 0):
        raise NpzProblem(f"array '{time_key}' goes back in time")
    if qpos is not None and (len(qpos) != len(time) or (len(qpos) and qpos.shape[1] == 0)):
        raise NpzProblem(f"array '{qpos_key}' has shape {qpos.shape}, expected "
                         f"({len(time)}, nq)")


_TRAJECTORY_ARRAYS = {"time": _STEP_ARRAYS["trajectory_time"],
                      "qpos": _STEP_ARRAYS["trajectory_qpos"]}


def load_trajectory_file(path: str | os.PathLike) -> Trajectory:
    """``trajectory.npz``: ``time [T]`` and ``qpos [T, nq]``, finite, ``T >= 1``.

    Raises:
        RunFileError: a missing, damaged or malformed file.
    """
    path = Path(path)
    try:
        contents = read_npz(path)
        if set(contents.names) != set(_TRAJECTORY_ARRAYS):
            raise NpzProblem(f"holds arrays {sorted(contents.names)}, expected "
                             f"{sorted(_TRAJECTORY_ARRAYS)}")
        arrays = contents.arrays
        for key, spec in _TRAJECTORY_ARRAYS.items():
            check_array(key, arrays[key], spec)
        _check_frames("time", arrays["time"], "qpos", arrays["qpos"], allow_empty=False)
    except NpzProblem as exc:
        raise RunFileError(path, str(exc)) from None
    return Trajectory(time=arrays["time"].astype(np.float64),
                      qpos=arrays["qpos"].astype(np.float64))
