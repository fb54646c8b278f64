"""Property tests: a damaged run-directory file is refused with :class:`RunFileError` (one line
naming the file) or, when the damage left it valid, accepted; no loader raises anything else.

The files are those of a real two-object physics run (``sdfpack pack --mode physics``: it
writes all four formats, ``trajectory.npz`` included, which a geometric run has not), made
once per module. Damage: truncation at a random offset, flipped bytes, inserted bytes, zero
length; for the arrays wrong dtypes and shapes, NaN / inf / huge values, a missing key, a
pickled object array; for the JSON documents wrong types, huge and negative numbers, NaN,
deleted fields. ``SDFPACK_FUZZ_EXAMPLES`` sets the examples per property (default 25); the
``slow``-marked variants run 200 (``pytest -m slow``).
"""

from __future__ import annotations

import argparse
import io
import json
import math
import os
import shutil
import subprocess
import sys
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planner.container import ContainerSpec
from planner.errors import PlannerError
from sdfpack.resume import resumed_args
from twin.captions import end_lines, packed_volumes, sheet_title
from twin.inset import run_insets
from twin.palette import body_rgb
from twin.replay import load_trajectory, step_captions
from twin.runfiles import (
    RunDirError,
    RunFileError,
    load_metrics,
    load_run_json,
    load_step,
    load_trajectory_file,
)
from twin.runlog import read_run
from web.panels import metric_curves, run_terms

ROOT = Path(__file__).resolve().parents[1]
OBJECTS = ["shoe_box", "tea_box"]  # convex built-ins: no CoACD time
EXAMPLES = int(os.environ.get("SDFPACK_FUZZ_EXAMPLES", "25"))
SLOW_EXAMPLES = 200
COMMON = {"deadline": None, "suppress_health_check": [HealthCheck.too_slow]}


@dataclass(frozen=True)
class Source:
    """One real file of the run and how to load a copy of it."""

    name: str
    data: bytes
    load: Callable[[Path], Any]


@dataclass(frozen=True)
class RealRun:
    """The real run's files, and scratch folders for damaged copies (``run``: a whole copy
    of the run directory, for its readers)."""

    sources: dict[str, Source]
    container: ContainerSpec
    scratch: Path
    run: Path

    def write(self, name: str, data: bytes) -> Path:
        """A damaged copy of file ``name`` (overwritten by each example)."""
        path = self.scratch / self.sources[name].name
        path.write_bytes(data)
        return path


