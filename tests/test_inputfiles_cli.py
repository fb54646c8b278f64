"""The commands on a damaged input file of each format: exit status 2, one stderr line that
names the file, no traceback, no partial output (only the command's own ``log.txt`` is
appended where its directory already exists). A damaged object cache entry is not an error
for ``objects import``: it is a miss and rebuilt."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
from meshfolders import box_folder
from test_realcell_inputs import plane, write_bag, write_job

from sdfpack.cli import main

BOXES = {"cube": (0.05, 0.05, 0.05), "slab": (0.08, 0.06, 0.03), "brick": (0.06, 0.04, 0.04)}
CONTAINER = "0.16x0.16x0.12"


@pytest.fixture(scope="module")
def boxes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return box_folder(tmp_path_factory.mktemp("cli-boxes"), BOXES)


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SDFPACK_CACHE", str(tmp_path_factory.getbasetemp() / "cli-cache"))


def refused(capsys: pytest.CaptureFixture, argv: list[str], file: Path | str) -> str:
    """Runs ``sdfpack ARGV``; checks exit 2 and one stderr line naming ``file``."""
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1, err
    assert err.startswith(f"sdfpack {argv[0]}: error: {file}: "), err
    return err


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*")
            if p.is_file() and p.name != "log.txt"}


def _cut(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


@pytest.fixture(scope="module")
def bench_dir(boxes: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[str]]:
    out = tmp_path_factory.mktemp("cli-bench") / "bench"
    argv = ["bench", "--cases", "1", "--length", "3", "--methods", "dblf,first_fit", "--order",
            "fixed", "--container", CONTAINER, "--objects", str(boxes), "--out", str(out)]
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("SDFPACK_CACHE", str(tmp_path_factory.getbasetemp() / "cli-cache"))
        assert main(argv) == 0
    return out, argv


@pytest.mark.parametrize("suffix", [".json", ".npy"])
def test_damaged_sequence_files(boxes: Path, tmp_path: Path, capsys: pytest.CaptureFixture,
                                suffix: str) -> None:
    sequences = tmp_path / f"seq{suffix}"
    if suffix == ".json":
        sequences.write_text(json.dumps({"seed": -3, "sequences": [["cube", "slab"]]}))
    else:
        np.save(sequences, np.zeros((2, 3), np.int64))
        _cut(sequences)
    out = tmp_path / "out"
    refused(capsys, ["bench", "--sequences", str(sequences), "--objects", str(boxes),
                     "--container", CONTAINER, "--methods", "dblf", "--out", str(out)],
            sequences)
    refused(capsys, ["pack", "--sequence", f"{sequences}:0", "--objects", str(boxes),
                     "--container", CONTAINER, "--out", str(out)], sequences)
    assert not out.exists()


@pytest.mark.parametrize("text", [
    '[{"name": "cube", "file": "cube.obj", "mass": 1',  # truncated
    '[{"name": "cube", "file": "cube.obj", "scale": Infinity}]',  # no JSON number
    '[{"name": "cube", "file": "cube.obj", "scale": 1e999}]',  # overflows a float
], ids=["truncated", "infinity", "overflow"])
def test_a_manifest_that_is_not_json(text: str, boxes: Path, tmp_path: Path,
                                     capsys: pytest.CaptureFixture) -> None:
    folder = tmp_path / "objects"
    shutil.copytree(boxes, folder)
    (folder / "manifest.json").write_text(text)
    cache = tmp_path / "cache"
    err = refused(capsys, ["objects", "import", str(folder), "--cache", str(cache),
                           "--no-hulls"], folder / "manifest.json")
    assert "not valid JSON" in err
    assert not cache.exists()


def test_damaged_object_cache_files(boxes: Path, tmp_path: Path,
                                    capsys: pytest.CaptureFixture) -> None:
    cache = tmp_path / "cache"
    imported = ["objects", "import", str(boxes), "--cache", str(cache), "--no-hulls"]
    assert main(imported) == 0
    index = json.loads((cache / "index.json").read_text())
    entry = cache / index["cube"][:2] / index["cube"]
    (entry / "meta.json").write_bytes(b"")  # a damaged entry: a miss, rebuilt
    capsys.readouterr()
    assert main(imported) == 0
    assert "(2 from cache, 1 processed)" in capsys.readouterr().out
    assert json.loads((entry / "meta.json").read_text())["name"] == "cube"

    _cut(entry / "arrays.npz")
    png = tmp_path / "cube.png"
    refused(capsys, ["objects", "show", "cube", "--cache", str(cache), "-o", str(png)],
            entry / "arrays.npz")
    assert not png.exists()

    (cache / "index.json").write_text('{"cube": 7}')
    err = refused(capsys, ["objects", "list", "--cache", str(cache)], cache / "index.json")
    assert "rebuilds it" in err
    assert main(imported) == 0  # import rebuilds the index from the entries
    assert json.loads((cache / "index.json").read_text()) == index


def _damage_frame(folder: Path, kind: str) -> tuple[str, Path]:
    """A job's frame (or camera info) of ``kind`` with damage; the job's ``frames`` entry."""
    depth = np.round(plane() * 1000).astype(np.uint16)
    if kind == "npy":
        path = folder / "depth_0.npy"
        np.save(path, np.array([[{"x": 1}]], dtype=object), allow_pickle=True)
    elif kind == "png":
        path = folder / "depth.png"
        iio.imwrite(path, depth)
        _cut(path)
    elif kind == "bag":
        path = write_bag(folder / "depth.bag", [depth], "16UC1", kind="ros1")
        _cut(path)
    else:
        path = folder / "camera_info.json"
        path.write_text(json.dumps({"width": 64, "height": 48, "k": [1e999]}))
        return "depth_0.npy", path
    return path.name, path


@pytest.mark.parametrize("kind", ["npy", "png", "bag", "camera_info"])
def test_rehearse_with_a_damaged_frame_or_camera_info(tmp_path: Path, kind: str,
                                                      capsys: pytest.CaptureFixture) -> None:
    job = write_job(tmp_path)
    name, damaged = _damage_frame(tmp_path, kind)
    text = job.read_text().replace("depth_0.npy", name)
    job.write_text(text)
    out = tmp_path / "plan"
    capsys.readouterr()
    assert main(["rehearse", str(job), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1, err
    field = "camera.info" if kind == "camera_info" else "frames.0"
    assert err.startswith(f"sdfpack rehearse: error: job.yaml: {field}: {damaged.name}: "), err
    assert not out.exists()


def test_report_only_and_resume_of_a_damaged_bench_directory(
        bench_dir: tuple[Path, list[str]], tmp_path: Path,
        capsys: pytest.CaptureFixture) -> None:
    original, argv = bench_dir
    out = tmp_path / "bench"
    shutil.copytree(original, out)
    argv = [*argv[:-1], str(out)]
    record = sorted((out / "cases").glob("*/*/*.json"))[0]
    _cut(record)
    before = _files(out)
    refused(capsys, ["bench", "--report-only", "--out", str(out)], record)
    refused(capsys, argv, record)  # resume
    assert _files(out) == before

    shutil.copy(original / record.relative_to(out), record)
    (out / "config.json").write_text("[]")
    refused(capsys, ["bench", "--report-only", "--out", str(out)], out / "config.json")
    refused(capsys, argv, out / "config.json")

    shutil.copy(original / "config.json", out / "config.json")
    (out / "retried.json").write_text('[{"method": "dblf"}]')
    before = _files(out)
    refused(capsys, argv, out / "retried.json")
    assert _files(out) == before
    log = (out / "log.txt").read_text()
    assert log.count("run: sdfpack bench") == 6 and "retried.json: 0.order" in log
