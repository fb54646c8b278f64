"""Property tests: a damaged input file is refused with the project's one error of its kind
(:class:`planner.errors.InputFileError`, :class:`realcell.JobError` for the real-cell inputs),
in one line that names the file, or, when the damage left it valid, accepted; no loader
raises anything else.

The formats: sequence files (JSON and ``.npy``), an object folder's ``manifest.json``, the
object cache's ``meta.json``, ``arrays.npz`` and ``index.json``, a rehearsal job (YAML), a
ROS ``CameraInfo`` file, depth frames (``.npy``, 16-bit PNG, a ROS 1 bag), and a bench
directory's case record, ``config.json`` and ``retried.json``. Each is a real file written by
the project's own writers (a real import, a real tiny bench), made once per module. Damage:
truncation, flipped and inserted bytes, zero length; arrays of wrong dtype and shape, NaN /
inf / huge values, dropped or pickled; JSON and YAML of wrong types, huge and negative
numbers, NaN, deleted fields; paths through regular files and non-existent folders.
``SDFPACK_FUZZ_EXAMPLES`` sets the examples per property (default 25); the ``slow`` variants
run 200 (``pytest -m slow``).
"""

from __future__ import annotations

import argparse
import io
import json
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import imageio.v3 as iio
import numpy as np
import pytest
import trimesh
import yaml
from hypothesis import strategies as st
from rich.console import Console
from test_realcell_inputs import plane, write_bag, write_job
from test_runfiles_fuzz import _both, array_damage, byte_damage, json_damage, non_finite

from objectlib.cache import ObjectCache
from objectlib.layouts import discover
from objectlib.pipeline import import_folder
from objectlib.records import ImportOptions
from planner.errors import InputFileError
from planner.sequences import generate_sequences, load_sequences, save_sequences
from realcell import JobError, load_camera_info, load_depth_frames, load_job
from sdfpack.bench import run_bench
from sdfpack.bench_args import add_bench_arguments
from sdfpack.bench_files import load_config, load_retried
from sdfpack.bench_records import load_record

NAMES = ["brick", "cube", "slab"]
BOXES = {"cube": (0.05, 0.05, 0.05), "slab": (0.08, 0.06, 0.03), "brick": (0.06, 0.04, 0.04)}


@dataclass(frozen=True)
class Format:
    """One real file, where damaged copies go, how to load one and the error it may raise.

    Attributes:
        data: the real file's bytes.
        path: where each example writes its damaged copy (the loader reads it there).
        load: loads the file at ``path``.
        error: the one error class the loader may raise.
        named: the file's name as the message starts with it.
        parse: decodes ``data`` for structured damage (JSON / YAML / arrays), or None.
        dump: encodes a damaged structure back to bytes.
    """

    data: bytes
    path: Path
    load: Callable[[Path], Any]
    error: type[Exception]
    named: str
    parse: Callable[[bytes], Any] | None = None
    dump: Callable[[Any], bytes] | None = None
    siblings: tuple[tuple[Path, bytes], ...] = ()

    def __repr__(self) -> str:
        return f"Format({self.path.name})"


class Formats(dict):
    """Format name -> :class:`Format` (a short repr for hypothesis' reports)."""

    def __repr__(self) -> str:
        return f"Formats({', '.join(self)})"


def _json(data: bytes) -> Any:
    return json.loads(data)


def _dump_json(value: Any) -> bytes:
    return json.dumps(value).encode()


def _npz_arrays(data: bytes) -> dict[str, np.ndarray]:
    with np.load(io.BytesIO(data)) as archive:
        return {k: archive[k] for k in archive.files}


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)  # pickles object arrays, as a hostile writer would
    return buffer.getvalue()


def _npy_arrays(data: bytes) -> dict[str, np.ndarray]:
    return {"array": np.load(io.BytesIO(data))}


def _npy_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    buffer = io.BytesIO()
    pickled = [a for a in arrays.values() if a.dtype.hasobject]  # the hostile one, if any
    np.save(buffer, pickled[0] if pickled else arrays.get("array", np.zeros((0, 0))),
            allow_pickle=True)
    return buffer.getvalue()


def _bench_argv(boxes: Path, out: Path, *extra: str) -> list[str]:
    return ["--cases", "1", "--length", "3", "--methods", "dblf,first_fit", "--order", "fixed",
            "--container", "0.16x0.16x0.12", "--objects", str(boxes), "--workers", "1",
            "--out", str(out), *extra]


