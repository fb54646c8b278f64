"""Tasks of ``sdfpack bench``: which (method, order, case) to run, packing one case into a
record (geometric here, physics and robot in :mod:`sdfpack.bench_twin`), and running many of
them in this process or on isolated workers (:mod:`sdfpack.bench_backends`)."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

from planner.container import ContainerSpec
from planner.episode import EpisodeResult, run_episode
from planner.heuristics import method_yaws
from planner.packer import PackerConfig
from planner.sequences import SequenceSet
from planner.shapes import DEFAULT_YAWS, ObjectShape
from planner.threads import limit_threads
from sdfpack.bench_args import (
    GENETIC,
    GENETIC_GENERATIONS,
    GENETIC_POPULATION,
    BenchSettings,
    case_seed,
)
from sdfpack.bench_build import source_build
from sdfpack.bench_records import CaseRecord
from sdfpack.bench_twin import TwinOptions
from sdfpack.objects import load_object_set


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


@dataclass(frozen=True)
class WorkerContext:
    """What a task needs: built once per process, never sent with a task."""

    container: ContainerSpec
    shapes: dict[str, ObjectShape]
    sequences: SequenceSet
    buffer: int
    seed: int
    mode: str = "geometric"
    objects: str = "builtin"
    twin: TwinOptions | None = None


def run_case(ctx: WorkerContext, task: Task) -> CaseRecord:
    """Packs one case in geometric mode and returns its record."""
    sequence = ctx.sequences.resolve(ctx.shapes, task.case)
    seed = case_seed(ctx.seed, task.case)
    method = "dblf" if task.method == GENETIC else task.method
    config = PackerConfig(method=method, order=task.order, buffer_size=ctx.buffer, seed=seed,
                          keep_maps=False, yaws=method_yaws(method))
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
        plan_times=tuple(float(s.plan_time) for s in result.steps), build=source_build(),
    )


FAULT_ENV = "SDFPACK_BENCH_FAULT"
"""Fault injection for the tests of fault isolation: ``KIND:METHOD:ORDER:CASE`` with KIND
``crash`` (the worker process exits at once, as after a MuJoCo abort), ``hang`` (the case
never finishes) or ``raise``; only on a case's first attempt. Read by the driver."""


@dataclass(frozen=True)
class WorkerInit:
    """What a worker process (or Ray actor) builds its :class:`CaseRunner` from."""

    objects: str
    container: ContainerSpec
    sequences: SequenceSet
    buffer: int
    seed: int
    mode: str = "geometric"
    twin: TwinOptions | None = None
    fault: str | None = None
    rests: bool = False
    yaws: tuple[float, ...] = DEFAULT_YAWS


class CaseRunner:
    """Runs cases in one worker: the object set loaded once, the twin's cell kept across
    cases (:class:`sdfpack.bench_twin.TwinWorker`, built at the first twin case)."""

    def __init__(self, init: WorkerInit, shapes: dict[str, ObjectShape] | None = None) -> None:
        limit_threads(1)
        source_build()  # the digest of the code as this worker started (stamped on records)
        if shapes is None:
            shapes = load_object_set(init.objects, init.container, init.yaws,
                                     rests=init.rests).shapes
        self.init = init
        self.ctx = WorkerContext(init.container, shapes, init.sequences, init.buffer,
                                 init.seed, init.mode, init.objects, init.twin)
        self._twin = None

    def _inject(self, task: Task, attempt: int) -> None:
        if not self.init.fault or attempt > 0:
            return
        kind, _, where = self.init.fault.partition(":")
        if where != f"{task.method}:{task.order}:{task.case}":
            return
        if kind == "crash":
            os._exit(70)
        if kind == "hang":
            time.sleep(3600)
        if kind == "raise":
            raise RuntimeError("injected fault")

    def run(self, task: Task, attempt: int = 0) -> CaseRecord:
        """The record of ``task`` (``attempt`` 0 first, 1 for the retry)."""
        self._inject(task, attempt)
        if self.ctx.mode == "geometric":
            return run_case(self.ctx, task)
        from sdfpack.bench_twin import TwinWorker, run_twin_case

        if self._twin is None:
            self._twin = TwinWorker(self.ctx.objects, self.ctx.container,
                                    self.ctx.twin or TwinOptions(mode=self.ctx.mode))
        names = self.ctx.sequences.sequences[task.case]
        return run_twin_case(self._twin, task.method, task.order, self.ctx.buffer, task.case,
                             names, self.ctx.shapes, self.ctx.seed,
                             case_seed(self.ctx.seed, task.case),
                             {n for s in self.ctx.sequences.sequences for n in s})

    def close(self) -> None:
        """Frees the twin's cell."""
        if self._twin is not None:
            self._twin.close()


@dataclass(frozen=True)
class TaskError:
    """A task that failed: it raised, its worker died or it timed out. A task without a
    record is retried by a rerun."""

    task: Task
    error: str
    attempt: int = 1
