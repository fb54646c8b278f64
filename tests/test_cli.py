"""End-to-end tests of the ``sdfpack`` command line (real processes, real files)."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from twin.runlog import read_run

ROOT = Path(__file__).resolve().parents[1]


def run_cli(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    """Runs ``python -m sdfpack.cli`` and captures its output."""
    return subprocess.run([sys.executable, "-m", "sdfpack.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def test_pack_writes_a_complete_run_directory(tmp_path: Path) -> None:
    out = tmp_path / "run"
    started = time.perf_counter()
    result = run_cli("pack", "--mode", "geometric", "--method", "sdf", "--order", "controllable",
                     "--length", "20", "--seed", "3", "--out", str(out))
    elapsed = time.perf_counter() - started
    assert result.returncode == 0, result.stderr
    assert "packed volume" in result.stdout
    run = read_run(out)
    assert run.run["status"] == "finished"
    assert run.run["config"]["method"] == "sdf"
    assert len(run.run["sequence"]) == 20
    placed = [s for s in run.steps if s["success"]]
    assert len(placed) == run.metrics["count"] >= 3
    volume = sum(run.run["objects"][s["placement"]["object_name"]]["volume"] for s in placed)
    assert run.metrics["packed_volume"] == pytest.approx(volume)
    first = run.step_arrays(0)
    assert first["tsdf"].shape == (32, 32, 150)
    assert first["heightmap_before"].max() == 0.0
    assert first["heightmap_after"].max() > 0.0
    assert any(k.startswith("cost_b") for k in first)
    last = run.step_arrays(len(run.steps) - 1)
    assert np.isclose(last["heightmap_after"].max(), run.metrics["max_height"])
    assert 0.0 < run.metrics["wall_time"] < elapsed
    # Every file is complete JSON (atomic writes leave no temporary files behind).
    assert not list(out.rglob("*.tmp"))
    json.loads((out / "metrics.json").read_text())


def test_pack_replays_a_sequence_file_case(tmp_path: Path) -> None:
    sequences = tmp_path / "seq.json"
    sequences.write_text(json.dumps({"seed": 1, "objects": ["soda_can", "cereal_box"],
                                     "sequences": [["soda_can"], ["cereal_box", "soda_can"]]}))
    out = tmp_path / "run"
    result = run_cli("pack", "--sequence", f"{sequences}:1", "--method", "dblf", "--out", str(out))
    assert result.returncode == 0, result.stderr
    run = read_run(out)
    assert run.run["sequence"] == ["cereal_box", "soda_can"]
    assert [s["placement"]["object_name"] for s in run.steps] == ["cereal_box", "soda_can"]


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--method", "magic"], "method 'magic' does not exist"),
        (["--order", "sideways"], "order 'sideways' does not exist"),
        (["--container", "32x32"], "not of the form WxDxH"),
        (["--container", "32x32x30"], "implausible"),
        (["--container", "0.05x0.05x0.05"], "no usable object"),
        (["--mode", "teleport"], "mode 'teleport' does not exist"),
        (["--video", "demo.mp4"], "--video needs --mode physics or robot"),
        (["--buffer", "0"], "buffer_size must be a positive integer"),
        (["--objects", "/nonexistent/folder"], "/nonexistent/folder"),
        (["--sequence", "/nonexistent/seq.json:0"], "does not exist"),
        (["--clearance", "-1"], "--clearance must be in [0, 50) mm"),
        (["--clearance", "nan"], "--clearance must be in [0, 50) mm"),
        (["--camera", "640"], "--camera must be WxH in pixels"),
        (["--camera", "4x4"], "each side must be 8-4096 pixels"),
        (["--camera-views", "0,0;0.1"], "--camera-views must be X,Y[;X,Y...] in metres"),
        (["--camera-views", "0,0;0.9,0"], "within 0.5 m of the container centre"),
        (["--camera-fovy", "0.5"], "--camera-fovy must be in [1, 120] degrees"),
        (["--camera-fovy", "nan"], "--camera-fovy must be in [1, 120] degrees"),
        (["--camera-above-rim", "20"], "--camera-above-rim must be in [0.1, 10] m"),
        (["--mode", "physics", "--camera-fovy", "3"],
         "part of the 32 x 32 cm container is outside every scan camera"),
    ],
)
def test_bad_input_gives_one_line_error_and_status_2(tmp_path: Path, args: list[str],
                                                     expected: str) -> None:
    result = run_cli("pack", *args, "--length", "5", "--out", str(tmp_path / "run"))
    assert result.returncode == 2, result.stdout + result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert expected in lines[0]
    assert "Traceback" not in result.stderr


def test_unknown_object_in_sequence_file_is_named(tmp_path: Path) -> None:
    sequences = tmp_path / "seq.json"
    sequences.write_text(json.dumps({"seed": 0, "objects": ["unobtainium"],
                                     "sequences": [["unobtainium"]]}))
    result = run_cli("pack", "--sequence", str(sequences), "--out", str(tmp_path / "run"))
    assert result.returncode == 2
    assert "object 'unobtainium' does not exist" in result.stderr
    assert "soda_can" in result.stderr  # the message lists what is available


def test_pack_view_serves_the_run_live(tmp_path: Path) -> None:
    import socket
    import time
    import urllib.request

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    out = tmp_path / "run"
    process = subprocess.Popen(
        [sys.executable, "-m", "sdfpack.cli", "pack", "--length", "12", "--out", str(out),
         "--view", "--port", str(port), "--view-linger", "20"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline, page = time.monotonic() + 120, None
        while page is None and time.monotonic() < deadline and process.poll() is None:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2) as reply:
                    page = reply.read()
            except OSError:
                time.sleep(0.3)
        assert page is not None and b"<html" in page.lower()
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not (
                (out / "run.json").is_file() and read_run(out).run["status"] == "finished"):
            time.sleep(0.3)
        assert read_run(out).run["status"] == "finished"
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=5) as reply:
            assert reply.status == 200  # still serving after the episode
    finally:
        process.terminate()
        process.wait(timeout=30)


@pytest.mark.parametrize("mode", ["physics", "robot"])
def test_twin_modes_write_trajectories_and_drift(tmp_path: Path, mode: str) -> None:
    import os

    sequences = tmp_path / "seq.json"
    sequences.write_text(json.dumps({"seed": 0, "objects": ["shoe_box", "soda_can"],
                                     "sequences": [["shoe_box", "soda_can", "shoe_box"]]}))
    out = tmp_path / "run"
    env = {**os.environ, "SDFPACK_CACHE": str(tmp_path / "cache")}
    result = subprocess.run(
        [sys.executable, "-m", "sdfpack.cli", "pack", "--mode", mode, "--sequence",
         f"{sequences}:0", "--out", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=600, env=env)
    assert result.returncode == 0, result.stderr
    run = read_run(out)
    assert run.metrics["count"] == 3
    assert run.metrics["realised_fraction"] == 1.0
    assert run.metrics["left_container"] == 0
    assert run.metrics["drift_max"] < 0.01
    trajectory = np.load(out / "trajectory.npz")
    assert trajectory["qpos"].shape[0] == trajectory["time"].shape[0] > 10
    assert sorted(b["object"] for b in run.run["bodies"].values()) == \
        ["shoe_box", "shoe_box", "soda_can"]
    assert run.run["clearance"] == 0.0 and run.run["nudge"]["enabled"]
    nudges = [s["execution"]["nudge"] for s in run.steps if "nudge" in s["execution"]]
    assert len(nudges) == 3  # every executed pose went through the nudge
    assert any(n["gap"] > n["gap_before"] for n in nudges)  # the first box left the walls


def test_record_refuses_a_geometric_run_with_status_2(tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert run_cli("pack", "--length", "5", "--out", str(out)).returncode == 0
    result = run_cli("record", str(out), "-o", str(tmp_path / "x.mp4"))
    assert result.returncode == 2
    assert "record needs a physics or robot run" in result.stderr
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "x.mp4").exists()
