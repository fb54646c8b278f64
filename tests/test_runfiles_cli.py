"""Damaged and hostile inputs of the real commands: one stderr line naming the file, exit
status 2, no traceback and no output file (the failures users reported, run as they ran them).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sdfpack.cli import main

ROOT = Path(__file__).resolve().parents[1]
OBJECTS = ["shoe_box", "tea_box"]  # convex built-ins: no CoACD time


def _sdfpack(env: dict, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sdfpack.cli", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)


def _refused(result: subprocess.CompletedProcess, command: str, file: Path) -> str:
    """Checks the one-line refusal naming ``file``; returns the line."""
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(f"sdfpack {command}: error: {file}: "), lines[0]
    return lines[0]


def _files(folder: Path) -> dict[str, bytes]:
    """Every file below ``folder`` (hidden temporaries too) and its bytes, but the command
    log (``log.txt``: the refusal is appended to it, see sdfpack.commandlog)."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*")
            if p.is_file() and p.name != "log.txt"}


@pytest.fixture(scope="module")
def env(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The environment of the commands: an object cache of this module."""
    cache = tmp_path_factory.mktemp("cache")
    return {**os.environ, "SDFPACK_CACHE": str(cache), "MUJOCO_GL": "egl"}


@pytest.fixture(scope="module")
def physics_run(tmp_path_factory: pytest.TempPathFactory, env: dict) -> Path:
    """A two-object physics run (a trajectory to record) with a small scan camera."""
    tmp = tmp_path_factory.mktemp("physics")
    (tmp / "seq.json").write_text(json.dumps({"seed": 0, "objects": OBJECTS,
                                              "sequences": [OBJECTS]}))
    result = _sdfpack(env, "pack", "--mode", "physics", "--sequence", f"{tmp / 'seq.json'}:0",
                      "--camera", "160x120", "--out", str(tmp / "run"))
    assert result.returncode == 0, result.stderr
    return tmp / "run"


def _copy(run: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    return copy


def test_record_refuses_a_trajectory_cut_short(physics_run: Path, tmp_path: Path,
                                               env: dict) -> None:
    run = _copy(physics_run, tmp_path)
    trajectory = run / "trajectory.npz"
    data = trajectory.read_bytes()
    trajectory.write_bytes(data[: len(data) // 2])
    before = _files(run)
    result = _sdfpack(env, "record", str(run), "-o", str(run / "demo.mp4"))
    line = _refused(result, "record", trajectory)
    assert "not a whole npz archive" in line
    assert _files(run) == before  # no video, no temporary file


def test_record_refuses_nan_poses(physics_run: Path, tmp_path: Path, env: dict) -> None:
    run = _copy(physics_run, tmp_path)
    trajectory = run / "trajectory.npz"
    with np.load(trajectory) as data:
        time, qpos = data["time"], data["qpos"].copy()
    qpos[len(qpos) // 2, 9] = np.nan  # an object's position
    np.savez_compressed(trajectory, time=time, qpos=qpos)
    before = _files(run)
    line = _refused(_sdfpack(env, "record", str(run), "-o", str(tmp_path / "demo.mp4")),
                    "record", trajectory)
    assert "'qpos' holds NaN" in line
    assert _files(run) == before and not (tmp_path / "demo.mp4").exists()


def test_pack_refuses_a_run_directory_under_a_regular_file(tmp_path: Path, env: dict) -> None:
    blocker = tmp_path / "FILE"
    blocker.write_text("a regular file")
    result = _sdfpack(env, "pack", "--mode", "physics", "--out", str(blocker / "run"))
    assert "is not a directory" in _refused(result, "pack", blocker)
    result = _sdfpack(env, "pack", "--out", str(blocker))
    assert "exists and is not a directory" in _refused(result, "pack", blocker)
    assert [p.name for p in tmp_path.iterdir()] == ["FILE"]
    assert blocker.read_text() == "a regular file"


def test_objects_import_refuses_a_manifest_of_non_objects(tmp_path: Path, env: dict) -> None:
    folder = tmp_path / "meshes"
    folder.mkdir()
    (folder / "manifest.json").write_text("[2]")
    cache = tmp_path / "cache"
    result = _sdfpack(env, "objects", "import", str(folder), "--cache", str(cache))
    assert "holds no record" in _refused(result, "objects", folder / "manifest.json")
    assert not cache.exists() or not any(cache.rglob("*.json"))


def test_resume_refuses_a_damaged_step_file(physics_run: Path, tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    run = _copy(physics_run, tmp_path)
    record = json.loads((run / "run.json").read_text())
    (run / "run.json").write_text(json.dumps({**record, "status": "running"}))
    step = run / "steps" / "0001.npz"
    data = bytearray(step.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped byte in the compressed arrays
    step.write_bytes(bytes(data))
    before = _files(run)
    assert main(["pack", "--resume", "--out", str(run)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"sdfpack pack: error: {step}: ") and err.count("\n") == 1
    assert _files(run) == before


def test_record_refuses_a_run_json_of_wrong_types(physics_run: Path, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    run = _copy(physics_run, tmp_path)
    record = json.loads((run / "run.json").read_text())
    first = next(iter(record["bodies"]))
    record["bodies"][first]["qposadr"] = "seven"
    (run / "run.json").write_text(json.dumps(record))
    assert main(["record", str(run), "-o", str(tmp_path / "x.gif")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"sdfpack record: error: {run / 'run.json'}: bodies.{first}.qposadr: ")
    assert err.count("\n") == 1 and "'seven'" in err
    assert not (tmp_path / "x.gif").exists()
