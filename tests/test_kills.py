"""SIGKILL at seeded random moments of real ``sdfpack`` processes (``pack`` geometric and
physics, ``bench``, ``record``): rerunning the command (``pack --resume`` on an unfinished
run) gives the same records, metrics and step files as a run never killed, and a killed
``record`` leaves no partial video.

A moment is "after the log shows step K (a case record, the video's temporary file), plus a
random delay": the kill lands anywhere from before the first write to after the last one,
and each outcome (no run yet, an unfinished run, a finished one) is handled as a user would.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from sdfpack.cli import main
from twin.runlog import read_run

ROOT = Path(__file__).parents[1]
TIMINGS = {"timings", "wall_time", "time_median", "time_p95", "plan_time", "plan_times",
           "time_per_object", "elapsed"}


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(ROOT)}


def kill_when(argv: list[str], ready: Callable[[], bool], delay: float,
              timeout: float = 300) -> bool:
    """Runs ``sdfpack ARGV`` and SIGKILLs its process group ``delay`` s after ``ready()``;
    returns whether it was killed (False: it finished first)."""
    process = subprocess.Popen([sys.executable, "-m", "sdfpack.cli", *argv], env=_env(),
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               start_new_session=True)
    deadline = time.monotonic() + timeout
    while not ready() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(delay)
    killed = process.poll() is None
    if killed:
        os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    return killed


def logged(log: Path, text: str) -> Callable[[], bool]:
    """Whether ``log`` holds ``text`` yet."""
    return lambda: log.is_file() and text in log.read_text()


def _plain(value: object) -> object:
    """``value`` without its timings, floats rounded to 1e-9 (NaN kept comparable)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items() if k not in TIMINGS}
    if isinstance(value, list):
        return [_plain(v) for v in value]
    if isinstance(value, float):
        return "nan" if math.isnan(value) else round(value, 9)
    return value


def assert_same_run(run_dir: Path, expected: Path) -> None:
    """The same steps, metrics and step arrays, timings aside; only whole files."""
    a, b = read_run(run_dir), read_run(expected)
    assert a.run["status"] == b.run["status"] == "finished"
    assert _plain(a.steps) == _plain(b.steps)
    assert _plain(a.metrics) == _plain(b.metrics)
    assert sorted(p.name for p in (run_dir / "steps").iterdir()) == \
        sorted(p.name for p in (expected / "steps").iterdir())
    for index in range(len(b.steps)):
        got, want = a.step_arrays(index), b.step_arrays(index)
        assert set(got) == set(want)
        for key, array in want.items():
            np.testing.assert_allclose(got[key], array, atol=1e-9, err_msg=key)
    if (expected / "trajectory.npz").exists():
        np.testing.assert_allclose(a.trajectory().qpos, b.trajectory().qpos, atol=1e-9)
    assert not [p for p in run_dir.rglob(".*") if p.is_file()], "a temporary file is left"


def rerun_pack(out: Path, argv: list[str]) -> None:
    """What a user does after a crash: resume an unfinished run, start one never written."""
    if not (out / "run.json").is_file():
        assert main(argv) == 0
    elif read_run(out).run["status"] != "finished":
        assert main(["pack", "--resume", "--out", str(out)]) == 0


PACKS = {
    "geometric": ["--length", "24"],
    "physics": ["--mode", "physics", "--length", "4", "--container", "0.16x0.16x0.12"],
}


@pytest.mark.parametrize("mode", sorted(PACKS))
def test_a_killed_pack_resumes_to_the_same_run(tmp_path: Path, mode: str) -> None:
    expected = tmp_path / "expected"
    argv = ["pack", *PACKS[mode], "--out", str(expected)]
    assert main(argv) == 0
    steps = len(read_run(expected).steps)
    rng = np.random.default_rng(7 if mode == "physics" else 3)
    unfinished = 0
    for moment in range(2):
        out = tmp_path / f"killed{moment}"
        argv = ["pack", *PACKS[mode], "--out", str(out)]
        step = int(rng.integers(0, steps))
        kill_when(argv, logged(out / "log.txt", f"step {step}:"), float(rng.uniform(0, 0.1)))
        unfinished += (out / "run.json").is_file() and read_run(out).run["status"] == "running"
        rerun_pack(out, argv)
        assert_same_run(out, expected)
        log = (out / "log.txt").read_text()
        assert log.count("run: sdfpack pack") >= 1  # one log, appended by the resume
    assert unfinished >= 1  # at least one kill landed mid-run


def _bench_argv(out: Path) -> list[str]:
    return ["bench", "--cases", "3", "--length", "8", "--methods", "sdf,dblf", "--order",
            "fixed", "--workers", "1", "--out", str(out)]


def _cases(out: Path) -> dict[str, object]:
    return {str(p.relative_to(out)): _plain(json.loads(p.read_text()))
            for p in sorted((out / "cases").glob("*/*/*.json"))}


def test_a_killed_bench_reruns_to_the_same_records(tmp_path: Path) -> None:
    expected, out = tmp_path / "expected", tmp_path / "killed"
    assert main(_bench_argv(expected)) == 0
    rng = np.random.default_rng(11)
    first_case = lambda: any((out / "cases").glob("*/*/*.json"))  # noqa: E731
    kill_when(_bench_argv(out), first_case, float(rng.uniform(0, 0.3)))
    assert main(_bench_argv(out)) == 0
    assert _cases(out) == _cases(expected)
    assert not [p for p in out.rglob(".*") if p.is_file()], "a temporary file is left"


def test_a_killed_record_leaves_no_video_and_rerenders_a_valid_one(tmp_path: Path) -> None:
    run = tmp_path / "run"
    assert main(["pack", *PACKS["physics"], "--out", str(run)]) == 0
    video = tmp_path / "demo.mp4"
    argv = ["record", str(run), "-o", str(video), "--size", "160x120", "--fps", "10"]
    started = lambda: any(tmp_path.glob(".demo.*.mp4"))  # noqa: E731 - the temporary
    if kill_when(argv, started, float(np.random.default_rng(5).uniform(0, 0.3))) \
            and video.exists():  # killed after its rename: then the video is whole
        frames = iio.imread(video)
        assert frames.ndim == 4 and len(frames) > 1 and frames.shape[1:] == (120, 160, 3)
        video.unlink()

    assert main(argv) == 0
    frames = iio.imread(video)
    assert frames.ndim == 4 and len(frames) > 1 and frames.shape[1:] == (120, 160, 3)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
