"""``sdfpack pack --resume``: a crashed run continues where its last finished step left it."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from sdfpack.cli import main
from twin.runlog import read_run


def _crash_after(run_dir: Path, steps: int) -> None:
    """Leaves the run as a crash after ``steps`` steps would: later records gone, status
    running, no trajectory yet, and one orphan step file written just before the crash."""
    run = json.loads((run_dir / "run.json").read_text())
    run["steps"], run["status"] = run["steps"][:steps], "running"
    (run_dir / "run.json").write_text(json.dumps(run))
    (run_dir / "trajectory.npz").unlink(missing_ok=True)
    for late in sorted((run_dir / "steps").glob("*.npz"))[steps + 1:]:
        late.unlink()


def _decisions(run_dir: Path) -> list:
    return [(s["placement"], s["success"], s["failed_objects"]) for s in read_run(run_dir).steps]


def test_a_resumed_geometric_run_makes_the_same_decisions(tmp_path: Path) -> None:
    full, crashed = tmp_path / "full", tmp_path / "crashed"
    assert main(["pack", "--max-objects", "6", "--out", str(full)]) == 0
    shutil.copytree(full, crashed)
    _crash_after(crashed, 2)
    assert (crashed / "steps" / "0002.npz").is_file()  # the orphan
    assert main(["pack", "--resume", "--out", str(crashed)]) == 0
    assert _decisions(crashed) == _decisions(full)
    assert read_run(crashed).run["status"] == "finished"
    a, b = read_run(crashed).metrics, read_run(full).metrics
    assert a["packed_volume"] == b["packed_volume"] and a["count"] == b["count"]


def test_a_resumed_physics_run_continues_the_same_simulation(tmp_path: Path) -> None:
    full, crashed = tmp_path / "full", tmp_path / "crashed"
    assert main(["pack", "--mode", "physics", "--max-objects", "4", "--out", str(full)]) == 0
    shutil.copytree(full, crashed)
    _crash_after(crashed, 2)
    assert main(["pack", "--resume", "--out", str(crashed)]) == 0
    assert _decisions(crashed) == _decisions(full)
    settled = [[s["execution"][k] for k in ("position_drift", "tilt")]
               for s in read_run(crashed).steps]
    expected = [[s["execution"][k] for k in ("position_drift", "tilt")]
                for s in read_run(full).steps]
    np.testing.assert_allclose(settled, expected, atol=1e-9)
    with np.load(crashed / "trajectory.npz") as a, np.load(full / "trajectory.npz") as b:
        assert a["qpos"].shape == b["qpos"].shape
        np.testing.assert_allclose(a["qpos"], b["qpos"], atol=1e-9)


def test_resuming_a_finished_or_missing_run_is_a_clear_error(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    done = tmp_path / "done"
    assert main(["pack", "--max-objects", "2", "--out", str(done)]) == 0
    capsys.readouterr()
    assert main(["pack", "--resume", "--out", str(done)]) == 2
    assert "already finished" in capsys.readouterr().err
    assert main(["pack", "--resume", "--out", str(tmp_path / "nothing")]) == 2
    assert "not a run directory" in capsys.readouterr().err
    _crash_after(done, 1)  # a crashed run of an older object library: its objects differ
    run = json.loads((done / "run.json").read_text())
    run["versions"]["objectlib"] = "objectlib-1"
    (done / "run.json").write_text(json.dumps(run))
    assert main(["pack", "--resume", "--out", str(done)]) == 2
    assert "object library objectlib-1" in capsys.readouterr().err


def test_a_run_recorded_before_the_scan_margin_resumes_without_it(tmp_path: Path) -> None:
    import argparse

    from sdfpack.resume import resumed_args
    from sdfpack.twin_setup import nudge_params

    run_dir = tmp_path / "old"
    assert main(["pack", "--max-objects", "2", "--out", str(run_dir)]) == 0
    _crash_after(run_dir, 1)
    run = json.loads((run_dir / "run.json").read_text())
    run["nudge"] = {"enabled": True}  # what runs before the scan margin recorded
    (run_dir / "run.json").write_text(json.dumps(run))
    args = resumed_args(argparse.Namespace(out=run_dir, resume=True))
    assert nudge_params(args).enabled and nudge_params(args).cell_margin == 0.0
    run["nudge"] = {"enabled": True, "scan_margin": 0.002}
    (run_dir / "run.json").write_text(json.dumps(run))
    assert nudge_params(resumed_args(argparse.Namespace(out=run_dir))).cell_margin == 0.002


def test_a_run_with_several_cameras_records_and_resumes_them(tmp_path: Path) -> None:
    import argparse

    from sdfpack.resume import resumed_args
    from sdfpack.twin_setup import twin_camera

    run_dir = tmp_path / "cams"
    assert main(["pack", "--mode", "physics", "--max-objects", "2", "--camera", "320x240",
                 "--camera-views", "0,0;0.1,-0.1", "--camera-fovy", "40", "--camera-above-rim",
                 "0.8", "--out", str(run_dir)]) == 0
    camera = read_run(run_dir).run["camera"]
    assert (camera["width"], camera["height"]) == (320, 240)
    assert (camera["fovy_deg"], camera["height_above_rim"]) == (40.0, 0.8)
    assert camera["views"] == [[0.0, 0.0], [0.1, -0.1]]
    assert all(s["success"] for s in read_run(run_dir).steps)
    _crash_after(run_dir, 1)
    spec = twin_camera(resumed_args(argparse.Namespace(out=run_dir, resume=True)))
    assert (spec.width, spec.height, spec.views) == (320, 240, ((0.0, 0.0), (0.1, -0.1)))
    assert (spec.fovy_deg, spec.height_above_rim) == (40.0, 0.8)


def test_a_run_recorded_before_the_camera_options_resumes_with_its_d435(tmp_path: Path) -> None:
    import argparse

    from sdfpack.resume import resumed_args
    from sdfpack.twin_setup import twin_camera
    from twin.cell import CameraSpec

    run_dir = tmp_path / "old"
    assert main(["pack", "--mode", "physics", "--max-objects", "2", "--out", str(run_dir)]) == 0
    _crash_after(run_dir, 1)
    run = json.loads((run_dir / "run.json").read_text())
    assert CameraSpec.from_record(run["camera"]) == CameraSpec()
    del run["camera"]  # what physics and robot runs recorded before the camera options
    (run_dir / "run.json").write_text(json.dumps(run))
    spec = twin_camera(resumed_args(argparse.Namespace(out=run_dir, resume=True)))
    assert spec == CameraSpec.d435() and spec != CameraSpec()
    run["camera"] = {"width": 320, "height": 240, "views": [[0.0, 0.0]]}  # sizes only
    (run_dir / "run.json").write_text(json.dumps(run))
    spec = twin_camera(resumed_args(argparse.Namespace(out=run_dir, resume=True)))
    assert spec == CameraSpec.d435(width=320, height=240)
    assert main(["pack", "--resume", "--out", str(run_dir)]) == 0  # and it runs on
