"""Runs the benchmark's tasks: in this process or on a worker backend
(:mod:`sdfpack.bench_backends`), with a progress bar, writing each record as it finishes."""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import replace

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from planner.heuristics import turns_objects, yaws_for
from sdfpack.bench_args import BenchSettings
from sdfpack.bench_backends import make_backend, schedule, with_traceback
from sdfpack.bench_records import CaseRecord, write_record
from sdfpack.bench_tasks import FAULT_ENV, Task, TaskError, WorkerContext, WorkerInit, run_case

LOG = logging.getLogger(__name__)


def _run_serial(ctx: WorkerContext, tasks: Sequence[Task],
                done: Callable[[Task, CaseRecord | None, str | None], None]) -> None:
    for task in tasks:
        try:
            record = run_case(ctx, task)
        except Exception as exc:  # one broken case must not stop the benchmark
            done(task, None, with_traceback(exc))
        else:
            done(task, record, None)


def _split(error: str) -> tuple[str, str]:
    """A failure's one-line error and the rest (its traceback, when the worker sent one)."""
    summary, _, detail = error.partition("\n")
    return summary, detail.strip()


def _log_failure(what: str, task: Task, error: str) -> str:
    """Logs a failed case with its traceback; returns the one-line error."""
    summary, detail = _split(error)
    LOG.error("%s %s %s case %d: %s%s", what, task.method, task.order, task.case, summary,
              f"\n{detail}" if detail else "")
    return summary


def execute(settings: BenchSettings, ctx: WorkerContext, tasks: Sequence[Task],
            console: Console, retried: list[TaskError] | None = None) -> list[TaskError]:
    """Runs ``tasks`` with a progress bar (cases done, rate, ETA), writing each record as it
    finishes.

    Geometric cases with one worker and no timeout run in this process; everything else in
    isolated workers (:mod:`sdfpack.bench_backends`): a case that raises, kills its worker or
    times out is retried once, and ``retried`` collects the first failures of such cases.

    Returns:
        The tasks that failed twice (or, in this process, once).
    """
    errors: list[TaskError] = []
    retried = retried if retried is not None else []
    columns = ("[progress.description]{task.description}", BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[rate]}"), TimeElapsedColumn(), TimeRemainingColumn())
    started = time.perf_counter()
    with Progress(*columns, console=console) as progress:
        bar = progress.add_task("bench", total=len(tasks), rate="")
        finished = [0]

        def done(task: Task, record: CaseRecord | None, error: str | None) -> None:
            if record is not None:
                write_record(settings.out, record)
                LOG.info("done %s %s case %d: %.1f cm3 packed, %d objects, %.1f s",
                         task.method, task.order, task.case,
                         record.metrics.packed_volume * 1e6, record.metrics.count,
                         record.wall_time)
            else:
                error = _log_failure("failed", task, error or "unknown error")
                errors.append(TaskError(task, error))
                progress.console.print(f"[red]failed[/] {task.method} {task.order} case "
                                       f"{task.case}: {error}", markup=False)
            finished[0] += 1
            rate = finished[0] / max(time.perf_counter() - started, 1e-9)
            progress.update(bar, advance=1, description=f"{task.method} {task.order}",
                            rate=f"{rate * 60:.1f} cases/min")

        def retry(failure: TaskError) -> None:
            failure = replace(failure, error=_log_failure("retrying", failure.task,
                                                          failure.error))
            retried.append(failure)
            progress.console.print(f"[yellow]retrying[/] {failure.task.method} "
                                   f"{failure.task.order} case {failure.task.case}: "
                                   f"{failure.error}")

        in_process = (settings.mode == "geometric" and settings.backend == "process"
                      and settings.case_timeout is None
                      and (settings.workers == 1 or len(tasks) <= 1))
        if in_process:
            _run_serial(ctx, tasks, done)
        else:
            init = WorkerInit(settings.objects, settings.container, ctx.sequences,
                              settings.buffer, settings.seed, settings.mode, ctx.twin,
                              os.environ.get(FAULT_ENV) or None,
                              rests=turns_objects(settings.methods),
                              yaws=yaws_for(settings.methods))
            backend = make_backend(settings, init, min(settings.workers, len(tasks)))
            try:
                schedule(backend, tasks, done, retry, settings.case_timeout)
            finally:
                backend.close()
    return errors
