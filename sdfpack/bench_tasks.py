"""Tasks of ``sdfpack bench``: which (method, order, case) to run, packing one case into a
record, and running many of them serially or in a pool of worker processes."""

from __future__ import annotations

import multiprocessing
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass

import numpy as np
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from planner.container import ContainerSpec
from planner.episode import EpisodeResult, run_episode
from planner.packer import PackerConfig
from planner.sequences import SequenceSet
from planner.shapes import ObjectShape
from planner.threads import limit_threads
from sdfpack.bench_args import GENETIC, BenchSettings
from sdfpack.bench_records import CaseRecord, write_record
from sdfpack.objects import load_object_set

GENETIC_GENERATIONS = 10
GENETIC_POPULATION = 10


@dataclass(frozen=True)
class Task:
    """One benchmark case: a method in an order setting on sequence ``case``."""

    method: str
    order: str
    case: int


def plan_tasks(settings: BenchSettings, cases: int) -> tuple[list[Task], list[str]]:
    """Lists every task to run (Genetic-DBL first: it is the slowest) and notes about skips."""
    notes = []
    genetic_cases = cases if settings.genetic_cases is None else min(settings.genetic_cases, cases)
    if GENETIC in settings.methods:
        skipped = [o for o in settings.orders if o != "controllable"]
        if skipped:
            notes.append(f"Genetic-DBL plans the packing order itself, so it runs in controllable "
                         f"order only; skipped in {', '.join(skipped)}.")
        if "controllable" in settings.orders and genetic_cases < cases:
            notes.append(f"Genetic-DBL ran on the first {genetic_cases} of {cases} cases; its "
                         "volume change is against DBLF on those cases.")
    tasks = []
    for method in sorted(settings.methods, key=lambda m: m != GENETIC):
        for order in settings.orders:
            if method == GENETIC and order != "controllable":
                continue
            count = genetic_cases if method == GENETIC else cases
            tasks.extend(Task(method, order, case) for case in range(count))
    return tasks, notes


def case_seed(seed: int, case: int) -> int:
    """Seed of a case's random choices (Random heuristic, genetic search)."""
    return int(np.random.SeedSequence([seed, case]).generate_state(1)[0])


@dataclass(frozen=True)
class WorkerContext:
    """What a task needs: built once per process, never sent with a task."""

    container: ContainerSpec
    shapes: dict[str, ObjectShape]
    sequences: SequenceSet
    buffer: int
    seed: int


def run_case(ctx: WorkerContext, task: Task) -> CaseRecord:
    """Packs one case and returns its record."""
    sequence = ctx.sequences.resolve(ctx.shapes, task.case)
    seed = case_seed(ctx.seed, task.case)
    method = "dblf" if task.method == GENETIC else task.method
    config = PackerConfig(method=method, order=task.order, buffer_size=ctx.buffer, seed=seed,
                          keep_maps=False)
    start = time.perf_counter()
    if task.method == GENETIC:
        from planner.genetic import run_genetic_episode

        result = run_genetic_episode(sequence, ctx.container, config, seed=seed,
                                     generations=GENETIC_GENERATIONS,
                                     population=GENETIC_POPULATION)
    else:
        result = run_episode(sequence, ctx.container, config)
    return _record(task, ctx.buffer, len(sequence), result, time.perf_counter() - start)


def _record(task: Task, buffer: int, objects: int, result: EpisodeResult,
            wall_time: float) -> CaseRecord:
    return CaseRecord(
        method=task.method, order=task.order, buffer=buffer, case=task.case, objects=objects,
        metrics=result.metrics, wall_time=wall_time,
        plan_times=tuple(float(s.plan_time) for s in result.steps),
    )


_WORKER: list[WorkerContext] = []
"""The context of a pool worker process (set by its initializer; unused in the parent)."""


def _init_worker(objects: str, container: ContainerSpec, sequences: SequenceSet, buffer: int,
                 seed: int) -> None:
    limit_threads(1)
    shapes = load_object_set(objects, container).shapes
    _WORKER.append(WorkerContext(container, shapes, sequences, buffer, seed))


def _pool_case(task: Task) -> CaseRecord:
    return run_case(_WORKER[-1], task)


@dataclass(frozen=True)
class TaskError:
    """A task that raised; it has no record, so a rerun retries it."""

    task: Task
    error: str


def _run_serial(ctx: WorkerContext, tasks: Sequence[Task],
                done: Callable[[Task, CaseRecord | None, str | None], None]) -> None:
    for task in tasks:
        try:
            record = run_case(ctx, task)
        except Exception as exc:  # one broken case must not stop the benchmark
            done(task, None, f"{type(exc).__name__}: {exc}")
        else:
            done(task, record, None)


def _run_pool(settings: BenchSettings, sequences: SequenceSet, tasks: Sequence[Task],
              done: Callable[[Task, CaseRecord | None, str | None], None]) -> None:
    context = multiprocessing.get_context("spawn")
    initargs = (settings.objects, settings.container, sequences, settings.buffer, settings.seed)
    with ProcessPoolExecutor(max_workers=min(settings.workers, len(tasks)), mp_context=context,
                             initializer=_init_worker, initargs=initargs) as pool:
        futures: dict[Future, Task] = {pool.submit(_pool_case, t): t for t in tasks}
        try:
            for future in as_completed(futures):
                try:
                    record = future.result()
                except Exception as exc:  # includes a worker that died
                    done(futures[future], None, f"{type(exc).__name__}: {exc}")
                else:
                    done(futures[future], record, None)
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise


def execute(settings: BenchSettings, ctx: WorkerContext, tasks: Sequence[Task],
            console: Console) -> list[TaskError]:
    """Runs ``tasks`` with a progress bar, writing each record as it finishes."""
    errors: list[TaskError] = []
    columns = ("[progress.description]{task.description}", BarColumn(), MofNCompleteColumn(),
               TimeElapsedColumn(), TimeRemainingColumn())
    with Progress(*columns, console=console) as progress:
        bar = progress.add_task("bench", total=len(tasks))

        def done(task: Task, record: CaseRecord | None, error: str | None) -> None:
            if record is not None:
                write_record(settings.out, record)
            else:
                errors.append(TaskError(task, error or "unknown error"))
                progress.console.print(f"[red]failed[/] {task.method} {task.order} case "
                                       f"{task.case}: {error}")
            progress.update(bar, advance=1, description=f"{task.method} {task.order}")

        if settings.workers == 1 or len(tasks) <= 1:
            _run_serial(ctx, tasks, done)
        else:
            _run_pool(settings, ctx.sequences, tasks, done)
    return errors
