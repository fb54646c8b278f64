"""Following a run that is still being written: which steps are whole, and watching run.json.

The run writer (``twin.runlog.RunWriter``) writes a step's arrays, then the records that list
it, each to a temporary file renamed into place; another writer (a copy, a network file
system) may not. A step is shown only once its ``.npz`` reads back whole and valid
(:func:`twin.runfiles.load_step`): a zip archive keeps its directory at the end, so a file
still being written does not open. The first step that is not whole hides the ones listed
after it too, until it is.

A run directory can also lose files while it is viewed (deleted, cut short, a run started
again over it): :func:`run_stamp` is what the watch compares from one look to the next, so
a step file that changes after it was shown is looked at again, and a run directory that
comes back is read again even with its old modification times.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Hashable
from pathlib import Path

from twin.runlog import RunData, RunDirError


def step_file_whole(run: RunData, index: int) -> bool:
    """Whether step ``index``'s file is all there and valid (its loader accepts it)."""
    try:
        run.step_arrays(index)
    except RunDirError:
        return False
    return True


def complete_steps(run: RunData, checked: int = 0) -> tuple[RunData, int, bool]:
    """``run`` cut to its steps up to the first whose file is not whole.

    Args:
        run: the run as ``run.json`` lists it.
        checked: how many leading steps were found whole before (not opened again; reset
            when the run lists fewer, i.e. it was started again).

    Returns:
        The run (the same object when every listed step is whole), the number of whole
        leading steps, and whether a listed step is not whole yet.
    """
    steps = run.steps
    if len(steps) < checked:
        checked = 0
    while checked < len(steps) and step_file_whole(run, checked):
        checked += 1
    if checked == len(steps):
        return run, checked, False
    cut = RunData(path=run.path, run={**run.run, "steps": steps[:checked]}, metrics=run.metrics)
    return cut, checked, True


Stamp = tuple[int, int] | None
"""A file's (modification time [ns], size), None when it is not there."""


def file_stamp(path: Path) -> Stamp:
    """(modification time [ns], size) of ``path``; None when it cannot be looked at."""
    try:
        stat = os.stat(path)
    except (OSError, ValueError):
        return None
    return stat.st_mtime_ns, stat.st_size


def run_stamp(run: RunData) -> tuple[Stamp, tuple[Stamp, ...]]:
    """The stamps of ``run.json`` and of the step files ``run`` lists (all None once the
    run directory is deleted)."""
    return (file_stamp(run.path / "run.json"),
            tuple(file_stamp(run.step_file(i)) for i in range(len(run.steps))))


def watch(stamp: Callable[[], Hashable], interval: float, stop: threading.Event,
          pending: Callable[[], bool], changed: Callable[[], None]) -> None:
    """Calls ``changed`` at the first look, whenever ``stamp()`` differs from the last look
    (e.g. :func:`run_stamp`: a file changed, went away or came back), and at every look
    while ``pending()`` (a listed step was not whole yet), one look every ``interval`` [s]
    until ``stop`` is set."""
    seen: object = object()  # equal to no stamp: the first look calls changed
    while not stop.wait(interval):
        now = stamp()
        if now != seen or pending():
            seen = now
            changed()