def bench(argv: list[str]) -> int:
    """``sdfpack bench ARGV`` in this process (its console output discarded)."""
    parser = argparse.ArgumentParser()
    add_bench_arguments(parser)
    return run_bench(parser.parse_args(argv), console=Console(file=io.StringIO()))


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The real files: boxes and their manifest, a cache, sequences, a job, a bench run."""
    tmp = tmp_path_factory.mktemp("inputs")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("SDFPACK_CACHE", str(tmp / "cache"))
        boxes = tmp / "boxes"
        boxes.mkdir()
        for name, size in BOXES.items():
            trimesh.creation.box(extents=size).export(boxes / f"{name}.obj")
        (boxes / "manifest.json").write_text(json.dumps(
            [{"name": n, "file": f"{n}.obj", "mass": 0.1, "color_rgb": [0.2, 0.4, 0.6]}
             for n in BOXES]))
        cache = ObjectCache(tmp / "cache")
        summary = import_folder(boxes, ImportOptions(decompose=False), cache)
        assert len(summary.objects) == 3
        cache.write_index(summary.keys)
        sequences = generate_sequences(NAMES, 3, 4, seed=1)
        save_sequences(sequences, tmp / "seq.json")
        save_sequences(sequences, tmp / "seq.npy")
        realcell = tmp / "realcell"
        realcell.mkdir()
        write_job(realcell)
        iio.imwrite(realcell / "depth.png", np.round(plane() * 1000).astype(np.uint16))
        write_bag(realcell / "depth.bag", [np.round(plane() * 1000).astype(np.uint16)],
                  "16UC1", kind="ros1")
        out = tmp / "bench"
        assert bench(_bench_argv(boxes, out)) == 0
        (out / "retried.json").write_text(json.dumps(
            [{"method": "dblf", "order": "fixed", "case": 0, "error": "RuntimeError: x"}]))
        yield {"tmp": tmp, "boxes": boxes, "cache": cache, "keys": summary.keys,
               "realcell": realcell, "bench": out}


def _formats(world: dict[str, Any]) -> dict[str, Format]:
    tmp, cache = world["tmp"], world["cache"]
    scratch = tmp / "scratch"
    scratch.mkdir(exist_ok=True)
    key = world["keys"]["cube"]
    entry = cache.root / key[:2] / key
    damaged_cache = ObjectCache(scratch / "cache")
    damaged_entry = damaged_cache.root / key[:2] / key
    damaged_entry.mkdir(parents=True, exist_ok=True)
    for name in ("meta.json", "arrays.npz"):
        (damaged_entry / name).write_bytes((entry / name).read_bytes())
    manifest_folder = scratch / "objects"
    manifest_folder.mkdir(exist_ok=True)
    for name in BOXES:
        (manifest_folder / f"{name}.obj").write_bytes((world["boxes"] / f"{name}.obj")
                                                      .read_bytes())
    real, info = world["realcell"], load_camera_info(world["realcell"] / "camera_info.json")
    job_dir = scratch / "job"
    job_dir.mkdir(exist_ok=True)
    for name in ("camera_info.json", "depth_0.npy"):
        (job_dir / name).write_bytes((real / name).read_bytes())
    record = next((world["bench"] / "cases").glob("*/*/*.json"))
    record_copy = scratch / "bench" / record.relative_to(world["bench"])
    record_copy.parent.mkdir(parents=True, exist_ok=True)
    bench_dir = scratch / "bench"

    def entry_load(_: Path) -> Any:
        assert damaged_cache.load(key) is None or damaged_cache.load_meta(key) is not None
        return damaged_cache.read_entry(key)

    def frames(path: Path) -> Any:
        return load_depth_frames(path, info)

    yaml_parse = yaml.safe_load
    entry_files = tuple((damaged_entry / n, (entry / n).read_bytes())
                        for n in ("meta.json", "arrays.npz"))
    found = {
        "sequences.json": Format((tmp / "seq.json").read_bytes(), scratch / "seq.json",
                                 lambda p: load_sequences(p, NAMES), InputFileError, "",
                                 _json, _dump_json),
        "sequences.npy": Format((tmp / "seq.npy").read_bytes(), scratch / "seq.npy",
                                lambda p: load_sequences(p, NAMES), InputFileError, "",
                                _npy_arrays, _npy_bytes),
        "manifest.json": Format((world["boxes"] / "manifest.json").read_bytes(),
                                manifest_folder / "manifest.json",
                                lambda p: discover(p.parent), InputFileError, "",
                                _json, _dump_json),
        "meta.json": Format((entry / "meta.json").read_bytes(), damaged_entry / "meta.json",
                            entry_load, InputFileError, "", _json, _dump_json),
        "arrays.npz": Format((entry / "arrays.npz").read_bytes(), damaged_entry / "arrays.npz",
                             entry_load, InputFileError, "", _npz_arrays, _npz_bytes),
        "index.json": Format((cache.root / "index.json").read_bytes(),
                             damaged_cache.root / "index.json",
                             lambda p: damaged_cache.read_index(), InputFileError, "",
                             _json, _dump_json),
        "job.yaml": Format((real / "job.yaml").read_bytes(), job_dir / "job.yaml", load_job,
                           JobError, "job.yaml", lambda d: yaml_parse(d),
                           lambda v: yaml.safe_dump(v).encode()),
        "camera_info.json": Format((real / "camera_info.json").read_bytes(),
                                   scratch / "camera_info.json", load_camera_info, JobError,
                                   "camera_info.json", _json, _dump_json),
        "depth.npy": Format((real / "depth_0.npy").read_bytes(), scratch / "depth.npy", frames,
                            JobError, "depth.npy", _npy_arrays, _npy_bytes),
        "depth.png": Format((real / "depth.png").read_bytes(), scratch / "depth.png", frames,
                            JobError, "depth.png"),
        "depth.bag": Format((real / "depth.bag").read_bytes(), scratch / "depth.bag", frames,
                            JobError, "depth.bag"),
        "record": Format(record.read_bytes(), record_copy, load_record, InputFileError, "",
                         _json, _dump_json),
        "config.json": Format((world["bench"] / "config.json").read_bytes(),
                              bench_dir / "config.json", lambda p: load_config(p.parent),
                              InputFileError, "", _json, _dump_json),
        "retried.json": Format((world["bench"] / "retried.json").read_bytes(),
                               bench_dir / "retried.json", lambda p: load_retried(p.parent),
                               InputFileError, "", _json, _dump_json),
    }
    for name in ("meta.json", "arrays.npz"):  # each loads both files of the entry
        found[name] = replace(found[name], siblings=entry_files)
    return Formats(found)


@pytest.fixture(scope="module")
def formats(world: dict[str, Any]) -> dict[str, Format]:
    found = _formats(world)
    for fmt in found.values():  # the real files load
        fmt.path.write_bytes(fmt.data)
        fmt.load(fmt.path)
    return found


def refused(fmt: Format, data: bytes) -> bool:
    """Loads ``data`` as the format's file; True when refused with a proper one-line error
    that names the file (anything else propagates and fails the test)."""
    for path, original in fmt.siblings:
        path.write_bytes(original)
    fmt.path.write_bytes(data)
    try:
        fmt.load(fmt.path)
    except fmt.error as exc:
        message = str(exc)
        named = fmt.named or str(fmt.path)
        assert message.startswith(f"{named}: ") and len(message) > len(named) + 2, message
        assert "\n" not in message
        return True
    return False


ALL = ("sequences.json", "sequences.npy", "manifest.json", "meta.json", "arrays.npz",
       "index.json", "job.yaml", "camera_info.json", "depth.npy", "depth.png", "depth.bag",
       "record", "config.json", "retried.json")
STRUCTURED = tuple(n for n in ALL if n not in ("depth.png", "depth.bag"))
ARRAYS = ("sequences.npy", "arrays.npz", "depth.npy")
DOCUMENTS = tuple(n for n in STRUCTURED if n not in ARRAYS)
MUST_REFUSE_CUT = {"sequences.npy", "arrays.npz", "depth.npy", "depth.png", "depth.bag"}
"""Binary formats: a cut-off file can never be whole (JSON can: a truncated number)."""


def _bytes_property(formats: dict[str, Format], name: str, draw: st.DataObject) -> None:
    fmt = formats[name]
    damaged = draw.draw(byte_damage(fmt.data))
    was_refused = refused(fmt, damaged)
    if name in MUST_REFUSE_CUT and len(damaged) < len(fmt.data):
        assert was_refused, "a cut-off file was accepted"
    assert was_refused or damaged, "an empty file was accepted"


test_damaged_bytes, test_damaged_bytes_slow = _both(_bytes_property, draw=st.data())
test_damaged_bytes = pytest.mark.parametrize("name", ALL)(test_damaged_bytes)
test_damaged_bytes_slow = pytest.mark.parametrize("name", ALL)(test_damaged_bytes_slow)


def _arrays_property(formats: dict[str, Format], name: str, draw: st.DataObject) -> None:
    fmt = formats[name]
    arrays, _ = draw.draw(array_damage(fmt.parse(fmt.data)))
    pickled = any(a.dtype.hasobject for a in arrays.values())
    was_refused = refused(fmt, fmt.dump(arrays))
    assert was_refused or not pickled, "a pickled array was accepted"


test_damaged_arrays, test_damaged_arrays_slow = _both(_arrays_property, draw=st.data())
test_damaged_arrays = pytest.mark.parametrize("name", ARRAYS)(test_damaged_arrays)
test_damaged_arrays_slow = pytest.mark.parametrize("name", ARRAYS)(test_damaged_arrays_slow)


def _documents_property(formats: dict[str, Format], name: str, draw: st.DataObject) -> None:
    fmt = formats[name]
    damaged = draw.draw(json_damage(fmt.parse(fmt.data)))
    try:
        data = fmt.dump(damaged)
    except (ValueError, OverflowError):  # YAML cannot write every value JSON decodes to
        return
    was_refused = refused(fmt, data)
    if name not in ("record", "job.yaml", "camera_info.json", "manifest.json"):
        assert was_refused or not non_finite(damaged), "NaN was accepted"


test_damaged_documents, test_damaged_documents_slow = _both(_documents_property,
                                                            draw=st.data())
test_damaged_documents = pytest.mark.parametrize("name", DOCUMENTS)(test_damaged_documents)
test_damaged_documents_slow = pytest.mark.parametrize("name", DOCUMENTS)(
    test_damaged_documents_slow)


@pytest.mark.parametrize("name", ["sequences.json", "sequences.npy", "manifest.json",
                                  "job.yaml", "camera_info.json", "depth.npy", "depth.png",
                                  "depth.bag", "record"])
@pytest.mark.parametrize("where", ["through a file", "missing folder"])
def test_paths_through_a_regular_file_or_a_missing_folder(formats: dict[str, Format],
                                                          tmp_path: Path, name: str,
                                                          where: str) -> None:
    fmt = formats[name]
    (tmp_path / "FILE").write_text("a regular file")
    parent = tmp_path / ("FILE" if where == "through a file" else "missing")
    path = parent / "cases" / "fixed" / "dblf" / "0000.json" if name == "record" else \
        parent / fmt.path.name
    with pytest.raises(fmt.error) as info:
        fmt.load(path)
    assert "\n" not in str(info.value)
    assert str(info.value).startswith(fmt.named or str(path if name != "manifest.json"
                                                       else path.parent))


def test_a_damaged_cache_entry_is_a_miss_and_rebuilt(world: dict[str, Any],
                                                     tmp_path: Path) -> None:
    cache = ObjectCache(tmp_path / "cache")
    first = import_folder(world["boxes"], ImportOptions(decompose=False), cache)
    key = first.keys["cube"]
    meta = cache.root / key[:2] / key / "meta.json"
    record = json.loads(meta.read_text())
    meta.write_text(json.dumps({**record, "hulls": -1}))
    assert cache.load(key) is None and cache.load_meta(key) is None
    with pytest.raises(InputFileError, match=r"meta\.json: hulls: must be a count"):
        cache.read_entry(key)
    again = import_folder(world["boxes"], ImportOptions(decompose=False), cache)
    assert (again.cache_hits, again.processed) == (2, 1)
    assert cache.read_entry(key).name == "cube"
    (cache.root / "index.json").write_text('{"cube": "../../etc"}')
    with pytest.raises(InputFileError, match="not a cache key"):
        cache.read_index()
    assert cache.rebuild_index() == first.keys


def test_hostile_arrays_are_refused(formats: dict[str, Format]) -> None:
    header = io.BytesIO()  # a .npy whose header declares 8 TB and holds nothing
    np.lib.format.write_array_header_1_0(header, {"descr": "<i8", "fortran_order": False,
                                                 "shape": (10**6, 10**6)})
    for name in ("sequences.npy", "depth.npy"):
        assert refused(formats[name], b"\x93NUMPY\x01\x00" + header.getvalue()[8:])
    assert refused(formats["depth.npy"], np.lib.format.MAGIC_PREFIX + b"\x09\x00")
