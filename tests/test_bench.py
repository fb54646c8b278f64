"""Tests of ``sdfpack bench``: records, CSV, report, resume, errors and the statistics."""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
from pathlib import Path

import imageio
import numpy as np
import pytest
from meshfolders import box_folder
from rich.console import Console

from planner.metrics import PackingMetrics
from sdfpack.bench import run_bench
from sdfpack.bench_args import GENETIC, BenchSettings, add_bench_arguments
from sdfpack.bench_build import source_build
from sdfpack.bench_records import CaseRecord
from sdfpack.bench_stats import mean_ci, summarize, t_quantile_975
from sdfpack.bench_tasks import plan_tasks

METHODS = ("sdf", "dblf")
ORDERS = ("fixed", "controllable")
CASES = 2
CONTAINER = "0.16x0.16x0.12"
BOXES = {"cube": (0.05, 0.05, 0.05), "slab": (0.08, 0.06, 0.03), "brick": (0.06, 0.04, 0.04),
         "stick": (0.10, 0.03, 0.03)}


def _parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_bench_arguments(parser)
    return parser.parse_args(list(argv))


def _run(*argv: str) -> tuple[int, str]:
    out = io.StringIO()
    code = run_bench(_parse(*argv), console=Console(file=out, width=120))
    return code, out.getvalue()


@pytest.fixture(scope="module")
def boxes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder of four box meshes (fast to rasterise, independent of the catalogue)."""
    return box_folder(tmp_path_factory.mktemp("boxes"), BOXES)


def _tiny(boxes: Path, out: Path, workers: int, *extra: str) -> list[str]:
    return ["--cases", str(CASES), "--length", "15", "--methods", ",".join(METHODS),
            "--order", ",".join(ORDERS), "--container", CONTAINER, "--objects", str(boxes),
            "--workers", str(workers), "--out", str(out), *extra]


@pytest.fixture(scope="module")
def serial_run(boxes: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("serial")
    code, _ = _run(*_tiny(boxes, out, 1))
    assert code == 0
    return out


def _records(out: Path) -> dict[tuple[str, str, int], dict]:
    return {(p.parts[-3], p.parts[-2], int(p.stem)): json.loads(p.read_text())
            for p in (out / "cases").glob("*/*/*.json")}


def test_records_csv_and_report_are_written(serial_run: Path) -> None:
    records = _records(serial_run)
    expected = {(o, m, c) for o in ORDERS for m in METHODS for c in range(CASES)}
    assert set(records) == expected
    for (order, method, case), rec in records.items():
        assert (rec["order"], rec["method"], rec["case"]) == (order, method, case)
        assert rec["buffer"] == 5 and rec["objects"] == 15
        assert rec["packed_volume"] > 0 and 0 < rec["compactness"] <= 1
        assert rec["count"] + rec["failed"] <= 15 and rec["count"] > 0
        assert len(rec["plan_times"]) >= rec["count"]
        assert all(t > 0 for t in rec["plan_times"])
        if order == "fixed":
            assert len(rec["plan_times"]) == rec["count"] + rec["failed"]

    with (serial_run / "results.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == len(expected)
    assert {(r["order"], r["method"], int(r["case"])) for r in rows} == expected
    row = next(r for r in rows if r["method"] == "sdf" and r["order"] == "fixed")
    assert float(row["packed_volume"]) == pytest.approx(records["fixed", "sdf", 0]["packed_volume"])

    report = (serial_run / "RESULTS.md").read_text()
    assert "## Fixed packing order" in report and "## Controllable order" in report
    assert report.count("| DBLF | 2 |") == 2 and report.count("| SDF-Min | 2 |") == 2
    assert "| DBLF | 2 |" in report.split("| SDF-Min")[0]  # paper order: DBLF above SDF-Min
    assert "planning time per decision" in report
    assert "core-hours" in report.split("## Rate")[1].split("##")[0]
    for order in ORDERS:  # geometric mode: the volume box plots only
        plot = serial_run / "plots" / f"volume_{order}.png"
        assert f"(plots/{plot.name})" in report
        image = imageio.v3.imread(plot)
        assert image.ndim == 3 and image.shape[0] > 200 and len(np.unique(image)) > 10
    assert not list((serial_run / "plots").glob("drift_*.png"))

    sequences = json.loads((serial_run / "sequences.json").read_text())
    assert len(sequences["sequences"]) == CASES and sorted(sequences["objects"]) == sorted(BOXES)
    config = json.loads((serial_run / "config.json").read_text())
    assert config["methods"] == list(METHODS) and config["container"] == "0.16x0.16x0.12"


def test_two_workers_give_the_same_results(boxes: Path, serial_run: Path,
                                           tmp_path: Path) -> None:
    code, _ = _run(*_tiny(boxes, tmp_path, 2))

    assert code == 0
    pooled, serial = _records(tmp_path), _records(serial_run)
    assert set(pooled) == set(serial)
    for key, rec in pooled.items():
        assert rec["packed_volume"] == pytest.approx(serial[key]["packed_volume"])
        assert rec["count"] == serial[key]["count"]


def _copy_run(run: Path, target_dir: Path) -> None:
    """Copies a finished run's files and case records."""
    for path in run.iterdir():
        if path.is_file():
            (target_dir / path.name).write_bytes(path.read_bytes())
    for path in (run / "cases").glob("*/*/*.json"):
        target = target_dir / path.relative_to(run)
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(path.read_bytes())