@pytest.fixture(scope="module")
def real(tmp_path_factory: pytest.TempPathFactory) -> RealRun:
    tmp = tmp_path_factory.mktemp("fuzz")
    (tmp / "seq.json").write_text(json.dumps({"seed": 0, "objects": OBJECTS,
                                              "sequences": [OBJECTS]}))
    env = {**os.environ, "SDFPACK_CACHE": str(tmp / "cache"), "MUJOCO_GL": "egl"}
    result = subprocess.run(
        [sys.executable, "-m", "sdfpack.cli", "pack", "--mode", "physics", "--camera",
         "160x120", "--sequence", f"{tmp / 'seq.json'}:0", "--out", str(tmp / "run")],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    run = tmp / "run"
    container = ContainerSpec(**json.loads((run / "run.json").read_text())["container"])
    files = {"run.json": ("run.json", load_run_json),
             "metrics.json": ("metrics.json", load_metrics),
             "step": ("steps/0001.npz", lambda p: load_step(p, container)),
             "trajectory": ("trajectory.npz", load_trajectory_file)}
    sources = {key: Source(Path(rel).name, (run / rel).read_bytes(), load)
               for key, (rel, load) in files.items()}
    for source in sources.values():  # the real files load
        path = tmp / source.name
        path.write_bytes(source.data)
        source.load(path)
    scratch = tmp / "scratch"
    scratch.mkdir()
    shutil.copytree(run, tmp / "copy")
    return RealRun(sources, container, scratch, tmp / "copy")


def _refused_or_loaded(real: RealRun, name: str, data: bytes) -> bool:
    """Loads a damaged copy of file ``name``; True when refused (with a proper message)."""
    path = real.write(name, data)
    try:
        real.sources[name].load(path)
    except RunFileError as exc:
        message = str(exc)
        assert message.startswith(f"{path}: ") and len(message) > len(f"{path}: ")
        assert "\n" not in message
        return True
    return False


def _both(body: Callable, **strategies: st.SearchStrategy) -> tuple[Callable, Callable]:
    """The default property and its ``slow``-marked 200-example variant."""
    fast = settings(max_examples=EXAMPLES, **COMMON)(given(**strategies)(body))
    slow = settings(max_examples=SLOW_EXAMPLES, **COMMON)(given(**strategies)(body))
    return fast, pytest.mark.slow(slow)


FORMATS = ("run.json", "metrics.json", "step", "trajectory")
formats = pytest.mark.parametrize("name", FORMATS)

# ------------------------------------------------------------------------------ bytes


@st.composite
def byte_damage(draw: st.DrawFn, data: bytes) -> bytes:
    """``data`` truncated, with flipped or inserted bytes, or emptied."""
    kind = draw(st.sampled_from(["truncate", "flip", "insert", "empty"]))
    if kind == "empty":
        return b""
    if kind == "truncate":
        return data[: draw(st.integers(0, len(data) - 1))]
    if kind == "insert":
        at = draw(st.integers(0, len(data)))
        return data[:at] + draw(st.binary(min_size=1, max_size=64)) + data[at:]
    damaged = bytearray(data)
    for _ in range(draw(st.integers(1, 8))):
        damaged[draw(st.integers(0, len(data) - 1))] ^= draw(st.integers(1, 255))
    return bytes(damaged)


def _bytes_property(real: RealRun, name: str, draw: st.DataObject) -> None:
    data = real.sources[name].data
    damaged = draw.draw(byte_damage(data))
    refused = _refused_or_loaded(real, name, damaged)
    assert refused or len(damaged) >= len(data), "a cut-off file was accepted"


test_damaged_bytes, test_damaged_bytes_slow = _both(_bytes_property, draw=st.data())
test_damaged_bytes = formats(test_damaged_bytes)
test_damaged_bytes_slow = formats(test_damaged_bytes_slow)

# ------------------------------------------------------------------------------ arrays

_VALUES = st.sampled_from([math.nan, math.inf, -math.inf, 1e30, -1e30, -1.0])


@st.composite
def array_damage(draw: st.DrawFn, arrays: dict[str, np.ndarray]) -> tuple[dict, bool]:
    """A copy of ``arrays`` with one array damaged, and whether that must be refused."""
    arrays = dict(arrays)
    key = draw(st.sampled_from(sorted(arrays)))
    array = arrays[key]
    kind = draw(st.sampled_from(["dtype", "shape", "value", "drop", "pickle", "junk"]))
    if kind == "drop":
        del arrays[key]
        return arrays, key in ("heightmap_before", "heightmap_after", "time", "qpos")
    if kind == "pickle":
        arrays[draw(st.sampled_from([key, "extra"]))] = np.array([{"x": 1}, None], dtype=object)
        return arrays, True
    if kind == "junk":
        arrays["extra"] = draw(st.sampled_from([np.array(["text"]), np.zeros(2, np.complex64),
                                                np.zeros(3, np.int8)]))
        return arrays, arrays["extra"].dtype.kind in "UOc"
    if kind == "dtype":
        dtype = draw(st.sampled_from(["int64", "bool", "complex64", "U4", "float16"]))
        with np.errstate(all="ignore"):
            arrays[key] = array.astype(dtype)
        return arrays, np.dtype(dtype).kind in "Uc"
    if kind == "shape":
        change = draw(st.sampled_from(["flat", "axis", "transpose", "empty", "shorter"]))
        arrays[key] = {"flat": lambda a: a.reshape(-1), "axis": lambda a: a[None],
                       "transpose": lambda a: a.T, "empty": lambda a: a[:0],
                       "shorter": lambda a: a[:-1]}[change](array)
        return arrays, change == "axis" and key in ("heightmap_before", "heightmap_after")
    if array.dtype.kind != "f" or array.size == 0:
        return arrays, False
    array = array.copy()
    value = draw(_VALUES)
    array.flat[draw(st.integers(0, array.size - 1))] = value
    arrays[key] = array
    finite = key in ("heightmap_before", "heightmap_after", "tsdf", "trajectory_time",
                     "trajectory_qpos", "sim_state", "time", "qpos")
    return arrays, bool(finite and not math.isfinite(value))


def _npz(arrays: dict[str, np.ndarray]) -> bytes:
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)  # pickles object arrays, as a hostile writer would
    return buffer.getvalue()


def _arrays_property(real: RealRun, name: str, draw: st.DataObject) -> None:
    with np.load(io.BytesIO(real.sources[name].data)) as data:
        arrays = {k: data[k] for k in data.files}
    damaged, must_refuse = draw.draw(array_damage(arrays))
    refused = _refused_or_loaded(real, name, _npz(damaged))
    assert refused or not must_refuse, "a malformed array was accepted"


array_formats = pytest.mark.parametrize("name", ["step", "trajectory"])
test_damaged_arrays, test_damaged_arrays_slow = _both(_arrays_property, draw=st.data())
test_damaged_arrays = array_formats(test_damaged_arrays)
test_damaged_arrays_slow = array_formats(test_damaged_arrays_slow)

