"""Runs the benchmark's tasks: in this process or on a worker backend
(:mod:`sdfpack.bench_backends`), with a progress bar, writing each record as it finishes."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from sdfpack.bench_args import BenchSettings
from sdfpack.bench_backends import make_backend, schedule
from sdfpack.bench_records import CaseRecord, write_record
from sdfpack.bench_tasks import FAULT_ENV, Task, TaskError, WorkerContext, WorkerInit, run_case


def _run_serial(ctx: WorkerContext, tasks: Sequence[Task],
                done: Callable[[Task, CaseRecord | None, str | None], None]) -> None:
    for task in tasks:
        try:
            record = run_case(ctx, task)
        except Exception as exc:  # one broken case must not stop the benchmark
            done(task, None, f"{type(exc).__name__}: {exc}")
        else:
            done(task, record, None)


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
            else:
                errors.append(TaskError(task, error or "unknown error"))
                progress.console.print(f"[red]failed[/] {task.method} {task.order} case "
                                       f"{task.case}: {error}")
            finished[0] += 1
            rate = finished[0] / max(time.perf_counter() - started, 1e-9)
            progress.update(bar, advance=1, description=f"{task.method} {task.order}",
                            rate=f"{rate * 60:.1f} cases/min")

        def retry(failure: TaskError) -> None:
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
                              os.environ.get(FAULT_ENV) or None)
            backend = make_backend(settings, init, min(settings.workers, len(tasks)))
            try:
                schedule(backend, tasks, done, retry, settings.case_timeout)
            finally:
                backend.close()
    return errors
