"""Where ``sdfpack bench`` runs its cases: local worker processes or a Ray cluster.

Both backends keep one long-lived worker per slot (a spawned process, or a Ray actor of one
CPU), so a worker reuses what it built (the object set, the twin's cell) across cases. Faults
stay within a case: :func:`schedule` records a case that raised, whose worker died (a MuJoCo
abort, the out-of-memory killer) or that ran past ``--case-timeout``, replaces the worker
when it is gone or stuck, and retries the case once; no other case is lost. Results do not
depend on the backend or the number of workers: every case is seeded by itself and a
worker's earlier cases do not change it (see :mod:`twin.pool`).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import time
import traceback
from collections import deque
from collections.abc import Callable, Sequence
from multiprocessing.connection import Connection, wait
from typing import Protocol

from planner.errors import InvalidInputError
from sdfpack.bench_args import BenchSettings
from sdfpack.bench_records import CaseRecord
from sdfpack.bench_tasks import CaseRunner, Task, TaskError, WorkerInit

Finished = tuple[int, CaseRecord | None, str | None, bool]
"""A slot's finished case: (slot, record or None, error or None, whether the worker died)."""


class Backend(Protocol):
    """Slots that each run one case at a time."""

    slots: int

    def submit(self, slot: int, task: Task, attempt: int) -> None:
        """Starts ``task`` on the idle ``slot``."""
        ...

    def wait(self, timeout: float) -> list[Finished]:
        """The cases that finished within ``timeout`` seconds (maybe none)."""
        ...

    def replace(self, slot: int) -> None:
        """Stops the slot's worker (stuck or dead) and starts a fresh one."""
        ...

    def close(self) -> None:
        """Stops every worker."""
        ...


def _error(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}".splitlines()[0][:500]


def with_traceback(exc: BaseException, trace: str | None = None) -> str:
    """A failed case's error for the driver: the one-line error, then the traceback (the
    driver keeps the first line in its records and logs the rest, see
    :mod:`sdfpack.bench_run`)."""
    trace = trace if trace is not None else "".join(traceback.format_exception(exc))
    return f"{_error(exc)}\n{trace[-20_000:]}"


def _process_main(conn: Connection, init: WorkerInit) -> None:
    """A worker process: builds its runner, then runs the tasks it is sent until the pipe
    closes (the driver finished, or died)."""
    try:
        runner = CaseRunner(init)
    except Exception as exc:
        conn.send(("init", None, with_traceback(exc)))
        return
    while True:
        try:
            task, attempt = conn.recv()
        except (EOFError, OSError):
            break
        try:
            record = runner.run(task, attempt)
        except Exception as exc:  # the case's error (and traceback) goes back to the driver
            message: tuple = ("done", None, with_traceback(exc))
        else:
            message = ("done", record, None)
        try:
            conn.send(message)
        except (BrokenPipeError, OSError):
            break
    runner.close()


class ProcessBackend:
    """Local worker processes (spawned, one pipe each)."""

    def __init__(self, init: WorkerInit, slots: int) -> None:
        self.init = init
        self.slots = slots
        self._context = multiprocessing.get_context("spawn")
        self._workers: list = [None] * slots
        self._pipes: list[Connection | None] = [None] * slots
        self._busy: set[int] = set()
        for slot in range(slots):
            self._start(slot)

    def _start(self, slot: int) -> None:
        parent, child = self._context.Pipe()
        process = self._context.Process(target=_process_main, args=(child, self.init),
                                        daemon=True, name=f"sdfpack-bench-{slot}")
        process.start()
        child.close()
        self._workers[slot], self._pipes[slot] = process, parent

    def submit(self, slot: int, task: Task, attempt: int) -> None:
        pipe = self._pipes[slot]
        assert pipe is not None
        with contextlib.suppress(BrokenPipeError, OSError):  # a dead worker: wait() says so
            pipe.send((task, attempt))
        self._busy.add(slot)

    def wait(self, timeout: float) -> list[Finished]:
        busy = sorted(self._busy)
        handles = {}
        for slot in busy:
            handles[self._pipes[slot]] = slot
            handles[self._workers[slot].sentinel] = slot
        finished: list[Finished] = []
        for handle in wait(list(handles), timeout):
            slot = handles[handle]
            if slot not in self._busy:
                continue
            pipe = self._pipes[slot]
            message = None
            if pipe is not None and pipe.poll():
                try:
                    message = pipe.recv()
                except (EOFError, OSError):
                    message = None
            if message is None:
                self._workers[slot].join(timeout=5)
                code = self._workers[slot].exitcode
                finished.append((slot, None, f"worker process died (exit code {code})", True))
            elif message[0] == "init":
                finished.append((slot, None, f"worker failed to start: {message[2]}", True))
            else:
                finished.append((slot, message[1], message[2], False))
            self._busy.discard(slot)
        return finished

    def replace(self, slot: int) -> None:
        self._stop(slot)
        self._busy.discard(slot)
        self._start(slot)

    def _stop(self, slot: int) -> None:
        process, pipe = self._workers[slot], self._pipes[slot]
        if pipe is not None:
            pipe.close()
        if process is not None and process.is_alive():
            process.kill()  # a process this backend started, by its own handle
        if process is not None:
            process.join(timeout=10)
        self._workers[slot] = self._pipes[slot] = None

    def close(self) -> None:
        for slot in range(self.slots):
            pipe = self._pipes[slot]
            if pipe is not None:
                pipe.close()  # idle workers exit at the closed pipe
        for slot in range(self.slots):
            process = self._workers[slot]
            if process is not None:
                process.join(timeout=0 if slot in self._busy else 10)
                if process.is_alive():
                    process.kill()
                    process.join(timeout=10)
        self._workers = [None] * self.slots
        self._pipes = [None] * self.slots


