"""Run directory: atomic step-by-step writing and defensive reading."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from planner.container import ContainerSpec
from twin.runlog import RunDirError, RunFileError, RunWriter, read_run

CONTAINER = ContainerSpec(0.04, 0.05, 0.04)
META = {"mode": "geometric", "container": asdict(CONTAINER), "sequence": [], "objects": {},
        "config": {"method": "sdf", "order": "fixed", "buffer_size": 1}}


def _arrays(height: float = 0.0) -> dict[str, np.ndarray]:
    """The arrays every step file holds: the heightmaps before and after the step."""
    return {"heightmap_before": np.zeros(CONTAINER.grid_shape, np.float32),
            "heightmap_after": np.full(CONTAINER.grid_shape, height, np.float32)}


def test_steps_are_readable_while_the_run_is_still_being_written(tmp_path: Path) -> None:
    writer = RunWriter(tmp_path, META)
    writer.write_step({"success": True}, _arrays(0.01), {"packed_volume": 1.0})
    partial = read_run(tmp_path)
    assert partial.run["status"] == "running"
    assert len(partial.steps) == 1
    assert partial.step_arrays(0)["heightmap_after"].shape == (4, 5)
    writer.write_step({"success": False}, _arrays(0.01), {"packed_volume": 1.0})
    writer.finish({"packed_volume": 1.0, "count": 1})
    done = read_run(tmp_path)
    assert done.run["status"] == "finished"
    assert [s["index"] for s in done.steps] == [0, 1]
    assert done.metrics == {"packed_volume": 1.0, "count": 1}


def test_missing_and_truncated_runs_give_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(RunDirError, match=r"run\.json is missing"):
        read_run(tmp_path)
    (tmp_path / "run.json").write_text('{"format": "sdfpack-run", "vers')
    with pytest.raises(RunDirError, match="unreadable"):
        read_run(tmp_path)
    (tmp_path / "run.json").write_text(json.dumps({"format": "sdfpack-run", "version": 99}))
    with pytest.raises(RunDirError, match="format version 99"):
        read_run(tmp_path)


def test_missing_step_file_is_reported(tmp_path: Path) -> None:
    writer = RunWriter(tmp_path, META)
    writer.write_step({}, _arrays(), {})
    (tmp_path / "steps" / "0000.npz").unlink()
    with pytest.raises(RunFileError, match=r"0000\.npz: no such file"):
        read_run(tmp_path).step_arrays(0)


def test_pickled_arrays_are_refused(tmp_path: Path) -> None:
    writer = RunWriter(tmp_path, META)
    writer.write_step({}, _arrays(), {})
    np.savez(tmp_path / "steps" / "0000.npz", **_arrays(),
             a=np.array([{"evil": 1}], dtype=object))
    with pytest.raises(RunFileError, match="object array"):
        read_run(tmp_path).step_arrays(0)


def test_nan_metrics_are_rejected_before_anything_is_written(tmp_path: Path) -> None:
    writer = RunWriter(tmp_path, META)
    with pytest.raises(ValueError):
        writer.write_step({}, _arrays(), {"packed_volume": float("nan")})
    assert json.loads((tmp_path / "run.json").read_text())["steps"] == []


def test_step_files_are_checked_against_the_container(tmp_path: Path) -> None:
    writer = RunWriter(tmp_path, META)
    writer.write_step({}, {**_arrays(), "tsdf": np.zeros((4, 5, 20), np.float32)}, {})
    run = read_run(tmp_path)
    assert set(run.step_arrays(0)) == {"heightmap_before", "heightmap_after", "tsdf"}
    assert set(run.step_arrays(0, keys=("tsdf",))) == {"tsdf"}
    step = tmp_path / "steps" / "0000.npz"
    bad = {"heightmap_before": np.zeros((5, 4), np.float32),  # transposed
           "heightmap_after": np.zeros((4, 5), np.float32)}
    np.savez(step, **bad)
    with pytest.raises(RunFileError, match=r"'heightmap_before' has shape \(5, 4\)"):
        run.step_arrays(0)
    np.savez(step, heightmap_after=np.zeros((4, 5)))
    with pytest.raises(RunFileError, match="no array 'heightmap_before'"):
        run.step_arrays(0, keys=("heightmap_after",))  # required keys, even when not read
    np.savez(step, **_arrays(), tsdf=np.zeros((4, 5, 20), np.float32),
             trajectory_time=np.zeros(2))
    with pytest.raises(RunFileError, match="only some of trajectory_time, trajectory_qpos"):
        run.step_arrays(0)


@pytest.mark.parametrize("key, value, message", [
    ("heightmap_after", np.full((4, 5), np.nan, np.float32), "NaN or infinite"),
    ("heightmap_after", np.full((4, 5), 1e30, np.float32), "above"),
    ("heightmap_after", np.zeros((4, 5), np.int64), "dtype int64, expected float"),
    ("tsdf", np.zeros((4, 5)), "expected 3 dimensions"),
    ("cost_b0_r0", np.full((3, 3), np.nan, np.float32), "NaN values"),
    ("label", np.array(["a"]), "dtype <U1"),
])
def test_bad_step_arrays_name_the_file_and_the_array(tmp_path: Path, key: str,
                                                    value: np.ndarray, message: str) -> None:
    writer = RunWriter(tmp_path, META)
    writer.write_step({}, _arrays(), {})
    np.savez(tmp_path / "steps" / "0000.npz", **{**_arrays(), key: value})
    with pytest.raises(RunFileError, match=message) as raised:
        read_run(tmp_path).step_arrays(0)
    assert str(raised.value).startswith(f"{tmp_path / 'steps' / '0000.npz'}: ")


def test_run_json_schema_names_the_field(tmp_path: Path) -> None:
    writer = RunWriter(tmp_path, META)
    writer.write_step({"success": True}, _arrays(), {"count": 1})
    run = json.loads((tmp_path / "run.json").read_text())
    for change, message in (
            ({"container": {**META["container"], "width": "wide"}}, "container.width"),
            ({"container": {**META["container"], "width": 1e6}}, "container.width"),
            ({"mode": "space"}, "mode"),
            ({"sequence": ["ghost"]}, "'sequence' names objects missing"),
            ({"steps": [{**run["steps"][0], "success": "yes"}]}, "steps.0.success"),
            ({"steps": [{**run["steps"][0], "index": 3}]}, "steps.0.index is 3"),
            ({"seed": -1}, "seed"),
            ({"bodies": None}, "'bodies' must not be null")):
        (tmp_path / "run.json").write_text(json.dumps({**run, **change}))
        with pytest.raises(RunFileError, match=message) as raised:
            read_run(tmp_path)
        assert str(raised.value).startswith(f"{tmp_path / 'run.json'}: ")
    (tmp_path / "run.json").write_text(json.dumps(run).replace("true", "NaN"))
    with pytest.raises(RunFileError, match="unreadable"):
        read_run(tmp_path)
    (tmp_path / "run.json").write_text(json.dumps(run))
    (tmp_path / "metrics.json").write_text(json.dumps({"count": -2}))
    with pytest.raises(RunFileError, match=r"metrics\.json: count"):
        read_run(tmp_path)


def test_unwritable_run_directory_is_named_and_nothing_is_written(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(RunFileError, match=r"file: is not a directory") as raised:
        RunWriter(blocker / "run", META)
    assert raised.value.path == blocker
    with pytest.raises(RunFileError, match="exists and is not a directory"):
        RunWriter(blocker, META)
    assert blocker.read_text() == "not a folder"
