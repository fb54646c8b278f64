"""Tests of ``sdfpack bench`` in physics mode and of its backends: the same results on worker
processes and on Ray, a crashed, raising or stuck case retried, a killed driver resumed."""

from __future__ import annotations

import argparse
import io
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from meshfolders import box_folder
from rich.console import Console

from planner.errors import InputFileError
from sdfpack.bench import run_bench
from sdfpack.bench_args import add_bench_arguments
from sdfpack.bench_plots import drift_histogram, step_volume_curves
from sdfpack.bench_records import load_record, load_records
from sdfpack.bench_tasks import FAULT_ENV

CONTAINER = "0.16x0.16x0.12"
BOXES = {"cube": (0.05, 0.05, 0.05), "slab": (0.08, 0.06, 0.03), "brick": (0.06, 0.04, 0.04)}
TIMING = {"wall_time", "plan_times", "time_per_object", "time_median", "time_p95"}
TWIN_TIMING = {"time_plan", "time_scan", "time_settle", "time_rehearse", "time_other",
               "time_per_decision", "episode_time", "cell_build_time"}


@pytest.fixture(scope="module")
def boxes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return box_folder(tmp_path_factory.mktemp("twin-boxes"), BOXES)


def _argv(boxes: Path, out: Path, *extra: str, mode: str = "physics") -> list[str]:
    return ["--mode", mode, "--scan", "exact", "--cases", "2", "--length", "5",
            "--methods", "sdf,dblf", "--order", "fixed", "--container", CONTAINER,
            "--objects", str(boxes), "--workers", "2", "--out", str(out), *extra]


def _run(argv: list[str]) -> tuple[int, str]:
    parser = argparse.ArgumentParser()
    add_bench_arguments(parser)
    text = io.StringIO()
    code = run_bench(parser.parse_args(argv), console=Console(file=text, width=120))
    return code, text.getvalue()


def _results(out: Path) -> dict[tuple[str, str, int], dict]:
    """Every case record without its timings (the rest must agree exactly)."""
    results = {}
    for path in (out / "cases").glob("*/*/*.json"):
        record = {k: v for k, v in json.loads(path.read_text()).items() if k not in TIMING}
        if "twin" in record:
            record["twin"] = {k: v for k, v in record["twin"].items() if k not in TWIN_TIMING}
        results[(path.parts[-3], path.parts[-2], int(path.stem))] = record
    return results


def _same(a: dict, b: dict) -> bool:
    """Equal, NaN equal to NaN."""
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True) or all(
        (math.isnan(x) and math.isnan(y)) if isinstance(x, float) and isinstance(y, float)
        else x == y for x, y in zip(_flat(a), _flat(b), strict=True))


def _flat(value: object) -> list:
    if isinstance(value, dict):
        return [x for k in sorted(value) for x in [k, *_flat(value[k])]]
    if isinstance(value, list):
        return [x for v in value for x in _flat(v)]
    return [value]