class _RayCaseWorker:
    """The body of a Ray actor: a :class:`CaseRunner` kept for the actor's life."""

    def __init__(self, init: WorkerInit) -> None:
        self.runner = CaseRunner(init)

    def run(self, task: Task, attempt: int) -> CaseRecord:
        return self.runner.run(task, attempt)


class RayBackend:
    """One Ray actor (one CPU) per slot, spread over the cluster's nodes.

    Args:
        init: what every actor builds its runner from.
        slots: number of actors.
        address: ``auto`` or ``HOST:PORT`` of a running cluster, or None for a Ray
            instance started on this machine with ``slots`` CPUs.
    """

    def __init__(self, init: WorkerInit, slots: int, address: str | None) -> None:
        try:
            import ray
        except ImportError:
            raise InvalidInputError("--backend ray needs the ray package "
                                    "(pip install 'ray>=2.9')") from None
        self.ray = ray
        if not ray.is_initialized():
            options = {"include_dashboard": False, "log_to_driver": False,
                       "configure_logging": False}
            try:
                if address is None:
                    ray.init(num_cpus=slots, **options)
                else:
                    ray.init(address=address, **options)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise InvalidInputError(f"cannot connect to Ray at '{address}': "
                                        f"{_error(exc)}") from None
            self._owns = True
        else:
            self._owns = False
        self.init = init
        self.slots = slots
        self._actor_class = ray.remote(num_cpus=1, max_restarts=0,
                                       max_task_retries=0)(_RayCaseWorker)
        self._actors: list = [None] * slots
        self._refs: dict = {}  # object ref -> slot
        for slot in range(slots):
            self._start(slot)

    def _start(self, slot: int) -> None:
        self._actors[slot] = self._actor_class.options(
            scheduling_strategy="SPREAD").remote(self.init)

    def submit(self, slot: int, task: Task, attempt: int) -> None:
        self._refs[self._actors[slot].run.remote(task, attempt)] = slot

    def wait(self, timeout: float) -> list[Finished]:
        if not self._refs:
            time.sleep(min(timeout, 0.1))
            return []
        ray = self.ray
        ready, _ = ray.wait(list(self._refs), num_returns=1, timeout=timeout)
        finished: list[Finished] = []
        for ref in ready:
            slot = self._refs.pop(ref)
            try:
                record = ray.get(ref)
            except ray.exceptions.RayTaskError as exc:  # the case raised
                cause = getattr(exc, "cause", None) or exc
                finished.append((slot, None, with_traceback(cause, str(exc)), False))
            except (ray.exceptions.RayActorError, ray.exceptions.WorkerCrashedError,
                    ray.exceptions.ObjectLostError) as exc:
                finished.append((slot, None, f"worker died: {_error(exc)}", True))
            else:
                finished.append((slot, record, None, False))
        return finished

    def replace(self, slot: int) -> None:
        for ref in [r for r, s in self._refs.items() if s == slot]:
            del self._refs[ref]
        actor = self._actors[slot]
        if actor is not None:
            self.ray.kill(actor, no_restart=True)
        self._start(slot)

    def close(self) -> None:
        for actor in self._actors:
            if actor is not None:
                self.ray.kill(actor, no_restart=True)
        self._actors = [None] * self.slots
        self._refs = {}
        if self._owns:
            self.ray.shutdown()


def make_backend(settings: BenchSettings, init: WorkerInit, slots: int) -> Backend:
    """The backend ``settings`` asks for, with ``slots`` workers started.

    Raises:
        InvalidInputError: Ray is not installed or its cluster is unreachable.
    """
    if settings.backend == "ray":
        return RayBackend(init, slots, settings.ray_address)
    return ProcessBackend(init, slots)


def schedule(backend: Backend, tasks: Sequence[Task],
             done: Callable[[Task, CaseRecord | None, str | None], None],
             retry: Callable[[TaskError], None], case_timeout: float | None) -> None:
    """Runs every task on ``backend``, each failed one (raised, worker died, timed out) once
    more; ``done`` gets every task's final outcome, ``retry`` every first failure."""
    queue: deque[tuple[Task, int]] = deque((t, 0) for t in tasks)
    running: dict[int, tuple[Task, int, float]] = {}
    idle = list(range(backend.slots))

    def failed(slot: int, error: str) -> None:
        task, attempt, _ = running.pop(slot)
        if attempt == 0:
            retry(TaskError(task, error, attempt=1))
            queue.appendleft((task, 1))
        else:
            done(task, None, error)

    while queue or running:
        while idle and queue:
            slot = idle.pop(0)
            task, attempt = queue.popleft()
            backend.submit(slot, task, attempt)
            running[slot] = (task, attempt, time.monotonic())
        timeout = 1.0
        if case_timeout is not None and running:
            first = min(started for _, _, started in running.values())
            timeout = max(0.01, min(timeout, first + case_timeout - time.monotonic()))
        for slot, record, error, died in backend.wait(timeout):
            if slot not in running:
                continue
            if record is not None:
                task, _, _ = running.pop(slot)
                done(task, record, None)
            else:
                failed(slot, error or "unknown error")
            if died:
                backend.replace(slot)
            idle.append(slot)
        if case_timeout is not None:
            now = time.monotonic()
            for slot in [s for s, (_, _, t) in running.items() if now - t > case_timeout]:
                failed(slot, f"timed out after {case_timeout:g} s")
                backend.replace(slot)
                idle.append(slot)
        idle.sort()