# ------------------------------------------------------------------------------ JSON

_SCALARS = st.one_of(
    st.none(), st.booleans(), st.integers(-10, 10), st.sampled_from([-1, 2**70, -(2**70)]),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([1e308, -1e308, 1e-300]),
    st.text(max_size=6))
_JSON = st.recursive(_SCALARS, lambda inner: st.one_of(
    st.lists(inner, max_size=3), st.dictionaries(st.text(max_size=5), inner, max_size=3)),
    max_leaves=6)


def _paths(value: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path into a JSON document (dict keys and list indices)."""
    found = [prefix]
    children = value.items() if isinstance(value, dict) else \
        enumerate(value) if isinstance(value, list) else ()
    for key, child in children:
        found.extend(_paths(child, (*prefix, key)))
    return found


@st.composite
def json_damage(draw: st.DrawFn, document: Any) -> Any:
    """``document`` with one value replaced by another JSON value, or one field deleted."""
    document = json.loads(json.dumps(document))
    path = draw(st.sampled_from(_paths(document)))
    if not path:
        return draw(_JSON)
    parent = document
    for key in path[:-1]:
        parent = parent[key]
    if isinstance(parent, dict) and draw(st.booleans()):
        del parent[path[-1]]
    else:
        parent[path[-1]] = draw(_JSON)
    return document


def non_finite(value: Any) -> bool:
    """Whether a JSON document holds a NaN or infinite number (not a string spelling one)."""
    if isinstance(value, float):
        return not math.isfinite(value)
    children = value.values() if isinstance(value, dict) else \
        value if isinstance(value, list) else ()
    return any(non_finite(child) for child in children)


def _json_property(real: RealRun, name: str, draw: st.DataObject) -> None:
    damaged = draw.draw(json_damage(json.loads(real.sources[name].data)))
    text = json.dumps(damaged)  # NaN and Infinity become their (non-JSON) tokens
    refused = _refused_or_loaded(real, name, text.encode())
    assert refused or not non_finite(damaged), "NaN was accepted"


json_formats = pytest.mark.parametrize("name", ["run.json", "metrics.json"])
test_damaged_json, test_damaged_json_slow = _both(_json_property, draw=st.data())
test_damaged_json = json_formats(test_damaged_json)
test_damaged_json_slow = json_formats(test_damaged_json_slow)


def _readers_property(real: RealRun, draw: st.DataObject) -> None:
    """A run.json the loader accepts is safe for its readers: they return, or raise the
    errors the command line reports in one line (exit 2)."""
    document = {**json.loads(real.sources["run.json"].data), "status": "running"}
    (real.run / "run.json").write_text(json.dumps(draw.draw(json_damage(document))))
    try:
        run = read_run(real.run)
        sheet_title(run), end_lines(run), packed_volumes(run), body_rgb(run.run)
        metric_curves(run), run_terms(run), run_insets(run, 16)
        step_captions(run, load_trajectory(run)[0])
        resumed_args(argparse.Namespace(out=real.run, resume=True))
    except (RunDirError, PlannerError):
        pass


test_readers_of_accepted_run_json, test_readers_of_accepted_run_json_slow = _both(
    _readers_property, draw=st.data())


@pytest.mark.parametrize("text, message", [
    ('{"count": 1e999}', "overflows"),
    ('{"count": 1' + "0" * 5000 + "}", "unreadable"),
    ("[" * 100_000 + "]" * 100_000, "unreadable"),
    ('{"count": NaN}', "NaN is not a JSON number"),
    ('\xff{"count": 1}', "unreadable"),
    ("[1, 2]", "top level"),
])
def test_hostile_json_is_refused(real: RealRun, text: str, message: str) -> None:
    path = real.write("metrics.json", text.encode("latin-1"))
    with pytest.raises(RunFileError, match=message):
        load_metrics(path)


def test_a_plain_npy_file_or_a_huge_declared_array_is_refused(real: RealRun) -> None:
    buffer = io.BytesIO()
    np.save(buffer, np.zeros(3))
    path = real.write("trajectory", buffer.getvalue())
    with pytest.raises(RunFileError, match="not a whole npz archive"):
        load_trajectory_file(path)
    header = io.BytesIO()  # a member whose header declares 8 TB of data, and holds none
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False,
                                                 "shape": (10**12,)})
    member = header.getvalue()
    archive = io.BytesIO()
    with zipfile.ZipFile(archive, "w") as out:
        out.writestr("time.npy", member)
        out.writestr("qpos.npy", member)
    path = real.write("trajectory", archive.getvalue())
    with pytest.raises(RunFileError, match="more than its member holds"):
        load_trajectory_file(path)
