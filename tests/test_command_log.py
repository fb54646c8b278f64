"""``log.txt`` of the long-running commands (:mod:`sdfpack.commandlog`): what was run, the
milestones and why it failed, appended on a rerun, nothing written for a refused fresh run,
no handler left behind."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import pytest
from meshfolders import box_folder

from sdfpack.bench_tasks import FAULT_ENV
from sdfpack.cli import main
from sdfpack.commandlog import LOG_FILE, LOGGER, command_log

BOXES = {"cube": (0.05, 0.05, 0.05), "slab": (0.08, 0.06, 0.03), "brick": (0.06, 0.04, 0.04)}
CONTAINER = "0.16x0.16x0.12"


@pytest.fixture(scope="module")
def boxes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return box_folder(tmp_path_factory.mktemp("log-boxes"), BOXES)


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SDFPACK_CACHE", str(tmp_path_factory.getbasetemp() / "log-cache"))


def _handlers() -> list[logging.Handler]:
    return list(logging.getLogger(LOGGER).handlers)


def test_pack_logs_the_command_its_steps_and_a_refused_resume(boxes: Path, tmp_path: Path,
                                                              capsys: pytest.CaptureFixture
                                                              ) -> None:
    before = _handlers()
    run = tmp_path / "run"
    argv = ["pack", "--objects", str(boxes), "--container", CONTAINER, "--length", "4",
            "--out", str(run)]
    assert main(argv) == 0
    log = (run / LOG_FILE).read_text()
    assert f"run: sdfpack {' '.join(argv)}" in log
    assert "versions: sdfpack" in log and "numpy" in log
    assert "step 0: " in log and "finished: exit status 0" in log
    assert _handlers() == before  # detached

    capsys.readouterr()
    assert main(["pack", "--resume", "--out", str(run)]) == 2
    err = capsys.readouterr().err
    again = (run / LOG_FILE).read_text()
    assert again.startswith(log)  # appended, never truncated
    reason = err.strip().removeprefix("sdfpack pack: error: ")
    assert f"ERROR   sdfpack: error: {reason}" in again
    assert "already finished" in again and _handlers() == before


def test_a_refused_fresh_run_writes_no_directory_for_its_log(boxes: Path,
                                                             tmp_path: Path) -> None:
    run = tmp_path / "run"
    assert main(["pack", "--objects", str(boxes), "--container", CONTAINER,
                 "--sequence", str(tmp_path / "missing.json"), "--out", str(run)]) == 2
    assert not run.exists() and list(tmp_path.iterdir()) == []


def test_record_logs_why_it_failed(boxes: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    assert main(["pack", "--objects", str(boxes), "--container", CONTAINER, "--length", "2",
                 "--out", str(run)]) == 0
    assert main(["record", str(run), "-o", str(tmp_path / "demo.mp4")]) == 2
    log = (run / LOG_FILE).read_text()
    assert f"run: sdfpack record {run}" in log
    assert "ERROR" in log and "trajectory" in log.split("run: sdfpack record")[1]


def test_a_failing_bench_case_has_its_error_and_traceback_in_the_log(
        boxes: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "bench"
    argv = ["bench", "--cases", "2", "--length", "3", "--methods", "dblf", "--order", "fixed",
            "--container", CONTAINER, "--objects", str(boxes), "--workers", "1",
            "--case-timeout", "120", "--out", str(out)]
    monkeypatch.setenv(FAULT_ENV, "raise:dblf:fixed:1")  # the first attempt of case 1 raises
    assert main(argv) == 0  # retried once, then done
    log = (out / LOG_FILE).read_text()
    assert "run: sdfpack bench" in log and "2 tasks" in log
    assert "retrying dblf fixed case 1: RuntimeError: injected fault" in log
    assert "Traceback (most recent call last)" in log and "_inject" in log
    assert "done dblf fixed case 0" in log and "report: " in log
    retried = json.loads((out / "retried.json").read_text())
    assert retried[0]["error"] == "RuntimeError: injected fault"  # one line in the records

    monkeypatch.delenv(FAULT_ENV)
    (out / "config.json").write_text('{"format": 1, "mode": ')  # cut short
    assert main(argv) == 2
    again = (out / LOG_FILE).read_text()
    assert again.startswith(log) and again.count("run: sdfpack bench") == 2
    assert f"{out / 'config.json'}: not valid JSON" in again


def test_an_unexpected_exception_is_logged_with_its_traceback(tmp_path: Path) -> None:
    (tmp_path / "run.json").write_text("{}")
    before = _handlers()
    with pytest.raises(ZeroDivisionError), \
            command_log(tmp_path, lambda f: (f / "run.json").is_file(), "pack", ["pack"]) as log:
        try:
            _ = 1 / 0
        except ZeroDivisionError:
            log.exception("unexpected error")
            raise
    text = (tmp_path / LOG_FILE).read_text()
    assert "run: sdfpack pack" in text and "unexpected error" in text
    assert "Traceback (most recent call last)" in text and "ZeroDivisionError" in text
    assert _handlers() == before