@pytest.fixture(scope="module")
def process_run(boxes: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("physics-process")
    code, output = _run(_argv(boxes, out))
    assert code == 0, output
    return out


def test_physics_cases_record_the_twin(process_run: Path) -> None:
    results = _results(process_run)
    assert set(results) == {("fixed", m, c) for m in ("sdf", "dblf") for c in (0, 1)}
    for record in results.values():
        twin = record["twin"]
        assert record["mode"] == "physics"
        assert record["count"] > 0 and record["packed_volume"] > 0
        assert twin["placements"] >= record["count"]
        assert twin["realised"] <= twin["placements"]
        assert len(twin["drifts"]) == twin["placements"] == len(twin["tilts"])
        assert twin["step_volumes"][-1] == pytest.approx(record["packed_volume"])
        assert all(0 <= d < 0.05 for d in twin["drifts"])
    full = json.loads((process_run / "cases/fixed/sdf/0000.json").read_text())["twin"]
    assert full["time_settle"] > 0 and full["time_scan"] > 0
    assert "realised" in (process_run / "results.csv").read_text().splitlines()[0]
    config = json.loads((process_run / "config.json").read_text())
    assert config["twin"] == {"mode": "physics", "scan": "exact", "rehearse": True,
                              "density_range": [100.0, 1000.0]}
    twin = full
    assert math.isfinite(twin["tilt_p95"]) and twin["tilt_p95"] >= 0
    assert twin["failed_picks"] == twin["unreachable"] == twin["wall_hits"] == 0  # no arm
    assert "Picks failed" not in (process_run / "RESULTS.md").read_text()  # no arm column


def test_robot_mode_cases_place_with_the_arm(boxes: Path, tmp_path: Path) -> None:
    """Robot mode through the benchmark: the Panda picks and places every object; its motion
    is timed, its pick, reach and wall-contact failures are counted and reported."""
    argv = _argv(boxes, tmp_path, mode="robot")
    argv[argv.index("--cases") + 1] = "1"
    argv[argv.index("--methods") + 1] = "dblf"
    argv[argv.index("--workers") + 1] = "1"
    code, output = _run(argv)
    assert code == 0, output
    record = json.loads((tmp_path / "cases/fixed/dblf/0000.json").read_text())
    twin = record["twin"]
    assert record["mode"] == "robot" and record["count"] >= 3
    assert twin["placements"] == record["count"] + twin["lost"]
    assert twin["realised"] >= record["count"] - 1
    assert twin["time_other"] > twin["time_settle"]  # the arm's motion: most of a robot step
    assert twin["failed_picks"] + twin["unreachable"] <= 1
    report = (tmp_path / "RESULTS.md").read_text()
    assert "Picks failed / unreachable / wall hits" in report


def test_physics_plots_show_the_records(process_run: Path) -> None:
    """The step curves end at the mean packed volume, the drift histogram holds every
    placement, and RESULTS.md links both."""
    records = load_records(process_run)
    groups = {m: [r for r in records if r.method == m] for m in ("dblf", "sdf")}
    curves = step_volume_curves(groups, "t").axes[0].lines
    for line, group in zip(curves, groups.values(), strict=True):
        longest = max(len(r.twin.step_volumes) for r in group)
        assert len(line.get_ydata()) == longest
        final = np.mean([r.metrics.packed_volume for r in group]) * 1e6
        assert line.get_ydata()[-1] == pytest.approx(final)
    bars = drift_histogram(groups, "t").axes[0].patches
    assert len(bars) == 2  # one outline per method
    report = (process_run / "RESULTS.md").read_text()
    for name in ("volume_fixed", "steps_fixed", "drift_fixed"):
        assert (process_run / "plots" / f"{name}.png").stat().st_size > 5000
        assert f"(plots/{name}.png)" in report


def test_ray_gives_the_same_results_as_processes(boxes: Path, process_run: Path,
                                                 tmp_path: Path) -> None:
    pytest.importorskip("ray")
    code, output = _run(_argv(boxes, tmp_path, "--backend", "ray"))

    assert code == 0, output
    ray_results, process_results = _results(tmp_path), _results(process_run)
    assert set(ray_results) == set(process_results)
    for key, record in ray_results.items():
        assert _same(record, process_results[key]), key


@pytest.mark.parametrize("kind", ["raise", pytest.param("hang", marks=pytest.mark.slow)])
def test_a_failing_case_is_retried_once(boxes: Path, tmp_path: Path, kind: str,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(FAULT_ENV, f"{kind}:dblf:fixed:1")
    argv = _argv(boxes, tmp_path, "--case-timeout", "30", mode="geometric")

    code, output = _run(argv)

    assert code == 0, output
    assert len(_results(tmp_path)) == 4
    retried = json.loads((tmp_path / "retried.json").read_text())
    assert [(r["method"], r["case"]) for r in retried] == [("dblf", 1)]
    expected = "injected fault" if kind == "raise" else "timed out after 30 s"
    assert expected in retried[0]["error"]
    assert "retried" in (tmp_path / "RESULTS.md").read_text()


@pytest.mark.slow
def test_a_killed_worker_on_a_two_node_ray_cluster_is_retried(
        boxes: Path, process_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    ray = pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    monkeypatch.setenv(FAULT_ENV, "crash:sdf:fixed:0")  # the worker process exits at once
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    cluster.add_node(num_cpus=1)
    try:
        code, output = _run(_argv(boxes, tmp_path, "--backend", "ray", "--ray-address",
                                  cluster.address))
    finally:
        ray.shutdown()
        cluster.shutdown()

    assert code == 0, output
    retried = json.loads((tmp_path / "retried.json").read_text())
    assert [(r["method"], r["case"]) for r in retried] == [("sdf", 0)]
    assert "worker died" in retried[0]["error"]
    results, expected = _results(tmp_path), _results(process_run)
    assert set(results) == set(expected)
    assert all(_same(results[k], expected[k]) for k in results)


@pytest.mark.slow
def test_a_killed_driver_resumes_to_the_same_results(boxes: Path, process_run: Path,
                                                     tmp_path: Path) -> None:
    argv = [sys.executable, "-m", "sdfpack.cli", "bench", *_argv(boxes, tmp_path)]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])}
    driver = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 600
    while not list((tmp_path / "cases").glob("*/*/*.json")) and time.monotonic() < deadline:
        time.sleep(0.2)
    os.killpg(driver.pid, signal.SIGKILL)  # the driver and its workers, as a crash would
    driver.wait()
    done = len(list((tmp_path / "cases").glob("*/*/*.json")))
    assert 1 <= done < 4

    resumed = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=900)

    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert f"{done} already done" in resumed.stdout
    results, expected = _results(tmp_path), _results(process_run)
    assert set(results) == set(expected)
    assert all(_same(results[k], expected[k]) for k in results)


def test_physics_records_say_which_placements_lay_down(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """``twin.lying`` marks each executed placement whose object the method laid down (and
    ``benchmarks.drift_by_pose`` splits the drift by it); the record loader refuses anything
    but true/false there."""
    code, output = _run(["--mode", "physics", "--scan", "exact", "--no-rehearse", "--cases", "1",
                         "--length", "10", "--methods", "sdf_poses", "--order", "fixed",
                         "--workers", "1", "--out", str(tmp_path / "out")])
    assert code == 0, output
    path = tmp_path / "out/cases/fixed/sdf_poses/0000.json"
    record = json.loads(path.read_text())
    lying = record["twin"]["lying"]
    assert len(lying) == record["twin"]["placements"] == len(record["twin"]["drifts"])
    assert all(isinstance(flag, bool) for flag in lying)
    assert any(lying) and not all(lying)  # built-in sequence 0: one of ten lies
    assert load_record(path).twin.lying == tuple(lying)

    from benchmarks.drift_by_pose import main as drift_by_pose

    capsys.readouterr()
    assert drift_by_pose([str(tmp_path / "out")]) == 0
    upright, down = capsys.readouterr().out.splitlines()
    assert upright.split()[:4] == ["fixed", "sdf_poses", "upright", str(lying.count(False))]
    assert down.split()[:4] == ["fixed", "sdf_poses", "lying", str(lying.count(True))]

    record["twin"]["lying"] = [1] * len(lying)
    path.write_text(json.dumps(record))
    with pytest.raises(InputFileError, match=r"twin\.lying: must be a list of true/false"):
        load_record(path)