def test_resume_skips_existing_cases(boxes: Path, serial_run: Path, tmp_path: Path) -> None:
    _copy_run(serial_run, tmp_path)
    kept = tmp_path / "cases" / "fixed" / "sdf" / "0000.json"
    marked = json.loads(kept.read_text()) | {"packed_volume": 1.0}
    kept.write_text(json.dumps(marked))
    removed = tmp_path / "cases" / "controllable" / "dblf" / "0001.json"
    removed.unlink()
    (tmp_path / "results.csv").unlink()

    code, output = _run(*_tiny(boxes, tmp_path, 1))

    assert code == 0
    assert "7 already done, 1 to run" in output
    assert json.loads(kept.read_text())["packed_volume"] == 1.0  # not recomputed
    assert removed.is_file()
    with (tmp_path / "results.csv").open() as handle:
        assert len(list(csv.DictReader(handle))) == 8


def test_records_carry_the_build_and_resume_refuses_another(
        boxes: Path, serial_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert {r["build"] for r in _records(serial_run).values()} == {source_build()}
    assert len(source_build()) == 12 and int(source_build(), 16) >= 0
    _copy_run(serial_run, tmp_path)
    old = tmp_path / "cases" / "fixed" / "sdf" / "0001.json"
    old.write_text(json.dumps(json.loads(old.read_text()) | {"build": "0123456789ab",
                                                             "packed_volume": 1.0}))

    code, _ = _run(*_tiny(boxes, tmp_path, 1))
    assert code == 2
    err = capsys.readouterr().err
    assert "holds 1 case records of another build" in err and "(sdf fixed x1)" in err
    assert "--stale rerun" in err and err.count("\n") == 1

    code, output = _run(*_tiny(boxes, tmp_path, 1, "--stale", "keep"))
    assert code == 0 and "8 already done, 0 to run" in output
    assert json.loads(old.read_text())["packed_volume"] == 1.0
    assert "several builds of the code" in (tmp_path / "RESULTS.md").read_text()
    assert "0123456789ab: 1" in (tmp_path / "RESULTS.md").read_text()

    code, output = _run(*_tiny(boxes, tmp_path, 1, "--stale", "rerun"))
    assert code == 0 and "7 already done, 1 to run" in output
    rerun = json.loads(old.read_text())
    assert rerun["build"] == source_build() and rerun["packed_volume"] != 1.0
    assert "several builds" not in (tmp_path / "RESULTS.md").read_text()


def test_report_only_rebuilds_the_report(serial_run: Path, tmp_path: Path) -> None:
    for path in (serial_run / "cases").glob("*/*/*.json"):
        target = tmp_path / path.relative_to(serial_run)
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(path.read_bytes())

    code, output = _run("--report-only", "--out", str(tmp_path))

    assert code == 0
    assert "SDF-Min" in output and "DBLF" in output
    assert "| SDF-Min | 2 |" in (tmp_path / "RESULTS.md").read_text()
    assert (tmp_path / "results.csv").is_file()


@pytest.mark.parametrize(("argv", "message"), [
    (["--methods", "sdf,nope"], "method 'nope' does not exist. Available: dblf, first_fit"),
    (["--container", "0.3x0.3"], "container size '0.3x0.3' is not of the form WxDxH"),
    (["--sequences", "/nonexistent/seq.json"],
     "/nonexistent/seq.json: does not exist"),
    (["--mode", "sideways"], "mode 'sideways' does not exist. Available: geometric, physics"),
    (["--scan", "xray"], "scan 'xray' does not exist. Available: exact, render"),
    (["--backend", "spark"], "backend 'spark' does not exist. Available: process, ray"),
    (["--ray-address", "auto"], "--ray-address needs --backend ray"),
    (["--case-timeout", "0"], "--case-timeout must be a positive number of seconds, got 0"),
    (["--order", "sideways"], "order 'sideways' does not exist"),
    (["--workers", "0"], "--workers must be at least 1, got 0"),
])
def test_bad_inputs_exit_2_with_one_line(boxes: Path, tmp_path: Path,
                                         capsys: pytest.CaptureFixture, argv: list[str],
                                         message: str) -> None:
    code = run_bench(_parse("--objects", str(boxes), "--out", str(tmp_path), *argv),
                     console=Console(file=io.StringIO()))

    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("sdfpack bench: error: ")
    assert message in err
    assert "Traceback" not in err


def test_resume_refuses_another_protocol(boxes: Path, serial_run: Path, tmp_path: Path,
                                         capsys: pytest.CaptureFixture) -> None:
    (tmp_path / "config.json").write_bytes((serial_run / "config.json").read_bytes())

    code, _ = _run(*_tiny(boxes, tmp_path, 1, "--buffer", "3"))

    assert code == 2
    assert "holds results of another run (buffer was 5, now 3)" in capsys.readouterr().err


def test_genetic_runs_in_controllable_order_only(tmp_path: Path) -> None:
    settings = BenchSettings(
        mode="geometric", cases=4, methods=("dblf", GENETIC), orders=("fixed", "controllable"),
        buffer=5, container=None, objects="builtin", sequences=None, seed=0, length=10,  # type: ignore[arg-type]
        workers=1, genetic_cases=2, out=tmp_path,
    )

    tasks, notes = plan_tasks(settings, 4)

    genetic = [t for t in tasks if t.method == GENETIC]
    assert [(t.order, t.case) for t in genetic] == [("controllable", 0), ("controllable", 1)]
    assert tasks[:2] == genetic  # slowest first
    assert len(tasks) == 2 + 2 * 4
    assert any("skipped in fixed" in n for n in notes)
    assert any("first 2 of 4 cases" in n for n in notes)


def test_confidence_interval_matches_hand_computation() -> None:
    # values 1..5: mean 3, sample std sqrt(2.5), t(0.975, 4) = 2.776445
    mean, half = mean_ci([1.0, 2.0, 3.0, 4.0, 5.0])
    assert mean == pytest.approx(3.0)
    assert half == pytest.approx(2.776445 * math.sqrt(2.5) / math.sqrt(5), rel=1e-4)
    assert math.isnan(mean_ci([2.0])[1])
    for df, expected in [(1, 12.7062), (10, 2.2281), (31, 2.0395), (60, 2.0003), (120, 1.9799)]:
        assert t_quantile_975(df) == pytest.approx(expected, abs=2e-4)


def _rec(method: str, case: int, volume: float) -> CaseRecord:
    metrics = PackingMetrics(packed_volume=volume, compactness=0.5, pyramidality=0.5, count=4,
                             failed=1, success_rate=0.8, max_height=0.1, time_per_object=0.01,
                             time_median=0.01, time_p95=0.02)
    return CaseRecord(method=method, order="fixed", buffer=5, case=case, objects=10,
                      metrics=metrics, wall_time=0.1, plan_times=(0.01,))


def test_volume_change_uses_the_cases_both_methods_ran() -> None:
    records = [_rec("sdf", 0, 1.5), _rec("sdf", 1, 3.5), _rec("sdf", 2, 10.0),
               _rec("dblf", 0, 1.0), _rec("dblf", 1, 3.0), _rec("random", 5, 1.0)]

    rows = {r.method: r for r in summarize(records, "fixed")}

    assert [r.method for r in summarize(records, "fixed")] == ["random", "dblf", "sdf"]
    assert rows["sdf"].volume_change == pytest.approx(5.0 / 4.0 - 1.0)
    assert rows["sdf"].paired_cases == 2 and rows["sdf"].cases == 3
    assert rows["dblf"].volume_change == pytest.approx(0.0)
    assert rows["random"].volume_change is None


def test_marked_blocks_are_filled_from_the_records(serial_run: Path) -> None:
    """README/RESULTS tables come from the records: a marked block is replaced by the same
    table as the run's own report, the hand-written text around it is kept, and blocks of
    other benchmarks are left alone."""
    from sdfpack.bench_records import load_records
    from sdfpack.report_blocks import fill_blocks

    records = load_records(serial_run)
    text = ("Intro.\n<!-- bench geo fixed -->\nold table\n<!-- /bench -->\nMiddle.\n"
            "<!-- bench geo rate -->\n<!-- /bench -->\n"
            "<!-- bench other fixed -->\nkept\n<!-- /bench -->\nEnd.\n")
    filled, count = fill_blocks(text, {"geo": records})
    assert count == 2
    assert filled.startswith("Intro.\n<!-- bench geo fixed -->\n| Method |")
    assert "old table" not in filled and "Middle.\n" in filled and filled.endswith("End.\n")
    assert "<!-- bench other fixed -->\nkept\n<!-- /bench -->" in filled
    table = filled.split("<!-- bench geo fixed -->\n")[1].split("<!-- /bench -->")[0]
    assert table.strip() in (serial_run / "RESULTS.md").read_text()
    assert "core-hours" in filled.split("<!-- bench geo rate -->")[1]
    assert fill_blocks(filled, {"geo": records}) == (filled, 2)  # idempotent
    only, _ = fill_blocks("<!-- bench geo fixed dblf -->\n<!-- /bench -->", {"geo": records})
    assert "| DBLF | 2 |" in only and "SDF-Min" not in only
    with pytest.raises(ValueError, match="block 'geo fixed-twin'"):
        fill_blocks("<!-- bench geo fixed-twin -->\n<!-- /bench -->", {"geo": records})
